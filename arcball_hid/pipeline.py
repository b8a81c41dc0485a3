"""The pointer stage of one device: decoded reports -> Orientation.

The flow, libinput's "accumulate per event, flush per frame"::

    PointerReport -> Tracker (exact integer counts; counters unwrapped)
                  -> PositionFilter (dead band on counts, radii, 1-euro, settle)
                  -> Clutch (drag sessions: button held, or motion after rest)
                  -> Arcball (wrap-around, constraints, detents)  -> Orientation

Encoders (``dial0``...) bypass the cursor: each turns the orientation about its
own configured axis, by an angle proportional to its exact integer count since
the session began (so turning a knob back restores the orientation exactly).

Rules:

* Time is the report's ``t_us`` (or ``tick(t_us)``'s); nothing here reads a clock.
* ``feed`` never raises for any report the decoder can produce, and no NaN is
  ever published (the Arcball ignores NaN positions; quaternions stay unit).
* Constraint axis sets: ``view`` (screen x, y, z), ``body`` (the object's own
  axes at the start of the drag), ``world`` (``constraint.world_orientation``
  applied to x, y, z), ``config`` (``constraint.config_axes``).  The set comes
  from a held modifier button at the start of the drag, else from the
  persistent toggle; within the set the nearest axis is picked at the start.
* Losses the transport reports go through ``note_losses`` into ``status()``.

Call order: ``Pipeline(...)``, then ``feed(report)`` for every report in order
of arrival, ``tick(t_us)`` when time passes without reports (the rest timeout
of the clutch and the filter's settle rule need it), ``set_orientation``/
``reset`` at any time.  ``feed_batch`` is ``feed`` on many reports at once.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from arcball_hid import arcball
from arcball_hid.clutch import BEGIN, END, Clutch
from arcball_hid.config import PointerSettings
from arcball_hid.coords import Counts, Cursor, SensorFrame
from arcball_hid.filters import PositionFilter
from arcball_hid.reports import AxisInfo, Orientation, PointerReport
from arcball_hid.tracker import Tracker, tablet_counts_per_radius

IDENTITY = (1.0, 0.0, 0.0, 0.0)
MODIFIER_SETS = ("view", "body", "world", "config")


def device_kind(tracker: Tracker) -> str:
    """What the axes say the device is: mouse-like, counter, tablet, encoders or none."""
    if tracker.kind == "relative":
        return "relative"
    if tracker.kind == "counter":
        return "counter"
    if tracker.kind == "absolute":
        return "tablet"
    return "encoders" if tracker.dials else "none"


class Pipeline:
    """One device's pointer stage.  See the module docstring for the call order."""

    def __init__(self, name: str, axes: Mapping[str, AxisInfo], settings: PointerSettings,
                 orientation: tuple[float, float, float, float] = IDENTITY) -> None:
        self.name = name
        self.settings = settings
        self.axes = dict(axes)
        probe = Tracker(self.axes, SensorFrame(1.0))
        if probe.kind == "absolute" and settings.counts_per_radius == 0:
            cpr = tablet_counts_per_radius(self.axes)
        else:
            cpr = settings.radius_counts()
        self.frame = SensorFrame(cpr, settings.swap_xy, settings.invert_x, settings.invert_y,
                                 settings.rotation_deg)
        self.tracker = Tracker(self.axes, self.frame)
        self.kind = device_kind(self.tracker)
        self.filter = PositionFilter(settings.filter, self.frame)
        self.clutch = Clutch(settings.drag)
        # Encoders have no drag button: a turn after rest begins a session, rest ends it.
        self.encoder_clutch = Clutch(dataclasses.replace(settings.drag, start_counts=1), mode="clutch")
        c = settings.constraint
        self.arcball = arcball.Arcball(orientation=orientation, wrap=settings.wrap,
                                       detent=math.radians(c.detent_deg) or None)
        self.world_axes = tuple(arcball.quat_rotate(c.world_orientation, e) for e in arcball.VIEW_AXES)
        self.modifiers = tuple((s, getattr(c, f"{s}_button")) for s in MODIFIER_SETS
                               if getattr(c, f"{s}_button"))
        self.persistent = c.persistent
        self.encoders = settings.encoder[:len(self.tracker.dials)]
        self._buttons: tuple[int, ...] = ()
        self._rest = Counts(0, 0)  # where the (dead-banded) position rested: a clutch drag begins here
        self._enc_base: tuple[int, ...] = self.tracker.dial_totals
        self._enc_q0 = self.arcball.orientation
        self._axis_set: str | None = None
        self._t = 0
        self.counters = {"reports": 0, "lost": 0, "filled": 0, "drags": 0, "encoder_turns": 0,
                         "toggles": 0, "published": 0}
        self._last = Orientation(t_us=0, device=name, q=self.arcball.orientation)
        if self.tracker.kind == "absolute":
            # A tablet's first report places the cursor; nothing to recenter.
            self._needs_place = True
        else:
            self._needs_place = False

    # ------------------------------------------------------------ reports

    @property
    def orientation(self) -> Orientation:
        """The last published orientation (or the starting one)."""
        return self._last

    def feed(self, report: PointerReport) -> Orientation | None:
        """Take one report; the new Orientation, or None when nothing changed."""
        t = report.t_us
        self._t = t
        self.counters["reports"] += 1
        buttons = report.buttons
        pressed = [b for b in buttons if b not in self._buttons]
        self._buttons = buttons
        toggle = self.settings.constraint.toggle_button
        if toggle and toggle in pressed:
            self.persistent = not self.persistent
            self.counters["toggles"] += 1
        moved, dial_moved = self.tracker.feed(report)
        self.counters["filled"] = self.tracker.filled
        if self.tracker.kind is not None:
            self._planar(t, buttons)
        if self.tracker.dials:
            self._encoders(t, dial_moved)
        return self._publish(t)

    def _planar(self, t: int, buttons: tuple[int, ...]) -> None:
        counts = self.tracker.counts()
        if self._needs_place:
            self._needs_place = False
            self.filter.reset(counts, t)
            self._rest = counts
        held_before = self.filter.held
        before = self.filter.raw
        cur = self.filter.feed(counts, t)
        held = self.filter.held
        moved = held != held_before
        displacement = max(abs(held.x - self._rest.x), abs(held.y - self._rest.y))
        event = self.clutch.update(t, buttons, moved, displacement)
        if event == BEGIN:
            self._begin(t, buttons, before)
            if self.clutch.mode == "button":
                cur = self.filter.reset(counts, t)
            self.arcball.drag(cur.x, cur.y)
        elif self.arcball.dragging and event is None:
            self.arcball.drag(cur.x, cur.y)
        elif event == END:
            self._end(t, before)
        if not self.clutch.dragging and self.clutch.mode == "button":
            self._rest = held

    def _begin(self, t: int, buttons: tuple[int, ...], before: Counts) -> None:
        axis_set = None
        for name, button in self.modifiers:
            if button in buttons:
                axis_set = name
                break
        if axis_set is None and self.persistent:
            axis_set = self.settings.constraint.axes
        self._axis_set = axis_set
        if axis_set == "world":
            self.arcball.axes = self.world_axes
        elif axis_set == "config":
            self.arcball.axes = self.settings.constraint.config_axes
        else:
            self.arcball.axes = axis_set  # None, "view" or "body"
        self.arcball.constrain = axis_set is not None
        if self.clutch.mode == "clutch":
            start = self.frame.to_cursor(self._rest)  # the motion that began the drag counts
        else:
            # Motion reported with the button down belongs to the drag: it starts
            # exactly where the counts were before this report, not where the
            # filter lags (so a drag back to its start point restores exactly).
            start = self.frame.to_cursor(before)
        self.arcball.begin(start.x, start.y)
        self.counters["drags"] += 1

    def _end(self, t: int, before: Counts | None = None) -> None:
        if before is not None and self.clutch.mode == "button":
            # The release ends the drag exactly where the counts were before this
            # report (its motion happened with the button up), not where the filter lags.
            exact = self.frame.to_cursor(before)
            self.arcball.drag(exact.x, exact.y)
            self.filter.reset(self.filter.raw, t)
        self.arcball.end()
        self._axis_set = None
        if self.settings.drag.return_to_center and self.tracker.kind != "absolute":
            self.tracker.recenter()
            self.filter.reset(Counts(0, 0), t)
        self._rest = self.filter.held

    def _encoders(self, t: int, dial_moved: bool) -> None:
        totals = self.tracker.dial_totals
        displacement = max((abs(a - b) for a, b in zip(totals, self._enc_base)), default=0)
        event = self.encoder_clutch.update(t, (), dial_moved, displacement)
        if event == BEGIN:
            self._enc_q0 = self.arcball.orientation
            self.counters["encoder_turns"] += 1
        if self.encoder_clutch.dragging and dial_moved:
            self.arcball.set_orientation(self._encoder_orientation(totals))
        elif event == END:
            self._enc_base = totals
            self._enc_q0 = self.arcball.orientation

    def _encoder_orientation(self, totals: tuple[int, ...]) -> tuple[float, float, float, float]:
        q0 = self._enc_q0
        q = q0
        detent = math.radians(self.settings.constraint.detent_deg)
        for enc, total, base in zip(self.encoders, totals, self._enc_base):
            steps = total - base
            if not steps:
                continue
            angle = math.radians(enc.degrees_per_turn) * steps / enc.counts_per_turn
            if enc.invert:
                angle = -angle
            if detent:
                angle = round(angle / detent) * detent
            axis = enc.axis if enc.frame == "view" else arcball.quat_rotate(q0, enc.axis)
            q = arcball.quat_mul(arcball.quat_from_axis_angle(axis, angle), q)
        return arcball.quat_normalize(q)

    # ------------------------------------------------------------ time and commands

    def tick(self, t_us: int) -> Orientation | None:
        """Time passes without reports: settle the filter, end rested drags."""
        self._t = t_us
        if self.tracker.kind is not None:
            cur = self.filter.tick(t_us)
            if cur is not None and self.arcball.dragging:
                self.arcball.drag(cur.x, cur.y)
            if self.clutch.tick(t_us) == END:
                self._end(t_us)
        if self.tracker.dials and self.encoder_clutch.tick(t_us) == END:
            self._enc_base = self.tracker.dial_totals
            self._enc_q0 = self.arcball.orientation
        return self._publish(t_us)

    def set_orientation(self, q: tuple[float, float, float, float], t_us: int) -> Orientation:
        """Jump to ``q`` (renormalized; raises ArcballError for a zero or non-finite q).
        A drag in progress goes on from ``q``."""
        self.arcball.set_orientation(q)
        self._enc_base = self.tracker.dial_totals
        self._enc_q0 = self.arcball.orientation
        self._t = t_us
        return self._publish(t_us, force=True)

    def reset(self, t_us: int) -> Orientation:
        """Back to the identity: ends any drag and puts the cursor at the center."""
        if self.arcball.dragging:
            self.arcball.end()
        self.clutch.cancel()
        self.encoder_clutch.cancel()
        self.tracker.recenter()
        counts = self.tracker.counts()
        self.filter.reset(counts, t_us)
        self._rest = counts
        return self.set_orientation(IDENTITY, t_us)

    def note_losses(self, n: int) -> None:
        """The transport lost ``n`` reports (sequence gaps); counted in ``status()``.
        With ``fill_lost`` a relative device estimates their motion from the next report."""
        if n <= 0:
            return
        self.counters["lost"] += n
        if self.settings.fill_lost:
            self.tracker.expect_lost(n)

    def status(self) -> dict[str, Any]:
        """A JSON-able summary for the daemon's ``status`` command."""
        cur = self.filter.out
        return {
            "device": self.name,
            "kind": self.kind,
            "counts_per_radius": self.frame.counts_per_radius,
            "dragging": self.arcball.dragging,
            "constraint": self._axis_set,
            "persistent_constraint": self.persistent,
            "cursor": [cur.x, cur.y],
            "counts": list(self.tracker.counts()),
            "dials": list(self.tracker.dial_totals),
            "q": list(self._last.q),
            **self.counters,
        }

    # ------------------------------------------------------------ publishing

    def _publish(self, t: int, force: bool = False) -> Orientation | None:
        ball = self.arcball
        q = ball.orientation
        dragging = ball.dragging or self.encoder_clutch.dragging
        arc = ball.arc
        axis = ball.axis
        last = self._last
        if not force and q == last.q and dragging == last.dragging and arc == last.arc and axis == last.axis:
            return None
        self._last = Orientation(t_us=t, device=self.name, q=q, dragging=dragging, arc=arc, axis=axis)
        self.counters["published"] += 1
        return self._last
