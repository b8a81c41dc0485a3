"""The paper's worked examples and claims, one named test each (arcball_hid.arcball).

Pure math, no fakes.  Conventions: x right, y up, z toward the viewer;
quaternions (w, x, y, z).  Rotations are compared sign-insensitively
(``quat_angle``) where the paper talks about rotations, and component-wise
where it talks about quaternions.
"""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arcball_hid.arcball import (
    Arcball,
    ArcballError,
    arc_points,
    constrain_to_axis,
    constraint_arc,
    map_to_sphere,
    nearest_axis,
    quat_angle,
    quat_conjugate,
    quat_from_axis_angle,
    quat_from_ball_points,
    quat_mul,
    quat_normalize,
    quat_rotate,
    quat_to_ball_points,
    quat_to_matrix,
    snap_to_detent,
    wrap_point,
)
from arcball_hid.errors import ArcballHidError

DEG = math.pi / 180.0
S45 = math.sqrt(0.5)


def close(a, b, tol=1e-12):
    return len(a) == len(b) and all(abs(x - y) <= tol for x, y in zip(a, b))


def same_rotation(a, b, tol=1e-9):
    return quat_angle(a, b) <= tol


def dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def norm(v):
    return math.sqrt(dot(v, v))


def unit(v):
    n = norm(v)
    return tuple(c / n for c in v)


def drag(ball: Arcball, *path):
    """One complete drag through the screen positions ``path``; returns the final orientation."""
    ball.begin(*path[0])
    for p in path[1:]:
        ball.drag(*p)
    return ball.end()


def axis_of(q):
    """Unit rotation axis of q (w >= 0 form)."""
    w, x, y, z = q
    if w < 0:
        x, y, z = -x, -y, -z
    return unit((x, y, z))


unit_floats = st.floats(-1.0, 1.0, allow_nan=False)


@st.composite
def sphere_points(draw):
    """Points on the front hemisphere, as map_to_sphere makes them (inside and on the rim)."""
    x, y = draw(st.floats(-1.5, 1.5)), draw(st.floats(-1.5, 1.5))
    return map_to_sphere(x, y, (0.0, 0.0), 1.0)


@st.composite
def unit_quats(draw):
    q = [draw(unit_floats) for _ in range(4)]
    if sum(c * c for c in q) < 1e-6:
        q = [1.0, 0.0, 0.0, 0.0]
    return quat_normalize(q)


screen = st.floats(-3.0, 3.0, allow_nan=False)


# --------------------------------------------------------------------------
# Mathematical fundamentals


def test_180_about_x_then_180_about_y_is_180_about_z():
    qx = quat_from_axis_angle((1, 0, 0), math.pi)
    qy = quat_from_axis_angle((0, 1, 0), math.pi)
    q = quat_mul(qy, qx)  # x first
    assert same_rotation(q, quat_from_axis_angle((0, 0, 1), math.pi))
    # The same with Arcball drags: centre to the bottom rim is 180 about +x
    # (the front turns down), centre to the right rim is 180 about +y.
    ball = Arcball()
    assert same_rotation(drag(ball, (0, 0), (0, -1)), qx)
    assert same_rotation(drag(ball, (0, 0), (1, 0)), q)
    # The paper's arcs: north pole to equator, then along the equator; the
    # third leg is a 90-degree arc, so 180 degrees about z.  Full-length arcs
    # would predict no rotation.
    pole, e1, e2 = (0.0, 0.0, 1.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0)
    leg = quat_mul(quat_from_ball_points(e1, e2), quat_from_ball_points(pole, e1))
    assert close(leg, quat_from_ball_points(pole, e2))
    assert math.isclose(quat_angle((1, 0, 0, 0), leg), math.pi)


def test_hysteresis_loop_ends_120_degrees_about_1_m1_m1():
    # +90x, +90y, -90x, -90y as quaternion products...
    seq = [((1, 0, 0), 90), ((0, 1, 0), 90), ((1, 0, 0), -90), ((0, 1, 0), -90)]
    q = (1.0, 0.0, 0.0, 0.0)
    for axis, deg in seq:
        q = quat_mul(quat_from_axis_angle(axis, deg * DEG), q)
    expected = quat_from_axis_angle((1, -1, -1), 120 * DEG)
    assert same_rotation(q, expected)
    # ...and as four Arcball drags, each a 45-degree (half-length) arc from the
    # centre: down = +x, right = +y, up = -x, left = -y.
    ball = Arcball()
    for path in [((0, 0), (0, -S45)), ((0, 0), (S45, 0)), ((0, 0), (0, S45)), ((0, 0), (-S45, 0))]:
        drag(ball, *path)
    assert same_rotation(ball.orientation, expected)
    assert math.isclose(quat_angle((1, 0, 0, 0), ball.orientation), 120 * DEG)
    assert close(axis_of(ball.orientation), unit((1, -1, -1)), 1e-12)


