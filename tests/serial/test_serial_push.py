"""Push delivery (``SerialSource.deliver_to``, the daemon's fast path) over a real pty.

The consumer calls ``deliver_to(sink)`` after each ``Connected``; from then on
reports arrive in the sink straight from the reader callback and ``events()``
yields only the next ``Disconnected``.  The reports, their order, their device
times and every counter must be exactly what the pull path (``events()``)
gives: the same firmware_sim streams and fault cases as test_serial_faults,
through the kernel's pty driver and pyserial.
"""

from __future__ import annotations

import asyncio

import pytest
from helpers.serial_pty import FAST_RECONNECT_S
from test_serial_faults import CASES, assert_exact

from arcball_hid.reports import RawReport
from arcball_hid.sources.base import Connected, Disconnected
from arcball_hid.sources.serial import SerialSource
from arcball_hid.sources.sim import SimSource
from firmware_sim import Firmware, Trackball, gestures
from firmware_sim.pty import PtyRunner


class PushRun:
    def __init__(self) -> None:
        self.reports: list[RawReport] = []
        self.events: list = []  # what events() yielded (must hold no list of reports after deliver_to)
        self.batches = 0
        self.counters: dict = {}
        self.finished = False  # the stop condition held (False: it timed out)

    @property
    def connected(self) -> list[Connected]:
        return [e for e in self.events if isinstance(e, Connected)]

    def sink(self, reports: list[RawReport]) -> None:
        assert reports, "an empty batch was pushed"
        self.batches += 1
        self.reports.extend(reports)


async def read_pushed(source, finished, timeout: float = 15.0) -> PushRun:
    run = PushRun()

    async def consume() -> None:
        async for event in source.events():
            run.events.append(event)
            if isinstance(event, list):
                run.reports.extend(event)  # counted with the rest; checked below not to happen
            if isinstance(event, Connected):
                assert source.deliver_to(run.sink) is True

    task = asyncio.create_task(consume())
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while loop.time() < deadline and not task.done() and not finished(run):
        await asyncio.sleep(0.005)
    run.finished = finished(run)
    await asyncio.sleep(0.05)  # stragglers would show up now
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    await source.close()
    run.counters = dict(source.counters)
    return run


@pytest.mark.parametrize("name", ["clean", "drop", "reorder", "corrupt", "vanish", "everything"])
def test_pushed_reports_and_counters_equal_what_was_sent(name, tmp_path):
    faults = CASES.get(name)
    fw = Firmware(Trackball(), gestures.make("random_walk", 1000, seed=4, duration_s=0.8), faults)
    runner = PtyRunner(fw, link=str(tmp_path / "ttyACM0"), realtime=False)
    runner.start()
    try:
        source = SerialSource(f"serial:{tmp_path / 'ttyACM0'}")
        source.RECONNECT_DELAY_S = FAST_RECONNECT_S
        run = asyncio.run(read_pushed(source, lambda r: runner.done.is_set() and len(r.reports) >= len(fw.delivered)))
    finally:
        runner.stop()
    assert not [e for e in run.events if isinstance(e, list)], "events() yielded reports while pushing"
    assert_exact(fw, run)
    assert run.counters["reports"] == len(fw.delivered)
    assert run.batches < len(fw.delivered), "not a single read carried two reports: nothing was batched"
    if name in ("vanish", "everything"):
        # Each vanish ends push delivery with a Disconnected; the next Connected starts it again.
        n = fw.injected["vanishes"]
        assert n >= 1 and len(run.connected) == n + 1
        assert sum(isinstance(e, Disconnected) for e in run.events) >= n


def test_sim_source_pushes_and_keeps_its_counters():
    source = SimSource("sim?gesture=random_walk&rate=2000&drop=0.1&fault_seed=3&realtime=0")
    run = asyncio.run(read_pushed(source, lambda r: len(r.reports) >= 600, timeout=10))
    assert len(run.reports) >= 600 and run.batches < len(run.reports)
    assert not [e for e in run.events if isinstance(e, list)]
    c = source.counters
    # The sim's own counters follow the pushed stream: reports, and the serial source's framing counters.
    assert c["reports"] == len(run.reports) == c["frames_ok"] - c["hellos"]
    assert c["lost"] > 0 and c["corrupt"] == 0
    steps = [b.t_us - a.t_us for a, b in zip(run.reports, run.reports[1:])]
    assert all(step > 0 and step % 500 == 0 for step in steps)  # 2 kHz device clock, in order
    assert sum(step // 500 - 1 for step in steps) == c["lost"]  # each gap is a counted loss
