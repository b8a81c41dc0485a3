"""``serial:PATH[?baud=N&hello_timeout=S&max_frame=N]``: a microcontroller speaking docs/serial-protocol.md.

    serial:/dev/ttyACM0
    serial:/dev/ttyUSB0?baud=115200
    serial:/tmp/ttyACM0?hello_timeout=5

The adapter is thin (as pyserial's ``threaded.Protocol`` over a Packetizer):
pyserial opens and configures the port, the asyncio loop watches its file
descriptor (``loop.add_reader``; pyserial is used with ``timeout=0`` so no
call ever blocks the loop), and ``arcball_hid.framing.Decoder`` does all the
protocol work.  Call order, driven by ``Source.events()``:

1. ``_connect``: open the port, send GET_DESCRIPTOR, wait for HELLO (resending
   every 0.25 s, giving up after ``hello_timeout`` with SourceError, after
   which the base class retries).  Returns DeviceInfo with the HELLO's
   descriptor, name, VID and PID (bus ``BUS_VIRTUAL``).
2. ``_read``: the RawReports decoded since the last call (``t_us`` is device
   time, unwrapped), waiting until there is at least one.  Raises SourceGone
   when the port vanished (read error, hang-up) or the device sent a HELLO
   with a different descriptor (it was replaced or reflashed).
3. ``_disconnect``: stop watching, close.  Never raises.

Push delivery (the daemon's fast path): after taking ``Connected`` from
``events()``, a consumer may call ``deliver_to(sink)``.  The reports queued so
far go to ``sink(list_of_RawReport)`` at once, and from then on every read's
reports go to it straight from the reader callback, in wire order, with no
task switch in between (at 1 kHz that saves a loop iteration and a coroutine
resume per report).  ``events()`` meanwhile waits and still yields
``Disconnected`` when the connection ends, which also ends push delivery;
call ``deliver_to`` again after the next ``Connected``.  ``sink`` runs inside
an event-loop callback: it must not block, and what it raises goes to the
loop's exception handler (the daemon's sink catches everything itself).

Counters (cumulative over reconnects; every one is defined in section 1.7 of
docs/serial-protocol.md): the framing counters (frames_ok, corrupt, lost,
duplicated, reordered, bytes_skipped, resyncs, unsupported, oversize, hellos,
bytes), ``dropped_queue`` (reports discarded, oldest first, while more than
``MAX_QUEUE`` waited for a consumer) and the base ones (connects,
disconnects, reports).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import select
import time
from collections import deque
from collections.abc import Callable

import serial

from arcball_hid.errors import SourceError
from arcball_hid.framing import COUNTER_NAMES, DEFAULT_MAX_FRAME, Decoder, Encoder, Hello, InputReport
from arcball_hid.reports import DeviceInfo, RawReport, make_raw_report
from arcball_hid.sources.base import Source, SourceGone, push_queued

BUS_VIRTUAL = 0x06  # linux/input.h: what the kernel uses for devices without a real bus
HELLO_RESEND_S = 0.25
MAX_QUEUE = 65536  # reports held for a consumer that stopped reading; older ones are dropped


def _positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise ValueError("must be > 0")
    return value


def _baud(text: str) -> int:
    value = int(text)
    if value not in serial.Serial.BAUDRATES and not 50 <= value <= 12_000_000:
        raise ValueError("not a baud rate")
    return value


class SerialSource(Source):
    SCHEME = "serial"
    GRAMMAR = "serial:PATH[?baud=N&hello_timeout=S&max_frame=N]"
    OPTIONS = {"baud": _baud, "hello_timeout": _positive_float, "max_frame": int}
    MAX_QUEUE: int = MAX_QUEUE  # per instance before the first connect, as RECONNECT_DELAY_S

    def __init__(self, url: str) -> None:
        super().__init__(url)
        if not self.path:
            raise SourceError(f"{url!r}: no port path (expected {self.GRAMMAR})")
        self.baud: int = self.options.get("baud", 115200)
        self.hello_timeout: float = self.options.get("hello_timeout", 3.0)
        self.max_frame: int = self.options.get("max_frame", DEFAULT_MAX_FRAME)
        self._totals = dict.fromkeys(COUNTER_NAMES, 0)  # counters of finished connections
        self._decoder: Decoder | None = None
        self._counters.update(dict.fromkeys(COUNTER_NAMES, 0))
        self._counters["dropped_queue"] = 0
        self._port: serial.Serial | None = None
        self._encoder = Encoder()
        self._queue: deque[RawReport] = deque()
        self._wakeup: asyncio.Event | None = None
        self._gone: str | None = None
        self._hello: Hello | None = None
        self._fd = -1
        self._sink: Callable[[list[RawReport]], None] | None = None

    @property
    def counters(self) -> dict[str, int]:
        """The base counters with the framing counters of every connection so far.

        Merged when read (status, tests), not at every read of the port: at 1 kHz
        that would be eleven sums a millisecond for nobody.
        """
        counters, totals, decoder = self._counters, self._totals, self._decoder
        now = decoder.counters if decoder is not None else None
        for name in COUNTER_NAMES:
            counters[name] = totals[name] + (now[name] if now is not None else 0)
        return counters

    @counters.setter
    def counters(self, value: dict[str, int]) -> None:
        self._counters = value

    # -- Source hooks ------------------------------------------------------------
    async def _connect(self) -> DeviceInfo:
        loop = asyncio.get_running_loop()
        try:
            port = serial.Serial(self.path, baudrate=self.baud, timeout=0, write_timeout=0)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise SourceError(f"{self.path}: {exc}") from None
        self._port = port
        self._decoder = Decoder(max_frame=self.max_frame)
        self._queue = deque(maxlen=self.MAX_QUEUE)
        self._wakeup = asyncio.Event()
        self._gone, self._hello, self._sink = None, None, None
        self._fd = port.fileno()  # pyserial opened it O_NONBLOCK: os.read never waits
        loop.add_reader(self._fd, self._on_readable)
        deadline = time.monotonic() + self.hello_timeout
        try:
            while self._hello is None:
                if self._gone is not None:
                    raise SourceGone(self._gone)
                if self._closed:
                    raise SourceError(f"{self.path}: closed while waiting for HELLO")
                self._send_request()
                left = deadline - time.monotonic()
                if left <= 0:
                    raise SourceError(f"{self.path}: no HELLO within {self.hello_timeout:g} s "
                                      "(is it an arcball-hid serial device? see docs/serial-protocol.md)")
                # Wait for data or the resend deadline, whichever comes first.  Not
                # asyncio.wait_for: on Python 3.11 it returns the inner result and drops a
                # cancellation that lands while the wakeup is being delivered, and the
                # daemon's stop then never ends.  A timer that sets the same event keeps
                # this a plain await, which always raises CancelledError when cancelled.
                self._wakeup.clear()
                timer = loop.call_later(min(HELLO_RESEND_S, left), self._wakeup.set)
                try:
                    await self._wakeup.wait()
                finally:
                    timer.cancel()
        except BaseException:
            await self._disconnect()
            raise
        hello = self._hello
        return DeviceInfo(name=hello.name, report_descriptor=hello.descriptor, bus=BUS_VIRTUAL,
                          vendor_id=hello.vendor_id, product_id=hello.product_id, phys=self.path)

    async def _read(self) -> list[RawReport]:
        assert self._wakeup is not None, "_read before _connect"
        while not self._queue:
            if self._gone is not None:
                raise SourceGone(self._gone)
            self._wakeup.clear()
            await self._wakeup.wait()
        reports = list(self._queue)
        self._queue.clear()
        return reports

    def deliver_to(self, sink: Callable[[list[RawReport]], None] | None) -> bool:
        """Push this connection's reports to ``sink`` (see the module docstring); None stops it.

        Call only after ``events()`` yielded ``Connected``.  Returns True (push
        delivery is supported); the queued reports are handed over before it returns.
        """
        self._sink = sink
        push_queued(self._queue, sink, self._counters)
        return True

    async def _disconnect(self) -> None:
        self._sink = None
        port, self._port = self._port, None
        if port is None:
            return
        # A _read still waiting (close() from another task) must wake up and end, not hang.
        if self._gone is None:
            self._gone = "closed"
        if self._wakeup is not None:
            self._wakeup.set()
        # Must not raise: after a hang-up the fd may already be invalid.
        with contextlib.suppress(OSError, ValueError, RuntimeError):
            asyncio.get_running_loop().remove_reader(port.fileno())
        with contextlib.suppress(serial.SerialException, OSError):
            port.close()
        if self._decoder is not None:
            for name in COUNTER_NAMES:
                self._totals[name] += self._decoder.counters[name]
            self._decoder = None

    # -- I/O edge ---------------------------------------------------------------
    def _send_request(self) -> None:
        if self._port is None:
            return
        try:
            self._port.write(self._encoder.descriptor_request(time.monotonic_ns() // 1000))
        except (serial.SerialException, OSError) as exc:
            # A full output buffer only delays the request; a dead port shows up on read.
            if "timeout" not in str(exc).lower():
                self._mark_gone(f"write failed: {exc}")

    def has_unread(self) -> bool:
        if self._sink is None or self._port is None:
            return False
        readable, _, _ = select.select([self._fd], [], [], 0)
        return bool(readable)

    def _on_readable(self) -> None:
        """add_reader callback: read what is there (never blocks), decode, then push or queue."""
        decoder = self._decoder
        if self._port is None or decoder is None:
            return
        try:
            # os.read on pyserial's non-blocking descriptor: Serial.read(timeout=0) would
            # add a select() and a Timeout object per call for the same bytes.
            data = os.read(self._fd, 65536)
        except BlockingIOError:
            return  # woken for nothing (another reader took it): wait for the next wakeup
        except OSError as exc:
            self._mark_gone(f"{self.path}: {exc}")
            return
        if not data:  # readable but empty: the port is gone (what pyserial reports too)
            self._mark_gone(f"{self.path}: device reports readiness to read but returned no data")
            return
        decoder.receive_data(data)
        reports: list[RawReport] = []
        replaced = False
        for event in decoder.events_received():
            if type(event) is InputReport:
                # Reports before the HELLO are kept: they are delivered right after Connected.
                reports.append(make_raw_report(t_us=event.t_us, data=event.data,
                                         lost_before=event.lost_before, late=event.late))
            elif isinstance(event, Hello):
                if self._hello is None:
                    self._hello = event
                elif event.descriptor != self._hello.descriptor:
                    # Reports after it belong to the new descriptor: reconnect, do not mix them in.
                    replaced = True
                    break
        counters = self._counters  # the framing counters are merged in when read (``counters``)
        if reports:
            sink = self._sink
            if sink is not None:
                counters["reports"] += len(reports)
                sink(reports)
            else:
                overflow = len(self._queue) + len(reports) - self.MAX_QUEUE
                if overflow > 0:  # a consumer that stopped reading: the deque keeps the newest
                    counters["dropped_queue"] += overflow
                self._queue.extend(reports)
        if replaced:
            self._mark_gone(f"{self.path}: the device sent a new descriptor")
        elif self._sink is None and self._wakeup is not None:
            # Wake _connect (HELLO?) or _read (reports queued).  While pushing, events()
            # waits only for the end of the connection: waking it per read would cost a
            # task switch per read for nothing.
            self._wakeup.set()

    def _mark_gone(self, reason: str) -> None:
        self._gone = reason
        self._sink = None  # events() takes over again: it yields Disconnected next
        if self._port is not None:  # stop the callback firing on a dead fd; _disconnect closes it
            with contextlib.suppress(OSError, ValueError, RuntimeError):
                asyncio.get_running_loop().remove_reader(self._port.fileno())
        if self._wakeup is not None:
            self._wakeup.set()


SOURCE = SerialSource
