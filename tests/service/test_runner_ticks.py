"""The runner's ticks: none while reads keep coming, the end of a rested drag published after
they stop, none once nothing more can fall due.  A real event loop and the real runner and
pipeline; the reads are handed to the runner as a source's push would."""

from __future__ import annotations

import asyncio

from arcball_hid.config import config_from_dict
from arcball_hid.reports import DeviceInfo, RawReport
from arcball_hid.service import runner as runner_module
from arcball_hid.service.runner import TICK_INTERVAL_S, DeviceRunner
from arcball_hid.sources.base import Connected
from firmware_sim.models import Trackball

MODEL = Trackball(cpi=800)
INFO = DeviceInfo(name=MODEL.name, report_descriptor=MODEL.descriptor, vendor_id=0x1209, product_id=MODEL.product_id)


def test_reads_push_the_tick_out_and_a_rested_drag_ends_by_a_tick_after_they_stop():
    config = config_from_dict({"device": [{"name": "m", "url": "sim", "profile": "trackball"}]})
    stream: list = []

    async def body():
        loop = asyncio.get_running_loop()
        runner = DeviceRunner(config.devices[0], (1.0, 0.0, 0.0, 0.0), lambda b: stream.extend(b))
        runner._on_connected(Connected(INFO))
        ticks = []
        real_tick = runner.pipeline.tick
        runner.pipeline.tick = lambda t: (ticks.append(t), real_tick(t))[1]
        for i in range(20):  # a clutch drag (motion past start_counts): every read pushes the tick out
            runner._on_reports([RawReport(t_us=1000 * (i + 1), data=MODEL.pack((3, 2), 0))])
            assert runner._tick is not None
            assert runner._tick.when() >= loop.time() + TICK_INTERVAL_S / 2 - 1e-6
        assert stream[-1].dragging
        rest_s = runner.pipeline.settings.drag.rest_ms / 1000
        # The drag rests rest_ms after its last report; only a tick can publish that now.
        deadline = loop.time() + rest_s + 20 * TICK_INTERVAL_S
        while stream[-1].dragging and loop.time() < deadline:
            await asyncio.sleep(TICK_INTERVAL_S)
        assert not stream[-1].dragging, "no tick ended the rested drag"
        assert ticks, "the drag ended without a tick"
        # Quiet: past what can fall due, no tick is armed until the next read.
        settings = runner.pipeline.settings
        quiet_s = max(settings.drag.rest_ms, settings.filter.settle_ms) / 1000 + 2 * TICK_INTERVAL_S
        deadline = loop.time() + quiet_s + 20 * TICK_INTERVAL_S
        while runner._tick is not None and loop.time() < deadline:
            await asyncio.sleep(TICK_INTERVAL_S)
        assert runner._tick is None, "the runner kept ticking an idle device"
        n = len(ticks)
        await asyncio.sleep(3 * TICK_INTERVAL_S)
        assert len(ticks) == n
        runner._on_reports([RawReport(t_us=10_000_000, data=MODEL.pack((1, 0), 0))])
        assert runner._tick is not None  # a read wakes the ticks again
        await runner.stop()
        assert runner._tick is None

    asyncio.run(body())
    assert runner_module.TICK_INTERVAL_S == TICK_INTERVAL_S
