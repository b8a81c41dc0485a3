"""``evdev:/dev/input/eventN[?grab=1]``: a Linux input device through python-evdev, grabbed exclusively.

The exclusive grab (EVIOCGRAB, ``grab=1``, the default) stops the desktop from
seeing the device: a trackball dedicated to 3-D work no longer moves the cursor.

evdev delivers kernel input events (EV_REL, EV_ABS, EV_KEY, framed by
SYN_REPORT), not HID reports.  The choice made here: **synthesize HID**.  On
connect this module builds a small HID report descriptor from the device's
capabilities (buttons, REL_X/Y, REL_WHEEL/HWHEEL or their _HI_RES forms with a
Resolution Multiplier of 120, REL_Z/RX/RY/RZ/DIAL, ABS_X/Y with the device's
absinfo ranges, ABS_Z/RX/RY/RZ/WHEEL), and packs every SYN_REPORT frame into
one input report of that layout.  So everything downstream (decoder, record,
replay, the daemon) sees one kind of device, and an evdev device can be
recorded to a ``.hid`` file and replayed like any other.

Layout of the synthesized report (no report ID): 16 button bits (buttons 1-8
from BTN_LEFT..BTN_TASK, or BTN_TOUCH/BTN_STYLUS/BTN_STYLUS2 as 1-3 on tablets,
9-16 from BTN_0..BTN_7), then one signed 32-bit little-endian value per axis,
in the order of ``REL_AXES`` then ``ABS_AXES``.

Time: each report carries its frame's kernel time (the SYN_REPORT event's
``sec``/``usec``), not the time the read was processed: frames read together
were made apart, and the filters downstream go by that spacing.  On connect
the node's clock is set to CLOCK_MONOTONIC with the EVIOCSCLOCKID ioctl, as
libinput does, so these times are in the same base as every other HID
source's (the kernel's default is CLOCK_REALTIME, which jumps with the wall
clock).  A kernel that refuses the ioctl (before Linux 3.4) gets its frames
stamped at the read instead, and ``counters["read_stamped"]`` says so.

SYN_DROPPED (the kernel's buffer overflowed): events since the last
SYN_REPORT and up to the next are discarded (motion in them is lost), button
and absolute state are re-read from the device and sent in a report with no
motion, and ``counters["dropped"]`` counts it.  An I/O error (unplugged)
raises SourceGone; ``events()`` reopens the node when it comes back.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import struct
import time

from arcball_hid.errors import SourceError
from arcball_hid.hidspec import usages as hut
from arcball_hid.reports import DeviceInfo, RawReport, make_raw_report
from arcball_hid.sources.base import Source, SourceGone
from arcball_hid.sources._node import node_open_error

# Codes from linux/input-event-codes.h (python-evdev's ecodes has the same names).
EV_SYN, EV_KEY, EV_REL, EV_ABS = 0x00, 0x01, 0x02, 0x03
SYN_REPORT, SYN_DROPPED = 0, 3
REL_X, REL_Y, REL_Z, REL_RX, REL_RY, REL_RZ, REL_HWHEEL, REL_DIAL, REL_WHEEL = 0, 1, 2, 3, 4, 5, 6, 7, 8
REL_WHEEL_HI_RES, REL_HWHEEL_HI_RES = 11, 12
ABS_X, ABS_Y, ABS_Z, ABS_RX, ABS_RY, ABS_RZ, ABS_WHEEL = 0, 1, 2, 3, 4, 5, 8
BTN_0, BTN_LEFT, BTN_TOUCH, BTN_STYLUS, BTN_STYLUS2 = 0x100, 0x110, 0x14A, 0x14B, 0x14C
HI_RES_PER_DETENT = 120  # the kernel's unit for REL_*_HI_RES
# linux/input.h: #define EVIOCSCLOCKID _IOW('E', 0xa0, int): direction write, 4-byte argument.
EVIOCSCLOCKID = (1 << 30) | (4 << 16) | (ord("E") << 8) | 0xA0

# (evdev code, HID usage) in report order; wheels get their hi-res code when the device has it.
REL_AXES = ((REL_X, hut.GD_X), (REL_Y, hut.GD_Y), (REL_WHEEL, hut.GD_WHEEL), (REL_HWHEEL, hut.AC_PAN),
            (REL_Z, hut.GD_Z), (REL_RX, hut.GD_RX), (REL_RY, hut.GD_RY), (REL_RZ, hut.GD_RZ), (REL_DIAL, hut.GD_DIAL))
ABS_AXES = ((ABS_X, hut.GD_X), (ABS_Y, hut.GD_Y), (ABS_Z, hut.GD_Z), (ABS_RX, hut.GD_RX), (ABS_RY, hut.GD_RY),
            (ABS_RZ, hut.GD_RZ), (ABS_WHEEL, hut.GD_WHEEL))
HI_RES = {REL_WHEEL: REL_WHEEL_HI_RES, REL_HWHEEL: REL_HWHEEL_HI_RES}


def _item(prefix: int, value: int, size: int) -> bytes:
    """One short item: the prefix with its size code, then ``size`` little-endian bytes."""
    code = {0: 0, 1: 1, 2: 2, 4: 3}[size]
    return bytes([prefix | code]) + (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little") if size else bytes([prefix])


def _usage(usage: int, page_now: list[int]) -> bytes:
    out = b""
    if usage >> 16 != page_now[0]:
        page_now[0] = usage >> 16
        out += _item(0x04, page_now[0], 2 if page_now[0] > 0xFF else 1)  # Usage Page
    return out + _item(0x08, usage & 0xFFFF, 2 if usage & 0xFFFF > 0xFF else 1)  # Usage


def button_map(keys: list[int]) -> dict[int, int]:
    """evdev key code -> HID button number (1..16)."""
    mapping = {}
    if any(BTN_LEFT <= k <= BTN_LEFT + 7 for k in keys):
        mapping.update({BTN_LEFT + i: i + 1 for i in range(8) if BTN_LEFT + i in keys})
    else:
        mapping.update({code: n for code, n in ((BTN_TOUCH, 1), (BTN_STYLUS, 2), (BTN_STYLUS2, 3)) if code in keys})
    mapping.update({BTN_0 + i: 9 + i for i in range(8) if BTN_0 + i in keys})
    return mapping


def synthesize(rel: list[int], absinfo: dict[int, tuple[int, int]], keys: list[int]):
    """(descriptor bytes, [("rel"|"abs", code)] in report order, button map) for these capabilities."""
    axes: list[tuple[str, int]] = []
    pointer_like = REL_X in rel or ABS_X in absinfo
    app = hut.GD_MOUSE if REL_X in rel else hut.GD_POINTER if ABS_X in absinfo else hut.GD_MULTI_AXIS
    page = [hut.GENERIC_DESKTOP]
    d = _item(0x04, hut.GENERIC_DESKTOP, 1) + _item(0x08, app & 0xFF, 1) + _item(0xA0, 0x01, 1)  # Collection (Application)
    buttons = button_map(keys)
    # 16 button bits: buttons 1..n (Usage Minimum/Maximum, Logical 0..1, Input Data,Var,Abs), then padding
    n = max(buttons.values(), default=0)
    d += _item(0x74, 1, 1)  # Report Size 1
    if n:
        d += _item(0x04, hut.BUTTON, 1) + _item(0x18, 1, 1) + _item(0x28, n, 1) + _item(0x14, 0, 1) + _item(0x24, 1, 1)
        d += _item(0x94, n, 1) + _item(0x80, 0x02, 1)
        page[0] = hut.BUTTON
    if n < 16:
        d += _item(0x94, 16 - n, 1) + _item(0x80, 0x03, 1)  # Input (Cnst,Var,Abs): padding
    d += _item(0x74, 32, 1) + _item(0x94, 1, 1)  # Report Size 32, Report Count 1 from here on
    d += _item(0x14, -0x7FFFFFFF, 4) + _item(0x24, 0x7FFFFFFF, 4)  # Logical -(2^31-1) .. 2^31-1
    for code, usage in REL_AXES:
        hi = HI_RES.get(code)
        if hi is not None and hi in rel:
            # Logical Collection: the Resolution Multiplier applies to the wheel inside it (HID 1.11, HUT 4.3.1)
            d += _item(0xA0, 0x02, 1)
            d += _usage(hut.GD_RESOLUTION_MULTIPLIER, page) + _item(0x14, 0, 1) + _item(0x24, 1, 1)
            d += _item(0x34, 1, 1) + _item(0x44, HI_RES_PER_DETENT, 1) + _item(0x74, 8, 1) + _item(0xB0, 0x02, 1)
            d += _item(0x34, 0, 1) + _item(0x44, 0, 1) + _item(0x74, 32, 1)
            d += _item(0x14, -0x7FFFFFFF, 4) + _item(0x24, 0x7FFFFFFF, 4)
            d += _usage(usage, page) + _item(0x80, 0x06, 1) + _item(0xC0, 0, 0)
            axes.append(("rel", hi))
        elif code in rel:
            d += _usage(usage, page) + _item(0x80, 0x06, 1)  # Input (Data,Var,Rel)
            axes.append(("rel", code))
    for code, usage in ABS_AXES:
        if code in absinfo:
            low, high = absinfo[code]
            d += _item(0x14, low, 4) + _item(0x24, high, 4) + _usage(usage, page) + _item(0x80, 0x02, 1)
            axes.append(("abs", code))
    d += _item(0xC0, 0, 0)
    if not pointer_like and not axes:
        raise SourceError("the input device has no relative or absolute axes")
    return d, axes, buttons


def set_monotonic_clock(fd: int) -> bool:
    """Have the kernel stamp this node's events with CLOCK_MONOTONIC; False when it refuses."""
    try:
        fcntl.ioctl(fd, EVIOCSCLOCKID, struct.pack("i", time.CLOCK_MONOTONIC))
    except OSError:
        return False
    return True


