"""Test harness: a firmware on a real pty (PtyRunner) read by a real Source (pyserial underneath).

Used by tests/serial/ and tests/helpers/golden_serial.py.
Nothing is faked: the bytes go through the kernel's pty driver, pyserial
opens and configures the slave, the asyncio loop watches its descriptor.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass, field

from arcball_hid.reports import RawReport
from arcball_hid.sources.base import Connected, Disconnected, Source
from arcball_hid.sources.serial import SerialSource
from firmware_sim.firmware import Firmware
from firmware_sim.pty import PtyRunner

FAST_RECONNECT_S = 0.05  # the base class waits 0.5 s between attempts; tests need not


@dataclass
class Run:
    events: list = field(default_factory=list)
    counters: dict = field(default_factory=dict)
    ticks_while_stalled: int = 0
    reads: int = 0  # lists of reports events() yielded
    finished: bool = False  # the stop condition held (False: it timed out)

    @property
    def reports(self) -> list[RawReport]:
        return [e for e in self.events if isinstance(e, RawReport)]

    @property
    def connected(self) -> list[Connected]:
        return [e for e in self.events if isinstance(e, Connected)]

    @property
    def disconnected(self) -> list[Disconnected]:
        return [e for e in self.events if isinstance(e, Disconnected)]


async def collect(source: Source, finished: Callable[[Run], bool], *, timeout: float = 15.0,
                  runner: PtyRunner | None = None) -> Run:
    """Read ``source`` until ``finished(run)`` (or timeout: ``run.finished`` says which), wait 50 ms, close.

    A ticker task runs alongside and counts the ticks it gets while the runner
    is stalled: a reader that blocked the loop would leave it at zero.
    """
    run = Run()
    loop = asyncio.get_running_loop()

    async def consume() -> None:
        async for event in source.events():
            if isinstance(event, list):  # one read's reports
                run.reads += 1
                run.events.extend(event)
            else:
                run.events.append(event)

    async def tick() -> None:
        while True:
            if runner is not None and runner.stalling.is_set():
                run.ticks_while_stalled += 1
            await asyncio.sleep(0.002)

    consumer, ticker = asyncio.create_task(consume()), asyncio.create_task(tick())
    deadline = loop.time() + timeout
    while loop.time() < deadline and not consumer.done() and not finished(run):
        if runner is not None and runner.error is not None:
            break
        await asyncio.sleep(0.005)
    run.finished = finished(run)
    await asyncio.sleep(0.05)  # anything extra still on its way would show up now
    for task in (consumer, ticker):
        task.cancel()
    await asyncio.gather(consumer, ticker, return_exceptions=True)
    await source.close()
    if runner is not None and runner.error is not None:
        raise runner.error
    run.counters = dict(source.counters)
    return run


def run_firmware(firmware: Firmware, tmp_path, *, realtime: bool = False, url_options: str = "",
                 timeout: float = 15.0) -> Run:
    """Serve a finite ``firmware`` on a pty behind ``tmp_path/ttyACM0``, read it with SerialSource.

    Finishes when the runner has written (and the reader drained) everything
    and every report the firmware expects to be delivered has arrived.
    """
    link = str(tmp_path / "ttyACM0")
    runner = PtyRunner(firmware, link=link, realtime=realtime)
    runner.start()
    try:
        source = SerialSource(f"serial:{link}{url_options}")
        source.RECONNECT_DELAY_S = FAST_RECONNECT_S

        def finished(run: Run) -> bool:
            return runner.done.is_set() and len(run.reports) >= len(firmware.delivered)

        return asyncio.run(collect(source, finished, timeout=timeout, runner=runner))
    finally:
        runner.stop()
