"""``arcball-hid devices``: what can be opened, what it is, the spec to pass, and why not when it cannot.

Sources of the list: hidapi's enumerate() for HID interfaces (``hid:`` and
``hidraw:`` specs; the descriptor comes from sysfs, which is readable even
when the node is not), and python-evdev for ``/dev/input/event*`` nodes
(``evdev:`` specs).  Each pointer-capable entry shows its decoded fields
(``5 buttons, dx, dy, wheel x12``); one that cannot be opened says why, and
for permissions points to the udev rule ``configs/70-arcball-hid.rules``.
Keyboards and other devices without pointer fields are hidden unless ``--all``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TextIO

from arcball_hid.errors import DescriptorError
from arcball_hid.hidspec import usages as hut
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.hidspec.descriptor import ReportDescriptor
from arcball_hid.sources import hidraw as hidraw_source

NAME = "devices"
HELP = "list HID and input devices that can be opened, with the spec to pass"

SYSFS_INPUT = Path("/sys/class/input")


@dataclass
class Entry:
    spec: str
    name: str
    usage: str
    openable: bool
    pointer: str = ""  # decoded fields, "" when none
    reason: str = ""  # why it cannot be opened / used
    vendor_id: int = 0
    product_id: int = 0
    alternatives: list[str] = field(default_factory=list)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--all", action="store_true", help="also list devices without pointer fields (keyboards...)")
    parser.add_argument("--json", action="store_true", help="one JSON object per device")


def _accessible(node: str) -> bool:
    return os.access(node, os.R_OK | os.W_OK)


def hid_entries() -> list[Entry]:
    """One entry per hidraw node that hidapi enumerates."""
    hid = hidraw_source.hidapi()
    if hid is None:
        return []
    by_path: dict[str, list[dict]] = {}
    for e in hid.enumerate():
        by_path.setdefault(hidraw_source._text(e.get("path")), []).append(e)
    ids_seen: dict[tuple[int, int], int] = {}
    for group in by_path.values():
        key = (group[0].get("vendor_id", 0), group[0].get("product_id", 0))
        ids_seen[key] = ids_seen.get(key, 0) + 1
    out = []
    for node, group in sorted(by_path.items()):
        e = group[0]
        vid, pid = e.get("vendor_id", 0), e.get("product_id", 0)
        name = " ".join(p for p in (hidraw_source._text(e.get("manufacturer_string")),
                                    hidraw_source._text(e.get("product_string"))) if p) or node
        serial = hidraw_source._text(e.get("serial_number"))
        spec = f"hid:{vid:04x}:{pid:04x}" + (f":{serial}" if serial and ids_seen[(vid, pid)] > 1 else "")
        usages = [(g.get("usage_page", 0) << 16) | g.get("usage", 0) for g in group]
        descriptor = hidraw_source.sysfs_descriptor(node)
        pointer, reason = "", ""
        if descriptor:
            try:
                desc = ReportDescriptor.from_bytes(descriptor)
                usages = desc.applications or usages
                pointer = PointerDecoder(desc).describe()
            except DescriptorError as exc:
                reason = f"no pointer fields ({str(exc).split(';')[0]})" if "no usable" in str(exc) else f"bad descriptor: {exc}"
        else:
            reason = "report descriptor not readable from sysfs"
        openable = _accessible(node)
        if not openable:
            reason = hidraw_source.permission_hint(node)
        usage = ", ".join(dict.fromkeys(hut.application_kind(u) for u in usages if u)) or "unknown"
        out.append(Entry(spec=spec, name=name, usage=usage, openable=openable, pointer=pointer, reason=reason,
                         vendor_id=vid, product_id=pid, alternatives=[f"hidraw:{node}", f"usb:{vid:04x}:{pid:04x}"]))
    return out


def _sysfs_caps(node: str) -> tuple[str, int, int]:
    """(name, rel bitmask, abs bitmask) of an event node from sysfs, for nodes we may not open."""
    base = SYSFS_INPUT / os.path.basename(node) / "device"
    try:
        name = (base / "name").read_text().strip()
        rel = int((base / "capabilities" / "rel").read_text().split()[-1] or "0", 16)
        absolute = int((base / "capabilities" / "abs").read_text().split()[-1] or "0", 16)
    except (OSError, ValueError, IndexError):
        return "", 0, 0
    return name, rel, absolute


def evdev_entries() -> list[Entry]:
    try:
        import evdev
    except ImportError:
        return []
    from arcball_hid.sources.evdev import ABS_X, EV_ABS, EV_REL, REL_DIAL, REL_WHEEL, REL_X

    out = []
    for node in sorted(evdev.list_devices()):
        reason = ""
        try:
            dev = evdev.InputDevice(node)
        except PermissionError:
            name, rel_mask, abs_mask = _sysfs_caps(node)
            rel = [c for c in range(16) if rel_mask >> c & 1]
            absolute = [c for c in range(64) if abs_mask >> c & 1]
            vid = pid = 0
            reason = hidraw_source.permission_hint(node)
            openable = False
        except OSError as exc:
            out.append(Entry(spec=f"evdev:{node}", name="", usage="unknown", openable=False,
                             reason=f"cannot open: {exc.strerror or exc}"))
            continue
        else:
            caps = dev.capabilities(absinfo=False)  # codes only: with absinfo, EV_ABS holds (code, AbsInfo) pairs
            rel, absolute = list(caps.get(EV_REL, [])), list(caps.get(EV_ABS, []))
            name, vid, pid = dev.name, dev.info.vendor, dev.info.product
            dev.close()
            openable = True
        if REL_X in rel:
            usage = "mouse"
        elif ABS_X in absolute:
            usage = "tablet"
        elif REL_DIAL in rel or REL_WHEEL in rel:
            usage = "encoder"
        else:
            usage = "other"
        pointer = ""
        if usage != "other":
            axes = [n for n, code in (("dx", REL_X), ("dy", 1), ("wheel", REL_WHEEL), ("dial", REL_DIAL)) if code in rel]
            axes += [n for n, code in (("x", ABS_X), ("y", 1)) if code in absolute]
            pointer = ", ".join(axes)
        elif not reason:
            reason = "no pointer axes"
        out.append(Entry(spec=f"evdev:{node}", name=name, usage=usage, openable=openable, pointer=pointer,
                         reason=reason, vendor_id=vid, product_id=pid))
    return out


def list_devices(show_all: bool = False) -> tuple[list[Entry], int]:
    """(entries to show, number hidden because they have no pointer fields)."""
    entries = hid_entries() + evdev_entries()
    shown = [e for e in entries if show_all or e.pointer or not e.openable and e.usage not in ("keyboard", "other")]
    return shown, len(entries) - len(shown)


def print_entries(entries: list[Entry], hidden: int, out: TextIO, as_json: bool) -> None:
    if as_json:
        for e in entries:
            out.write(json.dumps(asdict(e)) + "\n")
        return
    if not entries:
        out.write("no HID or input pointer devices found" + (f" ({hidden} other devices: --all)" if hidden else "") + "\n")
        return
    width = max(len(e.spec) for e in entries)
    for e in entries:
        ids = f"{e.vendor_id:04x}:{e.product_id:04x}"
        status = f"ok: {e.pointer}" if e.openable and e.pointer else f"cannot use: {e.reason}" if e.reason else "ok"
        out.write(f"{e.spec:<{width}}  {ids}  {e.usage:<12}  {e.name}\n")
        out.write(f"{'':<{width}}  {status}\n")
        if e.alternatives:
            out.write(f"{'':<{width}}  also: {', '.join(e.alternatives)}\n")
    if hidden:
        out.write(f"({hidden} device(s) without pointer fields hidden; --all shows them)\n")


def run(args: argparse.Namespace) -> int:
    entries, hidden = list_devices(args.all)
    print_entries(entries, hidden, sys.stdout, args.json)
    return 0