@pytest.mark.parametrize("angle_deg", [0, 30, 90, 135, 200, 270, 333])
def test_center_to_rim_drag_turns_180_degrees(angle_deg):
    a = angle_deg * DEG
    ball = Arcball(center=(10.0, -5.0), radius=50.0)
    q = drag(ball, (10.0, -5.0), (10.0 + 50.0 * math.cos(a), -5.0 + 50.0 * math.sin(a)))
    assert math.isclose(quat_angle((1, 0, 0, 0), q), math.pi, rel_tol=1e-12)
    # The axis is in the screen plane, perpendicular to the drag direction.
    assert close(axis_of(q), (-math.sin(a), math.cos(a), 0.0), 1e-12)


@pytest.mark.parametrize("angle_deg", [0, 45, 90, 170, 260])
def test_drag_between_opposite_rim_points_is_identity(angle_deg):
    # On the rim: a hair outside, because cos^2 + sin^2 may round below 1
    # and the sphere is vertical there (z = 1e-8 for a 1e-16 shortfall).
    a = angle_deg * DEG
    c, s = math.cos(a) * (1 + 1e-12), math.sin(a) * (1 + 1e-12)
    start = quat_from_axis_angle((1, 2, 3), 0.7)
    ball = Arcball(radius=2.0, orientation=start)
    q = drag(ball, (2 * c, 2 * s), (-2 * c, -2 * s))
    assert same_rotation(q, start, 1e-12)
    assert all(math.isfinite(v) for v in q)
    # Opposite points "are the same point": q = (-1, 0, 0, 0), a 360-degree turn.
    p = map_to_sphere(c, s, (0, 0), 1)
    m = map_to_sphere(-c, -s, (0, 0), 1)
    assert close(quat_from_ball_points(p, m), (-1.0, 0.0, 0.0, 0.0), 1e-15)


@settings(max_examples=200, deadline=None)
@given(sphere_points(), sphere_points(), sphere_points())
def test_spherical_triangle_composition(p0, p1, p2):
    # p2 p1* p1 p0* = p2 p0*: the third leg of the triangle.
    q = quat_mul(quat_from_ball_points(p1, p2), quat_from_ball_points(p0, p1))
    assert close(q, quat_from_ball_points(p0, p2), 1e-12)


@settings(max_examples=100, deadline=None)
@given(st.tuples(screen, screen), st.tuples(screen, screen), st.tuples(screen, screen))
def test_spherical_triangle_composition_with_arcball_drags(a, b, c):
    start = quat_from_axis_angle((0.3, -1, 0.2), 1.1)
    two = Arcball(orientation=start)
    drag(two, a, b)
    drag(two, b, c)
    one = Arcball(orientation=start)
    drag(one, a, c)
    assert same_rotation(two.orientation, one.orientation, 1e-7)


@settings(max_examples=200, deadline=None)
@given(
    st.tuples(screen, screen),
    st.lists(st.tuples(screen, screen), min_size=1, max_size=30),
    unit_quats(),
    st.sampled_from([None, "view", "body", ((1, 1, 0), (0, 1, 1))]),
)
def test_no_hysteresis_closed_path_restores_start_exactly(start_xy, path, q0, axes):
    ball = Arcball(orientation=q0, axes=axes, constrain=axes is not None)
    ball.begin(*start_xy)
    before = ball.orientation
    for xy in path:
        ball.drag(*xy)
    # Back at the start point: exactly the start orientation, whatever the path.
    assert ball.drag(*start_xy) == before
    # And any intermediate point gives the same orientation whenever revisited.
    first = ball.drag(*path[0])
    for xy in path:
        ball.drag(*xy)
    assert ball.drag(*path[0]) == first


# --------------------------------------------------------------------------
# Constrained rotation


def _check_only_about(q, axis, tol=1e-9):
    v = q[1:]
    assert norm(cross(v, axis)) <= tol


@pytest.mark.parametrize("axes", ["view", "body", ((1, 1, 0), (-1, 1, 0), (0.2, -0.3, 1.0))])
def test_constrained_drag_turns_only_about_its_axis(axes):
    rng = random.Random(7)
    start = quat_from_axis_angle((1, -2, 0.5), 0.9)
    ball = Arcball(radius=3.0, orientation=start, axes=axes, constrain=True)
    for _ in range(50):
        a = (rng.uniform(-4, 4), rng.uniform(-4, 4))
        qstart = ball.orientation
        ball.begin(*a)
        axis = ball.axis
        assert axis is not None
        assert axis in ball.current_axes()
        for _ in range(5):
            q = ball.drag(rng.uniform(-4, 4), rng.uniform(-4, 4))
            # The drag's own rotation q qstart* is about the chosen axis only.
            _check_only_about(quat_mul(q, quat_conjugate(qstart)), axis)
            # The rubber-band arc lies on the axis' great circle, front half.
            p0, p1 = ball.arc
            assert abs(dot(p0, axis)) < 1e-12 and abs(dot(p1, axis)) < 1e-12
            assert p0[2] >= 0 and p1[2] >= 0
        ball.end()
        assert ball.axis is None


