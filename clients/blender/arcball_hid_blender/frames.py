"""Frame conversions between arcball-hid's view frame and Blender's, with plain-float quaternions.

Standard library only (Blender's bundled Python has no arcball_hid).  Quaternions
are ``(w, x, y, z)`` tuples, as in the daemon's protocol and in Blender's
``mathutils.Quaternion``.

The frames:

* arcball-hid's view frame: x right, y up, z toward the viewer (right-handed).
* Blender's object (world) frame: Z up; its Front view (numpad 1) looks along
  +Y, so on screen right is +X, up is +Z and toward the viewer is -Y.  Our
  axes in Blender's world are therefore x -> +X, y -> +Z, z -> -Y: the
  rotation ``FRONT`` (+90 degrees about X).  A rotation ``q`` of ours is
  ``FRONT q FRONT*`` in Blender's world: a turn about our +y (front turns
  right) is a turn about Blender's +Z.
* Blender's view frame (``RegionView3D.view_rotation`` maps it to the world)
  is x right, y up, z toward the viewer: the same as ours, so a device
  rotation applies to the view unchanged; ``view_rotation`` itself is the
  conversion to the world for an object seen in that view (``frame = VIEW``).
"""

from __future__ import annotations

import math

Quat = tuple[float, float, float, float]

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)
FRONT: Quat = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)  # our view frame -> Blender's world (Front view)


def mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product ``a b``: ``b`` first, then ``a``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def conj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def normalize(q: Quat) -> Quat:
    n = math.sqrt(sum(c * c for c in q))
    if not math.isfinite(n) or n == 0.0:
        return IDENTITY
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def to_world(q: Quat, frame: Quat = FRONT) -> Quat:
    """A rotation of our view frame, expressed in Blender's world as seen through ``frame``."""
    return normalize(mul(mul(frame, q), conj(frame)))


def object_rotation(q: Quat, q_engage: Quat, rot_engage: Quat, mode: str, frame: Quat = FRONT) -> Quat:
    """The object's ``rotation_quaternion`` for device orientation ``q``.

    ``ABSOLUTE``: the device's orientation times the offset taken at engage,
    ``to_world(q) * offset`` with ``offset = to_world(q_engage)* rot_engage``: no jump
    at engage, and the object turns on screen exactly as the device's orientation
    does (with the device at identity when engaged, rotation == to_world(q)).
    ``RELATIVE``: the device's change since engage applied in the object's own
    axes, ``rot_engage * (q_engage* q)`` (its body frame, not the screen's).
    """
    if mode == "RELATIVE":
        return normalize(mul(rot_engage, mul(conj(q_engage), q)))
    offset = mul(conj(to_world(q_engage, frame)), rot_engage)
    return normalize(mul(to_world(q, frame), offset))


def view_rotation(q: Quat, q_engage: Quat, view_engage: Quat) -> Quat:
    """The 3-D view's ``view_rotation`` for device orientation ``q``: the scene turns on screen
    as an object held by the device would, by ``d = q q_engage*`` in the view frame; the view
    (which maps view to world) turns the other way: ``view_engage d*``."""
    d = mul(q, conj(q_engage))
    return normalize(mul(view_engage, conj(d)))
