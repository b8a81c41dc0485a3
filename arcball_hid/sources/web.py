"""``web:``: the viewer page's mouse or finger, as an absolute pointer (a tablet).

    web:            one device fed by ``drag`` commands (docs/protocol.md)

No hardware: the daemon's endpoints hand each ``drag`` command to ``push`` and
this source turns it into an input report of a synthetic HID descriptor
(``DESCRIPTOR``: X and Y absolute, 0..32767, and eight buttons), so the real
decoder and the whole pointer pipeline (Arcball, wrap-around, constraints,
detents) run on the page's input exactly as on a tablet's.  The daemon adds
the device when ``[web]`` is on; its profile is ``configs/profiles/web.toml``.

The mapping is fixed: the logical middle is the ball's centre and
``COUNTS_PER_RADIUS`` counts are one radius, so the area reaches two radii
each way and the cursor can leave the circle (wrap-around).  HID y grows
downward; ``drag``'s y grows upward, turned here.
"""

from __future__ import annotations

import asyncio
import struct
from collections import deque
from collections.abc import Callable

from arcball_hid.reports import DeviceInfo, RawReport
from arcball_hid.sources.base import Source, push_queued

LOGICAL_MAX = 32767
MIDDLE = LOGICAL_MAX // 2  # the tracker's centre of an absolute axis: (min + max) // 2
COUNTS_PER_RADIUS = 8192  # configs/profiles/web.toml says the same: MIDDLE / 2 radii
# Reports kept while nobody takes them (before the pipeline connects): the newest win.
BACKLOG = 256

DESCRIPTOR = bytes([
    0x05, 0x01,        # Usage Page (Generic Desktop)
    0x09, 0x02,        # Usage (Mouse)
    0xA1, 0x01,        # Collection (Application)
    0x09, 0x01,        # .Usage (Pointer)
    0xA1, 0x00,        # .Collection (Physical)
    0x05, 0x09,        # ..Usage Page (Button)
    0x19, 0x01,        # ..Usage Minimum (1)
    0x29, 0x08,        # ..Usage Maximum (8)
    0x15, 0x00,        # ..Logical Minimum (0)
    0x25, 0x01,        # ..Logical Maximum (1)
    0x95, 0x08,        # ..Report Count (8)
    0x75, 0x01,        # ..Report Size (1)
    0x81, 0x02,        # ..Input (Data,Var,Abs): buttons 1-8, one byte
    0x05, 0x01,        # ..Usage Page (Generic Desktop)
    0x09, 0x30,        # ..Usage (X)
    0x09, 0x31,        # ..Usage (Y)
    0x15, 0x00,        # ..Logical Minimum (0)
    0x26, 0xFF, 0x7F,  # ..Logical Maximum (32767)
    0x75, 0x10,        # ..Report Size (16)
    0x95, 0x02,        # ..Report Count (2)
    0x81, 0x02,        # ..Input (Data,Var,Abs): X, Y little-endian
    0xC0,              # .End Collection
    0xC0,              # End Collection
])


def _logical(v: float, sign: float) -> int:
    return max(0, min(LOGICAL_MAX, MIDDLE + round(sign * v * COUNTS_PER_RADIUS)))


def make_report(x: float, y: float, buttons: int) -> bytes:
    """The input report for cursor (x, y) in ball radii (y up) with ``buttons`` (bit 0 = button 1)."""
    return struct.pack("<BHH", buttons & 0xFF, _logical(x, 1.0), _logical(y, -1.0))


class WebSource(Source):
    SCHEME = "web"
    GRAMMAR = "web:"
    OPTIONS: dict = {}

    def __init__(self, url: str) -> None:
        super().__init__(url)
        self._sink: Callable[[list[RawReport]], None] | None = None
        self._queue: deque[RawReport] = deque(maxlen=BACKLOG)
        self._ready = asyncio.Event()
        self._last_t_us = 0
        self._last_buttons = 0
        self._last_data = make_report(0.0, 0.0, 0)
        self.counters["drags"] = 0

    def push(self, x: float, y: float, buttons: int, t_us: int) -> None:
        """One pointer event (from a ``drag`` command), stamped by the endpoint at ``t_us``.

        Delivered in this call when the runner takes pushes (the same loop callback that
        read the command), else queued for ``_read``.  Times never go backwards: two
        commands in one microsecond are a microsecond apart.
        """
        self.counters["drags"] += 1
        data = make_report(x, y, buttons)
        reports = []
        if buttons & 1 and not self._last_buttons & 1 and data[1:] != self._last_data[1:]:
            # A press somewhere new (a finger landing, no hover before it): first the move
            # there with the button still up, as a tablet reports its pen in range, so the
            # drag begins where it was pressed, not where the pointer was last.
            reports.append(self._report(bytes([self._last_buttons & 0xFF]) + data[1:], t_us))
        reports.append(self._report(data, t_us))
        self._last_buttons, self._last_data = buttons, data
        if self._sink is not None:
            self.counters["reports"] += len(reports)
            self._sink(reports)
        else:
            self._queue.extend(reports)
            self._ready.set()

    def _report(self, data: bytes, t_us: int) -> RawReport:
        t_us = max(t_us, self._last_t_us + 1)
        self._last_t_us = t_us
        return RawReport(t_us=t_us, data=data)

    async def _connect(self) -> DeviceInfo:
        return DeviceInfo(name="arcball-hid web page pointer", report_descriptor=DESCRIPTOR, bus=0x06)

    async def _read(self) -> list[RawReport]:
        while not self._queue:
            self._ready.clear()
            await self._ready.wait()
        reports = list(self._queue)
        self._queue.clear()
        return reports

    def deliver_to(self, sink: Callable[[list[RawReport]], None] | None) -> bool:
        self._sink = sink
        push_queued(self._queue, sink, self.counters)
        return True

    async def _disconnect(self) -> None:
        self._sink = None


SOURCE = WebSource
