"""Helpers shared by the backends that open device nodes (hidraw, evdev, usb).

Private to ``sources``: a backend imports them from here, never from a sibling
backend, so each backend module stands on its own.
"""

from __future__ import annotations

import re

from arcball_hid.errors import SourceError
from arcball_hid.sources.base import SourceGone

UDEV_RULE = "configs/70-arcball-hid.rules"


def permission_hint(node: str) -> str:
    return (f"permission denied on {node}: install the udev rule {UDEV_RULE} "
            f"(sudo cp {UDEV_RULE} /etc/udev/rules.d/ && sudo udevadm control --reload && sudo udevadm trigger), "
            "then replug the device")


def node_open_error(url: str, node: str, exc: OSError) -> SourceError:
    """The error to raise for a device node that would not open: gone (the reconnect loop
    waits for it), no permission (pointing to the udev rule), or the system's reason."""
    if isinstance(exc, FileNotFoundError):
        return SourceGone(f"{url!r}: {node} does not exist (device unplugged?)")
    if isinstance(exc, PermissionError):
        return SourceError(f"{url!r}: {permission_hint(node)}")
    return SourceError(f"{url!r}: cannot open {node}: {exc.strerror or exc}")


def parse_ids(text: str, url: str, grammar: str) -> tuple[int, int, str]:
    match = re.fullmatch(r"([0-9a-fA-F]{1,4}):([0-9a-fA-F]{1,4})(?::(.+))?", text)
    if match is None:
        raise SourceError(f"{url!r}: expected {grammar} with VID and PID in hex")
    return int(match.group(1), 16), int(match.group(2), 16), match.group(3) or ""
