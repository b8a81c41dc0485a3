"""Shoemake's Arcball (Graphics Interface 1992), all of it, as pure math.

Rules of this module (read these first):

* No I/O, no clock, no global state.  Every function is a plain function of its
  arguments; ``Arcball`` holds only the state of one controller.
* Conventions: screen and sphere axes are x right, y up, z out of the screen
  toward the viewer (the paper's).  A cursor dragged right turns the object's
  front to the right.  Sphere points are 3-tuples of floats; quaternions are
  ``(w, x, y, z)`` tuples of floats (``w`` = cos(angle/2)).  Screen positions
  from a y-down window system must be flipped (``y_up = height - y_down``)
  before they come here.
* Half-length arcs: a drag from sphere point ``p0`` to ``p1`` rotates by twice
  the arc between them, about ``cross(p0, p1)``.  ``q = [dot(p0, p1),
  cross(p0, p1)]`` is the paper's ``p1 p0*``; ``quat_mul(q, qstart)`` applies
  ``qstart`` first.
* Finite input never raises and never yields NaN.  Set-up errors (a zero,
  negative or non-finite radius, a zero axis, a zero quaternion) raise
  ``ArcballError``, which is a ``ValueError``.  The free functions raise
  ``ArcballError`` for a NaN cursor position; ``Arcball.begin``/``drag``
  ignore one (a noisy device must not stop the controller).

The scalar functions use plain floats and ``math``; ``Arcball.drag`` (about
half a microsecond, see ``bench/bench_arcball.py``) folds the start point and
start orientation into one linear map at ``begin``.  The ``*_batch`` forms do
the scalar functions' arithmetic in the same order on numpy arrays, for
replaying long recordings, and agree with them to rounding (1e-12 is tested);
``Arcball.drag_batch`` uses ``drag``'s folded map in ``drag``'s operation
order and is bit-identical to it (tested), so replay equals live input.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Union

import numpy as np

from arcball_hid.errors import ArcballError
# The scalar quaternion algebra lives in its own numpy-free module (wire, state and
# the client need it without the paper's machinery); it is part of this API too.
from arcball_hid.quaternion import (
    _N2_MAX,
    _N2_MIN,
    IDENTITY,
    Point,
    Quat,
    _unit_slow,
    quat_angle,
    quat_conjugate,
    quat_mul,
    quat_normalize,
    quat_rotate,
    quat_to_matrix,
)

__all__ = [
    "ArcballError",
    "Point",
    "Quat",
    "map_to_sphere",
    "wrap_point",
    "constrain_to_axis",
    "nearest_axis",
    "quat_from_ball_points",
    "quat_mul",
    "quat_normalize",
    "quat_conjugate",
    "quat_angle",
    "quat_rotate",
    "quat_to_matrix",
    "quat_from_axis_angle",
    "quat_to_ball_points",
    "arc_points",
    "constraint_arc",
    "snap_to_detent",
    "map_to_sphere_batch",
    "wrap_point_batch",
    "constrain_to_axis_batch",
    "quat_from_ball_points_batch",
    "quat_mul_batch",
    "quat_normalize_batch",
    "Arcball",
    "IDENTITY",
    "VIEW_AXES",
]

AxesSpec = Union[None, str, Sequence[Sequence[float]]]

VIEW_AXES: tuple[Point, Point, Point] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

# A projection shorter than this counts as "the point lies on the axis": its
# direction would be rounding noise (~1e-16), so the paper's arbitrary choice
# is as good and cannot overflow 1/norm.
_ON_AXIS = 1e-12
_INF = math.inf
_sqrt = math.sqrt  # one global lookup instead of two on the drag path
_TWO_PI = 2.0 * math.pi
# Below this many rows drag_batch calls drag row by row (numpy calls cost more).
_DRAG_ROWS_MIN = 48


# --------------------------------------------------------------------------
# Screen to sphere


def _far_silhouette(x: float, y: float, cx: float, cy: float) -> Point:
    """Silhouette point in the direction of (x, y) from the centre when squaring overflowed.

    Reached only for absurd inputs (a cursor 1e154 radii away, a subnormal
    radius, infinite coordinates); kept out of the fast path.  Halving before
    subtracting keeps the difference of two finite numbers finite.
    """
    dx = 0.5 * x - 0.5 * cx
    dy = 0.5 * y - 0.5 * cy
    if math.isinf(dx) or math.isinf(dy):
        ux = math.copysign(1.0, dx) if math.isinf(dx) else 0.0
        uy = math.copysign(1.0, dy) if math.isinf(dy) else 0.0
    else:
        m = max(abs(dx), abs(dy))
        ux, uy = dx / m, dy / m
    n = math.hypot(ux, uy)
    return (ux / n, uy / n, 0.0)


def map_to_sphere(x: float, y: float, center: Sequence[float], radius: float) -> Point:
    """The paper's screen-to-sphere mapping.

    Inside the circle the point is lifted onto the front hemisphere
    (``z = sqrt(1 - r^2)``); outside it goes to the silhouette (``z = 0``) in
    the same direction.  Raises ``ArcballError`` for a radius that is not a
    positive finite number or a NaN position.
    """
    if not 0.0 < radius < _INF:
        raise ArcballError(f"radius must be a positive finite number, got {radius!r}")
    cx, cy = center
    px = (x - cx) / radius
    py = (y - cy) / radius
    r2 = px * px + py * py
    if r2 <= 1.0:
        return (px, py, math.sqrt(1.0 - r2))
    if r2 < _INF:
        s = 1.0 / math.sqrt(r2)
        return (px * s, py * s, 0.0)
    if r2 == _INF:
        return _far_silhouette(x, y, cx, cy)
    raise ArcballError(f"cursor position must not be NaN, got ({x!r}, {y!r}) with center {center!r}")


def wrap_point(x: float, y: float, center: Sequence[float], radius: float) -> tuple[float, float]:
    """Wrap-around (the paper's Fig. 4): a position that left the circle re-enters opposite.

    A cursor that crosses the rim at rim point ``e`` and goes on a distance
    ``d`` re-enters at ``-e`` and has moved ``d`` inward from there.  As a
    function of position only: along each ray from the centre the distance
    ``s`` (in radii) is folded into ``(-1, 1]`` with period 2 and a negative
    result lands on the opposite side.  Positions inside the circle (and on
    the rim) are returned unchanged.

    Orientation stays continuous across the jump because opposite rim points
    give the same rotation (``q`` and ``-q``); the pointer stage applies this
    to its virtual cursor so the rotation a drag can make is unlimited.
    Raises like ``map_to_sphere``.  Positions so far out that the distance
    overflows (``inf``) are returned unchanged (they map to the silhouette).
    The result is finite whenever ``center ± 2 radius`` is representable
    (``Arcball(wrap=True)`` wraps in sphere units and has no such limit).
    """
    if not 0.0 < radius < _INF:
        raise ArcballError(f"radius must be a positive finite number, got {radius!r}")
    cx, cy = center
    px = (x - cx) / radius
    py = (y - cy) / radius
    r2 = px * px + py * py
    if r2 <= 1.0 or r2 == _INF:
        return (x, y)
    if r2 != r2:
        raise ArcballError(f"cursor position must not be NaN, got ({x!r}, {y!r}) with center {center!r}")
    d = math.sqrt(r2)
    k = _fold(d) / d
    return (cx + px * k * radius, cy + py * k * radius)


def _fold(d: float) -> float:
    """Fold a distance ``d > 1`` (in radii) into ``[-1, 1)``: the signed wrapped distance."""
    return math.fmod(d + 1.0, 2.0) - 1.0


# --------------------------------------------------------------------------
# Constraints


def _constrain(px: float, py: float, pz: float, ax: float, ay: float, az: float) -> Point:
    """``constrain_to_axis`` for a unit axis, unpacked (the drag's inner step)."""
    dot = px * ax + py * ay + pz * az
    qx = px - ax * dot
    qy = py - ay * dot
    qz = pz - az * dot
    norm = math.sqrt(qx * qx + qy * qy + qz * qz)
    if norm > _ON_AXIS:
        if qz < 0.0:
            # Flip to the front hemisphere: the arc we draw is the front half,
            # and the flip is the wrap effect (opposite points, same rotation).
            norm = -norm
        # Divide (not multiply by 1/norm): Arcball.drag inlines this and
        # must get the very same bits for the same point.
        return (qx / norm, qy / norm, qz / norm)
    # The point lies on the axis: any point of the perpendicular great circle
    # will do.  The paper tests axis.z = 1; an axis pointing away from the
    # viewer (z = -1) has the same circle, the silhouette, so test |z| = 1.
    h = math.sqrt(ax * ax + ay * ay)
    if h < _ON_AXIS:
        return (1.0, 0.0, 0.0)
    return (-ay / h, ax / h, 0.0)


def _unit_axis(axis: Sequence[float]) -> Point:
    ax, ay, az = (float(c) for c in axis)
    n2 = ax * ax + ay * ay + az * az
    if _N2_MIN < n2 < _N2_MAX:
        n = math.sqrt(n2)
        return (ax / n, ay / n, az / n)
    u = _unit_slow((ax, ay, az))
    if u is None:
        raise ArcballError(f"a constraint axis must be a non-zero finite 3-vector, got {tuple(axis)!r}")
    return u  # type: ignore[return-value]


def constrain_to_axis(point: Sequence[float], axis: Sequence[float]) -> Point:
    """Project a sphere point onto the great circle perpendicular to ``axis``.

    The paper's recipe: project onto the plane through the centre
    perpendicular to the axis, flip to the front hemisphere (``z >= 0``),
    renormalize; a point on the axis gets an arbitrary point of that circle
    (``(1, 0, 0)`` for an axis along ±z, else ``unit(-axis.y, axis.x, 0)``).
    ``axis`` need not be unit; a zero axis raises ``ArcballError``.
    """
    ax, ay, az = _unit_axis(axis)
    px, py, pz = point
    return _constrain(px, py, pz, ax, ay, az)


def nearest_axis(point: Sequence[float], axes: Sequence[Sequence[float]]) -> int:
    """Index of the axis whose constrained point is nearest to ``point``.

    Nearest = largest dot product with the free point (the paper's rule); ties
    go to the first.  Used to pick the constraint at ``begin`` and to highlight
    the arc a click would pick.  Raises ``ArcballError`` for no axes or a zero axis.
    """
    if len(axes) == 0:
        raise ArcballError("nearest_axis needs at least one axis")
    return _nearest(point, [_unit_axis(a) for a in axes])


def _nearest(point: Sequence[float], unit_axes: Sequence[Point]) -> int:
    px, py, pz = point
    best, best_dot = 0, -_INF
    for i, (ax, ay, az) in enumerate(unit_axes):
        cx, cy, cz = _constrain(px, py, pz, ax, ay, az)
        d = cx * px + cy * py + cz * pz
        if d > best_dot:
            best, best_dot = i, d
    return best


# --------------------------------------------------------------------------
# Quaternions


def quat_from_ball_points(p0: Sequence[float], p1: Sequence[float]) -> Quat:
    """The rotation of a drag from ``p0`` to ``p1``: ``[dot(p0, p1), cross(p0, p1)]``.

    That is the paper's ``p1 p0*``: twice the arc, about the arc's normal.  Unit
    when both points are.  Opposite points give ``(-1, 0, 0, 0)``, the identity
    rotation (a 360-degree turn).
    """
    ax, ay, az = p0
    bx, by, bz = p1
    return (
        ax * bx + ay * by + az * bz,
        ay * bz - az * by,
        az * bx - ax * bz,
        ax * by - ay * bx,
    )


def quat_from_axis_angle(axis: Sequence[float], angle: float) -> Quat:
    """Rotation by ``angle`` radians counter-clockwise about ``axis`` (need not be unit)."""
    ax, ay, az = _unit_axis(axis)
    s = math.sin(0.5 * angle)
    return (math.cos(0.5 * angle), ax * s, ay * s, az * s)


def snap_to_detent(q: Sequence[float], detent: float) -> Quat:
    """Angle detents: ``q``'s angle rounded to a multiple of ``detent`` radians, same axis.

    The angle is measured in ``[0, 2 pi]`` about ``q``'s own vector, so a
    constrained drag snaps about its constraint axis.  ``detent`` 0 or None
    returns ``q`` unchanged.  A ``q`` with no axis (identity or a 360-degree
    turn) is returned unchanged.  Choose a detent that divides 360 degrees, or
    the snap jumps where the angle passes 360.
    """
    w, x, y, z = q
    if not detent:
        return (w, x, y, z)
    vn2 = x * x + y * y + z * z
    if vn2 > _N2_MIN:
        vn = math.sqrt(vn2)
        ux, uy, uz = x / vn, y / vn, z / vn
    else:
        u = _unit_slow((x, y, z))  # a tiny vector: squaring would underflow
        if u is None:
            return (w, x, y, z)
        ux, uy, uz = u
        vn = abs(x * ux + y * uy + z * uz)
    theta = 2.0 * math.atan2(vn, w)
    snapped = round(theta / detent) * detent
    s = math.sin(0.5 * snapped)
    return (math.cos(0.5 * snapped), ux * s, uy * s, uz * s)


# --------------------------------------------------------------------------
# Arcs: the rubber band, constraint circles, orientation graphing


def quat_to_ball_points(q: Sequence[float], shorter_arc: bool = False) -> tuple[Point, Point]:
    """Orientation graphing: a pair of sphere points whose drag gives ``q``.

    The paper's recipe: ``p0`` is the rim point perpendicular to ``q``'s
    vector (``(0, 1, 0)`` when the vector is along z), ``p1 = q p0``.  Then
    ``quat_from_ball_points(p0, p1) == q``.  With ``shorter_arc`` and
    ``w < 0`` the rim point is negated: the arc is shorter and gives ``-q``,
    the same rotation.  ``q`` is normalized first (``ArcballError`` if zero).
    """
    w, x, y, z = quat_normalize(q)
    m = max(abs(x), abs(y))
    if m == 0.0:
        p0x, p0y = 0.0, 1.0
    else:
        # The paper's [-y/s, x/s], scaled by m first: for subnormal x, y
        # even hypot rounds, and p0 would lose its unit length.
        ux, uy = x / m, y / m
        s = math.hypot(ux, uy)
        p0x, p0y = -uy / s, ux / s
    p1 = (w * p0x - z * p0y, w * p0y + z * p0x, x * p0y - y * p0x)
    if shorter_arc and w < 0.0:
        p0x, p0y = -p0x, -p0y
    return (p0x, p0y, 0.0), p1


def arc_points(p0: Sequence[float], p1: Sequence[float], n: int) -> list[Point]:
    """``n + 1`` points along the great arc from ``p0`` to ``p1`` (unit points).

    Built by the paper's reflection recurrence: with the first point ``p0`` and
    the point ``1/n`` of the arc away, each next point is the one before the
    last reflected across the last, ``p[k+1] = 2 d p[k] - p[k-1]`` with
    ``d = dot(p0, p[1])``.  Evenly spaced; the last point is exactly ``p1``.
    Equal points give ``n + 1`` copies; for opposite points (no unique arc)
    the arc goes over the front of the sphere.  ``n < 1`` raises ``ArcballError``.
    """
    if n < 1:
        raise ArcballError(f"arc_points needs n >= 1 segments, got {n!r}")
    ax, ay, az = (float(c) for c in p0)
    bx, by, bz = (float(c) for c in p1)
    end = (bx, by, bz)
    cos_o = ax * bx + ay * by + az * bz
    cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    sin_o = math.sqrt(cx * cx + cy * cy + cz * cz)
    if sin_o > 1e-9:
        omega = math.atan2(sin_o, cos_o)
        # The paper's extra point: (p0 sin((n-1)W/n) + p1 sin(W/n)) / sin W.
        f0 = math.sin(omega * (n - 1) / n) / sin_o
        f1 = math.sin(omega / n) / sin_o
        second = (ax * f0 + bx * f1, ay * f0 + by * f1, az * f0 + bz * f1)
        # Dividing by a small sin W loses digits for nearly opposite points;
        # a unit seed keeps every point of the recurrence on the sphere.
        sn = math.sqrt(second[0] * second[0] + second[1] * second[1] + second[2] * second[2])
        second = (second[0] / sn, second[1] / sn, second[2] / sn)
    elif cos_o > 0.0:
        return [(ax, ay, az)] * n + [end]
    else:
        # Opposite points: every great circle through them is an arc of
        # length pi.  Take the one through the front (toward +z), or through
        # +y when p0 is a pole.
        ux, uy, uz = -ax * az, -ay * az, 1.0 - az * az
        un = math.sqrt(ux * ux + uy * uy + uz * uz)
        if un < 1e-9:
            ux, uy, uz = -ax * ay, 1.0 - ay * ay, -az * ay
            un = math.sqrt(ux * ux + uy * uy + uz * uz)
        c, s = math.cos(math.pi / n), math.sin(math.pi / n) / un
        second = (ax * c + ux * s, ay * c + uy * s, az * c + uz * s)
    d2 = 2.0 * (ax * second[0] + ay * second[1] + az * second[2])
    pts: list[Point] = [(ax, ay, az), second]
    prev, cur = pts[0], second
    for _ in range(n - 1):
        nxt = (d2 * cur[0] - prev[0], d2 * cur[1] - prev[1], d2 * cur[2] - prev[2])
        pts.append(nxt)
        prev, cur = cur, nxt
    # The recurrence's last point is p1 up to rounding; make it exactly p1.
    pts[n] = end
    return pts[: n + 1]


def constraint_arc(axis: Sequence[float], n: int = 16) -> list[Point]:
    """The front half of the great circle perpendicular to ``axis``, for drawing.

    The paper splits it in two at its top point ``[-xz/s, -yz/s, s]`` with
    ``s = sqrt(1 - z^2)``; the ends are ``±[y/s, -x/s, 0]``.  Returns
    ``2n + 1`` points from one end over the top to the other.  When the axis
    is along ±z the "arc" is the whole silhouette: ``4n + 1`` points around it.
    """
    x, y, z = _unit_axis(axis)
    s = math.sqrt(max(0.0, 1.0 - z * z))
    if s < _ON_AXIS:
        quarters = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0)]
        pts: list[Point] = []
        for a, b in zip(quarters, quarters[1:]):
            pts.extend(arc_points(a, b, n)[:-1])
        pts.append(quarters[-1])
        return pts
    top = (-x * z / s, -y * z / s, s)
    end = (y / s, -x / s, 0.0)
    start = (-end[0], -end[1], 0.0)
    return arc_points(start, top, n)[:-1] + arc_points(top, end, n)


