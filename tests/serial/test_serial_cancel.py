"""Cancelling the serial source while it waits for HELLO, over a real pty.

The daemon stops a device by cancelling its task.  If that cancellation
arrives in the few loop iterations between "data arrived, the HELLO wait was
woken" and "the waiting coroutine resumed", Python 3.11's ``asyncio.wait_for``
returns the inner result and drops the cancellation: the source then asks for
HELLO again and runs on (it hung daemon shutdown about 1 time in 6).

The test puts the cancellation at each of those iterations in turn: it reads
the GET_DESCRIPTOR request from the pty master (the source now waits), writes
one input-report frame (data, but no HELLO: the wait loop goes round again),
blocks until the kernel shows the bytes readable on the slave, then lets the
loop run ``k`` iterations before ``task.cancel()``.  Nothing is faked: the
bytes go through the kernel's pty driver and pyserial reads them.
"""

from __future__ import annotations

import asyncio
import os
import pty
import select
import tty

from arcball_hid.framing import Encoder
from arcball_hid.sources.serial import SerialSource
from firmware_sim import Trackball

ITERATIONS = range(8)  # loop iterations let run between "readable" and the cancel
ROUNDS = 6  # each iteration count this many times: about 50 trials, well under a second


def _read_request(master: int) -> None:
    """Block (bounded) until the source's GET_DESCRIPTOR request is on the master side."""
    got = b""
    while b"\x00" not in got:
        ready, _, _ = select.select([master], [], [], 5)
        assert ready, "the source never asked for HELLO"
        got += os.read(master, 4096)


async def _trial(path: str, master: int, slave: int, encoder: Encoder, k: int) -> str:
    """One connect attempt cancelled ``k`` loop iterations after its data became readable.

    Returns "" when the cancellation ended the task, else what the task did instead.
    """
    # A long hello_timeout: a swallowed cancellation leaves the task waiting, never finished by a timeout.
    source = SerialSource(f"serial:{path}?hello_timeout=30")
    task = asyncio.create_task(source._connect())
    try:
        while source._wakeup is None:  # let _connect open the port and start waiting
            await asyncio.sleep(0)
        await asyncio.to_thread(_read_request, master)
        os.write(master, encoder.input_report(1, Trackball().pack((1, 0), 0)))
        ready, _, _ = select.select([slave], [], [], 5)  # blocks the loop: the schedule below is exact
        assert ready, "the pty never delivered the frame"
        for _ in range(k):
            await asyncio.sleep(0)
        task.cancel()
        await asyncio.wait({task}, timeout=2)  # bounded; a cancelled connect ends at once
        if task.cancelled():
            return ""
        return f"ended with {task.exception()!r}" if task.done() else "ran on"
    finally:
        if not task.done():  # the cancellation was swallowed: clean up for the report
            await source.close()
            task.cancel()
            await asyncio.wait({task}, timeout=5)


def test_a_cancellation_racing_the_hello_wait_is_never_swallowed():
    master, slave = pty.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    path = os.ttyname(slave)
    encoder = Encoder()

    async def main() -> list[tuple[int, str]]:
        for _round in range(ROUNDS):
            for k in ITERATIONS:
                outcome = await _trial(path, master, slave, encoder, k)
                if outcome:
                    return [(k, outcome)]  # one is enough, and each costs the 2 s bound
        return []

    try:
        swallowed = asyncio.run(main())
    finally:
        os.close(master)
        os.close(slave)
    assert swallowed == [], f"cancellations swallowed (iterations before cancel, outcome): {swallowed}"
