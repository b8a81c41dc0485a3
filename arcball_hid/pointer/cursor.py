"""The planar cursor of one device and its drag sessions: counts -> filter -> clutch -> Arcball.

``PlanarCursor`` takes the tracker's exact counts (sphere frame), runs them
through the ``PositionFilter`` and tells the ``Clutch`` what the held position
did; on ``BEGIN`` it arms the constraint (``ConstraintArming``) and begins an
Arcball drag, while dragging it drags, on ``END`` it ends the drag (and with
``return_to_center`` puts the cursor back at the center).

Where a drag starts and ends:

* button mode: exactly where the counts were before the report that pressed
  (or released) the button, not where the filter lags, so a drag back to its
  start point restores the start orientation exactly;
* clutch mode: at the point where the position rested (``rest``); the motion
  that began the drag counts.

Time is the caller's: ``feed(t, buttons)`` per report after the tracker took
it, ``due(t)`` first for what time alone did (a rested clutch drag ends as of
its ``rest_end``, the filter's settle snap), ``feed_run`` for a run of reports
that the caller knows holds no clutch event (see its docstring).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from arcball_hid import arcball
from arcball_hid.pointer.clutch import BEGIN, END, Clutch
from arcball_hid.pointer.constraints import ConstraintArming
from arcball_hid.pointer.coords import Counts, Cursor, SensorFrame
from arcball_hid.pointer.filters import PositionFilter
from arcball_hid.pointer.settings import PointerSettings
from arcball_hid.pointer.tracker import ABSOLUTE, Tracker, axes_kind, tablet_counts_per_radius
from arcball_hid.reports import AxisInfo


def sensor_frame(axes: Mapping[str, AxisInfo], settings: PointerSettings) -> SensorFrame:
    """The device's counts -> cursor frame: the configured counts per radius, or for an
    absolute pointer without one, the circle inscribed in its active area (round on the
    surface even when its counts per millimetre differ between x and y)."""
    if axes_kind(axes) == ABSOLUTE and settings.counts_per_radius == 0:
        cpr_x, cpr_y = tablet_counts_per_radius(axes)
        if settings.swap_xy != (SensorFrame(1.0, rotation_deg=settings.rotation_deg).quarter_turns in (1, 3)):
            cpr_x, cpr_y = cpr_y, cpr_x
    else:
        cpr_x = cpr_y = settings.radius_counts()
    return SensorFrame(cpr_x, settings.swap_xy, settings.invert_x, settings.invert_y,
                       settings.rotation_deg, y_counts_per_radius=cpr_y)


class PlanarCursor:
    """One device's cursor, from exact counts to the Arcball drags it makes."""

    def __init__(self, settings: PointerSettings, tracker: Tracker, ball: arcball.Arcball,
                 arming: ConstraintArming) -> None:
        self.settings = settings
        self.tracker = tracker
        self.frame = tracker.frame
        self.ball = ball
        self.arming = arming
        self.filter = PositionFilter(settings.filter, self.frame)
        self.clutch = Clutch(settings.drag)
        self.button_mode = self.clutch.mode == "button"
        # A return to the center moves the origin; an absolute pointer has no origin to move.
        self.recenters = settings.drag.return_to_center and tracker.kind != ABSOLUTE
        self.rest = Counts(0, 0)  # where the (dead-banded) position rested: a clutch drag begins here
        self.needs_place = tracker.kind == ABSOLUTE  # a tablet's first report places the cursor
        self.axis_set: str | None = None  # the constraint of the drag in progress
        self.drags = 0  # drags begun

    # ------------------------------------------------------------ one report

    def feed(self, t: int, buttons: tuple[int, ...]) -> None:
        """The tracker took a report at ``t`` with ``buttons`` held: filter, clutch, drag."""
        counts = self.tracker.counts()
        filt = self.filter
        if self.needs_place:
            self.needs_place = False
            filt.reset(counts, t)
            self.rest = counts
        held_before = filt.held
        before = filt.raw
        cur = filt.feed(counts, t)
        self._clutch(t, buttons, before, counts, cur, filt.held != held_before)

    def _clutch(self, t: int, buttons: tuple[int, ...], before: Counts, counts: Counts, cur: Cursor,
                moved: bool) -> None:
        held = self.filter.held
        displacement = max(abs(held.x - self.rest.x), abs(held.y - self.rest.y))
        event = self.clutch.update(t, buttons, moved, displacement)
        if event == BEGIN:
            self._begin(buttons, before)
            if self.button_mode:
                cur = self._press(before, counts, t)
            self.ball.drag(cur.x, cur.y)
        elif self.ball.dragging and event is None:
            self.ball.drag(cur.x, cur.y)
        elif event == END:
            self._end(t, before)
        if not self.clutch.dragging and self.button_mode:
            self.rest = held

    def _begin(self, buttons: tuple[int, ...], before: Counts) -> None:
        axis_set = self.arming.armed_set(buttons)
        self.axis_set = axis_set
        self.arming.arm(self.ball, axis_set)
        start = self.frame.to_cursor(before if self.button_mode else self.rest)
        self.ball.begin(start.x, start.y)
        self.drags += 1

    def _press(self, before: Counts, counts: Counts, t: int) -> Cursor:
        """The filter at a button press: it starts where the drag starts, and the
        press report's counts go through the dead band (so jitter at the press
        turns nothing), or, if they left it, are taken exactly."""
        self.filter.reset(before, t)
        cur = self.filter.feed(counts, t)
        if self.filter.held != before:
            cur = self.filter.reset(counts, t)
        return cur

    def _end(self, t: int, before: Counts | None = None) -> None:
        """End the drag: ``before`` given, at a report (button mode: its motion happened
        with the button up, so the drag ends where the counts were before it); None, as
        of a time with no report (a rested clutch drag)."""
        if before is not None and self.button_mode:
            exact = self.frame.to_cursor(before)
            self.ball.drag(exact.x, exact.y)
            self.filter.reset(self.filter.raw, t)
        self.ball.end()
        self.axis_set = None
        if self.recenters:
            self.tracker.recenter()
            self.filter.reset(Counts(0, 0), t, at_report=before is not None)
        self.rest = self.filter.held

    # ------------------------------------------------------------ time and commands

    def due(self, t: int) -> None:
        """What time alone did by ``t``, each step as of when it fell due."""
        end = self.clutch.rest_end()
        if end is not None and end <= t:
            self.settle(end)  # a settle snap due before the drag's end belongs to the drag
            self.clutch.tick(end)
            self._end(end)
        self.settle(t)

    def settle(self, t: int) -> None:
        cur = self.filter.tick(t)
        if cur is not None and self.ball.dragging:
            self.ball.drag(cur.x, cur.y)

    def reset(self, t: int) -> None:
        """Forget any drag; the cursor goes to the center (a command, not a report)."""
        self.clutch.cancel()
        self.axis_set = None
        self.tracker.recenter()
        counts = self.tracker.counts()
        self.filter.reset(counts, t, at_report=False)
        self.rest = counts

    def hover_axis(self, buttons: tuple[int, ...]) -> tuple[float, float, float] | None:
        """The constraint axis a drag starting now would pick (see ``ConstraintArming.hover_axis``)."""
        start = self.frame.to_cursor(self.filter.raw if self.button_mode else self.rest)
        return self.arming.hover_axis(self.ball, buttons, start)

    # ------------------------------------------------------------ runs of reports

    def first_button_event(self, masks: np.ndarray) -> int:
        """Button mode: the index of the first of ``masks`` (the reports' button masks)
        whose buttons begin or end a drag; ``len(masks)`` when none does."""
        return self.clutch.first_button_event(masks)

    def feed_run(self, xs: list[int], ys: list[int], ts: list[int]) -> tuple[list[float], list[float], bool]:
        """Reports the tracker took (sphere-frame counts from the origin, and times) up to
        the first clutch event: the cursors of the rows fed, and whether the last of them
        begins a clutch drag (``begin_run_drag`` then begins it).

        Button mode: the caller stops the run before a row that presses or releases a
        drag button (``first_button_event``).  Clutch mode: the run stops by itself
        before a row at which the drag in progress has rested ``rest_ms`` (``due`` and
        ``feed`` take that row), or after the row whose held position is ``start_counts``
        from the rest point.  The Arcball is not touched: while dragging, each row's
        cursor is the drag's (``Arcball.drag_batch`` or ``drag`` per row).
        """
        if self.button_mode:
            out_x, out_y, _ = self.filter.feed_many(xs, ys, ts)
            if not self.clutch.dragging:
                self.rest = self.filter.held
            return out_x, out_y, False
        clutch = self.clutch
        if clutch.dragging:
            out_x, out_y, t_moved = self.filter.feed_many(xs, ys, ts, still=(clutch.last_motion, clutch.rest_us))
            clutch.moved_at(t_moved)
            return out_x, out_y, False
        out_x, out_y, _ = self.filter.feed_many(xs, ys, ts, away=(self.rest.x, self.rest.y, clutch.start_counts))
        held = self.filter.held
        began = bool(out_x) and max(abs(held.x - self.rest.x), abs(held.y - self.rest.y)) >= clutch.start_counts
        return out_x, out_y, began

    def begin_run_drag(self, t: int, buttons: tuple[int, ...], cur: Cursor) -> None:
        """The last row of a ``feed_run`` (at ``t``, ``buttons`` held, cursor ``cur``) begins
        a clutch drag: what ``feed`` does after the filter on that row."""
        self._clutch(t, buttons, self.filter.raw, self.filter.held, cur, True)