def test_body_axes_turn_with_the_object():
    # After +90 about y the object's x axis points toward -z (away from the viewer).
    ball = Arcball(orientation=quat_from_axis_angle((0, 1, 0), math.pi / 2), axes="body", constrain=True)
    bx, by, bz = ball.current_axes()
    assert close(bx, (0.0, 0.0, -1.0), 1e-15)
    assert close(by, (0.0, 1.0, 0.0), 1e-15)
    assert close(bz, (1.0, 0.0, 0.0), 1e-15)
    assert close(quat_to_matrix(ball.orientation)[2], (bx[2], by[2], bz[2]), 1e-15)
    # A click near the screen's vertical centre line is nearest the great circle of the
    # body z axis (now view x), so the drag turns about view x.
    ball.begin(0.0, 0.5)
    assert close(ball.axis, bz, 1e-15)
    q = ball.drag(0.0, -0.5)
    _check_only_about(quat_mul(q, quat_conjugate(quat_from_axis_angle((0, 1, 0), math.pi / 2))), (1, 0, 0))


def test_nearest_reports_the_axis_begin_picks():
    rng = random.Random(3)
    axes = ((1, 1, 0), (-1, 1, 0), (0, 0, 1))
    ball = Arcball(radius=2.0, axes=axes, constrain=True)
    assert Arcball().nearest(0, 0) is None
    for _ in range(200):
        x, y = rng.uniform(-3, 3), rng.uniform(-3, 3)
        i = ball.nearest(x, y)
        assert i == nearest_axis(map_to_sphere(x, y, (0, 0), 2.0), axes)
        ball.begin(x, y)
        assert ball.axis == ball.current_axes()[i]
        ball.end()


def test_nearest_axis_picks_largest_dot_product():
    p = map_to_sphere(0.3, 0.1, (0, 0), 1)
    axes = [(1, 0, 0), (0, 1, 0), (0, 0, 1)]
    dots = [dot(constrain_to_axis(p, a), p) for a in axes]
    assert nearest_axis(p, axes) == dots.index(max(dots))
    with pytest.raises(ArcballError):
        nearest_axis(p, [])


def test_constrain_to_axis_projects_flips_and_renormalizes():
    p = map_to_sphere(0.2, -0.4, (0, 0), 1)
    axis = unit((1, 2, 3))
    c = constrain_to_axis(p, (1, 2, 3))
    assert math.isclose(norm(c), 1.0, rel_tol=1e-15)
    assert abs(dot(c, axis)) < 1e-15
    assert c[2] >= 0.0
    # Same direction as the projection, or its opposite when that was behind.
    proj = tuple(pc - ac * dot(p, axis) for pc, ac in zip(p, axis))
    assert close(cross(proj, c), (0, 0, 0), 1e-15)
    # Flip: (0, 0.8, 0.6) projects to (0, 0.1, -0.1), behind the sphere, so
    # the front point opposite it is used.
    assert close(constrain_to_axis((0.0, 0.8, 0.6), (0.0, 1.0, 1.0)), (0.0, -S45, S45), 1e-14)


@pytest.mark.parametrize(
    "axis, expected",
    [
        ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0)),  # the paper's axis.z = 1 case
        ((0.0, 0.0, -1.0), (1.0, 0.0, 0.0)),  # pointing away from the viewer: the paper's formula gives 0/0
        ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),  # unit(-y, x, 0)
        ((0.0, 0.6, 0.8), (-1.0, 0.0, 0.0)),
    ],
)
def test_constrain_point_on_axis_picks_the_papers_arbitrary_point(axis, expected):
    for point in (axis, tuple(-c for c in axis)):
        c = constrain_to_axis(point, axis)
        assert all(math.isfinite(v) for v in c)
        assert close(c, expected, 1e-15)
        assert abs(dot(c, axis)) < 1e-15


def test_constrained_drag_with_the_point_on_an_axis_pointing_away():
    # The only axis points away from the viewer; the click at the centre is
    # the sphere point (0, 0, 1), exactly on the axis line.
    ball = Arcball(radius=10.0, axes=[(0.0, 0.0, -1.0)], constrain=True)
    ball.begin(0.0, 0.0)
    assert ball.axis == (0.0, 0.0, -1.0)
    assert ball.arc[0] == (1.0, 0.0, 0.0)
    for x, y in [(0.0, 0.0), (0.0, 5.0), (-3.0, 0.1), (20.0, -20.0), (0.0, 0.0)]:
        q = ball.drag(x, y)
        assert all(math.isfinite(c) for c in q)
        _check_only_about(q, (0, 0, 1))
    # Dragging up from the arbitrary point (1, 0, 0) to (0, 1, 0): 180 about z.
    q = ball.drag(0.0, 5.0)
    assert math.isclose(quat_angle((1, 0, 0, 0), q), math.pi, rel_tol=1e-12)


# --------------------------------------------------------------------------
# Wrap-around


