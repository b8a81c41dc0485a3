"""Filters: 1-euro (Casiez et al., CHI 2012), dead band, and the settle rule; time passed in."""

from __future__ import annotations

import math
import random

import pytest

from arcball_hid.config import FilterSettings
from arcball_hid.pointer.coords import Counts, Cursor, SensorFrame
from arcball_hid.pointer.filters import DeadBand, NoFilter, OneEuroFilter, PositionFilter


def test_one_euro_first_step_is_the_papers_low_pass():
    """One step from rest: alpha = 1 / (1 + tau / dt), tau = 1 / (2 pi cutoff); at beta 0 the
    cutoff is min_cutoff_hz."""
    f = OneEuroFilter(min_cutoff_hz=1.0, beta=0.0, d_cutoff_hz=1.0)
    f.reset(0.0, 0.0, 0)
    x, _ = f.filter(1.0, 0.0, 1_000_000)  # dt = 1 s
    assert x == pytest.approx(1 / (1 + 1 / (2 * math.pi)))


def test_one_euro_smooths_slow_jitter_and_follows_fast_motion():
    rng = random.Random(1)
    f = OneEuroFilter(min_cutoff_hz=1.0, beta=50.0, d_cutoff_hz=1.0)
    out = [f.filter(rng.uniform(-1e-3, 1e-3), 0.0, i * 1000)[0] for i in range(2000)]
    raw_rms = 1e-3 / math.sqrt(3)
    out_rms = math.sqrt(sum(v * v for v in out[500:]) / 1500)
    assert out_rms < raw_rms / 5
    # A fast ramp (2 radii/s): the 1-euro output stays within a few milliseconds of it.
    g = OneEuroFilter(min_cutoff_hz=1.0, beta=50.0, d_cutoff_hz=1.0)
    for i in range(1000):
        x = 2.0 * i / 1000
        y, _ = g.filter(x, 0.0, i * 1000)
    assert (x - y) / 2.0 < 0.01  # lag below 10 ms at speed


def test_one_euro_never_divides_by_zero_time():
    f = OneEuroFilter(1.0, 1.0, 1.0)
    f.filter(0.0, 0.0, 100)
    assert f.filter(1.0, 1.0, 100) == (0.0, 0.0)  # same time: output kept
    assert f.filter(1.0, 1.0, 50) == (0.0, 0.0)   # reordered: output kept
    x, y = f.filter(1.0, 1.0, 10_000)
    assert 0 < x < 1 and math.isfinite(y)


def test_no_filter_and_bad_parameters():
    assert NoFilter().filter(0.25, -1.0, 0) == (0.25, -1.0)
    with pytest.raises(ValueError):
        OneEuroFilter(min_cutoff_hz=0.0)


def test_dead_band_holds_jitter_and_jumps_exactly():
    band = DeadBand(2)
    band.reset(100, 100)
    for dx, dy in [(1, 0), (-1, 1), (0, -1), (2, 2), (-2, 1)]:
        assert band.filter(100 + dx, 100 + dy) == (100, 100)
    assert band.filter(103, 100) == (103, 100)  # left the band: the exact input
    assert DeadBand(0).filter(5, -5) == (5, -5)


def settings(**kw) -> FilterSettings:
    return FilterSettings(**kw)


def test_position_filter_jitter_at_rest_gives_no_motion_and_no_drift():
    rng = random.Random(7)
    pf = PositionFilter(settings(), SensorFrame(2000.0))
    pf.reset(Counts(10, -4), 0)
    outs = set()
    for i in range(1, 60_000):
        out = pf.feed(Counts(10 + rng.randint(-1, 1), -4 + rng.randint(-1, 1)), i * 1000)
        outs.add(out)
    assert outs == {Cursor(10 / 2000, -4 / 2000)}


def test_position_filter_settles_exactly_after_motion():
    pf = PositionFilter(settings(), SensorFrame(2000.0))
    t = 0
    for i in range(1, 301):
        t = i * 1000
        pf.feed(Counts(i * 3, i), t)
    assert pf.out != Cursor(900 / 2000, 300 / 2000)   # the filter lags while moving
    assert pf.tick(t + 10_000) is None or pf.out != Cursor(0.45, 0.15)
    settled = pf.tick(t + 31_000)
    assert settled == Cursor(900 / 2000, 300 / 2000)  # exact, bit for bit
    assert pf.tick(t + 40_000) is None


def test_position_filter_slow_creep_inside_band_lands_exactly():
    pf = PositionFilter(settings(dead_band=2), SensorFrame(2000.0))
    pf.feed(Counts(1, 0), 1000)
    pf.feed(Counts(2, 0), 2000)
    assert pf.held == Counts(0, 0)           # still inside the band
    pf.tick(2000 + 30_000)
    assert pf.held == Counts(2, 0) and pf.out == Cursor(2 / 2000, 0.0)


def test_filter_disabled_is_exact_every_report():
    pf = PositionFilter(settings(enabled=False, dead_band=0), SensorFrame(2000.0))
    for i in range(1, 50):
        assert pf.feed(Counts(i * 7, -i), i * 1000) == Cursor(i * 7 / 2000, -i / 2000)


def test_one_euro_lag_at_one_hertz_is_below_two_ms():
    """The defaults: a 1 Hz circle of half a radius at 1 kHz lags the input by < 2 ms."""
    pf = PositionFilter(settings(dead_band=0), SensorFrame(2000.0))
    lags = []
    r = 1000.0
    w = 2 * math.pi
    for i in range(1, 3000):
        t = i / 1000
        c = Counts(round(r * math.cos(w * t)), round(r * math.sin(w * t)))
        out = pf.feed(c, i * 1000)
        if i > 1000:
            raw = (c.x / 2000, c.y / 2000)
            speed = r * w / 2000
            lags.append(math.hypot(out.x - raw[0], out.y - raw[1]) / speed)
    assert sum(lags) / len(lags) < 0.002


