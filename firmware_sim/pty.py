"""Run a Firmware on a real pseudo-terminal, in a background thread.

The slave side is what a program opens, exactly like ``/dev/ttyACM0``; with
``link=PATH`` a symlink at PATH always points at the current slave, so a
*vanish* (close the pty, wait, open a new one, move the link) looks to the
reader like a USB device unplugged and plugged back in.

    runner = PtyRunner(firmware, link="/tmp/ttyACM0", realtime=True)
    path = runner.start()        # the path to open (the link if given)
    ...                          # a reader opens path with pyserial
    runner.wait_done(timeout=5)  # finite gestures: every byte written and read
    runner.stop()

Rules: the runner keeps its own slave fd open (in raw mode) so bytes written
before the reader opens are not mangled by the line discipline and the master
never sees a hang-up; with ``wait_for_host=True`` (default) it writes nothing
until the host's first GET_DESCRIPTOR (pyserial flushes the input queue on
open, which would otherwise eat the boot HELLO).  Before a vanish and at the
end it waits until the reader has drained the slave's input queue, so no byte
is lost in the kernel and the firmware's ``expected`` counters stay exact.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import pty
import select
import struct
import termios
import threading
import time
import tty

from firmware_sim.firmware import Firmware, Stall, Vanish, Write

POLL_S = 0.02
DRAIN_TIMEOUT_S = 5.0


class PtyRunner:
    """See module docstring.  ``speed`` scales real time (2.0 = twice as fast); ignored if not realtime."""

    def __init__(self, firmware: Firmware, *, link: str | None = None, realtime: bool = True,
                 wait_for_host: bool = True, speed: float = 1.0) -> None:
        self.firmware = firmware
        self.link = link
        self.realtime = realtime
        self.wait_for_host = wait_for_host
        self.speed = speed
        self.slave_path = ""
        self.done = threading.Event()  # every action carried out and drained
        self.stalling = threading.Event()  # set while a Stall is being carried out
        self.vanished = 0  # vanishes carried out
        self.error: BaseException | None = None
        self._master = self._slave = -1
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()

    # -- control (any thread) ---------------------------------------------------
    def start(self) -> str:
        """Open the pty, start the thread; return the path a reader should open."""
        self._open()
        self._thread = threading.Thread(target=self._run, name="firmware_sim-pty", daemon=True)
        self._thread.start()
        return self.path

    @property
    def path(self) -> str:
        return self.link or self.slave_path

    def wait_done(self, timeout: float | None = None) -> bool:
        return self.done.wait(timeout)

    def stop(self) -> None:
        """Stop the thread, close the pty, remove the link.  Safe to call twice."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5)
        self._close()
        if self.link and os.path.islink(self.link):
            os.unlink(self.link)

    # -- the thread ---------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._serve()
        except BaseException as exc:  # recorded for the test/daemon; the thread must not die silently
            self.error = exc
            self.done.set()

    def _serve(self) -> None:
        fw = self.firmware
        if self.wait_for_host and not self._wait_for_request():
            return
        t0 = time.monotonic()
        t_first: int | None = None
        for action in fw.actions():
            if self._stop.is_set():
                return
            self._service_host()
            if isinstance(action, Write):
                if self.realtime:
                    if t_first is None:
                        t_first = action.t_us
                    due = t0 + (action.t_us - t_first) / 1e6 / self.speed
                    self._sleep_until(due)
                self._write(action.data)
            elif isinstance(action, Stall):
                self.stalling.set()
                self._sleep_until(time.monotonic() + action.ms / 1000)
                self.stalling.clear()
            elif isinstance(action, Vanish):
                self._drain()
                if self.link and os.path.islink(self.link):
                    os.unlink(self.link)  # first, so a quick reopen cannot find the dying pty
                self._close()
                self.vanished += 1
                self._sleep_until(time.monotonic() + action.ms / 1000)
                self._open()
                if self.wait_for_host and not self._wait_for_request():
                    return
                if self.realtime:  # device time ran on while unplugged; do not rush to catch up
                    t0, t_first = time.monotonic(), None
        self._drain()
        self.done.set()
        while not self._stop.is_set():  # stay plugged in, still answering requests
            self._service_host(timeout=POLL_S * 5)

    def _open(self) -> None:
        master, slave = pty.openpty()
        tty.setraw(slave)  # no echo, no CR/LF mangling: a byte pipe like a USB CDC port
        self._master, self._slave = master, slave
        self.slave_path = os.ttyname(slave)
        if self.link:
            tmp = f"{self.link}.tmp{os.getpid()}"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self.slave_path, tmp)
            os.replace(tmp, self.link)  # atomic: the link is never missing half-way

    def _close(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):  # closing is all we want; already closed is fine
                    os.close(fd)
        self._master = self._slave = -1

    def _sleep_until(self, due: float) -> None:
        while not self._stop.is_set():
            left = due - time.monotonic()
            if left <= 0:
                return
            self._service_host(timeout=min(left, POLL_S))

    def _wait_for_request(self) -> bool:
        requests = self.firmware.injected["hello_requests"]
        while not self._stop.is_set():
            self._service_host(timeout=POLL_S)
            if self.firmware.injected["hello_requests"] > requests:
                return True
        return False

    def _service_host(self, timeout: float = 0.0) -> None:
        """Pass whatever the host wrote to the firmware (GET_DESCRIPTOR requests)."""
        if self._master < 0:
            return
        readable, _, _ = select.select([self._master], [], [], timeout)
        if readable:
            try:
                data = os.read(self._master, 4096)
            except OSError as exc:
                if exc.errno not in (errno.EIO, errno.EAGAIN):
                    raise
                return
            self.firmware.receive_data(data)

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view and not self._stop.is_set():
            _, writable, _ = select.select([], [self._master], [], POLL_S)
            if not writable:
                self._service_host()
                continue
            written = os.write(self._master, view)
            view = view[written:]

    def _pending(self) -> int:
        """Bytes written to the master that no reader has taken from the slave yet.

        FIONREAD alone counts only what the line discipline holds.  A byte written
        to the master first waits in the tty's flip buffer until a kernel worker
        moves it on, and under load that worker can run many milliseconds late: a
        burst the reader has not even seen then reads as 0, and a vanish closed the
        pty on it (the reader lost a whole short connection, boot byte and HELLO
        included).  A zero-timeout poll of the slave first makes n_tty finish that
        work when nothing is available yet (n_tty_poll -> tty_buffer_flush_work),
        so a 0 after it means every byte was read.  The poll consumes nothing.
        """
        select.select([self._slave], [], [], 0)
        raw = fcntl.ioctl(self._slave, termios.FIONREAD, struct.pack("i", 0))
        return struct.unpack("i", raw)[0]

    def _drain(self) -> None:
        """Wait until the reader has read every byte written (``_pending`` is exact, see there)."""
        deadline = time.monotonic() + DRAIN_TIMEOUT_S
        while self._pending() and time.monotonic() < deadline and not self._stop.is_set():
            self._service_host(timeout=0.005)