def _evdev():
    try:
        import evdev
    except ImportError as exc:
        raise SourceError(f"python-evdev is not installed ({exc}); pip install evdev (Linux only)") from None
    return evdev


def _flag(text: str) -> bool:
    if text not in ("0", "1", "true", "false"):
        raise ValueError("expected 0 or 1")
    return text in ("1", "true")


class EvdevSource(Source):
    SCHEME = "evdev"
    GRAMMAR = "evdev:/dev/input/eventN[?grab=1]"
    OPTIONS = {"grab": _flag}

    def __init__(self, url: str) -> None:
        super().__init__(url)
        self.grab = self.options.get("grab", True)
        self._dev = None
        self._event_time = True
        self.counters["dropped"] = 0
        self.counters["read_stamped"] = 0

    async def _connect(self) -> DeviceInfo:
        evdev = _evdev()
        node = self.path
        try:
            dev = evdev.InputDevice(node)
        except OSError as exc:
            raise node_open_error(self.url, node, exc) from None
        try:
            # First: the kernel flushes the node's queue when its clock changes (with a
            # SYN_DROPPED when there was something in it), so nothing read is lost to it.
            self._event_time = set_monotonic_clock(dev.fd)
            self.counters["read_stamped"] = int(not self._event_time)
            caps = dev.capabilities(absinfo=True)
            rel = list(caps.get(EV_REL, []))
            absinfo = {code: (info.min, info.max) for code, info in caps.get(EV_ABS, [])}
            keys = list(caps.get(EV_KEY, []))
            descriptor, self._axes, self._buttons = synthesize(rel, absinfo, keys)
            if self.grab:
                dev.grab()
        except SourceError as exc:
            dev.close()
            raise SourceError(f"{self.url!r}: {exc}") from None
        except OSError as exc:
            dev.close()
            raise SourceError(f"{self.url!r}: cannot grab {node} (another program holds it?): {exc}") from None
        self._dev = dev
        self._format = struct.Struct(f"<H{len(self._axes)}i")
        self._rel = {code: 0 for kind, code in self._axes if kind == "rel"}
        self._abs = {code: 0 for kind, code in self._axes if kind == "abs"}
        self._mask = 0
        self._dropping = False
        self._resync()
        info = dev.info
        return DeviceInfo(name=dev.name, report_descriptor=descriptor, bus=info.bustype, vendor_id=info.vendor,
                          product_id=info.product, phys=dev.phys or "", serial=getattr(dev, "uniq", "") or "")

    def _resync(self) -> None:
        """Re-read buttons and absolute values from the device (after connect and SYN_DROPPED)."""
        dev = self._dev
        self._mask = 0
        for code in dev.active_keys():
            if code in self._buttons:
                self._mask |= 1 << (self._buttons[code] - 1)
        for code in self._abs:
            self._abs[code] = dev.absinfo(code).value

    def _pack(self) -> bytes:
        values = [self._rel[c] if kind == "rel" else self._abs[c] for kind, c in self._axes]
        return self._format.pack(self._mask, *values)

    async def _read(self) -> list[RawReport]:
        try:
            events = await self._dev.async_read()
            out = []
            for ev in events:
                if ev.type == EV_SYN:
                    if ev.code == SYN_DROPPED:
                        # Kernel rule: drop everything since the last SYN_REPORT up to the next one.
                        self.counters["dropped"] += 1
                        self._dropping = True
                        for code in self._rel:
                            self._rel[code] = 0
                    elif ev.code == SYN_REPORT:
                        if self._dropping:
                            self._dropping = False
                            self._resync()  # this frame then carries the re-read state and no motion
                        t_us = ev.sec * 1_000_000 + ev.usec if self._event_time else time.monotonic_ns() // 1000
                        out.append(make_raw_report(t_us, self._pack()))
                        for code in self._rel:
                            self._rel[code] = 0
                elif self._dropping:
                    continue
                elif ev.type == EV_REL and ev.code in self._rel:
                    self._rel[ev.code] += ev.value
                elif ev.type == EV_ABS and ev.code in self._abs:
                    self._abs[ev.code] = ev.value
                elif ev.type == EV_KEY and ev.code in self._buttons:
                    bit = 1 << (self._buttons[ev.code] - 1)
                    self._mask = self._mask | bit if ev.value else self._mask & ~bit
            return out
        except OSError as exc:
            raise SourceGone(f"{self.url!r}: read failed ({os.strerror(exc.errno) if exc.errno else exc})") from None

    async def _disconnect(self) -> None:
        dev, self._dev = self._dev, None
        if dev is None:
            return
        for step in ((lambda: dev.ungrab()) if self.grab else (lambda: None), dev.close):
            # A vanished device cannot be ungrabbed; the kernel drops the grab with it.
            with contextlib.suppress(OSError):
                step()


SOURCE = EvdevSource
