"""The serial: source over real pseudo-terminals opened with pyserial.

Every test here runs the firmware simulator on a real pty (firmware_sim.pty)
and reads it through arcball_hid.sources.serial.SerialSource; only the
device at the far end of the cable is simulated.
"""

from __future__ import annotations

import asyncio
import os
import pty
import tty

import numpy as np
import pytest
from helpers.serial_pty import FAST_RECONNECT_S, collect, run_firmware

from arcball_hid.errors import SourceError
from arcball_hid.framing import Encoder
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.reports import RawReport
from arcball_hid.sources import open_source
from arcball_hid.sources.base import Connected
from arcball_hid.sources.serial import BUS_VIRTUAL, SerialSource
from arcball_hid.pointer.tracker import AxisAccumulator
from firmware_sim import Encoders, Faults, Firmware, Trackball, gestures


def test_url_grammar():
    source = open_source("serial:/dev/ttyACM0?baud=9600&hello_timeout=0.5")
    assert isinstance(source, SerialSource)
    assert (source.path, source.baud, source.hello_timeout) == ("/dev/ttyACM0", 9600, 0.5)
    assert SerialSource("serial:///dev/ttyUSB1").path == "/dev/ttyUSB1"
    for bad, message in [("serial:/dev/x?speed=1", "unknown option 'speed'"),
                         ("serial:/dev/x?baud=fast", "bad value"),
                         ("serial:/dev/x?hello_timeout=0", "bad value"),
                         ("serial:", "no port path")]:
        with pytest.raises(SourceError, match=message):
            SerialSource(bad)


def test_a_missing_port_is_reported_and_retried(tmp_path):
    source = SerialSource(f"serial:{tmp_path}/nothing")
    source.RECONNECT_DELAY_S = FAST_RECONNECT_S

    async def main():
        return await collect(source, lambda run: len(run.disconnected) >= 2, timeout=5)

    run = asyncio.run(main())
    assert "cannot open" in run.disconnected[0].reason
    assert len(run.disconnected) >= 2 and not run.connected


def test_a_port_that_never_says_hello_times_out():
    master, slave = pty.openpty()
    tty.setraw(slave)
    try:
        source = SerialSource(f"serial:{os.ttyname(slave)}?hello_timeout=0.3")
        source.RECONNECT_DELAY_S = FAST_RECONNECT_S
        run = asyncio.run(collect(source, lambda run: len(run.disconnected) >= 1, timeout=5))
        assert "no HELLO" in run.disconnected[0].reason
        # It asked, more than once (every 0.25 s): the requests are on the master side.
        sent = os.read(master, 4096)
        assert sent.count(b"\x00") >= 2 and sent.startswith(Encoder().descriptor_request(0)[:3])
    finally:
        os.close(master)
        os.close(slave)


def test_clean_stream_over_a_pty(tmp_path):
    model = Trackball(wheel=True, report_id=3)
    fw = Firmware(model, gestures.make("circle", 1000, seed=1, radius=300))
    run = run_firmware(fw, tmp_path)
    (connected,) = run.connected
    info = connected.info
    assert info.report_descriptor == model.descriptor and info.name == model.name
    assert (info.vendor_id, info.product_id, info.bus) == (model.vendor_id, model.product_id, BUS_VIRTUAL)
    assert [r.data for r in run.reports] == fw.truth.reports
    assert [r.t_us for r in run.reports] == fw.truth.t_us
    assert {k: run.counters[k] for k in fw.expected} == fw.expected
    assert run.counters["lost"] == run.counters["corrupt"] == 0
    # Through helper C's decoder, the deltas sum to the true position.
    decoder = PointerDecoder(info.report_descriptor)
    decoded = [decoder.decode(r) for r in run.reports]
    assert (sum(p.dx for p in decoded), sum(p.dy for p in decoded)) == fw.truth.counts[-1]


def test_realtime_pacing_over_a_pty(tmp_path):
    fw = Firmware(Trackball(), gestures.make("drag", 500, duration_s=0.2))
    run = run_firmware(fw, tmp_path, realtime=True)
    assert [r.data for r in run.reports] == fw.truth.reports


