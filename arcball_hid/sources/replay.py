"""``replay:PATH[?speed=1.0&loop=0&device=0]``: a hid-recorder file as a device.

* ``speed``: 1.0 plays in the recorded rhythm, 2.0 twice as fast, 0 as fast as
  possible (reports keep the recording's own times then).
* ``loop``: 0 plays once, then the source ends (``events()`` yields
  ``Disconnected("end of recording")`` and stops); N > 0 plays N more times;
  -1 loops forever.  Each pass continues the clock after the last report.
* ``device``: which ``D:`` device of a multi-device file (default 0).

Times (``RawReport.t_us``): the recording's time scaled by 1/speed, offset to
``time.monotonic_ns()`` at connect when speed > 0 (this module is the I/O edge
that may read the clock).  A file that cannot be read raises SourceError at
connect, naming the file.
"""

from __future__ import annotations

import asyncio
import time
from pathlib import Path

from arcball_hid.errors import ArcballHidError, SourceError
from arcball_hid.hidspec.recording import PackedReports, Recording
from arcball_hid.reports import DeviceInfo, RawReport
from arcball_hid.sources.base import Source, SourceGone

BATCH = 256  # reports per _read when playing as fast as possible


def _speed(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise ValueError("speed must be >= 0")
    return value


class ReplaySource(Source):
    SCHEME = "replay"
    GRAMMAR = "replay:PATH[?speed=1.0&loop=0&device=0]"
    OPTIONS = {"speed": _speed, "loop": int, "device": int}

    def __init__(self, url: str) -> None:
        super().__init__(url)
        self.speed: float = self.options.get("speed", 1.0)
        self.loops_left: int = self.options.get("loop", 0)
        self.device: int = self.options.get("device", 0)
        self._packed: PackedReports | None = None
        self._blob = b""
        self._pos = 0
        self._offset_us = 0
        self._start_us = 0
        self.counters["passes"] = 0

    async def _connect(self) -> DeviceInfo:
        path = Path(self.path).expanduser()
        try:
            recording = Recording.parse(path)
        except OSError as exc:
            raise SourceError(f"{self.url!r}: cannot read {path}: {exc.strerror or exc}") from None
        except ArcballHidError as exc:
            raise SourceError(f"{self.url!r}: {exc}") from None
        if self.device not in recording.infos:
            raise SourceError(f"{self.url!r}: no device {self.device} in {path} (devices: {sorted(recording.infos)})")
        self._packed = recording.packed_for(self.device)
        self._blob = self._packed.flat.tobytes()
        self._pos = 0
        self._start_us = time.monotonic_ns() // 1000
        self.counters["passes"] += 1
        return recording.infos[self.device]

    def _time(self, i: int) -> int:
        assert self._packed is not None
        t = int(self._packed.t_us[i]) + self._offset_us
        if self.speed == 0:
            return t
        return self._start_us + int(t / self.speed)

    def _report(self, i: int) -> RawReport:
        assert self._packed is not None
        s = int(self._packed.starts[i])
        return RawReport(self._time(i), self._blob[s:s + int(self._packed.lengths[i])], 0)

    async def _read(self) -> list[RawReport]:
        packed = self._packed
        assert packed is not None
        if self._pos >= len(packed):
            if self.loops_left == 0:
                self._closed = True  # events() stops after reporting the end
                raise SourceGone("end of recording")
            if self.loops_left > 0:
                self.loops_left -= 1
            self.counters["passes"] += 1
            last = int(packed.t_us[-1]) if len(packed) else 0
            self._offset_us += last + 1000  # the next pass starts 1 ms after the last report
            self._pos = 0
            if not len(packed):
                await asyncio.sleep(0.01)
                return []
        if self.speed == 0:
            end = min(self._pos + BATCH, len(packed))
            out = [self._report(i) for i in range(self._pos, end)]
            self._pos = end
            await asyncio.sleep(0)
            return out
        due = self._time(self._pos)
        now = time.monotonic_ns() // 1000
        if due > now:
            await asyncio.sleep((due - now) / 1e6)
            now = time.monotonic_ns() // 1000
        out = []
        while self._pos < len(packed) and self._time(self._pos) <= now:
            out.append(self._report(self._pos))
            self._pos += 1
        return out

    async def _disconnect(self) -> None:
        self._packed = None


SOURCE = ReplaySource
