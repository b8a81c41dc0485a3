"""The sim: source: firmware_sim in-process on a real pty, read through the real serial source."""

from __future__ import annotations

import asyncio
import threading

import pytest
from helpers.serial_pty import collect

from arcball_hid.errors import SourceError
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.sources import open_source
from arcball_hid.sources.sim import SimSource
from firmware_sim import Encoders, Tablet, Trackball


def read(url: str, n_reports: int):
    source = open_source(url)
    assert isinstance(source, SimSource)
    run = asyncio.run(collect(source, lambda run: len(run.reports) >= n_reports, timeout=10))
    return source, run


def test_default_is_a_trackball_playing_the_demo_in_real_time():
    source, run = read("sim", 150)
    info = run.connected[0].info
    assert info.report_descriptor == Trackball().descriptor
    assert len(run.reports) >= 150
    decoder = PointerDecoder(info.report_descriptor)
    moves = [decoder.decode(r) for r in run.reports]
    assert any(p.dx or p.dy for p in moves) and all(p.buttons == (1,) for p in moves[:100])
    times = [r.t_us for r in run.reports]
    assert all(b - a == 1000 for a, b in zip(times, times[1:]))  # 1000 Hz device clock, nothing lost
    assert source.counters["frames_ok"] >= 151 and source.counters["lost"] == 0
    assert not source.runner._thread.is_alive()  # close() stopped the simulator


def test_rest_gesture_does_not_move():
    _, run = read("sim?gesture=rest&rate=2000&realtime=0", 400)
    decoder = PointerDecoder(run.connected[0].info.report_descriptor)
    assert all(decoder.decode(r).dx == 0 == decoder.decode(r).dy for r in run.reports)


@pytest.mark.parametrize("url, model", [
    ("sim?device=encoders&encoders=3&gesture=circle&rate=500&realtime=0", Encoders(3)),
    ("sim?device=encoders&encoders=1&absolute=1&realtime=0", Encoders(1, absolute=True)),
    ("sim?device=tablet&gesture=lissajous&g_radius=5000&realtime=0", Tablet()),
    ("sim?absolute=1&cpi=1600&wheel=1&speed=4", Trackball(cpi=1600, wheel=True, absolute=True)),
])
def test_devices_and_options(url, model):
    _, run = read(url, 200)
    assert run.connected[0].info.report_descriptor == model.descriptor
    assert run.connected[0].info.name == model.name


def test_faults_reach_the_counters():
    source, run = read("sim?gesture=random_walk&drop=0.2&corrupt=0.1&fault_seed=4&realtime=0", 500)
    assert source.counters["lost"] > 0 and source.counters["corrupt"] > 0
    assert source.firmware.injected["dropped"] > 0


@pytest.mark.parametrize("url, message", [
    ("sim?colour=red", "unknown option 'colour'"),
    ("sim?gesture=wiggle", "unknown gesture"),
    ("sim?device=joystick", "device"),
    ("sim?rate=20", "rate"),
    ("sim?drop=2", "out of 0..1"),
    ("sim?realtime=maybe", "bad value"),
])
def test_bad_options_name_the_problem(url, message):
    with pytest.raises(SourceError, match=message):
        open_source(url)


def test_no_thread_is_left_behind():
    before = threading.active_count()
    read("sim?realtime=0", 50)
    assert threading.active_count() == before
