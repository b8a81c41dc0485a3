"""Coordinate spaces: HID counts -> sphere-frame counts -> cursor (radii), and the sensor frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from arcball_hid.pointer.coords import Counts, Cursor, SensorFrame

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


@given(ints, ints, st.floats(-360, 360) | st.sampled_from([90.0, -180.0, 270.0]), st.booleans(), st.booleans(),
       st.booleans())
def test_to_cursor_scales_then_rotates(x, y, rot, swap, ix, iy):
    frame = SensorFrame(1234.5, swap, ix, iy, rot)
    c = frame.orient(Counts(x, y))
    cur = frame.to_cursor(c)
    # Undo the rotation (quarter turns were done on the integers), then the scale.
    a = 0.0 if frame.quarter_turns is not None else -math.radians(rot)
    back = ((math.cos(a) * cur.x - math.sin(a) * cur.y) * 1234.5, (math.sin(a) * cur.x + math.cos(a) * cur.y) * 1234.5)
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
    for i, (rx, ry) in enumerate(rows):
        assert (bx[i], by[i]) == frame.orient(Counts(rx, ry))


def test_zero_counts_per_radius_is_refused():
    with pytest.raises(ValueError):
        SensorFrame(0.0)


def test_unequal_axis_scales():
    frame = SensorFrame(100.0, y_counts_per_radius=200.0)
    assert frame.to_cursor(Counts(100, 200)) == Cursor(1.0, 1.0)
    assert SensorFrame(5.0).y_counts_per_radius == 5.0