# --------------------------------------------------------------------------
# The controller


class Arcball:
    """One Arcball controller: a circle on the screen and the orientation it drives.

    Call order: ``begin(x, y)`` at button press, ``drag(x, y)`` for each
    motion (returns the orientation now), ``end()`` at release (returns the
    final orientation, renormalized, which the next drag starts from).
    ``drag`` without ``begin`` begins.  ``nearest(x, y)`` at any time tells
    which constraint arc a click there would pick (for highlighting).

    ``axes`` is ``None`` (no constraint), ``"view"`` (screen x, y, z),
    ``"body"`` (the object's own axes, turning with it) or a sequence of axes
    in view coordinates.  With ``constrain`` true and axes set, ``begin`` picks
    the nearest axis and ``.axis`` holds it (view frame) until ``end``.
    ``detent`` (radians; 0/None = off) snaps each drag's angle to multiples of
    it about the drag's axis.  ``wrap`` applies ``wrap_point`` to every
    position (for a virtual cursor that is never clamped).

    Raises ``ArcballError`` at construction (or on ``place``/``axes``/
    ``set_orientation``) for a bad radius, centre, axis or quaternion; never
    during ``begin``/``drag``/``end``.  A NaN position is ignored.
    """

    __slots__ = (
        "_cx", "_cy", "_r", "_axes", "_axes_spec", "constrain", "_detent", "wrap",
        "_qstart", "_qnow", "_p0", "_p1", "_axis", "_dragging", "_b",
    )

    def __init__(
        self,
        center: Sequence[float] = (0.0, 0.0),
        radius: float = 1.0,
        orientation: Sequence[float] = IDENTITY,
        axes: AxesSpec = None,
        constrain: bool = False,
        detent: float | None = None,
        wrap: bool = False,
    ) -> None:
        self.place(center, radius)
        self._qstart = self._qnow = quat_normalize(orientation)
        self.axes = axes
        self.constrain = bool(constrain)
        self.detent = detent
        self.wrap = bool(wrap)
        self._p0: Point = (0.0, 0.0, 1.0)
        self._p1: Point = (0.0, 0.0, 1.0)
        self._axis: Point | None = None
        self._dragging = False
        self._fold_start()

    # -- set-up ---------------------------------------------------------

    def place(self, center: Sequence[float], radius: float) -> None:
        """Move or resize the circle (window resized).  A drag in progress keeps its start point."""
        cx, cy = (float(c) for c in center)
        radius = float(radius)
        if not 0.0 < radius < _INF:
            raise ArcballError(f"Arcball radius must be a positive finite number, got {radius!r}")
        if not (math.isfinite(cx) and math.isfinite(cy)):
            raise ArcballError(f"Arcball center must be finite, got {tuple(center)!r}")
        self._cx, self._cy, self._r = cx, cy, radius

    @property
    def center(self) -> tuple[float, float]:
        return (self._cx, self._cy)

    @property
    def radius(self) -> float:
        return self._r

    @property
    def axes(self) -> None | str | tuple[Point, ...]:
        """The axis set: ``None``, ``"view"``, ``"body"`` or a tuple of unit axes (view frame)."""
        return self._axes_spec

    @axes.setter
    def axes(self, value: AxesSpec) -> None:
        if value is None or (isinstance(value, str) and value in ("view", "body")):
            self._axes_spec = value
            self._axes = VIEW_AXES if value == "view" else None
            return
        if isinstance(value, str):
            raise ArcballError(f'axes must be None, "view", "body" or a sequence of 3-vectors, got {value!r}')
        axes = tuple(_unit_axis(a) for a in value)
        if not axes:
            raise ArcballError("axes must not be an empty sequence (use None for no constraint)")
        self._axes_spec = self._axes = axes

    @property
    def detent(self) -> float | None:
        return self._detent

    @detent.setter
    def detent(self, value: float | None) -> None:
        if value is not None and value != 0 and not (0.0 < value <= _TWO_PI):
            raise ArcballError(f"detent must be 0/None or an angle in (0, 2*pi] radians, got {value!r}")
        self._detent = float(value) if value else None

    def current_axes(self) -> tuple[Point, ...] | None:
        """The axis set as unit vectors in the view frame now (body axes turned by the orientation)."""
        if self._axes_spec == "body":
            q = self._qstart if self._dragging else self._qnow
            return tuple(quat_rotate(q, a) for a in VIEW_AXES)
        return self._axes

    def set_orientation(self, q: Sequence[float]) -> Quat:
        """Jump to orientation ``q`` (renormalized).  A drag in progress goes on from here.

        The drag is rebased at the cursor's current point, so the next
        ``drag`` continues smoothly from ``q``.  Raises ``ArcballError`` for a
        zero or non-finite ``q``.
        """
        q = quat_normalize(q)
        self._qstart = self._qnow = q
        self._p0 = self._p1
        self._fold_start()
        return q

    # -- state ------------------------------------------------------------

    @property
    def orientation(self) -> Quat:
        """The orientation now (during a drag: the drag's result so far)."""
        return self._qnow

    @property
    def dragging(self) -> bool:
        return self._dragging

    @property
    def axis(self) -> Point | None:
        """The constraint axis of the drag in progress (view frame), else ``None``."""
        return self._axis

    @property
    def arc(self) -> tuple[Point, Point] | None:
        """The rubber-band arc ``(p0, p1)`` of the drag in progress (constrained points), else ``None``."""
        return (self._p0, self._p1) if self._dragging else None

    # -- the drag ---------------------------------------------------------

    def _point(self, x: float, y: float) -> Point | None:
        """Sphere point of a screen position (with wrap), or None for a NaN position."""
        r = self._r
        px = (x - self._cx) / r
        py = (y - self._cy) / r
        r2 = px * px + py * py
        if r2 <= 1.0:
            return (px, py, math.sqrt(1.0 - r2))
        if r2 < _INF:
            d = math.sqrt(r2)
            if self.wrap:
                f = _fold(d)
                k = f / d
                px *= k
                py *= k
                return (px, py, math.sqrt(max(0.0, 1.0 - f * f)))
            s = 1.0 / d
            return (px * s, py * s, 0.0)
        if r2 == _INF:
            return _far_silhouette(x, y, self._cx, self._cy)
        return None

    def nearest(self, x: float, y: float) -> int | None:
        """Index (into ``current_axes()``) of the arc a click at (x, y) would pick; None if no axes."""
        axes = self.current_axes()
        if axes is None:
            return None
        p = self._point(x, y)
        if p is None:
            return None
        return _nearest(p, axes)

    def begin(self, x: float, y: float) -> Quat:
        """Button down at (x, y): start a drag from the current orientation.

        With ``constrain`` and axes set, picks the nearest axis into ``.axis``.
        A NaN position starts nothing (the next valid ``drag`` begins).
        """
        p = self._point(x, y)
        if p is None:
            return self._qnow
        if self._dragging:
            self.end()  # a second press without release: close the first drag
        self._qstart = self._qnow
        axes = self.current_axes() if self.constrain else None
        if axes is not None:
            axis = axes[_nearest(p, axes)]
            self._axis = axis
            p = _constrain(p[0], p[1], p[2], axis[0], axis[1], axis[2])
        else:
            self._axis = None
        self._p0 = self._p1 = p
        self._fold_start()
        self._dragging = True
        return self._qnow

    def drag(self, x: float, y: float) -> Quat:
        """Cursor at (x, y) during a drag: returns the orientation now (unit to rounding).

        The result depends only on the drag's start and this position (no
        hysteresis): coming back to the start point restores the start
        orientation exactly.
        """
        if not self._dragging:
            return self.begin(x, y)
        # map_to_sphere, inlined for the common inside-the-circle case.
        r = self._r
        px = (x - self._cx) / r
        py = (y - self._cy) / r
        r2 = px * px + py * py
        if r2 <= 1.0:
            pz = _sqrt(1.0 - r2)
        else:
            p = self._point(x, y)
            if p is None:
                return self._qnow
            px, py, pz = p
        axis = self._axis
        if axis is not None:
            # constrain_to_axis, inlined; the rare point-on-axis case goes to _constrain.
            ax, ay, az = axis
            d = px * ax + py * ay + pz * az
            qx = px - ax * d
            qy = py - ay * d
            qz = pz - az * d
            n = _sqrt(qx * qx + qy * qy + qz * qz)
            if n > _ON_AXIS:
                if qz < 0.0:
                    n = -n
                px, py, pz = qx / n, qy / n, qz / n
            else:
                px, py, pz = _constrain(px, py, pz, ax, ay, az)
        p = (px, py, pz)
        self._p1 = p
        if p == self._p0:
            q = self._qstart  # back at the start point: exactly the start orientation
        elif self._detent is None:
            # qnow = quat_mul(quat_from_ball_points(p0, p), qstart) is linear
            # in p, so begin() folds p0 and qstart into one 4x3 matrix B:
            # 12 multiplies here instead of the 31 of dot, cross and product.
            # Unit to rounding (|B p| = |qstart| |p0| |p|, all unit), so no
            # renormalization here; end() renormalizes what the next drag uses.
            b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11 = self._b
            q = (
                b0 * px + b1 * py + b2 * pz,
                b3 * px + b4 * py + b5 * pz,
                b6 * px + b7 * py + b8 * pz,
                b9 * px + b10 * py + b11 * pz,
            )
        else:
            q = quat_normalize(quat_from_ball_points(self._p0, p))
            q = quat_mul(snap_to_detent(q, self._detent), self._qstart)
        self._qnow = q
        return q

    def _fold_start(self) -> None:
        """B = M(qstart) A(p0): the drag's rotation as one linear map of the current point.

        A maps p to [dot(p0, p), cross(p0, p)]; M(s) maps q to quat_mul(q, s).
        """
        ax, ay, az = self._p0
        sw, sx, sy, sz = self._qstart
        # Rows of A (coefficients of px, py, pz in w, x, y, z).
        a = ((ax, ay, az), (0.0, -az, ay), (az, 0.0, -ax), (-ay, ax, 0.0))
        # Rows of M (coefficients of w, x, y, z of q in quat_mul(q, s)).
        m = ((sw, -sx, -sy, -sz), (sx, sw, sz, -sy), (sy, -sz, sw, sx), (sz, sy, -sx, sw))
        self._b = tuple(sum(m[i][k] * a[k][j] for k in range(4)) for i in range(4) for j in range(3))

    def end(self) -> Quat:
        """Button up: the drag's orientation, renormalized, becomes the new start."""
        if self._dragging:
            self._qnow = self._qstart = quat_normalize(self._qnow)
            self._dragging = False
            self._axis = None
        return self._qnow

    # -- batch ------------------------------------------------------------

    def drag_batch(self, xy: np.ndarray) -> np.ndarray:
        """Orientations (N, 4) of ``drag`` at each position of ``xy`` (N, 2), bit for bit.

        Exactly (bit for bit) what calling ``drag`` on each row returns, and the
        controller ends in the same state (``orientation``, ``arc``): the same
        roundings in the same order, as numpy elementwise operations (IEEE
        ``+ - * /`` and ``sqrt`` are exact per element; no matmul or sums that
        could reorder).  Rows until a drag is in progress go through ``drag``
        (the first valid one begins); NaN rows keep the orientation of the row
        before; rare rows (a cursor so far out that squaring overflows, a point
        on the constraint axis) and drags with a detent (whose trigonometry
        numpy does not round like ``math``) are done row by row.
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return self._drag_columns(xy[:, 0], xy[:, 1])

    def _drag_columns(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """``drag_batch`` on separate x and y columns (float64, same length)."""
        n = len(x)
        out = np.empty((n, 4))
        i = 0
        while i < n and not self._dragging:
            out[i] = self.drag(float(x[i]), float(y[i]))
            i += 1
        if n - i < _DRAG_ROWS_MIN or self._detent is not None:
            drag = self.drag
            for j, (xj, yj) in enumerate(zip(x[i:].tolist(), y[i:].tolist()), i):
                out[j] = drag(xj, yj)
            return out
        if i:
            x, y, rest = x[i:], y[i:], out[i:]
        else:
            rest = out
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            self._drag_rows(x, y, rest)
        return out

    def _drag_rows(self, x: np.ndarray, y: np.ndarray, out: np.ndarray) -> None:
        """The vectorized body of ``drag_batch`` (a drag in progress, no detent)."""
        r = self._r
        px = (x - self._cx) / r
        py = (y - self._cy) / r
        r2 = px * px + py * py
        inside = r2 <= 1.0
        pz = np.sqrt(1.0 - r2)  # NaN outside: replaced below
        odd = np.zeros(len(x), dtype=bool)  # rows done one by one
        if not inside.all():
            # Arcball._point, outside the circle (NaN r2 -> odd, then ignored).
            out_rows = np.flatnonzero(~inside)
            r2o = r2[out_rows]
            d = np.sqrt(r2o)
            if self.wrap:
                f = np.fmod(d + 1.0, 2.0) - 1.0
                k = f / d
                px[out_rows] = px[out_rows] * k
                py[out_rows] = py[out_rows] * k
                pz[out_rows] = np.sqrt(np.maximum(0.0, 1.0 - f * f))
            else:
                s = 1.0 / d
                px[out_rows] = px[out_rows] * s
                py[out_rows] = py[out_rows] * s
                pz[out_rows] = 0.0
            odd[out_rows] = ~(r2o < _INF)  # infinite (far silhouette) or NaN (ignored)
        axis = self._axis
        if axis is not None:
            # The inlined constrain_to_axis of drag.
            ax, ay, az = axis
            dot = px * ax + py * ay + pz * az
            qx = px - ax * dot
            qy = py - ay * dot
            qz = pz - az * dot
            nrm = np.sqrt(qx * qx + qy * qy + qz * qz)
            odd |= ~(nrm > _ON_AXIS)
            nrm = np.where(qz < 0.0, -nrm, nrm)
            px, py, pz = qx / nrm, qy / nrm, qz / nrm
        b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11 = self._b
        out[:, 0] = b0 * px + b1 * py + b2 * pz
        out[:, 1] = b3 * px + b4 * py + b5 * pz
        out[:, 2] = b6 * px + b7 * py + b8 * pz
        out[:, 3] = b9 * px + b10 * py + b11 * pz
        p0x, p0y, p0z = self._p0
        home = (px == p0x) & (py == p0y) & (pz == p0z)
        if home.any():
            out[home] = self._qstart  # back at the start point: exactly the start orientation
        last = len(x) - 1
        if odd.any():
            for j in np.flatnonzero(odd).tolist():
                p = self._drag_point(float(x[j]), float(y[j]))
                if p is None:
                    out[j] = out[j - 1] if j else self._qnow  # NaN: drag keeps the orientation
                    continue
                px[j], py[j], pz[j] = p
                out[j] = self._qstart if p == self._p0 else self._fold_apply(p)
            good = np.flatnonzero(~np.isnan(r2))
            if not len(good):
                return
            last = int(good[-1])
        self._p1 = (float(px[last]), float(py[last]), float(pz[last]))
        self._qnow = tuple(out[last].tolist())

    def _drag_point(self, x: float, y: float) -> Point | None:
        """The (constrained) sphere point ``drag`` uses for (x, y); None for a NaN position."""
        p = self._point(x, y)
        if p is None or self._axis is None:
            return p
        return _constrain(p[0], p[1], p[2], *self._axis)

    def _fold_apply(self, p: Point) -> Quat:
        """``drag``'s B p (no detent), for one point."""
        b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11 = self._b
        px, py, pz = p
        return (
            b0 * px + b1 * py + b2 * pz,
            b3 * px + b4 * py + b5 * pz,
            b6 * px + b7 * py + b8 * pz,
            b9 * px + b10 * py + b11 * pz,
        )


