"""A backlog through the real daemon: hundreds of reports in one read (what a stall leaves).

In-process ``Daemon`` on a real pty (``serial:``), a subscriber on its real Unix
socket.  The test plays the firmware on the pty's master (HELLO on request, then
``framing.Encoder`` frames of firmware_sim's Trackball), writes a burst of
reports in one write, and checks that the subscriber receives exactly what a
``Pipeline`` fed those reports one by one publishes: same device times,
quaternions, drag state, rubber-band arcs and axes, in order, while the reads
that brought at least ``BATCH_READ_MIN`` reports went through
``decode_batch`` + ``feed_batch(published=...)`` (``Pipeline.feed_read``
decides; ``feed_batch`` is wrapped to see it called).
"""

from __future__ import annotations

import asyncio
import os
import pty
import shutil
import time
import tty
from dataclasses import replace

import pytest

from helpers.daemon import short_dir
from helpers.sockets import LineClient
from arcball_hid import framing
from arcball_hid.config import load_config
from arcball_hid.service.daemon import Daemon, device_specs_to_config
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.pointer.pipeline import BATCH_READ_MIN, Pipeline
from arcball_hid.reports import RawReport
from firmware_sim.models import Trackball

DEADLINE_S = 10.0


@pytest.fixture
def workdir():
    d = short_dir()
    yield d
    shutil.rmtree(d, ignore_errors=True)


async def until(pred, what: str) -> None:
    deadline = time.monotonic() + DEADLINE_S
    while not pred():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        await asyncio.sleep(0.002)


def burst(model: Trackball, n: int, t0_us: int) -> list[tuple[int, bytes]]:
    """n reports 1 ms apart: button 1 held, then released for the last fifth, with varying motion."""
    out = []
    for i in range(n):
        button = 1 if i < n * 4 // 5 else 0
        out.append((t0_us + 1000 * i, model.pack((3 + i % 5, (i % 7) - 3), button)))
    return out


def test_a_backlog_in_one_read_publishes_what_report_by_report_would(workdir, monkeypatch):
    model = Trackball(cpi=800)
    reports = burst(model, 600, 5_000)
    batches = []
    feed_batch = Pipeline.feed_batch

    def counting(self, columns, t_us, published=None):
        batches.append(len(t_us))
        return feed_batch(self, columns, t_us, published=published)

    monkeypatch.setattr(Pipeline, "feed_batch", counting)
    master, slave = pty.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    config = device_specs_to_config([f"dev=serial:{os.ttyname(slave)}"], load_config(None))
    config = replace(config, daemon=replace(config.daemon, socket=str(workdir / "d.sock"),
                                            state_file=str(workdir / "state.json")))
    encoder = framing.Encoder()

    async def body():
        daemon = Daemon(config)
        await daemon.start()
        try:
            runner = daemon.devices["dev"]
            os.set_blocking(master, False)

            def requested() -> bool:
                try:
                    return bool(os.read(master, 4096))
                except BlockingIOError:
                    return False

            await until(requested, "the source's GET_DESCRIPTOR")
            os.write(master, b"\x00" + encoder.hello(0, model.descriptor, model.name, 0x1234, model.product_id))
            await until(lambda: runner.state == "connected", "connected")
            client, start = await LineClient.subscribed(workdir / "d.sock")
            # The whole burst while the daemon is not reading (a stall): one write of all of it.
            data = b"".join(encoder.input_report(t, r) for t, r in reports)
            os.set_blocking(master, True)
            await asyncio.get_running_loop().run_in_executor(None, os.write, master, data)
            await until(lambda: runner.counters["reports"] == len(reports), "every report")
            got = []
            while True:
                try:
                    msg = await client.recv(timeout=0.5)
                except asyncio.TimeoutError:
                    break
                got.append(msg)
            await client.close()
            return start, got, dict(runner.counters), runner.info
        finally:
            await daemon.stop()

    try:
        start, got, counters, info = asyncio.run(asyncio.wait_for(body(), 30))
    finally:
        os.close(master)
        os.close(slave)

    # The reference: the same reports, decoded and fed one by one.
    decoder = PointerDecoder(model.descriptor)
    settings = config.devices[0].settings_for(info)  # the profile the daemon picked for this device
    reference = Pipeline("dev", decoder.axes, settings, orientation=tuple(start["q"]))
    expected = []
    for t, r in reports:
        o = reference.feed(decoder.decode(RawReport(t_us=t, data=r)))
        if o is not None:
            expected.append(o)
    assert counters["reports"] == counters["decoded"] == len(reports) and counters["errors"] == 0
    assert any(n >= BATCH_READ_MIN for n in batches), f"no read took the batch path (reads: {batches})"
    assert got[:len(expected)] and len(got) >= len(expected)
    for msg, o in zip(got, expected):
        assert round(msg["t"] * 1e6) == o.t_us
        assert tuple(msg["q"]) == o.q and msg["dragging"] == o.dragging
        assert (None if msg["arc"] is None else tuple(map(tuple, msg["arc"]))) == o.arc
        assert (None if msg["axis"] is None else tuple(msg["axis"])) == o.axis
    assert [m["seq"] for m in got] == list(range(1, len(got) + 1))