def filter_state(pf: PositionFilter) -> tuple:
    band, euro = pf.band, pf.euro
    return (pf.raw, pf.held, pf.out, pf._t_raw, pf._t_held, pf._snapped, pf._t_report,
            tuple(getattr(band, s) for s in band.__slots__), tuple(getattr(euro, s) for s in euro.__slots__))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_one_late_tick_leaves_what_many_early_ticks_would(seed):
    """The settle rule acts as of the time it falls due: ticking every millisecond between
    reports, or once at the next report's time, leaves the same state (the 1-euro's too)."""
    rng = random.Random(seed)
    often, once = (PositionFilter(settings(dead_band=2, settle_ms=30.0), SensorFrame(2000.0)) for _ in range(2))
    t, x, y = 0, 0, 0
    for _ in range(3000):
        step = rng.choice((1000,) * 8 + (10_000, 29_000, 31_000, 45_000, 200_000))
        for tick in range(t + 1000, t + step, 1000):
            often.tick(tick)
        t += step
        once.tick(t)
        often.tick(t)
        if rng.random() < 0.5:
            x += rng.choice((-1, 1, 0, 0, 5, -7))
            y += rng.choice((-1, 1, 0))
        assert often.feed(Counts(x, y), t) == once.feed(Counts(x, y), t)
        assert filter_state(often) == filter_state(once)


def test_the_dead_band_lets_go_as_of_settle_ms_after_the_last_counts():
    pf = PositionFilter(settings(dead_band=2, settle_ms=30.0), SensorFrame(2000.0))
    pf.feed(Counts(2, 0), 2000)
    assert pf.held == Counts(0, 0)
    assert pf.tick(31_999) is None
    assert pf.tick(500_000) == Cursor(2 / 2000, 0.0)  # late: still as of 2 + 30 ms
    assert pf._t_held == 32_000


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
@pytest.mark.parametrize("enabled", [True, False])
def test_feed_many_is_tick_then_feed_on_each_row(seed, enabled):
    """The filter's batch form against its scalar form: outputs and state, bit for bit."""
    rng = random.Random(seed)
    frame = SensorFrame(2000.0, rotation_deg=30.0 if seed % 2 else 0.0)
    one, many = (PositionFilter(settings(enabled=enabled, dead_band=2, settle_ms=30.0), frame) for _ in range(2))
    xs, ys, ts = [], [], []
    t = x = y = 0
    for _ in range(5000):
        t += rng.choice((1000,) * 10 + (0, 125, 31_000, 200_000, -500))
        if rng.random() < 0.6:
            x += rng.choice((-2, -1, 0, 1, 1, 2, 5, -9))
            y += rng.choice((-1, 0, 1))
        xs.append(x), ys.append(y), ts.append(t)
    expected = []
    for xi, yi, ti in zip(xs, ys, ts):
        one.tick(ti)
        expected.append(one.feed(Counts(xi, yi), ti))
    got = []
    for a, b in ((0, 1), (1, 700), (700, 5000)):
        out_x, out_y, moved = many.feed_many(xs[a:b], ys[a:b], ts[a:b])
        assert moved is None
        got += [Cursor(cx, cy) for cx, cy in zip(out_x, out_y)]
    assert got == expected
    assert filter_state(many) == filter_state(one)


def test_feed_many_stops_where_the_clutch_must_act():
    pf = PositionFilter(settings(dead_band=0, settle_ms=30.0), SensorFrame(2000.0))
    # away: after the first row 3 counts from (0, 0); that row is fed
    out_x, _, _ = pf.feed_many([1, 2, 3, 4], [0, 0, 0, 0], [1000, 2000, 3000, 4000], away=(0, 0, 3))
    assert len(out_x) == 3 and pf.raw == Counts(3, 0)
    # still: before the first row 250 ms after the last motion; the last motion's time comes back
    out_x, _, t_moved = pf.feed_many([5, 5, 5], [0, 0, 0], [5000, 100_000, 300_000], still=(3000, 250_000))
    assert len(out_x) == 2 and t_moved == 5000 and pf.raw == Counts(5, 0)


def test_dead_band_takes_jitter_after_motion_back_to_the_rest_point():
    """Motion to 10, a report without motion, then jitter: +1 is followed (it could be motion),
    the jitter back returns to 10 and the axis is at rest, so +-2 is held there."""
    band = DeadBand(2, follow_us=30_000)
    band.reset(0, 0)
    for i, x in enumerate(range(2, 12, 2), 1):
        band.filter(x, 0, i * 1000)
    assert band.filter(10, 0, 6000) == (10, 0)  # the counts stop
    assert band.filter(11, 0, 7000) == (11, 0)  # one more count: followed
    assert band.filter(10, 0, 8000) == (10, 0)  # back: it was jitter
    for k, x in enumerate((12, 8, 11, 9, 12), 9):
        assert band.filter(x, 0, k * 1000) == (10, 0)
    assert band.filter(13, 0, 20_000) == (13, 0)  # out of the band: motion again
    # Steady motion keeps being followed count by count, pauses or not.
    for k, x in enumerate((14, 14, 15, 15, 16), 21):
        assert band.filter(x, 0, k * 1000) == (x, 0)
