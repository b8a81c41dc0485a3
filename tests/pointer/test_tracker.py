"""Tracker: exact integer accumulation, wrapping counters, absolute pointers, encoders."""

from __future__ import annotations

import random

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from devices.axes import CTR, REL, TAB_MM, TAB_WIDE
from arcball_hid.pointer.coords import Counts, SensorFrame
from arcball_hid.reports import AxisInfo, PointerReport
from arcball_hid.pointer.tracker import AxisAccumulator, Tracker, tablet_counts_per_radius, wrap_delta


def wrap16(v: int) -> int:
    return (v + 32768) % 65536 - 32768


@given(st.lists(st.integers(-127, 127), max_size=200))
def test_relative_sum_is_exact(deltas):
    t = Tracker(REL, SensorFrame(2000.0))
    for i, d in enumerate(deltas):
        t.feed(PointerReport(t_us=i, dx=d, dy=-d))
    assert t.raw_counts() == Counts(sum(deltas), -sum(deltas))
    assert t.counts() == Counts(sum(deltas), sum(deltas))  # y up


def test_relative_sum_has_no_float_rounding():
    # 10 million reports of 1 count would lose counts in float32; integers never do.
    acc = AxisAccumulator(REL["dx"])
    acc.total = 2 ** 60
    acc.add(1)
    assert acc.total == 2 ** 60 + 1


@pytest.mark.parametrize("value, last, span, step", [
    (5, 3, 65536, 2), (-32768, 32767, 65536, 1), (32767, -32768, 65536, -1), (0, 255, 256, 1),
])
def test_wrap_delta(value, last, span, step):
    assert wrap_delta(value, last, span) == step


def test_wrapping_counter_survives_losses_duplicates_and_reordering():
    rng = random.Random(5)
    true = [0]
    for _ in range(3000):
        true.append(true[-1] + rng.randint(-900, 900))  # passes the 16-bit wrap many times
    reports = [(i, wrap16(v)) for i, v in enumerate(true)]
    kept = [r for r in reports if rng.random() > 0.3]                 # 30 % lost
    kept = [r for r in kept for _ in range(2 if rng.random() < 0.05 else 1)]  # duplicated
    for i in range(0, len(kept) - 1, 50):
        kept[i], kept[i + 1] = kept[i + 1], kept[i]                      # reordered
    kept[0] = reports[0]
    kept.append(reports[-1])
    t = Tracker(CTR, SensorFrame(2000.0))
    for i, v in kept:
        t.feed(PointerReport(t_us=i, x=v, y=v))
    assert t.raw_counts() == Counts(true[-1], true[-1])


def test_counter_first_value_is_the_reference():
    t = Tracker(CTR, SensorFrame(2000.0))
    t.feed(PointerReport(t_us=0, x=1234, y=-50))
    assert t.raw_counts() == Counts(0, 0)
    t.feed(PointerReport(t_us=1, x=1240, y=-60))
    assert t.raw_counts() == Counts(6, -10)


def test_tablet_is_centered_and_sized_by_its_range():
    t = Tracker(TAB_WIDE, SensorFrame(tablet_counts_per_radius(TAB_WIDE)[0]))
    assert tablet_counts_per_radius(TAB_WIDE) == (16383 / 2, 16383 / 2)  # no physical size: logical units
    t.feed(PointerReport(t_us=0, x=16383, y=8191))
    assert t.raw_counts() == Counts(0, 0)
    t.feed(PointerReport(t_us=1, x=20000, y=0))
    assert t.raw_counts() == Counts(20000 - 16383, -8191)
    t.recenter()  # absolute: the pen is where it is
    assert t.raw_counts() == Counts(20000 - 16383, -8191)


def test_recenter_and_lost_fill():
    t = Tracker(REL, SensorFrame(2000.0))
    t.feed(PointerReport(t_us=0, dx=10, dy=3))
    t.recenter()
    assert t.raw_counts() == Counts(0, 0)
    t.expect_lost(2)
    t.feed(PointerReport(t_us=1, dx=4, dy=-1))
    assert t.raw_counts() == Counts(12, -3) and t.filled == 2


def test_encoders_each_have_a_total():
    axes = {"dial0": AxisInfo("dial0", True, -127, 127),
            "dial1": AxisInfo("dial1", False, 0, 255, wrap=True)}
    t = Tracker(axes, SensorFrame(1.0))
    assert t.kind is None
    t.feed(PointerReport(t_us=0, dials=(3, 250)))
    t.feed(PointerReport(t_us=1, dials=(-1, 4)))  # 250 -> 4 wraps forward by 10
    assert t.dial_totals == (2, 10)


@given(st.lists(st.integers(-32768, 32767), min_size=1, max_size=100), st.booleans())
def test_add_batch_equals_add(values, counter):
    info = CTR["x"] if counter else REL["dx"]
    a, b = AxisAccumulator(info), AxisAccumulator(info)
    one = []
    for v in values:
        a.add(v)
        one.append(a.total)
    assert b.add_batch(np.array(values)).tolist() == one
    assert b.total == a.total


def test_tablet_circle_is_round_on_a_surface_with_unequal_sides():
    cx, cy = tablet_counts_per_radius(TAB_MM)  # 0..32767 on both axes over 216 x 135 mm
    assert cx / (32767 / 216) == pytest.approx(67.5)  # half the shorter side, in mm
    assert cy / (32767 / 135) == pytest.approx(67.5)


def test_quirky_axes_never_raise():
    mixed = {"x": AxisInfo("x", False, 0, 100), "y": AxisInfo("y", False, 0, 65535, wrap=True)}
    t = Tracker(mixed, SensorFrame(1.0))
    assert t.kind == "relative"
    t.feed(PointerReport(t_us=0, x=50, y=65535))
    t.feed(PointerReport(t_us=1, x=60, y=2))
    assert t.raw_counts() == Counts(60 - 50, 3)
    flat = {"dial0": AxisInfo("dial0", False, 5, 5, wrap=True)}
    t = Tracker(flat, SensorFrame(1.0))
    t.feed(PointerReport(t_us=0, dials=(5,)))
    assert t.dial_totals == (0,)