def test_wrap_point_reenters_at_the_opposite_point():
    c, r = (100.0, 50.0), 20.0
    assert wrap_point(110.0, 55.0, c, r) == (110.0, 55.0)  # inside: unchanged
    assert wrap_point(120.0, 50.0, c, r) == (120.0, 50.0)  # on the rim: unchanged
    assert close(wrap_point(125.0, 50.0, c, r), (85.0, 50.0))  # 1/4 r out -> 3/4 r in, opposite
    assert close(wrap_point(100.0, 90.0, c, r), (100.0, 50.0))  # 2 r out -> the centre
    assert close(wrap_point(100.0, 50.0 - 65.0, c, r), (100.0, 50.0 + 15.0))  # 3.25 r -> opposite 0.75 r
    # The wrapped point is always inside, and maps to the same rotation.
    rng = random.Random(1)
    for _ in range(200):
        x, y = rng.uniform(-300, 300), rng.uniform(-300, 300)
        wx, wy = wrap_point(x, y, c, r)
        assert math.hypot(wx - c[0], wy - c[1]) <= r * (1 + 1e-12)
        a = Arcball(c, r, wrap=True)
        b = Arcball(c, r)
        a.begin(105.0, 52.0)
        b.begin(105.0, 52.0)
        assert same_rotation(a.drag(x, y), b.drag(wx, wy), 1e-6)


@pytest.mark.parametrize("direction_deg", [0.0, 37.0, 90.0, 200.0])
def test_wrap_around_changes_orientation_continuously(direction_deg):
    # A straight drag from inside, out through the rim and on for three radii.
    a = direction_deg * DEG
    ux, uy = math.cos(a), math.sin(a)
    r = 100.0
    ball = Arcball(radius=r, wrap=True, orientation=quat_from_axis_angle((1, 1, 1), 0.4))
    step = 0.01
    start = (-0.3 * r * uy, 0.3 * r * ux)  # off the centre line, so the path is not radial
    ball.begin(*start)
    prev = ball.orientation
    turned = 0.0
    largest = 0.0
    n = int(3.0 * r / step)
    for i in range(1, n + 1):
        q = ball.drag(start[0] + ux * i * step, start[1] + uy * i * step)
        d = quat_angle(prev, q)
        largest = max(largest, d)
        turned += d
        prev = q
    # Near the rim the sphere is vertical, so one step of s radii turns up
    # to about 2*sqrt(2*s) radians: small steps, small turns, everywhere,
    # including the jumps across the circle.
    assert largest < 3.0 * math.sqrt(2 * step / r)
    # And there is no limit on the amount of rotation: well past 360 degrees.
    assert turned > 2 * math.pi


def test_without_wrap_outside_points_stay_on_the_silhouette():
    p = map_to_sphere(300.0, 400.0, (0.0, 0.0), 100.0)
    assert close(p, (0.6, 0.8, 0.0), 1e-15)
    ball = Arcball(radius=100.0)
    ball.begin(0, 0)
    assert ball.drag(300, 400) == ball.drag(600, 800)


# --------------------------------------------------------------------------
# Orientation graphing and arcs


@settings(max_examples=300, deadline=None)
@given(unit_quats())
def test_orientation_graphing_inverts_quat_from_ball_points(q):
    p0, p1 = quat_to_ball_points(q)
    assert p0[2] == 0.0 and math.isclose(norm(p0), 1.0, rel_tol=1e-15)
    assert math.isclose(norm(p1), 1.0, rel_tol=1e-12)
    assert close(quat_from_ball_points(p0, p1), q, 1e-12)
    # Shorter-arc option: for w < 0 the rim point is negated; same rotation (-q), shorter arc.
    s0, s1 = quat_to_ball_points(q, shorter_arc=True)
    if q[0] < 0:
        assert close(s0, (-p0[0], -p0[1], 0.0), 0.0)
        assert close(quat_from_ball_points(s0, s1), tuple(-c for c in q), 1e-12)
        assert dot(s0, s1) >= -1e-15
    else:
        assert (s0, s1) == (p0, p1)


@settings(max_examples=200, deadline=None)
@given(sphere_points(), sphere_points())
def test_orientation_graphing_of_a_drag_gives_back_its_rotation(a, b):
    q = quat_from_ball_points(a, b)
    p0, p1 = quat_to_ball_points(q)
    assert close(quat_from_ball_points(p0, p1), quat_normalize(q), 1e-12)


def test_orientation_graphing_vector_along_z_uses_the_papers_rim_point():
    q = quat_from_axis_angle((0, 0, 1), 1.0)
    p0, p1 = quat_to_ball_points(q)
    assert p0 == (0.0, 1.0, 0.0)
    assert close(quat_from_ball_points(p0, p1), q, 1e-15)
    assert quat_to_ball_points((1, 0, 0, 0)) == ((0.0, 1.0, 0.0), (0.0, 1.0, 0.0))


@settings(max_examples=200, deadline=None)
@given(sphere_points(), sphere_points(), st.integers(1, 64))
def test_arc_points_lie_on_the_great_arc_evenly_spaced_ending_at_p1(p0, p1, n):
    pts = arc_points(p0, p1, n)
    assert len(pts) == n + 1
    assert pts[0] == tuple(p0)
    assert pts[-1] == tuple(p1)  # exactly
    for p in pts:
        assert math.isclose(norm(p), 1.0, rel_tol=1e-9)
    c = cross(p0, p1)
    if norm(c) > 1e-6:
        normal = unit(c)
        for p in pts:
            assert abs(dot(p, normal)) < 1e-9  # in the plane of p0, p1 and the centre
        # Evenly spaced: every segment subtends omega / n, and the points go monotonically.
        omega = math.atan2(norm(c), dot(p0, p1))
        for u, v in zip(pts, pts[1:]):
            step = math.atan2(norm(cross(u, v)), dot(u, v))
            assert math.isclose(step, omega / n, rel_tol=1e-7, abs_tol=1e-9)
            assert dot(cross(u, v), normal) > -1e-12


