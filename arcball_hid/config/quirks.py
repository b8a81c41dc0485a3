"""Which profile fits a device: matching by USB ids and name, as libinput's quirks.

Device oddities are data, not code: each profile file in ``configs/profiles/``
(and the user's profile directories) may carry a ``[match]`` table::

    [match]
    usb = ["047d:2041"]                  # vendor:product, hex
    name = ["*Trackball*", "*SlimBlade*"] # shell globs, case-insensitive
    priority = 10                        # higher wins when several match

A profile matches when any ``usb`` entry equals the device's ids or any ``name``
glob matches its name.  An id match beats a name match; then the higher
``priority``; then the directory order (user directories before built-in ones).
No profile matching returns ``None`` (the caller keeps the plain defaults).

Pure: the loader reads the files (``arcball_hid.config.read_matches``, each
time a device connects, so edited profiles apply on the next reconnect) and
hands the checked tables to ``match_profile``.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from typing import Any, Iterable

from arcball_hid.errors import ConfigError
from arcball_hid.reports import DeviceInfo

MATCH_KEYS = ("usb", "name", "priority")


@dataclass(frozen=True, slots=True)
class ProfileMatch:
    """The checked ``[match]`` table of one profile file."""

    profile: str
    usb: tuple[tuple[int, int], ...] = ()
    name: tuple[str, ...] = ()
    priority: int = 0

    @classmethod
    def from_table(cls, profile: str, table: Any, path: str) -> ProfileMatch:
        """Check a ``[match]`` table; raises ConfigError naming file and key."""
        if not isinstance(table, dict):
            raise ConfigError("expected a table", path=path, key="match")
        unknown = sorted(set(table) - set(MATCH_KEYS))
        if unknown:
            raise ConfigError(f"unknown key (allowed: {', '.join(MATCH_KEYS)})", path=path,
                              key=f"match.{unknown[0]}")
        ids = []
        for i, entry in enumerate(table.get("usb", [])):
            ids.append(parse_usb_id(entry, path, f"match.usb[{i}]"))
        names = table.get("name", [])
        if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
            raise ConfigError(f"got {names!r}, expected an array of non-empty glob strings", path=path,
                              key="match.name")
        priority = table.get("priority", 0)
        if isinstance(priority, bool) or not isinstance(priority, int):
            raise ConfigError(f"got {priority!r}, expected an integer", path=path, key="match.priority")
        return cls(profile=profile, usb=tuple(ids), name=tuple(names), priority=priority)

    def to_table(self) -> dict[str, Any]:
        """The inverse of ``from_table``."""
        return {"usb": [format_usb_id(v, p) for v, p in self.usb], "name": list(self.name),
                "priority": self.priority}

    def score(self, info: DeviceInfo) -> tuple[int, int] | None:
        """(2 for an id match or 1 for a name match, priority), or None when it does not match."""
        if (info.vendor_id, info.product_id) in self.usb:
            return (2, self.priority)
        lowered = info.name.lower()
        if any(fnmatch.fnmatchcase(lowered, pattern.lower()) for pattern in self.name):
            return (1, self.priority)
        return None


def parse_usb_id(entry: Any, path: str = "", key: str = "usb") -> tuple[int, int]:
    """``"047d:2041"`` -> ``(0x047D, 0x2041)``; raises ConfigError for anything else."""
    try:
        vid, pid = str(entry).split(":")
        if not (isinstance(entry, str) and len(vid) == 4 and len(pid) == 4):
            raise ValueError
        return int(vid, 16), int(pid, 16)
    except ValueError:
        raise ConfigError(f"got {entry!r}, expected \"vvvv:pppp\" (4 hex digits each)", path=path or None,
                          key=key) from None


def format_usb_id(vendor_id: int, product_id: int) -> str:
    """The inverse of ``parse_usb_id``."""
    return f"{vendor_id:04x}:{product_id:04x}"


def match_profile(info: DeviceInfo, matches: Iterable[ProfileMatch]) -> str | None:
    """The name of the best matching profile for ``info``, or None.

    ``matches`` in search order (the loader's ``read_matches``): on a tie the earlier wins.
    """
    best: tuple[tuple[int, int], int] | None = None
    best_name = None
    for order, match in enumerate(matches):
        score = match.score(info)
        if score is None:
            continue
        key = (score, -order)
        if best is None or key > best:
            best, best_name = key, match.profile
    return best_name
