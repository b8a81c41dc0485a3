"""Constraint arming: which axis set a drag starting now would be constrained to.

The paper's constraint mode: a modifier button held when the drag starts
(``view_button``, ``body_button``, ``world_button``, ``config_button``) picks
that axis set; else the persistent toggle (``toggle_button``, starting as
``persistent``) picks ``constraint.axes``; else the drag is free.  Within the
set, the Arcball picks the nearest axis at the start of the drag.

Axis sets: ``view`` (screen x, y, z), ``body`` (the object's own axes at the
start of the drag), ``world`` (``world_orientation`` applied to x, y, z),
``config`` (``config_axes``).  Pure: the pipeline tells it the buttons of each
report (``press``) or of a run of reports (``press_many``).
"""

from __future__ import annotations

import numpy as np

from arcball_hid import arcball
from arcball_hid.pointer.coords import Cursor
from arcball_hid.pointer.settings import ConstraintSettings

MODIFIER_SETS = ("view", "body", "world", "config")


class ConstraintArming:
    """The armed axis set of one device: modifier buttons and the persistent toggle."""

    __slots__ = ("settings", "world_axes", "modifiers", "persistent", "toggles", "_toggle_bit")

    def __init__(self, settings: ConstraintSettings) -> None:
        self.settings = settings
        self.world_axes = tuple(arcball.quat_rotate(settings.world_orientation, e) for e in arcball.VIEW_AXES)
        self.modifiers = tuple((s, getattr(settings, f"{s}_button")) for s in MODIFIER_SETS
                               if getattr(settings, f"{s}_button"))
        self.persistent = settings.persistent
        self.toggles = 0  # presses of the toggle button so far
        self._toggle_bit = 1 << (settings.toggle_button - 1) if settings.toggle_button else 0

    def press(self, pressed: list[int]) -> None:
        """Buttons newly pressed with one report: the toggle button flips the persistent constraint."""
        toggle = self.settings.toggle_button
        if toggle and toggle in pressed:
            self.persistent = not self.persistent
            self.toggles += 1

    def press_many(self, masks: np.ndarray, mask_before: int) -> None:
        """``press`` for a run of reports, given their button masks (bit n-1 = button n)
        and the mask of the report before the first."""
        bit = self._toggle_bit
        if not bit or not len(masks):
            return
        if masks.dtype == object:
            down = np.array([m & bit != 0 for m in masks.tolist()], dtype=bool)
        elif bit >= 1 << 64:
            return  # no uint64 mask carries that button
        else:
            down = (masks & np.uint64(bit)) != 0
        if not down.any():
            return  # the toggle button stayed up: no press
        before = np.empty_like(down)
        before[0] = mask_before & bit != 0
        before[1:] = down[:-1]
        presses = int(np.count_nonzero(down & ~before))
        if presses & 1:
            self.persistent = not self.persistent
        self.toggles += presses

    def armed_set(self, buttons: tuple[int, ...]) -> str | None:
        """The axis set a drag starting with ``buttons`` held would use (None = free)."""
        for name, button in self.modifiers:
            if button in buttons:
                return name
        return self.settings.axes if self.persistent else None

    def arm(self, ball: arcball.Arcball, axis_set: str | None) -> None:
        """Set ``ball``'s constraint to ``axis_set``."""
        if axis_set == "world":
            ball.axes = self.world_axes
        elif axis_set == "config":
            ball.axes = self.settings.config_axes
        else:
            ball.axes = axis_set  # None, "view" or "body"
        ball.constrain = axis_set is not None

    def hover_axis(self, ball: arcball.Arcball, buttons: tuple[int, ...],
                   start: Cursor) -> tuple[float, float, float] | None:
        """The axis (view frame) a drag starting at ``start`` with ``buttons`` held would pick,
        for the paper's highlighting of the nearest arc before the click; None when nothing
        is armed.  During a drag: the drag's axis.  Changes no state."""
        if ball.dragging:
            return ball.axis
        axis_set = self.armed_set(buttons)
        if axis_set is None:
            return None
        # A probe armed as the drag would arm the real one (same circle, wrap and orientation).
        probe = arcball.Arcball(ball.center, ball.radius, ball.orientation, wrap=ball.wrap)
        self.arm(probe, axis_set)
        index = probe.nearest(start.x, start.y)
        axes = probe.current_axes()
        return None if index is None or axes is None else axes[index]