def test_arc_points_reflection_recurrence():
    # Each point is the one before the last reflected across the last.
    pts = arc_points((1.0, 0.0, 0.0), unit((0.0, 1.0, 1.0)), 8)
    d = dot(pts[0], pts[1])
    for a, b, c in zip(pts, pts[1:], pts[2:-1]):
        assert close(c, tuple(2 * d * bb - aa for aa, bb in zip(a, b)), 1e-15)


def test_arc_points_degenerate_pairs():
    p = map_to_sphere(0.3, 0.4, (0, 0), 1)
    assert arc_points(p, p, 3) == [p] * 4
    rim = (0.6, 0.8, 0.0)
    opp = (-0.6, -0.8, 0.0)
    pts = arc_points(rim, opp, 4)
    assert pts[-1] == opp
    assert close(pts[2], (0.0, 0.0, 1.0), 1e-12)  # over the front of the sphere
    for u, v in zip(pts, pts[1:]):
        assert math.isclose(dot(u, v), math.cos(math.pi / 4), rel_tol=1e-12)
    pole = arc_points((0, 0, 1), (0, 0, -1), 2)
    assert close(pole[1], (0.0, 1.0, 0.0), 1e-12)
    with pytest.raises(ArcballError):
        arc_points(p, p, 0)


@pytest.mark.parametrize("axis", [(1, 0, 0), (1, 2, 3), (-0.2, 0.5, -0.9), (0, 0, 1), (0, 0, -1)])
def test_constraint_arc_is_the_front_half_circle_with_the_papers_endpoints(axis):
    a = unit(axis)
    pts = constraint_arc(axis, 8)
    for p in pts:
        assert abs(dot(p, a)) < 1e-12
        assert p[2] >= -1e-12
        assert math.isclose(norm(p), 1.0, rel_tol=1e-12)
    x, y, z = a
    s = math.sqrt(1 - z * z)
    if s > 0:
        assert len(pts) == 17
        assert close(pts[8], (-x * z / s, -y * z / s, s), 1e-12)
        assert close(pts[-1], (y / s, -x / s, 0.0), 1e-12)
        assert close(pts[0], (-y / s, x / s, 0.0), 1e-12)
    else:
        assert len(pts) == 33  # the whole silhouette
        assert pts[0] == pts[-1]


# --------------------------------------------------------------------------
# Published vectors (transformations' Arcball doctest, converted to y up: y' = 640 - y)

FREE_Q = (0.99170857, 0.07676208, -0.09950116, -0.02685547)
CONSTRAINED_Q = (0.60629921, 0.56231720, -0.56231720, 0.0)


def test_published_vector_free_drag():
    ball = Arcball(center=(320, 320), radius=320)
    ball.begin(500, 390)
    assert close(ball.drag(475, 365), FREE_Q, 5e-9)
    assert ball.axis is None


def test_published_vector_constrained_drag():
    ball = Arcball(center=(320, 320), radius=320, axes=[(1, 1, 0), (-1, 1, 0)], constrain=True)
    assert ball.nearest(400, 440) == 1
    ball.begin(400, 440)
    assert close(ball.axis, unit((-1, 1, 0)), 1e-15)
    assert close(ball.drag(200, 240), CONSTRAINED_Q, 5e-9)


def test_published_vectors_match_the_transformations_package_in_this_run():
    transformations = pytest.importorskip("transformations")
    peer = transformations.Arcball(initial=[1, 0, 0, 0])
    peer.place([320, 320], 320)
    peer.down([500, 250])
    peer.drag([475, 275])
    assert close(tuple(peer._qnow), FREE_Q, 5e-9)
    peer = transformations.Arcball(initial=[1, 0, 0, 0])
    peer.place([320, 320], 320)
    peer.setaxes([1, 1, 0], [-1, 1, 0])
    peer.constrain = True
    peer.down([400, 200])
    peer.drag([200, 400])
    assert close(tuple(peer._qnow), CONSTRAINED_Q, 5e-9)
    # And on random free drags ours equals the peer's (y flipped) to rounding.
    rng = random.Random(11)
    for _ in range(100):
        a = (rng.uniform(0, 640), rng.uniform(0, 640))
        b = (rng.uniform(0, 640), rng.uniform(0, 640))
        peer = transformations.Arcball(initial=[1, 0, 0, 0])
        peer.place([320, 320], 320)
        peer.down([a[0], 640 - a[1]])
        peer.drag([b[0], 640 - b[1]])
        ours = Arcball((320, 320), 320)
        ours.begin(*a)
        assert same_rotation(ours.drag(*b), tuple(peer._qnow), 1e-7)


# --------------------------------------------------------------------------
# Detents, renormalization, robustness, set-up errors


