"""Orientations -> spacenavd motion: the rotation between successive orientations, as a rate.

Pure (no I/O, no clock): the spnav output feeds it each published
``Orientation`` of the device that drives the socket and gets back a
``Step``: six contributions, each the value a real device would report
times the milliseconds it lasted (so a rate of ``full_scale`` for 3 ms is
``3 * full_scale``), in spacenavd's axes.  ``SpnavConnection`` turns those
into integers per client.

The frames (docs/spnav.md): our view frame is right-handed, x right, y up,
z toward the viewer.  spacenavd's is x right, y up, z *into* the screen, and
libspnav's own helper (``spnav_posrot_moveobj``) turns ``(rx, ry, rz)``
into the right-handed rotation about ``(rx, ry, -rz)``.  So a rotation
vector ``(wx, wy, wz)`` of ours is ``(rx, ry, rz) = (wx, wy, -wz)``, and a
translation ``(tx, ty, tz)`` is ``(x, y, z) = (tx, ty, -tz)``.

Which changes are motion: a change while the device drags (or the change
that ends a drag).  A change with no drag on either side is a jump
(``set``/``reset`` on the socket, a restored state): it moves the anchor
and sends nothing, as no hand moved.  ``Step.stop`` is set when a drag
ends, so the output sends the zero event right after the last motion.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from arcball_hid.quaternion import quat_conjugate, quat_mul
from arcball_hid.reports import Controls, Orientation

AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
TRANSLATE_CHOICES = ("", "x", "y", "z", "-x", "-y", "-z")


@dataclass(frozen=True, slots=True)
class MotionScale:
    """How big the numbers are: ``full_scale`` at ``full_scale_dps`` degrees per second."""

    full_scale: float = 350.0
    full_scale_dps: float = 180.0
    #: control axis name ("wheel", "hwheel", "dial0", ...) -> "x", "-z", ...: an axis of our
    #: view frame (x right, y up, z toward the viewer), converted to spacenavd's here
    translate: Mapping[str, str] | None = None
    translate_gain: float = 50.0  # value x ms per count of a mapped axis

    @property
    def per_radian(self) -> float:
        """Contribution (value x ms) of one radian of rotation."""
        return self.full_scale * 1000.0 / math.radians(self.full_scale_dps)


@dataclass(frozen=True, slots=True)
class Step:
    contrib: tuple[float, float, float, float, float, float]  # x y z rx ry rz, value x ms
    t_prev_us: int  # == t_us for the first step after a reconnect (a new time base)
    t_us: int
    stop: bool = False  # a drag ended with this step: send a zero event after it


def rotation_vector(q: Sequence[float]) -> tuple[float, float, float]:
    """The rotation vector (axis x angle, radians) of unit quaternion ``q``, the short way round."""
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-300:
        return (0.0, 0.0, 0.0)
    angle = 2.0 * math.atan2(s, w)
    k = angle / s
    return (x * k, y * k, z * k)


def view_to_spnav(v: Sequence[float]) -> tuple[float, float, float]:
    """A vector of our view frame in spacenavd's (z flipped; see the module docstring)."""
    return (v[0], v[1], -v[2])


class MotionMapper:
    """Successive orientations of one device -> Steps.  ``feed`` then, for controls, ``feed_controls``."""

    def __init__(self, scale: MotionScale) -> None:
        self.scale = scale
        self._q: tuple[float, float, float, float] | None = None
        self._t_us = 0
        self._dragging = False
        self._t_controls_us = 0
        self._restart = False

    def seed(self, q: Sequence[float], t_us: int) -> None:
        """Start from the device's orientation before its first published one (its restored state)."""
        self._q = (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
        self._t_us = t_us
        self._dragging = False

    def new_time_base(self) -> None:
        """The device reconnected: its next time is in a new base, so the next step spans no time."""
        self._restart = True

    def feed(self, o: Orientation) -> Step | None:
        """The step from the last orientation to ``o``; None for the first, a jump or no change."""
        q_old, t_old, dragged = self._q, self._t_us, self._dragging
        if self._restart:
            self._restart, t_old = False, o.t_us
        self._q, self._t_us, self._dragging = o.q, o.t_us, o.dragging
        if q_old is None or not (dragged or o.dragging):
            return None
        rot = rotation_vector(quat_mul(o.q, quat_conjugate(q_old)))
        k = self.scale.per_radian
        rx, ry, rz = view_to_spnav(rot)
        contrib = (0.0, 0.0, 0.0, rx * k, ry * k, rz * k)
        if not all(math.isfinite(c) for c in contrib):
            return None  # never publish NaN: a broken step is dropped, the anchor has moved on
        stop = dragged and not o.dragging
        if not any(contrib) and not stop:
            return None
        return Step(contrib, t_old, o.t_us, stop)

    def feed_controls(self, c: Controls) -> Step | None:
        """Mapped wheel/dial counts of one report -> a translation step (None if none are mapped)."""
        mapping = self.scale.translate or {}
        contrib = [0.0] * 6
        for name, delta in c.axes:
            target = mapping.get(name, "")
            if not target or not delta:
                continue
            sign = -1.0 if target.startswith("-") else 1.0
            index = AXIS_INDEX[target[-1]]
            # spacenavd's z points into the screen: our +z (toward the viewer) is its -z.
            if index == 2:
                sign = -sign
            contrib[index] += sign * delta * self.scale.translate_gain
        if not any(contrib):
            return None
        t_prev = self._t_controls_us if 0 < self._t_controls_us <= c.t_us else c.t_us
        self._t_controls_us = c.t_us
        return Step(tuple(contrib), t_prev, c.t_us)  # type: ignore[arg-type]
