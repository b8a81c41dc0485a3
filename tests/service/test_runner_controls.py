"""The runner's Controls channel (buttons, wheels, a new time base): in order with the orientations,
the same from a backlog read (decode_batch) as report by report."""

from __future__ import annotations

import asyncio

from arcball_hid.config import config_from_dict
from arcball_hid.reports import Controls, DeviceInfo, RawReport
from arcball_hid.pointer.pipeline import BATCH_READ_MIN
from arcball_hid.service.runner import DeviceRunner
from arcball_hid.sources.base import Connected, Disconnected
from firmware_sim.models import Trackball

MODEL = Trackball(cpi=800, wheel=True)
INFO = DeviceInfo(name=MODEL.name, report_descriptor=MODEL.descriptor, vendor_id=0x1209,
                  product_id=MODEL.product_id)


def reports(n: int) -> list[RawReport]:
    """Button 1 down for a while, the wheel now and then, button 3 pressed late."""
    out = []
    for i in range(n):
        buttons = (1 if 5 <= i < 20 else 0) | (4 if i >= 30 else 0)
        out.append(RawReport(t_us=1000 * (i + 1), data=MODEL.pack((2, -1, 1 if i % 7 == 3 else 0), buttons)))
    return out


def run(reads: list[list[RawReport]]) -> list:
    config = config_from_dict({"device": [{"name": "ball", "url": "sim", "profile": "mouse"}]})
    stream: list = []

    async def body():
        runner = DeviceRunner(config.devices[0], (1.0, 0.0, 0.0, 0.0), lambda b: stream.extend(b), stream.append)
        runner._on_connected(Connected(INFO))
        for raws in reads:
            runner._on_reports(raws)
        runner._on_disconnected(Disconnected("gone"))

    asyncio.run(body())
    return stream


def controls(stream) -> list[tuple]:
    return [(c.t_us, c.buttons, c.axes, c.new_time_base) for c in stream if isinstance(c, Controls)]


def test_controls_come_in_order_with_the_orientations_and_a_gone_device_releases_its_buttons():
    rows = reports(40)
    stream = run([rows[:10], rows[10:25], rows[25:]])
    got = controls(stream)
    assert got[0] == (0, (), (), True)  # the connection: a new time base
    presses = [(t, b) for t, b, axes, _ in got[1:] if not axes]
    assert (6000, (1,)) in presses and (21000, ()) in presses and (31000, (3,)) in presses
    assert got[-1][1:] == ((), (), False)  # released at the disconnect
    wheel = [t for t, _, axes, _ in got if axes == (("wheel", 1),) or ("wheel", 1) in axes]
    assert wheel == [1000 * (i + 1) for i in range(40) if i % 7 == 3]
    # In order: each Controls comes after the orientations of the reports before it.
    last_t = 0
    for item in stream[1:-1]:
        assert item.t_us >= last_t
        last_t = item.t_us


def test_a_backlog_read_gives_the_same_controls_as_report_by_report():
    rows = reports(40)
    assert len(rows) >= BATCH_READ_MIN
    assert controls(run([rows])) == controls(run([[r] for r in rows]))