@settings(max_examples=200, deadline=None)
@given(st.tuples(screen, screen), st.tuples(screen, screen), st.sampled_from([None, "view"]))
def test_detents_snap_the_drag_angle_to_multiples_about_the_drag_axis(a, b, axes):
    det = 15 * DEG
    ball = Arcball(axes=axes, constrain=axes is not None, detent=det)
    free = Arcball(axes=axes, constrain=axes is not None)
    ball.begin(*a)
    free.begin(*a)
    q = ball.drag(*b)
    qf = free.drag(*b)
    # Angle in [0, 2 pi] about the drag's own axis is a multiple of 15 degrees...
    theta = 2 * math.atan2(norm(q[1:]), q[0])
    k = theta / det
    assert abs(k - round(k)) < 1e-9
    # ...within half a detent of the free drag's angle, about the same axis.
    theta_f = 2 * math.atan2(norm(qf[1:]), qf[0])
    assert abs(theta - theta_f) <= det / 2 + 1e-9
    if norm(q[1:]) > 1e-9 and norm(qf[1:]) > 1e-9:
        assert close(unit(q[1:]), unit(qf[1:]), 1e-9)
    if axes is not None:
        _check_only_about(q, ball.axis)


def test_detent_of_zero_or_none_is_off_and_bad_detents_are_rejected():
    q = quat_from_axis_angle((0, 1, 0), 0.123)
    assert snap_to_detent(q, 0) == q
    assert snap_to_detent(q, None) == q
    assert close(snap_to_detent(q, 0.1), quat_from_axis_angle((0, 1, 0), 0.1), 1e-15)
    assert Arcball(detent=0).detent is None
    for bad in (-0.1, float("nan"), float("inf"), 7.0):
        with pytest.raises(ArcballError):
            Arcball(detent=bad)


def _many_drags(n):
    rng = random.Random(2026)
    ball = Arcball(center=(0.0, 0.0), radius=1.0, axes="body")
    for i in range(n):
        ball.constrain = i % 3 == 0
        ball.begin(rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2))
        ball.drag(rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2))
        q = ball.end()
    return q


def test_many_drags_never_drift_off_unit_length():
    q = _many_drags(100_000)
    assert abs(math.sqrt(sum(c * c for c in q)) - 1.0) < 1e-15


@pytest.mark.soak
def test_a_million_drags_never_drift_off_unit_length():
    q = _many_drags(1_000_000)
    assert abs(math.sqrt(sum(c * c for c in q)) - 1.0) < 1e-15


finite = st.floats(allow_nan=False, allow_infinity=False)
positive = st.floats(min_value=5e-324, max_value=1.7e308, allow_nan=False, allow_infinity=False)


@settings(max_examples=500, deadline=None)
@given(finite, finite, finite, finite, positive)
def test_map_to_sphere_never_nan_for_finite_input(x, y, cx, cy, r):
    p = map_to_sphere(x, y, (cx, cy), r)
    assert all(math.isfinite(c) for c in p)
    assert math.isclose(norm(p), 1.0, rel_tol=1e-12)
    assert p[2] >= 0.0
    if max(abs(cx), abs(cy)) + 2 * r < 1e308:  # else the wrapped point is not representable
        wx, wy = wrap_point(x, y, (cx, cy), r)
        assert math.isfinite(wx) and math.isfinite(wy)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(finite, finite), min_size=2, max_size=6),
    finite, finite, positive,
    st.sampled_from([None, "view", "body", ((0, 0, -1),), ((1e-300, 0, 1),)]),
    st.booleans(),
    st.sampled_from([None, 15 * DEG]),
)
def test_arcball_never_nan_and_never_raises_for_finite_input(path, cx, cy, r, axes, wrap, detent):
    ball = Arcball((cx, cy), r, axes=axes, constrain=axes is not None, wrap=wrap, detent=detent)
    ball.nearest(*path[0])
    ball.begin(*path[0])
    for xy in path[1:]:
        q = ball.drag(*xy)
        assert all(math.isfinite(c) for c in q)
        assert abs(norm(q) - 1.0) < 1e-12
    q = ball.end()
    assert all(math.isfinite(c) for c in q)


@settings(max_examples=300, deadline=None)
@given(sphere_points(), st.tuples(finite, finite, finite).filter(lambda a: any(a)))
def test_constrain_to_axis_never_nan_for_finite_input(p, axis):
    try:
        c = constrain_to_axis(p, axis)
    except ArcballError:
        # Only an axis whose length overflows is refused (a zero one cannot be drawn here).
        assert math.hypot(*axis) == math.inf
        return
    assert all(math.isfinite(v) for v in c)
    assert math.isclose(norm(c), 1.0, rel_tol=1e-12)


def test_nan_positions_are_ignored_by_the_controller_and_refused_by_the_functions():
    nan = float("nan")
    ball = Arcball()
    assert ball.begin(nan, 0.0) == (1.0, 0.0, 0.0, 0.0)
    assert not ball.dragging
    ball.begin(0.0, 0.0)
    q = ball.drag(0.5, 0.0)
    assert ball.drag(nan, 0.2) == q
    assert ball.drag(0.1, nan) == q
    with pytest.raises(ArcballError):
        map_to_sphere(nan, 0.0, (0, 0), 1)
    with pytest.raises(ArcballError):
        wrap_point(0.0, nan, (0, 0), 1)


