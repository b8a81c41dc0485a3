"""A serial device the test writes by hand: a real pty behind a symlink, unplugged and replugged at will.

Not collected (no test_ prefix).  The reader at the far end (the real daemon
or a ``SerialSource``) opens the link with pyserial as it would
``/dev/ttyACM0``.  Unplugging removes the link first, then closes both ends of
the pty, so the reader sees a hang-up exactly as when a USB cable is pulled;
``plug`` makes a new pty and moves the link to it atomically.  Everything the
device writes is counted in ``written`` so a test can know the exact
``bytes`` counter the reader must end with.
"""

from __future__ import annotations

import os
import pty
import tty

from arcball_hid.framing import Encoder
from firmware_sim import Trackball


class PtyDevice:
    """Frames written one call at a time; ``encoder`` numbers them across replugs (one device counter)."""

    def __init__(self, link: str) -> None:
        self.link = link
        self.encoder = Encoder()
        self.model = Trackball()
        self.master = self.slave = -1
        self.written = 0  # every byte written to the master, partial frames included
        self._pending_request = b""

    # -- the cable ------------------------------------------------------------
    def plug(self) -> None:
        self.master, self.slave = pty.openpty()
        tty.setraw(self.master)
        tty.setraw(self.slave)  # a byte pipe, as a USB CDC port
        os.set_blocking(self.master, False)
        tmp = f"{self.link}.tmp"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(os.ttyname(self.slave), tmp)
        os.replace(tmp, self.link)

    def unplug(self) -> None:
        if os.path.lexists(self.link):
            os.unlink(self.link)
        for fd in (self.master, self.slave):
            if fd >= 0:
                os.close(fd)
        self.master = self.slave = -1

    @property
    def plugged(self) -> bool:
        return self.master >= 0

    # -- the device's side of the protocol -----------------------------------
    def requested(self) -> bool:
        """True once the host has written a whole frame (its GET_DESCRIPTOR) since the last call."""
        try:
            self._pending_request += os.read(self.master, 4096)
        except (BlockingIOError, OSError):
            return False
        if b"\x00" in self._pending_request:
            self._pending_request = b""
            return True
        return False

    def write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(self.master, view)
            except BlockingIOError:
                continue  # the pty buffer is full: the reader drains it
            view = view[n:]
        self.written += len(data)

    def boot(self, t_us: int = 0) -> None:
        """The sync byte and a HELLO, as a device sends at power-up and on GET_DESCRIPTOR."""
        self.write(b"\x00" + self.encoder.hello(t_us, self.model.descriptor, self.model.name))

    def report_frame(self, t_us: int, buttons: int = 1, dx: int = 20, dy: int = 5) -> bytes:
        return self.encoder.input_report(t_us, self.model.pack((dx, dy), buttons))

    def reports(self, n: int, t0_us: int, period_us: int = 1000, **fields) -> None:
        self.write(b"".join(self.report_frame(t0_us + i * period_us, **fields) for i in range(n)))
