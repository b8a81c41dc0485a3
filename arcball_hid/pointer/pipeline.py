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
  What time alone does (the clutch's rest ends a drag, the filter's settle
  snap) happens as of the time it falls due, and ``feed`` first does whatever
  fell due before its report: so the orientations do not depend on whether,
  or how often, ``tick`` is called (replay never ticks, the daemon every 20 ms).
* ``feed`` never raises for any report the decoder can produce, and no NaN is
  ever published (the Arcball ignores NaN positions; quaternions stay unit).
* Constraint axis sets: ``view`` (screen x, y, z), ``body`` (the object's own
  axes at the start of the drag), ``world`` (``constraint.world_orientation``
  applied to x, y, z), ``config`` (``constraint.config_axes``).  The set comes
  from a held modifier button at the start of the drag, else from the
  persistent toggle; within the set the nearest axis is picked at the start.
* Losses the transport reports go through ``note_losses`` into ``status()``.

Call order: ``Pipeline(...)``, then ``feed(report)`` for every report in order
of arrival, ``tick(t_us)`` when time passes without reports (so that the end of
a rested drag or a settle snap is published when it falls due, not at the next
report), ``set_orientation``/``reset`` at any time.  ``feed_batch`` is ``feed``
on many reports at once.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from arcball_hid import arcball
from arcball_hid.pointer.clutch import BEGIN, END, Clutch
from arcball_hid.pointer.settings import PointerSettings
from arcball_hid.pointer.coords import Counts, Cursor, SensorFrame
from arcball_hid.pointer.filters import OneEuroFilter, PositionFilter
from arcball_hid.quaternion import IDENTITY
from arcball_hid.reports import AxisInfo, Orientation, PointerReport
from arcball_hid.pointer.tracker import Tracker, tablet_counts_per_radius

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
            # A tablet: the circle inscribed in its active area, round on the surface
            # even when its counts per millimetre differ between x and y.
            cpr_x, cpr_y = tablet_counts_per_radius(self.axes)
            if settings.swap_xy != (SensorFrame(1.0, rotation_deg=settings.rotation_deg).quarter_turns in (1, 3)):
                cpr_x, cpr_y = cpr_y, cpr_x
        else:
            cpr_x = cpr_y = settings.radius_counts()
        self.frame = SensorFrame(cpr_x, settings.swap_xy, settings.invert_x, settings.invert_y,
                                 settings.rotation_deg, y_counts_per_radius=cpr_y)
        self.tracker = Tracker(self.axes, self.frame)
        self.tracker.fill_lost = settings.fill_lost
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
        """Take one report; the new Orientation, or None when nothing changed.

        None means the published state (q, dragging, arc, axis) is bit for bit the
        last one: a report without motion, motion held by the dead band (jitter
        at rest), a report whose time does not advance (duplicated or reordered:
        the 1-euro filter keeps its output), a clutch not yet past
        ``start_counts``, a button that is no drag button, or motion the Arcball
        maps to the same (constrained) sphere point, e.g. radially outside the
        circle without wrap.  Reports stamped before the time of an earlier
        ``tick`` (the daemon ticks at an extrapolated device time, which runs
        ahead of a backlog it reads late) are new samples for the filter, not
        reordered ones (``filters``' module rules), so they do change q.
        Never raises for a report the decoder can produce.
        """
        t = report.t_us
        self._due(t)  # first what time alone did since the last report (tick's work)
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
                cur = self._press(before, counts, t)
            self.arcball.drag(cur.x, cur.y)
        elif self.arcball.dragging and event is None:
            self.arcball.drag(cur.x, cur.y)
        elif event == END:
            self._end(t, before)
        if not self.clutch.dragging and self.clutch.mode == "button":
            self._rest = held

    def _armed_set(self, buttons: tuple[int, ...]) -> str | None:
        """The axis set a drag starting with ``buttons`` held would use (None = free)."""
        for name, button in self.modifiers:
            if button in buttons:
                return name
        return self.settings.constraint.axes if self.persistent else None

    def _arm(self, axis_set: str | None, ball: arcball.Arcball | None = None) -> None:
        """Set ``ball``'s (default: the pipeline's Arcball) constraint to ``axis_set``."""
        ball = self.arcball if ball is None else ball
        if axis_set == "world":
            ball.axes = self.world_axes
        elif axis_set == "config":
            ball.axes = self.settings.constraint.config_axes
        else:
            ball.axes = axis_set  # None, "view" or "body"
        ball.constrain = axis_set is not None

    def hover_axis(self) -> tuple[float, float, float] | None:
        """The constraint axis (view frame) a drag starting now would pick, for the paper's
        highlighting of the nearest arc before the click; None when no constraint is armed.
        During a drag: the drag's axis.  Changes no state (a getter: ``status`` calls it)."""
        ball = self.arcball
        if ball.dragging:
            return ball.axis
        axis_set = self._armed_set(self._buttons)
        if axis_set is None:
            return None
        # A probe armed as the drag would arm the real one (same circle, wrap and orientation).
        probe = arcball.Arcball(ball.center, ball.radius, ball.orientation, wrap=ball.wrap)
        self._arm(axis_set, probe)
        start = self.frame.to_cursor(self._rest if self.clutch.mode == "clutch" else self.filter.raw)
        index = probe.nearest(start.x, start.y)
        axes = probe.current_axes()
        return None if index is None or axes is None else axes[index]

    def constraint_feedback(self) -> tuple[tuple[tuple[float, float, float], ...] | None,
                                           tuple[float, float, float] | None]:
        """(the armed axis set, the axis a drag starting now would take), view frame, for the
        published Orientation's ``axes`` and ``hover``; (None, None) when nothing is armed.
        During a constrained drag: the drag's set and its axis.  Changes no state."""
        ball = self.arcball
        if ball.dragging:
            return (ball.current_axes() if ball.constrain else None), ball.axis
        axis_set = self._armed_set(self._buttons)
        if axis_set is None:
            return None, None
        probe = arcball.Arcball(orientation=ball.orientation)
        self._arm(axis_set, probe)
        return probe.current_axes(), self.hover_axis()

    def _may_arm(self, masks: Any) -> bool:
        """Could a constraint be armed outside a drag during rows with these button ``masks``
        (bit n-1 = button n; None = no buttons)?  The persistent toggle on, or a modifier or
        the toggle button held now or in a row."""
        if self.persistent:
            return True
        toggle = self.settings.constraint.toggle_button
        buttons = [b for _, b in self.modifiers] + ([toggle] if toggle else [])
        if not buttons:
            return False
        if any(b in self._buttons for b in buttons):
            return True
        bits = sum(1 << (b - 1) for b in buttons)
        return masks is not None and bool((np.asarray(masks).astype(np.uint64) & np.uint64(bits)).any())

    def _begin(self, t: int, buttons: tuple[int, ...], before: Counts) -> None:
        axis_set = self._armed_set(buttons)
        self._axis_set = axis_set
        self._arm(axis_set)
        if self.clutch.mode == "clutch":
            start = self.frame.to_cursor(self._rest)  # the motion that began the drag counts
        else:
            # Motion reported with the button down belongs to the drag: it starts
            # exactly where the counts were before this report, not where the
            # filter lags (so a drag back to its start point restores exactly).
            start = self.frame.to_cursor(before)
        self.arcball.begin(start.x, start.y)
        self.counters["drags"] += 1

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
            # Ended by a report (before given) or by a tick, whose time is no report's.
            self.filter.reset(Counts(0, 0), t, at_report=before is not None)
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
        """Time passes without reports: publish what fell due by ``t_us`` (the filter's
        settle snap, the end of a rested drag), or None when nothing changed.

        ``feed`` does the same work first, at each report's time, so ticks decide only
        how soon such a change is published, never what it is.
        """
        self._t = t_us
        self._due(t_us)
        return self._publish(t_us)

    def _due(self, t: int) -> None:
        """What time alone does by ``t``, each step as of the time it fell due (not ``t``):
        so one call at the next report leaves exactly what ticks every few ms would."""
        if self.tracker.dials:
            end = self.encoder_clutch.rest_end()
            if end is not None and end <= t:
                self._due_planar(end)  # what the cursor did before the knobs' rest ended
                self.encoder_clutch.tick(end)
                self._enc_base = self.tracker.dial_totals
                self._enc_q0 = self.arcball.orientation
        self._due_planar(t)

    def _due_planar(self, t: int) -> None:
        if self.tracker.kind is None:
            return
        end = self.clutch.rest_end()
        if end is not None and end <= t:
            self._settle(end)  # a settle snap due before the drag's end belongs to the drag
            self.clutch.tick(end)
            self._end(end)
        self._settle(t)

    def _settle(self, t: int) -> None:
        cur = self.filter.tick(t)
        if cur is not None and self.arcball.dragging:
            self.arcball.drag(cur.x, cur.y)

    def set_orientation(self, q: tuple[float, float, float, float], t_us: int) -> Orientation:
        """Jump to ``q`` (renormalized; raises ArcballError for a zero or non-finite q).
        A drag in progress at ``t_us`` (after what fell due by then) goes on from ``q``."""
        arcball.quat_normalize(q)  # raises before anything changes
        self._due(t_us)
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
        self.filter.reset(counts, t_us, at_report=False)
        self._rest = counts
        return self.set_orientation(IDENTITY, t_us)

    def note_losses(self, n: int) -> None:
        """The transport lost ``n`` more reports (sequence gaps); counted in ``status()``.

        A negative ``n`` gives losses back (a reordered frame arrived late after
        all), so a caller may pass the change of its transport's ``lost`` counter.
        Estimating the motion of lost reports (``fill_lost``) goes by the reports'
        own ``lost_before`` and ``late`` instead (see ``Tracker.feed``): the
        estimate lands on the report right after the gap, and a report that turns
        up late replaces its estimate, where a count per read could do neither.
        """
        if n == 0:
            return
        self.counters["lost"] = max(0, self.counters["lost"] + n)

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
            "hover_axis": None if (axis := self.hover_axis()) is None else list(axis),
            "cursor": [cur.x, cur.y],
            "counts": list(self.tracker.counts()),
            "dials": list(self.tracker.dial_totals),
            "q": list(self._last.q),
            **self.counters,
        }

    # ------------------------------------------------------------ batches (replay, the daemon's backlogs)

    def feed_batch(self, columns: Mapping[str, np.ndarray], t_us: np.ndarray,
                   published: list[Orientation] | None = None) -> np.ndarray:
        """``feed`` on many reports at once: the orientation after each row, shape (N, 4).

        ``columns`` are ``PointerDecoder.decode_batch`` columns: ``valid`` (rows that
        decode to a report; the others change nothing), ``buttons`` (bit n-1 =
        button n) and one int column per axis.  The result and the pipeline's
        state afterwards are exactly (bit for bit) those of feeding the rows one
        by one (the last Orientation carries the time of the batch's last row).

        How: the integer sums and the sensor frame are vectorized (numpy
        cumsums); the dead band, settle rule, 1-euro filter and clutch, each
        step depending on the last, run as one tight loop with the state in
        plain locals (handed to ``_batch_event`` as a tuple, in
        ``_batch_state``'s order, when a drag begins or ends), which only notes
        the cursor of each row; the Arcball then turns each drag session's
        cursors into orientations at once (``Arcball.drag_batch``, bit-identical
        to ``drag``), and the rows between sessions keep the orientation the
        last session ended with.  Encoder boxes, pending loss estimates and
        (with ``published``) rows where a constraint may be armed outside a drag
        go row by row through ``feed``.

        With ``published`` (a list), every Orientation that ``feed`` would have
        returned row by row is appended to it, equal and in the same order: the
        daemon's path for a read of many reports (the backlog after a stall).
        The Arcball then drags row by row (``drag``: each row's arc and axis are
        what a subscriber is sent), and only the filter and clutch loop is
        shared with the batch path: 4.8 instead of 9.7 us a report at 150 a read.
        """
        t_us = np.asarray(t_us, dtype=np.int64)
        n = len(t_us)
        out = np.empty((n, 4))
        if n == 0:
            return out
        valid = np.asarray(columns.get("valid", np.ones(n, dtype=bool)), dtype=bool)
        masks = columns.get("buttons")
        # A constraint armed outside a drag publishes its feedback (axes, hover) from state the
        # batch loop keeps in locals: such rows go row by row too (rare: a modifier held).
        armed = published is not None and self._may_arm(masks)
        if self.tracker.dials or self.tracker.kind is None or self.tracker._pending_lost or armed:
            masks = [0] * n if masks is None else np.asarray(masks).astype(np.uint64).tolist()
            return self._feed_rows(columns, t_us, valid, masks, out, published)
        rows = np.flatnonzero(valid)
        m = len(rows)
        fx, fy = self.tracker.fields
        totals0 = (self.tracker.x.total, self.tracker.y.total)  # before the first row
        tx = self.tracker.x.add_batch(np.asarray(columns[fx])[rows])
        ty = self.tracker.y.add_batch(np.asarray(columns[fy])[rows])
        cxs, cys = self.frame.orient_batch(tx, ty)
        cxs, cys = cxs.tolist(), cys.tolist()
        times = t_us[rows].tolist()
        masks = [0] * m if masks is None else np.asarray(masks)[rows].astype(np.uint64).tolist()
        self.counters["reports"] += m

        filt, clutch, frame, euro = self.filter, self.clutch, self.frame, self.filter.euro
        toggle = self.settings.constraint.toggle_button
        toggle_bit = 1 << (toggle - 1) if toggle else 0
        button_mode = clutch.mode == "button"
        drag_bits = sum(1 << (b - 1) for b in clutch.buttons if b > 0)
        rest_us, start_counts = clutch.rest_us, clutch.start_counts
        band_w, follow, settle, enabled = filt.band.band, filt.band.follow_us, filt.settle_us, self.settings.filter.enabled
        still_at_change = settle <= 0  # "t - t_raw >= settle" on a row whose counts changed (t_raw = t)
        two_pi = 2.0 * math.pi
        mincut = beta = two_pi_dcut = 0.0
        if enabled:
            mincut, beta = euro.min_cutoff_hz, euro.beta
            two_pi_dcut = two_pi * euro.d_cutoff_hz  # (two_pi * dcut) * dt: the scalar filter's order
        scale, y_scale = float(frame.counts_per_radius), float(frame.y_counts_per_radius)
        rotate = frame.quarter_turns is None
        ca = sa = 0.0
        if rotate:
            angle = math.radians(frame.rotation_deg)
            ca, sa = math.cos(angle), math.sin(angle)
        hypot = math.hypot
        last_step = 0  # the 1-euro's last time step (us); dt (s) and its speed alpha ad go with it
        dt = ad = 0.0
        tuples: dict[int, tuple[int, ...]] = {}
        place = self._needs_place
        buttons = self._buttons
        prev_mask = sum(1 << (b - 1) for b in buttons)
        q_rows = out[rows] if m < n else out  # the valid rows' orientations, filled run by run
        per_row = published is not None
        if per_row:
            # Row by row: each row's orientation (into q_list) and what feed would publish.
            ball, publish = self.arcball, self._publish
            q_list: list[arcball.Quat] = [ball.orientation] * m

            def emit(k: int, t: int) -> None:
                q_list[k] = ball.orientation
                o = publish(t)
                if o is not None:
                    published.append(o)
        cur_x = [0.0] * m  # the cursor of each row of a drag session
        cur_y = [0.0] * m
        run = 0  # first row of the run in progress: a drag session, or rows between sessions

        (rx, ry, bx, by, bsx, bsy, btx, bty, hx, hy, gx, gy, ocx, ocy, t_raw, t_held, snapped,
         et, ex, ey, edx, edy, dragging, t_motion, rest_x, rest_y, t_rep, ox, oy) = self._batch_state()
        k = -1
        for t, mask, cx, cy in zip(times, masks, cxs, cys):
            k += 1
            # ---- Pipeline._due, inlined: what fell due before this report, as of when it did
            if dragging and not button_mode and t - t_motion >= rest_us:
                # A rested clutch drag: the rows before close its run; the scalar _due ends it.
                if k > run and not per_row:
                    q_rows[run:k] = self._drags(cur_x[run:k], cur_y[run:k])
                run = k
                (rx, ry, bx, by, bsx, bsy, btx, bty, hx, hy, gx, gy, ocx, ocy, t_raw, t_held, snapped,
                 et, ex, ey, edx, edy, dragging, t_motion, rest_x, rest_y, t_rep, ox, oy) = self._batch_event(
                    "due", t, buttons, Counts(rx, ry), Counts(rx, ry),
                    (int(tx[k - 1]), int(ty[k - 1])) if k else totals0,
                    (rx, ry, bx, by, bsx, bsy, btx, bty, hx, hy, gx, gy, ocx, ocy, t_raw, t_held, snapped,
                     et, ex, ey, edx, edy, dragging, t_motion, rest_x, rest_y, t_rep))
            elif not snapped:
                # PositionFilter.tick, inlined (a drag's Arcball sees this row's cursor anyway)
                if t - t_raw >= settle:
                    if hx != rx or hy != ry:
                        bx, by, bsx, bsy, btx, bty = rx, ry, 0, 0, 0, 0  # band.reset(rx, ry)
                        hx, hy = rx, ry
                        t_held = t_raw + settle
                        gx = hx / scale
                        gy = hy / y_scale
                        if rotate:
                            gx, gy = ca * gx - sa * gy, sa * gx + ca * gy
                    if enabled:
                        et, ex, ey, edx, edy = t_rep, gx, gy, 0.0, 0.0
                    ocx, ocy = gx, gy
                    snapped = True
                elif t - t_held >= settle:
                    if enabled:
                        et, ex, ey, edx, edy = t_rep, gx, gy, 0.0, 0.0
                    ocx, ocy = gx, gy
                    snapped = hx == rx and hy == ry
            if mask != prev_mask:
                buttons = tuples.get(mask)
                if buttons is None:
                    buttons = tuples[mask] = tuple(b + 1 for b in range(mask.bit_length()) if mask >> b & 1)
                if toggle_bit and mask & toggle_bit and not prev_mask & toggle_bit:
                    self.persistent = not self.persistent
                    self.counters["toggles"] += 1
                prev_mask = mask
            cx -= ox
            cy -= oy
            if place and self._needs_place:
                (rx, ry, bx, by, bsx, bsy, btx, bty, hx, hy, gx, gy, ocx, ocy, t_raw, t_held, snapped,
                 et, ex, ey, edx, edy, dragging, t_motion, rest_x, rest_y, t_rep, ox, oy) = self._batch_event(
                    "place", t, buttons, Counts(cx, cy), Counts(cx, cy), (0, 0),
                    (rx, ry, bx, by, bsx, bsy, btx, bty, hx, hy, gx, gy, ocx, ocy, t_raw, t_held, snapped,
                     et, ex, ey, edx, edy, dragging, t_motion, rest_x, rest_y, t_rep))
            # ---- PositionFilter.feed, inlined (same operations in the same order)
            before_x, before_y = rx, ry
            moved = False  # the held (dead-banded) position changed: what the clutch calls motion
            if cx != rx or cy != ry:
                rx, ry = cx, cy
                t_raw = t
                still = still_at_change
            else:
                still = t - t_raw >= settle
            if t > t_rep:
                t_rep = t
            d = rx - bx
            if d:
                if d > 0:
                    if (bsx == 1 and t - btx < follow) or d > band_w:
                        bx, bsx, btx = rx, 1, t
                elif (bsx == -1 and t - btx < follow) or -d > band_w:
                    bx, bsx, btx = rx, -1, t
            d = ry - by
            if d:
                if d > 0:
                    if (bsy == 1 and t - bty < follow) or d > band_w:
                        by, bsy, bty = ry, 1, t
                elif (bsy == -1 and t - bty < follow) or -d > band_w:
                    by, bsy, bty = ry, -1, t
            if still and (bx != rx or by != ry):
                bx, by, bsx, bsy, btx, bty = rx, ry, 0, 0, 0, 0  # band.reset(rx, ry)
            if bx != hx or by != hy:
                hx, hy = bx, by
                t_held = t
                moved = True
                gx = hx / scale  # frame.to_cursor(held): int / float converts the int exactly as float() does
                gy = hy / y_scale
                if rotate:
                    gx, gy = ca * gx - sa * gy, sa * gx + ca * gy
            if not enabled or (still and hx == rx and hy == ry) or t - t_held >= settle:
                if enabled and (not snapped or ocx != gx or ocy != gy):
                    et, ex, ey, edx, edy = t, gx, gy, 0.0, 0.0
                ocx, ocy = gx, gy
                snapped = hx == rx and hy == ry
            else:
                # OneEuroFilter.filter, inlined
                snapped = False
                step = t - et
                if step > 0:
                    if step != last_step:  # steady report rates repeat the same few steps
                        last_step = step
                        dt = step * 1e-6
                        ad = 1.0 / (1.0 + 1.0 / (two_pi_dcut * dt))
                    et = t
                    edx += ad * ((gx - ex) / dt - edx)
                    edy += ad * ((gy - ey) / dt - edy)
                    a = 1.0 / (1.0 + 1.0 / (two_pi * (mincut + beta * hypot(edx, edy)) * dt))
                    ex += a * (gx - ex)
                    ey += a * (gy - ey)
                ocx, ocy = ex, ey
            # ---- Clutch.update, inlined
            if button_mode:
                if mask & drag_bits:
                    event = None if dragging else BEGIN
                elif dragging:
                    event = END
                else:
                    rest_x, rest_y = hx, hy
                    if per_row:
                        emit(k, t)
                    continue
            elif dragging:
                event = None  # a rested drag ended above, before this row
                if moved:
                    t_motion = t
            elif max(abs(hx - rest_x), abs(hy - rest_y)) >= start_counts:
                event = BEGIN
                t_motion = t
            else:
                if per_row:
                    emit(k, t)
                continue
            if event is not None:
                # The rows before this one close their run; this row begins the next.
                if k > run and not per_row:
                    q_rows[run:k] = (self._drags(cur_x[run:k], cur_y[run:k]) if dragging
                                     else self.arcball.orientation)
                run = k
                dragging = event == BEGIN
                (rx, ry, bx, by, bsx, bsy, btx, bty, hx, hy, gx, gy, ocx, ocy, t_raw, t_held, snapped,
                 et, ex, ey, edx, edy, dragging, t_motion, rest_x, rest_y, t_rep, ox, oy) = self._batch_event(
                    event, t, buttons, Counts(before_x, before_y), Counts(cx, cy), (int(tx[k]), int(ty[k])),
                    (rx, ry, bx, by, bsx, bsy, btx, bty, hx, hy, gx, gy, ocx, ocy, t_raw, t_held, snapped,
                     et, ex, ey, edx, edy, dragging, t_motion, rest_x, rest_y, t_rep))
                if not dragging:
                    if per_row:
                        emit(k, t)
                    continue
            if per_row:
                ball.drag(ocx, ocy)
                emit(k, t)
                continue
            cur_x[k] = ocx
            cur_y[k] = ocy
        if per_row:
            if m:
                q_rows[:] = q_list
        elif m > run:
            q_rows[run:m] = self._drags(cur_x[run:m], cur_y[run:m]) if dragging else self.arcball.orientation
        self._set_batch_state((rx, ry, bx, by, bsx, bsy, btx, bty, hx, hy, gx, gy, ocx, ocy, t_raw, t_held, snapped,
                               et, ex, ey, edx, edy, dragging, t_motion, rest_x, rest_y, t_rep))
        self._buttons = buttons
        if m < n:
            out[rows] = q_rows
            # Rows that decoded to nothing keep the orientation of the row before.
            idx = np.where(valid, np.arange(n), -1)
            np.maximum.accumulate(idx, out=idx)
            carry = ~valid & (idx >= 0)
            out[carry] = out[idx[carry]]
            out[idx < 0] = self._last.q
        if m and not per_row:
            self._publish(times[-1])
        return out

    def _drags(self, xs: list[float], ys: list[float]) -> np.ndarray:
        """The orientations of a drag session's cursors (Arcball.drag_batch, bit-identical to drag)."""
        return self.arcball.drag_batch(np.array([xs, ys]).T)

    # feed_batch's loop state, as a tuple (this order) at the events that call the scalar methods:
    # raw x, y; dead band x, y, sx, sy, tx, ty; held x, y; held's cursor x, y; filter output x, y;
    # filter _t_raw, _t_held, _snapped; 1-euro _t, _x, _y, _dx, _dy; clutch dragging, _t_motion;
    # _rest x, y; filter _t_report; and (loaded only) the tracker origin in the sphere frame.

    def _batch_state(self) -> tuple:
        """The pipeline's filter, clutch and rest state as feed_batch's loop tuple."""
        filt, band, euro, clutch = self.filter, self.filter.band, self.filter.euro, self.clutch
        euro_state = ((euro._t, euro._x, euro._y, euro._dx, euro._dy) if isinstance(euro, OneEuroFilter)
                      else (0, 0.0, 0.0, 0.0, 0.0))
        origin = self.frame.orient(Counts(self.tracker.origin_x, self.tracker.origin_y))
        return (*filt.raw, band.x, band.y, band.sx, band.sy, band.tx, band.ty, *filt.held,
                *self.frame.to_cursor(filt.held), *filt.out, filt._t_raw, filt._t_held, filt._snapped,
                *euro_state, clutch.dragging, clutch._t_motion, *self._rest, filt._t_report, *origin)

    def _set_batch_state(self, state: tuple) -> None:
        """Write feed_batch's loop tuple (without the origin) back into the pipeline's parts."""
        (rx, ry, bx, by, bsx, bsy, btx, bty, hx, hy, _gx, _gy, ocx, ocy, t_raw, t_held, snapped,
         et, ex, ey, edx, edy, dragging, t_motion, rest_x, rest_y, t_rep) = state
        filt, band, euro, clutch = self.filter, self.filter.band, self.filter.euro, self.clutch
        filt.raw = Counts(rx, ry)
        band.x, band.y, band.sx, band.sy, band.tx, band.ty = bx, by, bsx, bsy, btx, bty
        filt.held = Counts(hx, hy)
        filt.out = Cursor(ocx, ocy)
        filt._t_raw, filt._t_held, filt._snapped = t_raw, t_held, snapped
        if isinstance(euro, OneEuroFilter):
            euro._t, euro._x, euro._y, euro._dx, euro._dy = et, ex, ey, edx, edy
        clutch.dragging, clutch._t_motion = dragging, t_motion
        self._rest = Counts(rest_x, rest_y)
        filt._t_report = t_rep

    def _batch_event(self, event: str, t: int, buttons: tuple[int, ...], before: Counts, counts: Counts,
                     totals: tuple[int, int], state: tuple) -> tuple:
        """A tablet's first report ("place"), a drag's BEGIN or END, or the end of a rested
        clutch drag that fell due before the row ("due"), at row time ``t`` of feed_batch:
        the loop state goes into the parts, the scalar methods do what ``feed`` does, and the
        new loop state comes back.  ``totals``: the tracker's totals at which a return to
        the center puts the origin (this row's, or the row before's for "due")."""
        self._set_batch_state(state)
        if event == "place":
            self._needs_place = False
            self.filter.reset(counts, t)
            self._rest = counts
        elif event == "due":
            self._due(t)
            if self.settings.drag.return_to_center and self.tracker.kind != "absolute":
                # recenter() took the batch's final totals: the center is the last row's.
                self.tracker.origin_x, self.tracker.origin_y = totals
        elif event == BEGIN:
            self._begin(t, buttons, before)
            if self.clutch.mode == "button":
                self._press(before, counts, t)
        else:
            self._end(t, before)
            if self.settings.drag.return_to_center and self.tracker.kind != "absolute":
                # recenter() took the batch's final totals: the center is this row's.
                self.tracker.origin_x, self.tracker.origin_y = totals
        return self._batch_state()

    def _feed_rows(self, columns: Mapping[str, np.ndarray], t_us: np.ndarray, valid: np.ndarray,
                   masks: list[int], out: np.ndarray, published: list[Orientation] | None = None) -> np.ndarray:
        """``feed_batch`` by way of ``feed`` (encoders, detents, pending loss estimates)."""
        names = [name for name in ("dx", "dy", "x", "y") if name in columns and name in self.axes]
        dials = [f"dial{i}" for i in range(len(self.tracker.dials))]
        cols = {name: np.asarray(columns[name]).tolist() for name in names + dials}
        times = t_us.tolist()
        for i in range(len(times)):
            if valid[i]:
                mask = masks[i]
                buttons = tuple(b + 1 for b in range(mask.bit_length()) if mask >> b & 1)
                kw = {name: cols[name][i] for name in names}
                if dials:
                    kw["dials"] = tuple(cols[name][i] for name in dials)
                o = self.feed(PointerReport(t_us=times[i], buttons=buttons, **kw))
                if o is not None and published is not None:
                    published.append(o)
            out[i] = self._last.q
        return out

    # ------------------------------------------------------------ publishing

    def _publish(self, t: int, force: bool = False) -> Orientation | None:
        ball = self.arcball
        q = ball.orientation
        dragging = ball.dragging or self.encoder_clutch.dragging
        arc = ball.arc
        axis = ball.axis
        axes, hover = self.constraint_feedback()
        last = self._last
        if (not force and q == last.q and dragging == last.dragging and arc == last.arc and axis == last.axis
                and axes == last.axes and hover == last.hover):
            return None
        self._last = Orientation(t_us=t, device=self.name, q=q, dragging=dragging, arc=arc, axis=axis,
                                 axes=axes, hover=hover)
        self.counters["published"] += 1
        return self._last