def test_infinite_positions_go_to_the_silhouette():
    inf = float("inf")
    assert map_to_sphere(inf, 3.0, (0, 0), 1) == (1.0, 0.0, 0.0)
    assert close(map_to_sphere(-inf, inf, (0, 0), 1), (-S45, S45, 0.0), 1e-15)
    # x - cx overflows, but the direction (2e308, -1e308) is still found.
    assert close(map_to_sphere(1e308, -1e308, (-1e308, 0), 1), (2 / math.sqrt(5), -1 / math.sqrt(5), 0.0), 1e-15)


@pytest.mark.parametrize("radius", [0, 0.0, -1.0, float("nan"), float("inf"), -float("inf")])
def test_bad_radius_is_rejected_at_construction(radius):
    with pytest.raises(ArcballError, match="radius") as err:
        Arcball(radius=radius)
    assert isinstance(err.value, ValueError) and isinstance(err.value, ArcballHidError)
    with pytest.raises(ValueError):
        map_to_sphere(0.0, 0.0, (0.0, 0.0), radius)


def test_bad_setup_values_are_rejected_with_clear_errors():
    with pytest.raises(ArcballError, match="center"):
        Arcball(center=(float("nan"), 0.0))
    with pytest.raises(ArcballError, match="quaternion"):
        Arcball(orientation=(0, 0, 0, 0))
    with pytest.raises(ArcballError, match="axis"):
        Arcball(axes=[(0, 0, 0)])
    with pytest.raises(ArcballError, match="axes"):
        Arcball(axes="world")
    with pytest.raises(ArcballError, match="empty"):
        Arcball(axes=[])
    ball = Arcball()
    with pytest.raises(ArcballError):
        ball.set_orientation((float("inf"), 0, 0, 0))
    with pytest.raises(ArcballError):
        ball.place((0, 0), -2)


def test_initial_orientation_is_renormalized_and_set_orientation_continues_a_drag():
    ball = Arcball(orientation=(2.0, 0.0, 0.0, 0.0))
    assert ball.orientation == (1.0, 0.0, 0.0, 0.0)
    ball.begin(0.0, 0.0)
    ball.drag(0.3, 0.0)
    target = quat_from_axis_angle((0, 0, 1), 0.5)
    assert close(ball.set_orientation(tuple(3 * c for c in target)), target, 1e-15)
    assert ball.dragging
    assert close(ball.orientation, target, 1e-15)
    # The drag goes on from the new orientation at the cursor's point.
    assert close(ball.drag(0.3, 0.0), target, 1e-15)
    q = ball.drag(0.3, 0.4)
    expect = quat_mul(quat_normalize(quat_from_ball_points(map_to_sphere(0.3, 0, (0, 0), 1), map_to_sphere(0.3, 0.4, (0, 0), 1))), target)
    assert close(q, expect, 1e-15)
    assert close(ball.end(), expect, 1e-15)
    assert not ball.dragging and ball.arc is None


def test_drag_without_begin_begins_and_a_second_begin_ends_the_first():
    ball = Arcball()
    assert ball.drag(0.2, 0.1) == (1.0, 0.0, 0.0, 0.0)
    assert ball.dragging
    q = ball.drag(0.5, 0.1)
    ball.begin(0.0, 0.0)
    assert close(ball.orientation, q, 1e-15)
    assert close(ball.drag(0.0, 0.0), q, 1e-15)


def test_drag_right_turns_the_front_to_the_right():
    ball = Arcball()
    ball.begin(0.0, 0.0)
    q = ball.drag(0.5, 0.0)
    front = quat_rotate(q, (0.0, 0.0, 1.0))
    assert front[0] > 0.0 and abs(front[1]) < 1e-15
    up = Arcball()
    up.begin(0.0, 0.0)
    assert quat_rotate(up.drag(0.0, 0.5), (0.0, 0.0, 1.0))[1] > 0.0


@settings(max_examples=200, deadline=None)
@given(unit_quats(), unit_quats())
def test_quat_angle_is_sign_insensitive_and_accurate(a, b):
    assert math.isclose(quat_angle(a, b), quat_angle(a, tuple(-c for c in b)), abs_tol=1e-12)
    assert math.isclose(quat_angle(a, b), quat_angle(b, a), abs_tol=1e-12)
    assert quat_angle(a, a) < 1e-7
    tiny = quat_mul(quat_from_axis_angle((1, 2, 3), 1e-9), a)
    assert math.isclose(quat_angle(a, tiny), 1e-9, rel_tol=1e-5)
    assert 0.0 <= quat_angle(a, b) <= math.pi + 1e-15


