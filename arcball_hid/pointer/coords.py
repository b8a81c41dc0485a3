"""Coordinate spaces of the pointer stage, as distinct types (libinput's device_coords ...).

The spaces, in the order a report goes through them (``pipeline`` and
``tracker`` do the going):

``Counts``  integer device counts in the *sensor's* frame, as HID reports them
            (x right, **y down**): the tracker's exact totals, less the origin
            a return to the center set (``Tracker.raw_counts``).
``Counts``  after ``SensorFrame.orient``: still integers, now in the sphere's
            frame (x right, **y up**), swapped/inverted as the config says;
            rotations by multiples of 90 degrees stay here.  The dead band
            and the clutch's ``start_counts`` work in this space.
``Cursor``  after ``SensorFrame.to_cursor``: the cursor in radii of the
            virtual sphere (floats) from the circle's center, x right, y up;
            other rotations happen here, on the sum.  It is unwrapped (it may
            lie anywhere outside the circle).  The 1-euro filter works here,
            and the pipeline hands it to ``Arcball.drag``, which applies the
            paper's wrap-around (``arcball.wrap_point``) and maps it onto the
            sphere (``arcball.map_to_sphere``) itself.

Only ``SensorFrame.to_cursor`` turns integers into floats: the one place where
rounding can happen, after all accumulation (so no count is ever lost).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np


class Counts(NamedTuple):
    """Integer counts (device units).  NamedTuple: cheap to make once per report."""

    x: int
    y: int


class Cursor(NamedTuple):
    """A cursor position in radii from the circle's center; x right, y up."""

    x: float
    y: float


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
        return Counts(*self.orient_batch(c.x, c.y))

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

    def orient_batch(self, x: np.ndarray | int, y: np.ndarray | int) -> tuple[np.ndarray | int, np.ndarray | int]:
        """``orient`` on int64 column arrays, or on two ints (``orient`` is this): negations only."""
        x, y = x, -y  # HID y grows downward, the sphere's y upward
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
        return x, y
