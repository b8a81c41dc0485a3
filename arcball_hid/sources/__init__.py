"""Open a device by URL, the way pyserial's ``serial_for_url`` does.

``open_source("serial:/dev/ttyACM0?baud=115200")`` imports the module registered
for the scheme and builds its ``Source`` class.  One module per scheme; each
documents its grammar in its header and in ``GRAMMAR``.
"""

from __future__ import annotations

import importlib

from arcball_hid.errors import SourceError
from arcball_hid.sources.base import Source, split_url

# scheme -> module under arcball_hid.sources that exports ``Source`` subclass ``SOURCE``.
SCHEMES: dict[str, str] = {
    "serial": "serial",
    "hid": "hidraw",
    "hidraw": "hidraw",
    "usb": "usb",
    "evdev": "evdev",
    "replay": "replay",
    "sim": "sim",
    "web": "web",
}


def open_source(url: str) -> Source:
    """Build (not yet connect) the source for ``url``.  Raises SourceError naming the known schemes."""
    scheme, _, _ = split_url(url)
    module_name = SCHEMES.get(scheme)
    if module_name is None:
        known = ", ".join(f"{s}:" for s in SCHEMES)
        raise SourceError(f"{url!r}: unknown device scheme {scheme!r} (known: {known})")
    try:
        module = importlib.import_module(f"arcball_hid.sources.{module_name}")
    except ModuleNotFoundError as exc:
        raise SourceError(f"{url!r}: the {scheme}: backend is not available ({exc})") from None
    return module.SOURCE(url)