def test_quat_helpers():
    q = quat_from_axis_angle((0, 0, 1), math.pi / 2)
    assert close(quat_rotate(q, (1, 0, 0)), (0, 1, 0), 1e-15)
    assert quat_conjugate(q) == (q[0], -0.0, -0.0, -q[3])
    assert close(quat_mul(q, quat_conjugate(q)), (1, 0, 0, 0), 1e-15)
    assert close(quat_normalize((1e-200, 0, 0, 1e-200)), (S45, 0, 0, S45), 1e-15)
    assert close(quat_normalize((1e200, 0, 0, 1e200)), (S45, 0, 0, S45), 1e-15)
    m = quat_to_matrix(q)
    for i, e in enumerate([(1, 0, 0), (0, 1, 0), (0, 0, 1)]):
        assert close(tuple(row[i] for row in m), quat_rotate(q, e), 1e-15)


def test_nearest_axis_uses_the_papers_front_flip_where_the_compiled_peer_does_not():
    # Axes with z components: the plane projection of a silhouette point can
    # fall behind the sphere, the paper flips it to the front, and then that
    # axis' arc is farther.  transformations' compiled constrain skips the
    # flip and so picks the other axis here (the note).
    axes = [(0.0, 1.0, 1.0), (1.0, 0.0, 0.3)]
    p = map_to_sphere(520, 584, (320, 320), 320)
    by_hand = []
    for a in axes:
        a = unit(a)
        proj = tuple(pc - ac * dot(p, a) for pc, ac in zip(p, a))
        c = unit(proj)
        if c[2] < 0:
            c = tuple(-v for v in c)
        by_hand.append(dot(c, p))
    assert by_hand.index(max(by_hand)) == 1
    assert nearest_axis(p, axes) == 1
    ball = Arcball((320, 320), 320, axes=axes, constrain=True)
    ball.begin(520, 584)
    assert close(ball.axis, unit(axes[1]), 1e-15)
    transformations = pytest.importorskip("transformations")
    import numpy as np

    peer = transformations.arcball_nearest_axis(np.array(p), [np.array(unit(a)) for a in axes])
    compiled = type(transformations.arcball_constrain_to_axis).__name__ == "builtin_function_or_method"
    # Its pure-Python fallback does flip, and then agrees with us.
    assert np.allclose(peer, unit(axes[0] if compiled else axes[1]))


@pytest.mark.parametrize(
    "q",
    [(1e-160, 1e-160, 0.0, 0.0), (0.0, 5e-324, 5e-324, 0.0), (1e300, -1e300, 1e300, 0.0), (930101.6, -230878.4, 329796.1, 1.8e-78)],
)
def test_quat_normalize_is_unit_for_tiny_and_huge_quaternions(q):
    u = quat_normalize(q)
    assert abs(math.sqrt(sum(c * c for c in u)) - 1.0) < 1e-15


def test_detent_with_a_tiny_rotation_vector_stays_unit():
    # Nearly opposite constrained points: the drag's vector is ~1e-161, whose square underflows.
    q = snap_to_detent((-1.0, 1e-161, 0.0, 1e-162), 0.3)
    assert abs(math.sqrt(sum(c * c for c in q)) - 1.0) < 1e-15
    ball = Arcball((0.0, 0.0), 1.0, axes=[(-1.3, -1.4e161, -1.65)], constrain=True, detent=0.3)
    ball.begin(1.0, 0.0)
    q = ball.drag(-1.0, 1e-150)
    assert all(math.isfinite(c) for c in q) and abs(math.sqrt(sum(c * c for c in q)) - 1.0) < 1e-12


def _raw_float(rng: random.Random) -> float:
    """Any finite float: raw bit patterns (subnormals, 1e300s) mixed with everyday values."""
    import struct

    while True:
        k = rng.random()
        if k < 0.3:
            v = rng.uniform(-2, 2)
        elif k < 0.55:
            v = struct.unpack("d", struct.pack("Q", rng.getrandbits(64)))[0]
        elif k < 0.75:
            v = rng.choice([0.0, -0.0, 1.0, -1.0, 1e308, -1e308, 5e-324, -5e-324, 1e-160, 1.7976931348623157e308])
        else:
            v = rng.uniform(-1e6, 1e6)
        if math.isfinite(v):
            return v


@pytest.mark.soak
def test_soak_fuzz_raw_floats_never_nan_never_off_unit():
    rng = random.Random(20261212)
    f = lambda: _raw_float(rng)  # noqa: E731
    made = 0
    for _ in range(200_000):
        axes = rng.choice([None, "view", "body", [(f(), f(), f())], [(0.0, 0.0, -1.0)]])
        try:
            ball = Arcball((f(), f()), abs(f()), orientation=(f(), f(), f(), f()), axes=axes,
                           constrain=True, wrap=rng.random() < 0.5, detent=rng.choice([None, 0.3]))
        except ArcballError:
            continue  # a zero radius, axis or quaternion: refused at set-up, as documented
        made += 1
        ball.begin(f(), f())
        for _ in range(3):
            q = ball.drag(f(), f())
            assert all(math.isfinite(c) for c in q)
            assert abs(math.sqrt(sum(c * c for c in q)) - 1.0) < 1e-12
        ball.end()
        p0 = map_to_sphere(f(), f(), (0.0, 0.0), 1.0)
        p1 = map_to_sphere(f(), f(), (0.0, 0.0), 1.0)
        assert all(math.isfinite(c) for p in arc_points(p0, p1, 5) for c in p)
    assert made > 100_000
