"""Batch forms (numpy, for replaying recordings) agree with the scalar forms to 1e-12;
``Arcball.drag_batch`` agrees with ``drag`` bit for bit.

Random inputs cover inside and outside the circle, chunk boundaries (the batch
code works in chunks of 8192 rows), far-away and infinite positions and the
degenerate point-on-axis cases.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from arcball_hid import arcball as ab
from arcball_hid.arcball import (
    Arcball,
    ArcballError,
    constrain_to_axis,
    constrain_to_axis_batch,
    map_to_sphere,
    map_to_sphere_batch,
    quat_from_axis_angle,
    quat_from_ball_points,
    quat_from_ball_points_batch,
    quat_mul,
    quat_mul_batch,
    quat_normalize,
    quat_normalize_batch,
    wrap_point,
    wrap_point_batch,
)

TOL = 1e-12
SEEDS = [0, 1, 2]


def rows(f, *columns):
    """The scalar form applied row by row (on plain floats, as callers pass them)."""
    return np.array([f(*args) for args in zip(*(np.asarray(c).tolist() for c in columns))], dtype=np.float64)


def sphere(rng, n):
    xy = rng.uniform(-1.5, 1.5, (n, 2))
    return map_to_sphere_batch(xy, (0.0, 0.0), 1.0)


def quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1)[:, None]


@pytest.mark.parametrize("seed", SEEDS)
def test_map_to_sphere_batch_equals_scalar(seed):
    rng = np.random.default_rng(seed)
    n = 2 * ab._CHUNK + 77
    center = tuple(rng.uniform(-500, 500, 2).tolist())
    radius = float(rng.uniform(1, 400))
    xy = np.asarray(center) + rng.uniform(-3 * radius, 3 * radius, (n, 2))
    xy[5] = (1e300, -1e300)  # squaring overflows: the far silhouette
    xy[6] = (math.inf, 2.0)
    xy[7] = center  # the pole
    xy[8] = (center[0] + radius, center[1])  # on the rim
    got = map_to_sphere_batch(xy, center, radius)
    want = rows(lambda x, y: map_to_sphere(x, y, center, radius), xy[:, 0], xy[:, 1])
    assert got.shape == (n, 3)
    assert np.max(np.abs(got - want)) <= TOL
    assert np.isfinite(got).all()
    # All inside: the fast path.
    inner = np.asarray(center) + rng.uniform(-0.7 * radius, 0.7 * radius, (1000, 2))
    want = rows(lambda x, y: map_to_sphere(x, y, center, radius), inner[:, 0], inner[:, 1])
    assert np.max(np.abs(map_to_sphere_batch(inner, center, radius) - want)) <= TOL


def test_map_to_sphere_batch_refuses_nan_and_bad_radius():
    with pytest.raises(ArcballError, match="NaN"):
        map_to_sphere_batch(np.array([[0.0, 0.0], [math.nan, 1.0]]), (0, 0), 1.0)
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ArcballError, match="radius"):
            map_to_sphere_batch(np.zeros((2, 2)), (0, 0), bad)
    assert map_to_sphere_batch(np.zeros((0, 2)), (0, 0), 1.0).shape == (0, 3)


@pytest.mark.parametrize("seed", SEEDS)
def test_wrap_point_batch_equals_scalar(seed):
    rng = np.random.default_rng(seed)
    center, radius = (10.0, -20.0), 50.0
    xy = rng.uniform(-400, 400, (5000, 2))
    got = wrap_point_batch(xy, center, radius)
    want = rows(lambda x, y: wrap_point(x, y, center, radius), xy[:, 0], xy[:, 1])
    assert np.max(np.abs(got - want)) <= TOL * 400


@pytest.mark.parametrize("seed", SEEDS)
def test_constrain_to_axis_batch_equals_scalar(seed):
    rng = np.random.default_rng(seed)
    pts = sphere(rng, 3000)
    for axis in [(1.0, 0.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, -1.0), tuple(rng.normal(size=3))]:
        pts[0] = np.asarray(axis) / np.linalg.norm(axis)  # on the axis: the arbitrary point
        got = constrain_to_axis_batch(pts, axis)
        want = rows(lambda p: constrain_to_axis(p, axis), pts)
        assert np.max(np.abs(got - want)) <= TOL
    # One axis per row.
    axes = rng.normal(size=(3000, 3))
    axes[1] = (0.0, 0.0, -2.0)
    pts[1] = (0.0, 0.0, 1.0)
    got = constrain_to_axis_batch(pts, axes)
    want = rows(constrain_to_axis, pts, axes)
    assert np.max(np.abs(got - want)) <= TOL
    with pytest.raises(ArcballError):
        constrain_to_axis_batch(pts, (0.0, 0.0, 0.0))


@pytest.mark.parametrize("seed", SEEDS)
def test_quat_from_ball_points_batch_equals_scalar(seed):
    rng = np.random.default_rng(seed)
    n = ab._CHUNK + 5
    a, b = sphere(rng, n), sphere(rng, n)
    assert np.max(np.abs(quat_from_ball_points_batch(a, b) - rows(quat_from_ball_points, a, b))) <= TOL
    p0 = tuple(a[3])
    got = quat_from_ball_points_batch(p0, b)
    assert np.max(np.abs(got - rows(lambda p: quat_from_ball_points(p0, p), b))) <= TOL
    got = quat_from_ball_points_batch(b, p0)
    assert np.max(np.abs(got - rows(lambda p: quat_from_ball_points(p, p0), b))) <= TOL
    one = quat_from_ball_points_batch(a[0], b[0])
    assert one.shape == (4,) and np.allclose(one, quat_from_ball_points(a[0], b[0]), rtol=0, atol=TOL)


@pytest.mark.parametrize("seed", SEEDS)
def test_quat_mul_batch_equals_scalar(seed):
    rng = np.random.default_rng(seed)
    n = ab._CHUNK + 9
    a, b = quats(rng, n), quats(rng, n)
    assert np.max(np.abs(quat_mul_batch(a, b) - rows(quat_mul, a, b))) <= TOL
    q = tuple(b[0])
    assert np.max(np.abs(quat_mul_batch(a, q) - rows(lambda x: quat_mul(x, q), a))) <= TOL
    assert np.max(np.abs(quat_mul_batch(q, a) - rows(lambda x: quat_mul(q, x), a))) <= TOL
    assert quat_mul_batch(a[0], b[0]).shape == (4,)


@pytest.mark.parametrize("seed", SEEDS)
def test_quat_normalize_batch_equals_scalar(seed):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(2000, 4)) * rng.uniform(1e-3, 1e3, (2000, 1))
    assert np.max(np.abs(quat_normalize_batch(q) - rows(quat_normalize, q))) <= TOL
    with pytest.raises(ArcballError):
        quat_normalize_batch(np.array([[1.0, 0, 0, 0], [0.0, 0, 0, 0]]))


DRAG_SETTINGS = [
    {},
    {"axes": "view", "constrain": True},
    {"axes": "body", "constrain": True},
    {"axes": [(1, 1, 0), (0, 0, -1)], "constrain": True},
    {"detent": math.radians(15)},
    {"wrap": True},
    {"wrap": True, "axes": "view", "constrain": True, "detent": math.radians(10)},
    {"wrap": True, "axes": [(0.3, -0.2, 0.9)], "constrain": True},
]


def assert_same_drag(scalar: Arcball, batch: Arcball, xy: np.ndarray) -> None:
    """drag_batch == drag row by row, bit for bit, and the controllers end in the same state."""
    want = np.array([scalar.drag(x, y) for x, y in xy.tolist()]).reshape(-1, 4)
    got = batch.drag_batch(xy)
    assert got.shape == want.shape and np.array_equal(got, want)
    assert batch.orientation == scalar.orientation
    assert batch.arc == scalar.arc and batch.axis == scalar.axis and batch.dragging == scalar.dragging
    assert batch.end() == scalar.end()


@pytest.mark.parametrize("settings", DRAG_SETTINGS)
def test_drag_batch_equals_dragging_row_by_row_bit_for_bit(settings):
    rng = np.random.default_rng(5)
    start = quat_from_axis_angle((1, 2, -1), 0.8)
    xy = rng.uniform(-450, 450, (3000, 2))
    xy[100] = (math.nan, 0.0)  # NaN rows are ignored by both
    xy[101] = (0.0, math.nan)
    xy[200] = (35.0, 5.0)  # back at the start point: exactly the start orientation
    xy[300] = (1e200, -1e200)  # squaring overflows: the far silhouette
    xy[2999] = (math.nan, math.nan)  # the last row ignored: the state is the row before's
    scalar = Arcball((20, -10), 150, orientation=start, **settings)
    batch = Arcball((20, -10), 150, orientation=start, **settings)
    for ball in (scalar, batch):
        ball.begin(35.0, 5.0)
    assert_same_drag(scalar, batch, xy)


def test_drag_batch_on_the_constraint_axis_and_short_batches():
    """A point on the constraint axis (the paper's arbitrary choice), and batches shorter than
    the row-by-row threshold, in both forms."""
    for n in (1, 5, ab._DRAG_ROWS_MIN - 1, ab._DRAG_ROWS_MIN, 500):
        xy = np.tile([[0.0, 0.0], [0.3, 0.1]], (n, 1))[:n]
        scalar = Arcball(axes=[(0.0, 0.0, 1.0)], constrain=True)
        batch = Arcball(axes=[(0.0, 0.0, 1.0)], constrain=True)
        for ball in (scalar, batch):
            ball.begin(0.2, 0.4)
        assert_same_drag(scalar, batch, xy)


def test_drag_batch_begins_when_not_dragging_and_handles_leading_nan():
    xy = np.array([[math.nan, 1.0], [0.1, 0.2], [0.5, 0.2], [0.0, -0.3]])
    assert_same_drag(Arcball(), Arcball(), xy[1:])
    assert_same_drag(Arcball(), Arcball(), xy)  # the NaN row begins nothing, the next begins
    assert_same_drag(Arcball(), Arcball(), np.tile(xy, (40, 1)))
    ball = Arcball()
    ball.begin(0.0, 0.0)
    got = ball.drag_batch(xy)
    assert np.array_equal(got[0], (1.0, 0.0, 0.0, 0.0))
    assert ball.drag_batch(np.zeros((0, 2))).shape == (0, 4)


from hypothesis import given, settings as hsettings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402


@hsettings(max_examples=60, deadline=None)
@given(st.sampled_from(range(len(DRAG_SETTINGS))),
       hnp.arrays(np.float64, st.tuples(st.integers(0, 200), st.just(2)),
                  elements=st.one_of(st.floats(-3, 3), st.sampled_from([0.0, -0.0, 1.0, -1.0, math.nan, 1e160]))),
       st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)), st.booleans())
def test_drag_batch_is_drag_for_any_positions(which, xy, start, begun):
    scalar, batch = (Arcball(orientation=(0.9, 0.1, -0.3, 0.2), **DRAG_SETTINGS[which]) for _ in range(2))
    if begun:
        for ball in (scalar, batch):
            ball.begin(*start)
    assert_same_drag(scalar, batch, xy)


def test_batch_forms_handle_tiny_and_huge_rows_like_the_scalar_forms():
    q = np.array([[1e-160, 1e-160, 0.0, 0.0], [1e200, 0.0, 0.0, -1e200], [0.3, 0.1, 0.2, 0.9]])
    got = quat_normalize_batch(q)
    assert np.max(np.abs(got - rows(quat_normalize, q))) <= TOL
    assert np.allclose(np.linalg.norm(got, axis=1), 1.0, rtol=0, atol=1e-15)
    # Detents on a drag whose rotation vector is tiny (opposite points on a constraint circle).
    snap = ab._snap_batch(np.array([[-1.0, 1e-161, 0.0, 1e-162], [0.9, 0.1, 0.3, 0.2]]), 0.3)
    want = rows(lambda r: ab.snap_to_detent(r, 0.3), [[-1.0, 1e-161, 0.0, 1e-162], [0.9, 0.1, 0.3, 0.2]])
    assert np.max(np.abs(snap - want)) <= TOL
    assert np.allclose(np.linalg.norm(snap, axis=1), 1.0, rtol=0, atol=1e-15)
