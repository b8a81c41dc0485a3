"""Coordinate spaces of the pointer stage, as distinct types (libinput's device_coords ...).

The spaces, in the order a report goes through them:

``Counts``        integer device counts, in the *sensor's* frame as HID reports
                  them (x right, **y down**).  Sums of counts stay integers.
``Counts`` again  after ``SensorFrame.orient``: still integers, now in the
                  sphere's frame (x right, **y up**), swapped/inverted as the
                  config says.  Rotations by multiples of 90 degrees stay here.
``Cursor``        the cursor position in radii of the virtual sphere (floats),
                  x right, y up, measured from the circle's center; it may lie
                  outside the circle (an unwrapped position).
``Cursor``        after ``wrap_cursor``: the paper's wrap-around applied, inside
                  or on the circle.
``BallPoint``     the point on the unit sphere (``arcball.map_to_sphere``).

Only ``SensorFrame.to_cursor`` turns integers into floats: the one place where
rounding can happen, after all accumulation (so no count is ever lost).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from arcball_hid import arcball


class Counts(NamedTuple):
    """Integer counts (device units).  NamedTuple: cheap to make once per report."""

    x: int
    y: int


class Cursor(NamedTuple):
    """A cursor position in radii from the circle's center; x right, y up."""

    x: float
    y: float


class BallPoint(NamedTuple):
    """A point on the unit sphere; x right, y up, z toward the viewer."""

    x: float
    y: float
    z: float


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """How a device's counts become cursor positions.

    Order of the steps (each the inverse-able one before the next):
    HID y down -> y up; ``swap_xy``; ``invert_x``/``invert_y``; rotation by
    division by ``counts_per_radius`` (``y_counts_per_radius`` for y when the
    device's counts are not square, as on a tablet whose sides differ);
    rotation by ``rotation_deg`` counter-clockwise.
    All but the last two are integer operations (and the rotation too when it
    is a multiple of 90 degrees).
    """

    counts_per_radius: float
    swap_xy: bool = False
    invert_x: bool = False
    invert_y: bool = False
    rotation_deg: float = 0.0
    #: counts per radius along (sphere-frame) y; 0 = the same as x
    y_counts_per_radius: float = 0.0
    #: the rotation as a number of quarter turns (0..3), or None when it is not a multiple of 90
    quarter_turns: int | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (self.counts_per_radius > 0 and math.isfinite(self.counts_per_radius)):
            raise ValueError(f"counts_per_radius must be positive and finite, got {self.counts_per_radius!r}")
        if not math.isfinite(self.rotation_deg):
            raise ValueError(f"rotation_deg must be finite, got {self.rotation_deg!r}")
        turns = self.rotation_deg / 90.0
        object.__setattr__(self, "quarter_turns", int(turns) % 4 if turns == int(turns) else None)
        if not (self.y_counts_per_radius >= 0 and math.isfinite(self.y_counts_per_radius)):
            raise ValueError(f"y_counts_per_radius must be >= 0 and finite, got {self.y_counts_per_radius!r}")
        if not self.y_counts_per_radius:
            object.__setattr__(self, "y_counts_per_radius", float(self.counts_per_radius))

    def orient(self, c: Counts) -> Counts:
        """HID-frame counts -> sphere-frame counts (y up, swap, invert; integers stay integers)."""
        x, y = c.x, -c.y  # HID y grows downward, the sphere's y upward
        if self.swap_xy:
            x, y = -y, -x  # swap the *sensor's* axes: its x (right) <-> its y (down)
        if self.invert_x:
            x = -x
        if self.invert_y:
            y = -y
        turns = self.quarter_turns
        if turns:
            for _ in range(turns):
                x, y = -y, x
        return Counts(x, y)

    def to_cursor(self, c: Counts | tuple[float, float]) -> Cursor:
        """Sphere-frame counts (from ``orient``, or a filtered float position) -> radii.

        The rotation by a non-multiple of 90 degrees happens here, on the sum.
        """
        x = float(c[0]) / self.counts_per_radius
        y = float(c[1]) / self.y_counts_per_radius
        if self.quarter_turns is None:
            a = math.radians(self.rotation_deg)
            ca, sa = math.cos(a), math.sin(a)
            x, y = ca * x - sa * y, sa * x + ca * y
        return Cursor(x, y)

    def from_cursor(self, cur: Cursor) -> tuple[float, float]:
        """The inverse of ``to_cursor``: radii -> sphere-frame counts (floats)."""
        x, y = cur.x, cur.y
        if self.quarter_turns is None:
            a = -math.radians(self.rotation_deg)
            ca, sa = math.cos(a), math.sin(a)
            x, y = ca * x - sa * y, sa * x + ca * y
        return (x * self.counts_per_radius, y * self.y_counts_per_radius)

    def orient_batch(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``orient`` on int64 column arrays (same integer results)."""
        x, y = x, -y
        if self.swap_xy:
            x, y = -y, -x
        if self.invert_x:
            x = -x
        if self.invert_y:
            y = -y
        turns = self.quarter_turns
        if turns:
            for _ in range(turns):
                x, y = -y, x
        return x, y

    def to_cursor_batch(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``to_cursor`` on column arrays (same float operations in the same order)."""
        x = x.astype(np.float64) / self.counts_per_radius
        y = y.astype(np.float64) / self.y_counts_per_radius
        if self.quarter_turns is None:
            a = math.radians(self.rotation_deg)
            ca, sa = math.cos(a), math.sin(a)
            x, y = ca * x - sa * y, sa * x + ca * y
        return x, y


def wrap_cursor(cur: Cursor) -> Cursor:
    """The paper's wrap-around as a function of position: a cursor that left the
    circle re-enters at the opposite point (``arcball.wrap_point``; see its docstring).

    Being a pure function of the unwrapped position keeps the whole stage free of
    hysteresis: the same counts always give the same sphere point.
    """
    x, y = arcball.wrap_point(cur.x, cur.y, (0.0, 0.0), 1.0)
    return Cursor(x, y)


def to_ball(cur: Cursor) -> BallPoint:
    """Cursor (radii) -> point on the unit sphere (the paper's mapping)."""
    return BallPoint(*arcball.map_to_sphere(cur.x, cur.y, (0.0, 0.0), 1.0))


def counts_per_radius_from(cpi: int, radius_mm: float) -> float:
    """Sensitivity from the sensor's CPI and the hand motion that should make one radius."""
    return cpi * radius_mm / 25.4
