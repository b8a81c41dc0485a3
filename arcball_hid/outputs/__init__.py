"""Open an output by URL, the way ``sources`` opens a device.

Every publisher of the orientation stream other than the Unix socket lives
here, one module per scheme, each a thin adapter over ``base.Output``:
``open_output("osc://127.0.0.1:9000/arcball")`` imports the module
registered for the scheme and builds its ``OUTPUT`` class (it connects when
the daemon starts it).  Each module documents its grammar in its header and
in ``GRAMMAR``.

``web.py`` is not one of them: the viewer page's endpoint is a listener whose
WebSocket connections are the socket server's own sessions (the daemon hands
it their factory), so it needs no mailbox of its own and no URL scheme.
"""

from __future__ import annotations

import importlib
from urllib.parse import urlsplit

from arcball_hid.errors import OutputError
from arcball_hid.outputs.base import Output, redact

# scheme -> module under arcball_hid.outputs that exports ``Output`` subclass ``OUTPUT``.
SCHEMES: dict[str, str] = {
    "mqtt": "mqtt",
    "mqtts": "mqtts",
    "osc": "osc",
    "opentrack": "opentrack",
    "spnav": "spnav",
}


def open_output(url: str, *, name: str = "") -> Output:
    """Build (not yet start) the output for ``url``.  Raises OutputError naming the known schemes."""
    try:
        scheme = urlsplit(url).scheme.lower()
    except ValueError as exc:  # a bad bracketed host: "[]", "[::1", "[8:1]"
        raise OutputError(f"{url!r}: malformed URL ({exc})") from None
    module_name = SCHEMES.get(scheme)
    if module_name is None:
        known = ", ".join(f"{s}://" for s in SCHEMES) or "none yet"
        raise OutputError(f"{redact(url)!r}: unknown output scheme {scheme!r} (known: {known})")
    try:
        module = importlib.import_module(f"arcball_hid.outputs.{module_name}")
    except ModuleNotFoundError as exc:
        raise OutputError(f"{redact(url)!r}: the {scheme}:// output is not available ({exc})") from None
    return module.OUTPUT(url, name=name)