# --------------------------------------------------------------------------
# Batch forms: the same arithmetic, same order, on numpy arrays


# Rows per chunk: temporaries of 8192 floats (64 KiB) stay in cache, which
# makes the batch forms several times faster than whole-array expressions.
_CHUNK = 8192


def _chunks(n: int):
    for i in range(0, n, _CHUNK):
        yield i, min(n, i + _CHUNK)


def _map_rows(xy: np.ndarray, center: Sequence[float], radius: float, wrap: bool, good: np.ndarray | None) -> np.ndarray:
    """Batch ``map_to_sphere`` (or ``Arcball._point`` with ``wrap``) into a new (N, 3) array.

    Branch-free form of the scalar code with the same roundings: inside the
    circle the scale ``1/sqrt(max(r2, 1))`` is exactly 1 and ``z =
    sqrt(max(1 - r2, 0))`` is the paper's; outside the scale is
    ``1/sqrt(r2)`` and ``z`` is exactly 0.  NaN rows raise unless ``good``
    is given (then they get a placeholder the caller masks).
    """
    cx, cy = (float(c) for c in center)
    n = xy.shape[0]
    out = np.empty((n, 3))
    r2 = np.empty(_CHUNK)
    t = np.empty(_CHUNK)
    with np.errstate(over="ignore", invalid="ignore"):  # absurd positions: handled in _map_outside
        _map_chunks(xy, cx, cy, radius, wrap, good, out, r2, t)
    return out


