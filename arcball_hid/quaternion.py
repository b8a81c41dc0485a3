"""Scalar quaternion and point algebra: plain floats, ``math`` only, no numpy.

Quaternions are ``(w, x, y, z)`` tuples (``w`` = cos(angle/2)), points and
vectors 3-tuples, in the view frame: x right, y up, z toward the viewer.  The
socket protocol, the state file, the client and ``subscribe`` need only this,
so they import it instead of ``arcball``, which pulls in numpy and with it a
large part of a client's start-up time.  ``arcball`` re-exports every name.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from arcball_hid.errors import ArcballError

Point = tuple[float, float, float]
Quat = tuple[float, float, float, float]

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)
_SQRT_EPS = math.sqrt(2.220446049250313e-16)

# Squared lengths in this range are computed without over- or underflow.
_N2_MIN, _N2_MAX = 1e-280, 1e280


def _unit_slow(c: tuple[float, ...]) -> tuple[float, ...] | None:
    """``c / |c|`` when squaring would over- or underflow; None for zero or non-finite ``c``.

    Scales by the largest component first: for subnormal components even
    ``hypot`` rounds, and the result would not be unit.
    """
    if not all(math.isfinite(v) for v in c):
        return None
    m = max(abs(v) for v in c)
    if m == 0.0:
        return None
    u = tuple(v / m for v in c)
    n = math.sqrt(sum(v * v for v in u))
    return tuple(v / n for v in u)


def quat_mul(a: Sequence[float], b: Sequence[float]) -> Quat:
    """Hamilton product ``a b``: the rotation ``b`` followed by ``a``.

    ``quat_mul(q, qstart)`` is the paper's ``qnow <- QuatMul[q, qstart]``.
    """
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_normalize(q: Sequence[float]) -> Quat:
    """``q`` scaled to unit length.  Raises ``ArcballError`` for a zero or non-finite ``q``."""
    w, x, y, z = (float(c) for c in q)
    n2 = w * w + x * x + y * y + z * z
    if _N2_MIN < n2 < _N2_MAX:
        n = math.sqrt(n2)
        return (w / n, x / n, y / n, z / n)
    u = _unit_slow((w, x, y, z))
    if u is None:
        raise ArcballError(f"quaternion must be non-zero and finite, got {tuple(q)!r}")
    return u  # type: ignore[return-value]


def quat_conjugate(q: Sequence[float]) -> Quat:
    """``(w, -x, -y, -z)``: the inverse rotation of a unit quaternion."""
    w, x, y, z = q
    return (w, -x, -y, -z)


def quat_angle(a: Sequence[float], b: Sequence[float]) -> float:
    """Angle in radians (``[0, pi]``) of the rotation taking orientation ``a`` to ``b``.

    Sign-insensitive (``q`` and ``-q`` are one rotation) and accurate for small
    angles (atan2 of the relative rotation's vector and scalar parts, not acos).
    """
    aw, ax, ay, az = quat_normalize(a)
    bw, bx, by, bz = quat_normalize(b)
    # r = b a*, the relative rotation.
    rw = bw * aw + bx * ax + by * ay + bz * az
    rx = -bw * ax + bx * aw - by * az + bz * ay
    ry = -bw * ay + bx * az + by * aw - bz * ax
    rz = -bw * az - bx * ay + by * ax + bz * aw
    return 2.0 * math.atan2(math.sqrt(rx * rx + ry * ry + rz * rz), abs(rw))


def quat_rotate(q: Sequence[float], v: Sequence[float]) -> Point:
    """The vector ``v`` turned by the unit quaternion ``q`` (``q v q*``)."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 (q.v x v); v' = v + w t + q.v x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def quat_to_matrix(q: Sequence[float]) -> tuple[Point, Point, Point]:
    """Row-major 3x3 rotation matrix of the unit quaternion ``q`` (column i = body axis i)."""
    w, x, y, z = q
    return (
        (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
        (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
        (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)),
    )


def euler_xyz(q: Sequence[float]) -> tuple[float, float, float]:
    """Static-axes x, y, z angles in radians (R = Rz(az)·Ry(ay)·Rx(ax))."""
    m = quat_to_matrix(q)
    cy = math.hypot(m[0][0], m[1][0])
    # Near gimbal lock the general branch's atan2s lose eps/cy and the lock branch drops
    # terms of size cy: switching at sqrt(eps) bounds both errors by ~1.5e-8.
    if cy > _SQRT_EPS:
        return (math.atan2(m[2][1], m[2][2]), math.atan2(-m[2][0], cy), math.atan2(m[1][0], m[0][0]))
    return (math.atan2(-m[1][2], m[1][1]), math.atan2(-m[2][0], cy), 0.0)  # gimbal lock: put it all in x
