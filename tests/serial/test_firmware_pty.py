"""PtyRunner's drain is exact: a byte written to the master counts as pending until a reader took it.

The vanish fault closes the pty once ``_drain`` says the reader has read
everything; if it says so while bytes are still in flight the reader loses
them, and its counters no longer equal ``Firmware.expected``.  Real pty, no fakes.
"""

from __future__ import annotations

import os

from firmware_sim import Firmware, Trackball, gestures
from firmware_sim.pty import PtyRunner

BURST = 357  # a short connection after a vanish: boot byte, HELLO, 11 input reports


def test_bytes_still_on_their_way_through_the_kernel_count_as_pending(tmp_path):
    """Right after a write to the master the bytes sit in the tty's flip buffer, not yet in FIONREAD.

    Each round is what the runner does after a vanish: a fresh pty, one burst,
    then the drain asks what is pending.  FIONREAD alone can read 0 there (the
    kernel worker that moves the flip buffer runs late, more often under load),
    so many rounds are run; the count must be exact in every round, and the
    bytes all still there for a reader.
    """
    fw = Firmware(Trackball(), gestures.make("random_walk", 1000, seed=4, duration_s=0.1))
    runner = PtyRunner(fw, link=str(tmp_path / "ttyACM0"), realtime=False)
    try:
        for i in range(1000):
            runner._open()
            try:
                burst = bytes([i % 255 + 1]) * BURST
                runner._write(burst)
                assert runner._pending() == BURST, f"round {i}: bytes in flight counted as read"
                reader = os.open(runner.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
                try:
                    assert os.read(reader, 65536) == burst
                finally:
                    os.close(reader)
                assert runner._pending() == 0
            finally:
                runner._close()
    finally:
        runner.stop()
