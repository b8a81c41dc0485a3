"""Coordinate spaces: counts -> cursor (radii) -> ball point, and the sensor frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from arcball_hid.coords import BallPoint, Counts, Cursor, SensorFrame, counts_per_radius_from, to_ball, wrap_cursor

ints = st.integers(-10**9, 10**9)


def test_hid_y_down_becomes_sphere_y_up():
    frame = SensorFrame(2000.0)
    assert frame.orient(Counts(5, 7)) == Counts(5, -7)
    assert frame.to_cursor(frame.orient(Counts(2000, -1000))) == Cursor(1.0, 0.5)


@pytest.mark.parametrize("kw, expected", [
    ({"swap_xy": True}, Counts(7, -5)),         # the sensor's x and y exchanged, then y turned up
    ({"invert_x": True}, Counts(-5, -7)),
    ({"invert_y": True}, Counts(5, 7)),
    ({"rotation_deg": 90}, Counts(7, 5)),        # counter-clockwise quarter turn of (5, -7)
    ({"rotation_deg": 180}, Counts(-5, 7)),
    ({"rotation_deg": -90}, Counts(-7, -5)),
])
def test_orient_steps_are_integer(kw, expected):
    got = SensorFrame(1.0, **kw).orient(Counts(5, 7))
    assert got == expected
    assert all(type(v) is int for v in got)


@given(ints, ints, st.floats(-360, 360), st.booleans(), st.booleans(), st.booleans())
def test_to_cursor_and_back(x, y, rot, swap, ix, iy):
    frame = SensorFrame(1234.5, swap, ix, iy, rot)
    c = frame.orient(Counts(x, y))
    back = frame.from_cursor(frame.to_cursor(c))
    assert back[0] == pytest.approx(c.x, abs=1e-6 * (abs(x) + abs(y) + 1))
    assert back[1] == pytest.approx(c.y, abs=1e-6 * (abs(x) + abs(y) + 1))


def test_arbitrary_rotation_happens_on_the_sum():
    frame = SensorFrame(1.0, rotation_deg=30.0)
    c = frame.to_cursor(frame.orient(Counts(1000, 0)))
    assert c.x == pytest.approx(1000 * math.cos(math.radians(30)))
    assert c.y == pytest.approx(1000 * math.sin(math.radians(30)))


@given(st.lists(st.tuples(ints, ints), min_size=1, max_size=20), st.floats(-360, 360), st.booleans())
def test_batch_forms_equal_scalar(rows, rot, swap):
    frame = SensorFrame(777.0, swap, True, False, rot)
    x = np.array([r[0] for r in rows], dtype=np.int64)
    y = np.array([r[1] for r in rows], dtype=np.int64)
    bx, by = frame.orient_batch(x, y)
    cx, cy = frame.to_cursor_batch(bx, by)
    for i, (rx, ry) in enumerate(rows):
        o = frame.orient(Counts(rx, ry))
        assert (bx[i], by[i]) == o
        assert (cx[i], cy[i]) == frame.to_cursor(o)


def test_wrap_reenters_at_opposite_point():
    # 0.1 radius past the rim to the right re-enters 0.1 inside on the left.
    w = wrap_cursor(Cursor(1.1, 0.0))
    assert w.x == pytest.approx(-0.9) and w.y == 0.0
    assert wrap_cursor(Cursor(0.3, 0.4)) == Cursor(0.3, 0.4)
    # Twice round: 3.1 radii is 0.1 past the rim again, back on the left.
    assert wrap_cursor(Cursor(3.1, 0.0)).x == pytest.approx(-0.9)


def test_to_ball_and_sensitivity():
    assert to_ball(Cursor(0.0, 0.0)) == BallPoint(0.0, 0.0, 1.0)
    assert to_ball(Cursor(2.0, 0.0)) == BallPoint(1.0, 0.0, 0.0)
    assert counts_per_radius_from(1000, 50.8) == pytest.approx(2000.0)
    with pytest.raises(ValueError):
        SensorFrame(0.0)


def test_unequal_axis_scales():
    frame = SensorFrame(100.0, y_counts_per_radius=200.0)
    assert frame.to_cursor(Counts(100, 200)) == Cursor(1.0, 1.0)
    assert frame.from_cursor(Cursor(1.0, 1.0)) == (100.0, 200.0)
    assert SensorFrame(5.0).y_counts_per_radius == 5.0