def _map_chunks(xy, cx, cy, radius, wrap, good, out, r2, t) -> None:
    for i, j in _chunks(xy.shape[0]):
        m = j - i
        px, py, pz = out[i:j, 0], out[i:j, 1], out[i:j, 2]
        r2m, tm = r2[:m], t[:m]
        np.subtract(xy[i:j, 0], cx, out=px)
        px /= radius
        np.subtract(xy[i:j, 1], cy, out=py)
        py /= radius
        np.multiply(px, px, out=r2m)
        np.multiply(py, py, out=tm)
        r2m += tm
        if not r2m.max() <= 1.0:
            _map_outside(xy[i:j], i, cx, cy, r2m, px, py, pz, wrap, good)
            continue
        np.subtract(1.0, r2m, out=tm)
        np.sqrt(tm, out=pz)


def _map_outside(xy, first_row, cx, cy, r2, px, py, pz, wrap, good) -> None:
    """The rest of ``_map_rows`` for a chunk with points outside the circle (or bad ones)."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        if wrap:
            d = np.sqrt(r2)
            f = np.fmod(d + 1.0, 2.0) - 1.0
            inside = r2 <= 1.0
            k = np.where(inside, 1.0, f / d)
            np.sqrt(np.maximum(0.0, 1.0 - np.where(inside, r2, f * f)), out=pz)
        else:
            k = 1.0 / np.sqrt(np.maximum(r2, 1.0))
            np.sqrt(np.maximum(1.0 - r2, 0.0), out=pz)
        px *= k
        py *= k
    far = r2 == np.inf
    for i in np.flatnonzero(far):
        px[i], py[i], pz[i] = _far_silhouette(float(xy[i, 0]), float(xy[i, 1]), cx, cy)
    bad = np.isnan(r2)
    if bad.any():
        if good is None:
            raise ArcballError(f"cursor positions must not be NaN (row {first_row + int(np.flatnonzero(bad)[0])})")
        px[bad], py[bad], pz[bad] = 0.0, 0.0, 1.0  # placeholder; the caller masks these rows


def map_to_sphere_batch(xy: np.ndarray, center: Sequence[float], radius: float) -> np.ndarray:
    """``map_to_sphere`` on each row of ``xy`` (N, 2): returns (N, 3).  Raises like it."""
    if not 0.0 < radius < _INF:
        raise ArcballError(f"radius must be a positive finite number, got {radius!r}")
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return _map_rows(xy, center, float(radius), False, None)


def wrap_point_batch(xy: np.ndarray, center: Sequence[float], radius: float) -> np.ndarray:
    """``wrap_point`` on each row of ``xy`` (N, 2): returns (N, 2)."""
    if not 0.0 < radius < _INF:
        raise ArcballError(f"radius must be a positive finite number, got {radius!r}")
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    cx, cy = (float(c) for c in center)
    px = (xy[:, 0] - cx) / radius
    py = (xy[:, 1] - cy) / radius
    r2 = px * px + py * py
    if np.isnan(r2).any():
        raise ArcballError(f"cursor positions must not be NaN (row {int(np.flatnonzero(np.isnan(r2))[0])})")
    keep = (r2 <= 1.0) | (r2 == np.inf)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        d = np.sqrt(r2)
        k = np.where(keep, 1.0, (np.fmod(d + 1.0, 2.0) - 1.0) / d)
        out = np.empty_like(xy)
        out[:, 0] = np.where(keep, xy[:, 0], cx + px * k * radius)
        out[:, 1] = np.where(keep, xy[:, 1], cy + py * k * radius)
    return out


def constrain_to_axis_batch(points: np.ndarray, axis: Sequence[float] | np.ndarray, *, _unit: bool = False) -> np.ndarray:
    """``constrain_to_axis`` on each row of ``points`` (N, 3); ``axis`` is one 3-vector or (N, 3)."""
    p = np.asarray(points, dtype=np.float64)
    a = np.asarray(axis, dtype=np.float64)
    if a.ndim == 1:
        a = np.asarray(a if _unit else _unit_axis(a), dtype=np.float64)
    else:
        n = np.sqrt(np.einsum("...i,...i->...", a, a))
        if not (np.all(n > 0.0) and np.all(np.isfinite(n))):
            raise ArcballError("constraint axes must be non-zero finite 3-vectors")
        a = a / n[..., None]
    px, py, pz = p[..., 0], p[..., 1], p[..., 2]
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    dot = px * ax + py * ay + pz * az
    qx = px - ax * dot
    qy = py - ay * dot
    qz = pz - az * dot
    norm = np.sqrt(qx * qx + qy * qy + qz * qz)
    ok = norm > _ON_AXIS
    norm = np.where(qz < 0.0, -norm, norm)
    shape = np.broadcast_shapes(p.shape, a.shape)
    out = np.empty(shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        out[..., 0] = qx / norm
        out[..., 1] = qy / norm
        out[..., 2] = qz / norm
    if not ok.all():
        h = np.sqrt(ax * ax + ay * ay)
        pole = h < _ON_AXIS
        with np.errstate(invalid="ignore", divide="ignore"):
            fx = np.where(pole, 1.0, -ay / h)
            fy = np.where(pole, 0.0, ax / h)
        fb = np.broadcast_to(np.stack([fx, fy, np.zeros_like(fx)], axis=-1), shape)
        sel = np.broadcast_to(~ok, shape[:-1])
        out[sel] = fb[sel]
    return out


def _rows_of(a: np.ndarray, i: int, j: int) -> np.ndarray:
    return a[i:j] if a.ndim == 2 else a


def quat_from_ball_points_batch(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """``quat_from_ball_points`` row by row; either argument may be one point (3,) or (N, 3)."""
    a = np.asarray(p0, dtype=np.float64)
    b = np.asarray(p1, dtype=np.float64)
    if a.ndim > 2 or b.ndim > 2:
        raise ArcballError("points must have shape (3,) or (N, 3)")
    n = max(a.shape[0] if a.ndim == 2 else 1, b.shape[0] if b.ndim == 2 else 1)
    out = np.empty((n, 4) if a.ndim == 2 or b.ndim == 2 else (4,))
    o = out.reshape(-1, 4)
    for i, j in _chunks(n):
        ac, bc = _rows_of(a, i, j), _rows_of(b, i, j)
        ax, ay, az = ac[..., 0], ac[..., 1], ac[..., 2]
        bx, by, bz = bc[..., 0], bc[..., 1], bc[..., 2]
        oc = o[i:j]
        oc[:, 0] = ax * bx + ay * by + az * bz
        oc[:, 1] = ay * bz - az * by
        oc[:, 2] = az * bx - ax * bz
        oc[:, 3] = ax * by - ay * bx
    return out


def quat_mul_batch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``quat_mul`` row by row; either argument may be one quaternion (4,) or (N, 4)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim > 2 or b.ndim > 2:
        raise ArcballError("quaternions must have shape (4,) or (N, 4)")
    if a.ndim == 1:
        a = a.tolist()  # plain floats multiply a numpy column fastest
    if b.ndim == 1:
        b = b.tolist()
    n = max(len(a) if isinstance(a, np.ndarray) else 1, len(b) if isinstance(b, np.ndarray) else 1)
    out = np.empty((n, 4) if isinstance(a, np.ndarray) or isinstance(b, np.ndarray) else (4,))
    o = out.reshape(-1, 4)
    for i, j in _chunks(n):
        if isinstance(a, np.ndarray):
            ac = a[i:j]
            aw, ax, ay, az = ac[:, 0], ac[:, 1], ac[:, 2], ac[:, 3]
        else:
            aw, ax, ay, az = a
        if isinstance(b, np.ndarray):
            bc = b[i:j]
            bw, bx, by, bz = bc[:, 0], bc[:, 1], bc[:, 2], bc[:, 3]
        else:
            bw, bx, by, bz = b
        oc = o[i:j]
        oc[:, 0] = aw * bw - ax * bx - ay * by - az * bz
        oc[:, 1] = aw * bx + ax * bw + ay * bz - az * by
        oc[:, 2] = aw * by - ax * bz + ay * bw + az * bx
        oc[:, 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def quat_normalize_batch(q: np.ndarray) -> np.ndarray:
    """``quat_normalize`` row by row (N, 4).  Raises ``ArcballError`` if any row is zero or non-finite."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore", under="ignore"):  # odd rows are redone below
        n2 = w * w + x * x + y * y + z * z
        out = q / np.sqrt(n2)[..., None]
    odd = ~((n2 > _N2_MIN) & (n2 < _N2_MAX))
    if odd.any():
        flat, oddf = out.reshape(-1, 4), odd.reshape(-1)
        for i, row in zip(np.flatnonzero(oddf), q.reshape(-1, 4)[oddf].tolist()):
            flat[i] = quat_normalize(row)  # raises for a zero or non-finite row
    return out


def _snap_batch(q: np.ndarray, detent: float) -> np.ndarray:
    """``snap_to_detent`` row by row (N, 4); rows with a tiny vector go through the scalar form."""
    vn2 = q[:, 1] * q[:, 1] + q[:, 2] * q[:, 2] + q[:, 3] * q[:, 3]
    tiny = ~(vn2 > _N2_MIN)
    vn = np.sqrt(np.where(tiny, 1.0, vn2))
    theta = 2.0 * np.arctan2(vn, q[:, 0])
    snapped = np.round(theta / detent) * detent
    out = np.empty_like(q)
    out[:, 0] = np.cos(0.5 * snapped)
    out[:, 1:] = q[:, 1:] / vn[:, None] * np.sin(0.5 * snapped)[:, None]
    for i in np.flatnonzero(tiny):
        out[i] = snap_to_detent(q[i].tolist(), detent)
    return out