@pytest.mark.parametrize("model", [Trackball(absolute=True), Encoders(3, absolute=True)], ids=repr)
def test_absolute_counters_with_ten_percent_loss_integrate_exactly(tmp_path, model):
    fw = Firmware(model, gestures.make("lissajous", 1000, seed=2, radius=20000, hz=1.0),
                  Faults(seed=8, drop=0.10))
    run = run_firmware(fw, tmp_path)
    assert run.counters["lost"] == fw.injected["dropped"] > 60
    decoder = PointerDecoder(run.connected[0].info.report_descriptor)
    names = sorted(decoder.axes)
    axes = [AxisAccumulator(decoder.axes[name]) for name in names]
    for raw in run.reports:
        report = decoder.decode(raw)
        values = report.dials if report.dials else (report.x, report.y)
        for acc, value in zip(axes, values, strict=True):
            acc.add(value)
    # The counters wrapped several times (radius 20000 > 65536/2 swing) and frames were lost, still:
    first = fw.truth.index_of(fw.delivered[0])
    truth = np.array(fw.truth.counts)
    assert np.ptp(truth[:, 0]) > 32768
    assert tuple(acc.total for acc in axes) == tuple(truth[-1] - truth[first])
    assert fw.truth.counts[-1] == (0,) * model.channels  # the figure is closed: back at the start


def test_a_new_descriptor_mid_stream_reconnects(tmp_path):
    """A device reflashed while plugged in: the reader reconnects and reports the new identity."""
    master, slave = pty.openpty()
    tty.setraw(slave)
    old, new = Trackball(), Encoders(2)
    enc = Encoder()

    async def device():
        # Answer every request: first as the trackball, then (after one report) as the encoder box.
        loop = asyncio.get_running_loop()
        answered = 0
        while answered < 2:
            data = await loop.run_in_executor(None, os.read, master, 4096)
            if b"\x81" not in data:
                continue
            model = old if answered == 0 else new
            frames = enc.hello(0, model.descriptor, model.name)
            if answered == 0:
                frames += enc.input_report(10, old.pack((1, 2), 0))
                frames += enc.hello(20, new.descriptor, new.name)  # reflashed
            os.write(master, frames)
            answered += 1

    async def main():
        source = SerialSource(f"serial:{os.ttyname(slave)}")
        source.RECONNECT_DELAY_S = FAST_RECONNECT_S
        task = asyncio.create_task(device())
        run = await collect(source, lambda run: len(run.connected) >= 2, timeout=5)
        await asyncio.wait_for(task, 2)
        return run

    try:
        run = asyncio.run(main())
    finally:
        os.close(master)
        os.close(slave)
    assert [c.info.name for c in run.connected] == [old.name, new.name]
    assert "new descriptor" in run.disconnected[0].reason
    assert [r.data for r in run.reports] == [old.pack((1, 2), 0)]
    assert isinstance(run.events[0], Connected) and isinstance(run.events[1], RawReport)


def test_close_from_another_task_ends_the_event_stream(tmp_path):
    """The daemon closes a source while its reader task waits for data: the iterator must end."""
    from firmware_sim.pty import PtyRunner

    fw = Firmware(Trackball(), gestures.make("rest", 125, duration_s=0.1))
    runner = PtyRunner(fw, link=str(tmp_path / "ttyACM0"), realtime=False)
    runner.start()

    async def main():
        source = SerialSource(f"serial:{runner.path}")
        events = []

        async def consume():
            async for event in source.events():
                events.extend(event) if isinstance(event, list) else events.append(event)

        task = asyncio.create_task(consume())
        while not runner.done.is_set() or len([e for e in events if isinstance(e, RawReport)]) < 12:
            await asyncio.sleep(0.01)
        await source.close()  # the consumer is now parked in _read: nothing more will come
        await asyncio.wait_for(task, 2)
        return events

    try:
        events = asyncio.run(main())
    finally:
        runner.stop()
    assert events[-1].reason == "closed"
