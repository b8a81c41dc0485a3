"""The pointer stage of one device: decoded reports -> Orientation.

The flow, libinput's "accumulate per event, flush per frame"::

    PointerReport -> Tracker (exact integer counts; counters unwrapped)
                  -> PlanarCursor: PositionFilter (dead band, radii, 1-euro, settle)
                                   -> Clutch (drag sessions) -> Arcball  -> Orientation
                  -> EncoderTurns (dials: each turns about its own axis)

``ConstraintArming`` says which axis set a drag that starts now is constrained
to.  This module only runs the parts in order and publishes what changed.

Rules:

* Time is the report's ``t_us`` (or ``tick(t_us)``'s); nothing here reads a clock.
  What time alone does (the clutch's rest ends a drag, the filter's settle
  snap) happens as of the time it falls due, and ``feed`` first does whatever
  fell due before its report: so the orientations do not depend on whether,
  or how often, ``tick`` is called (replay never ticks, the daemon every 20 ms).
* ``feed`` never raises for any report the decoder can produce, and no NaN is
  ever published (the Arcball ignores NaN positions; quaternions stay unit).
* Losses are counted per report, from the transport's own marks on it
  (``lost_before``: reports missing just before it; ``late``: a report counted
  lost that arrived after all), in ``status()["lost"]``.

Call order: ``Pipeline(...)``, then ``feed(report)`` for every report in order
of arrival (or ``feed_read(raws, decoder)`` for what one read of the device
gave, or ``feed_batch(columns, t_us)`` for decoded columns), ``tick(t_us)``
when time passes without reports (so that the end of a rested drag or a settle
snap is published when it falls due, not at the next report),
``set_orientation``/``reset`` at any time.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from arcball_hid import arcball
from arcball_hid.pointer.constraints import ConstraintArming
from arcball_hid.pointer.coords import Cursor
from arcball_hid.pointer.cursor import PlanarCursor, sensor_frame
from arcball_hid.pointer.encoders import EncoderTurns
from arcball_hid.pointer.settings import PointerSettings
from arcball_hid.pointer.tracker import Tracker, device_kind
from arcball_hid.quaternion import IDENTITY
from arcball_hid.reports import AxisInfo, Orientation, PointerReport, RawReport, make_orientation

# A read of at least this many reports (a backlog after a stall) goes through
# decode_batch + feed_batch: their numpy set-up costs about as much as ~20 reports
# fed one by one, so smaller reads are cheaper row by row.
BATCH_READ_MIN = 32
# Clutch mode: the first and the largest window of rows a run is offered.
RUN_WINDOW = 2048
RUN_WINDOW_MAX = 1 << 16


class ReportDecoder(Protocol):
    """What ``feed_read`` needs of a decoder (``hidspec.decode.PointerDecoder``)."""

    def decode(self, raw: RawReport) -> PointerReport | None: ...

    def decode_batch(self, data: list[bytes]) -> dict[str, np.ndarray]: ...


class Pipeline:
    """One device's pointer stage.  See the module docstring for the call order."""

    def __init__(self, name: str, axes: Mapping[str, AxisInfo], settings: PointerSettings,
                 orientation: tuple[float, float, float, float] = IDENTITY) -> None:
        self.name = name
        self.settings = settings
        self.axes = dict(axes)
        self.kind = device_kind(self.axes)
        self.frame = sensor_frame(self.axes, settings)
        self.tracker = Tracker(self.axes, self.frame)
        self.tracker.fill_lost = settings.fill_lost
        self.arcball = arcball.Arcball(orientation=orientation, wrap=settings.wrap,
                                       detent=math.radians(settings.constraint.detent_deg) or None)
        self.arming = ConstraintArming(settings.constraint)
        self.cursor = (PlanarCursor(settings, self.tracker, self.arcball, self.arming)
                       if self.tracker.kind is not None else None)
        self.encoders = (EncoderTurns(settings, self.tracker.dial_totals, self.arcball.orientation)
                         if self.tracker.dials else None)
        self._buttons: tuple[int, ...] = ()
        self._reports = 0
        self._lost = 0
        self._published = 0
        self._last = Orientation(t_us=0, device=name, q=self.arcball.orientation)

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
        self._take(report)
        return self._publish(report.t_us)

    def _take(self, report: PointerReport) -> None:
        """``feed`` without publishing."""
        t = report.t_us
        self._due(t)  # first what time alone did since the last report (tick's work)
        self._reports += 1
        self._count_loss(report.lost_before, report.late)
        buttons = report.buttons
        self.arming.press([b for b in buttons if b not in self._buttons])
        self._buttons = buttons
        _, dial_moved = self.tracker.feed(report)
        if self.cursor is not None:
            self.cursor.feed(t, buttons)
        if self.encoders is not None:
            self.encoders.feed(t, self.tracker.dial_totals, dial_moved, self.arcball)

    def _count_loss(self, lost_before: int, late: bool) -> None:
        # A late report gives back the loss counted for it when its gap was seen.
        if lost_before or late:
            self._lost = max(0, self._lost + lost_before - (1 if late else 0))

    def feed_read(self, raws: Sequence[RawReport], decoder: ReportDecoder,
                  on_report: Callable[[PointerReport, list[Orientation]], None] | None = None,
                  on_batch: Callable[[Mapping[str, np.ndarray], np.ndarray, list[Orientation]], None] | None = None,
                  ) -> list[Orientation]:
        """What one read of the device gave, in order: every Orientation ``feed`` would
        return for each report the decoder makes of ``raws``, in order.

        A read of ``BATCH_READ_MIN`` reports or more without losses goes through
        ``decoder.decode_batch`` and ``feed_batch`` (the same orientations, bit for
        bit, at a fraction of the cost); the others report by report.  For whoever
        needs the decoded reports too (the runner's buttons and wheels for the
        outputs): ``on_report(report, out)`` sees each report before it is fed and
        ``on_batch(columns, t_us, out)`` a batch after it; ``out`` is the list being
        filled, which they may publish and empty.
        """
        out: list[Orientation] = []
        if len(raws) >= BATCH_READ_MIN and not any(raw.lost_before or raw.late for raw in raws):
            columns = decoder.decode_batch([raw.data for raw in raws])
            t_us = np.fromiter((raw.t_us for raw in raws), np.int64, len(raws))
            self.feed_batch(columns, t_us, published=out)
            if on_batch is not None:
                on_batch(columns, t_us, out)
            return out
        for raw in raws:
            report = decoder.decode(raw)
            if report is None:
                self._count_loss(raw.lost_before, raw.late)  # the gap happened all the same
                continue
            if on_report is not None:
                on_report(report, out)
            o = self.feed(report)
            if o is not None:
                out.append(o)
        return out

    # ------------------------------------------------------------ time and commands

    def tick(self, t_us: int) -> Orientation | None:
        """Time passes without reports: publish what fell due by ``t_us`` (the filter's
        settle snap, the end of a rested drag), or None when nothing changed.

        ``feed`` does the same work first, at each report's time, so ticks decide only
        how soon such a change is published, never what it is.
        """
        self._due(t_us)
        return self._publish(t_us)

    def _due(self, t: int) -> None:
        """What time alone does by ``t``, each step as of the time it fell due (not ``t``):
        so one call at the next report leaves exactly what ticks every few ms would."""
        enc = self.encoders
        if enc is not None:
            end = enc.rest_end()
            if end is not None and end <= t:
                if self.cursor is not None:
                    self.cursor.due(end)  # what the cursor did before the knobs' rest ended
                enc.end_rest(end, self.tracker.dial_totals, self.arcball.orientation)
        if self.cursor is not None:
            self.cursor.due(t)

    def set_orientation(self, q: tuple[float, float, float, float], t_us: int) -> Orientation:
        """Jump to ``q`` (renormalized; raises ArcballError for a zero or non-finite q).
        A drag in progress at ``t_us`` (after what fell due by then) goes on from ``q``."""
        arcball.quat_normalize(q)  # raises before anything changes
        self._due(t_us)
        self.arcball.set_orientation(q)
        if self.encoders is not None:
            self.encoders.rebase(self.tracker.dial_totals, self.arcball.orientation)
        return self._publish(t_us, force=True)

    def reset(self, t_us: int) -> Orientation:
        """Back to the identity: ends any drag and puts the cursor at the center."""
        if self.arcball.dragging:
            self.arcball.end()
        if self.encoders is not None:
            self.encoders.cancel()
        if self.cursor is not None:
            self.cursor.reset(t_us)
        return self.set_orientation(IDENTITY, t_us)

    # ------------------------------------------------------------ what it shows

    @property
    def persistent(self) -> bool:
        """The persistent constraint is on (``constraint.toggle_button`` flips it)."""
        return self.arming.persistent

    @property
    def filter(self):
        """The cursor's PositionFilter (None without a planar pair)."""
        return None if self.cursor is None else self.cursor.filter

    @property
    def reports(self) -> int:
        """Reports taken so far (``counters["reports"]`` without building the dict)."""
        return self._reports

    @property
    def counters(self) -> dict[str, int]:
        """Reports taken, losses the transport marked (and ``filled``: estimated), drags
        and encoder sessions begun, constraint toggles, orientations published."""
        return {"reports": self._reports, "lost": self._lost, "filled": self.tracker.filled,
                "drags": 0 if self.cursor is None else self.cursor.drags,
                "encoder_turns": 0 if self.encoders is None else self.encoders.turns,
                "toggles": self.arming.toggles, "published": self._published}

    def hover_axis(self) -> tuple[float, float, float] | None:
        """The constraint axis (view frame) a drag starting now would pick, for the paper's
        highlighting of the nearest arc before the click; None when no constraint is armed.
        During a drag: the drag's axis.  Changes no state (a getter: ``status`` calls it)."""
        if self.cursor is None:
            return self.arming.hover_axis(self.arcball, self._buttons, Cursor(0.0, 0.0))
        return self.cursor.hover_axis(self._buttons)

    def constraint_feedback(self) -> tuple[tuple[tuple[float, float, float], ...] | None,
                                           tuple[float, float, float] | None]:
        """(the armed axis set, the axis a drag starting now would take), view frame, for the
        published Orientation's ``axes`` and ``hover`` (the viewer draws the constraint arcs
        and highlights the nearest); (None, None) when nothing is armed.  During a
        constrained drag: the drag's set and its axis.  Changes no state."""
        ball = self.arcball
        if ball.dragging:
            return (ball.current_axes() if ball.constrain else None), ball.axis
        axis_set = self.arming.armed_set(self._buttons)
        if axis_set is None:
            return None, None
        probe = arcball.Arcball(ball.center, ball.radius, ball.orientation, wrap=ball.wrap)
        self.arming.arm(probe, axis_set)
        return probe.current_axes(), self.hover_axis()

    def _may_arm(self, masks: np.ndarray) -> bool:
        """Could a constraint be armed outside a drag during rows with these button ``masks``
        (bit n-1 = button n)?  The persistent toggle on, or a modifier or the toggle button
        held now or in a row."""
        arming = self.arming
        if arming.persistent:
            return True
        toggle = arming.settings.toggle_button
        buttons = [b for _, b in arming.modifiers] + ([toggle] if toggle else [])
        if not buttons:
            return False
        if any(b in self._buttons for b in buttons):
            return True
        bits = sum(1 << (b - 1) for b in buttons)
        if masks.dtype == object:
            return any(int(m) & bits for m in masks.tolist())
        return bits < 1 << 64 and bool((masks & np.uint64(bits)).any())

    def status(self) -> dict[str, Any]:
        """A JSON-able summary for the daemon's ``status`` command."""
        cur = Cursor(0.0, 0.0) if self.cursor is None else self.cursor.filter.out
        return {
            "device": self.name,
            "kind": self.kind,
            "counts_per_radius": self.frame.counts_per_radius,
            "dragging": self.arcball.dragging,
            "constraint": None if self.cursor is None else self.cursor.axis_set,
            "persistent_constraint": self.arming.persistent,
            "hover_axis": None if (axis := self.hover_axis()) is None else list(axis),
            "cursor": [cur.x, cur.y],
            "counts": list(self.tracker.counts()),
            "dials": list(self.tracker.dial_totals),
            "q": list(self._last.q),
            **self.counters,
        }

    # ------------------------------------------------------------ many reports at once

    def feed_batch(self, columns: Mapping[str, np.ndarray], t_us: np.ndarray,
                   published: list[Orientation] | None = None) -> np.ndarray:
        """``feed`` on many reports at once: the orientation after each row, shape (N, 4).

        ``columns`` are ``PointerDecoder.decode_batch`` columns: ``valid`` (rows that
        decode to a report; the others change nothing), ``buttons`` (bit n-1 =
        button n) and one int column per axis.  The result and the pipeline's
        state afterwards are exactly (bit for bit) those of feeding the rows one
        by one (the last Orientation carries the time of the batch's last row).
        With ``published`` (a list), every Orientation that ``feed`` would have
        returned row by row is appended to it, equal and in the same order.

        How, as ``Arcball.drag_batch`` does it: the integer sums are vectorized
        (``Tracker.totals_after``), then the rows go in runs between clutch
        events.  A run goes through the cursor's batch form
        (``PlanarCursor.feed_run``: the filter's ``feed_many``) and, while a drag
        is in progress, ``Arcball.drag_batch`` (or ``drag`` per row, with
        ``published``, for each row's arc); a row with a clutch event (a button
        that begins or ends a drag, a clutch drag's rest, a tablet's first
        report) goes through ``feed`` itself.  Encoder boxes and pending loss
        estimates, and (with ``published``) rows where a constraint may be armed
        outside a drag, go row by row through ``feed``.
        """
        t_us = np.asarray(t_us, dtype=np.int64)
        n = len(t_us)
        out = np.empty((n, 4))
        if n == 0:
            return out
        valid = np.asarray(columns.get("valid", np.ones(n, dtype=bool)), dtype=bool)
        masks = columns.get("buttons")
        masks = np.zeros(n, dtype=np.uint64) if masks is None else np.asarray(masks)
        if masks.dtype != object:
            masks = masks.astype(np.uint64)
        # A constraint armed outside a drag publishes its feedback (axes, hover), which the
        # runs do not follow: such rows go row by row too (rare: a modifier held, a toggle on).
        armed = published is not None and self._may_arm(masks)
        if self.encoders is not None or self.cursor is None or self.tracker.estimating or armed:
            return self._feed_rows(columns, t_us, valid, masks, out, published)
        rows = np.flatnonzero(valid)
        m = len(rows)
        q_rows = out[rows] if m < n else out  # the valid rows' orientations
        if m:
            self._feed_runs(columns, t_us[rows], masks[rows] if m < n else masks, rows if m < n else None,
                            q_rows, published)
        if m < n:
            out[rows] = q_rows
            # Rows that decoded to nothing keep the orientation of the row before.
            idx = np.where(valid, np.arange(n), -1)
            np.maximum.accumulate(idx, out=idx)
            carry = ~valid & (idx >= 0)
            out[carry] = out[idx[carry]]
            out[idx < 0] = self._last.q
        if m and published is None:
            self._publish(int(t_us[rows[-1]]))
        return out

    def _feed_runs(self, columns: Mapping[str, np.ndarray], times: np.ndarray, masks: np.ndarray,
                   rows: np.ndarray | None, q_rows: np.ndarray, published: list[Orientation] | None) -> None:
        """``feed_batch`` on its valid rows (``rows``: their indexes in ``columns``, None = all)."""
        tracker, cursor, ball, arming = self.tracker, self.cursor, self.arcball, self.arming
        fx, fy = tracker.fields
        xcol, ycol = np.asarray(columns[fx]), np.asarray(columns[fy])
        if rows is not None:
            xcol, ycol = xcol[rows], ycol[rows]
        xcol, ycol = xcol.astype(np.int64), ycol.astype(np.int64)
        sx, sy = self.frame.orient_batch(*tracker.totals_after(xcol, ycol))  # sphere-frame totals per row
        tlist = times.tolist()
        m = len(tlist)
        mask_list: list[int] | None = None
        tuples: dict[int, tuple[int, ...]] = {}

        def buttons_of(k: int) -> tuple[int, ...]:
            nonlocal mask_list
            if mask_list is None:
                mask_list = masks.tolist()
            mask = int(mask_list[k])
            b = tuples.get(mask)
            if b is None:
                b = tuples[mask] = tuple(i + 1 for i in range(mask.bit_length()) if mask >> i & 1)
            return b

        def emit(k: int) -> None:
            q_rows[k] = ball.orientation
            if published is not None:
                o = self._publish(tlist[k])
                if o is not None:
                    published.append(o)

        committed = 0  # rows the tracker has taken

        def feed_row(k: int) -> None:
            """Row ``k`` has a clutch event: through ``feed`` itself (the tracker takes it there)."""
            nonlocal committed
            tracker.add_batch(xcol[committed:k], ycol[committed:k])
            self._take(PointerReport(t_us=tlist[k], buttons=buttons_of(k), **{fx: int(xcol[k]), fy: int(ycol[k])}))
            committed = k + 1
            emit(k)

        window = RUN_WINDOW
        k = 0
        while k < m:
            if cursor.needs_place or (cursor.button_mode and cursor.first_button_event(masks[k:k + 1]) == 0):
                feed_row(k)
                k += 1
                continue
            # A run: the rows up to the next clutch event.  In button mode the masks say
            # where that is; in clutch mode the cursor stops the run itself, so the rows
            # go in windows that grow while no event comes (each window's rows are
            # made into lists once, however many events the batch holds).
            if cursor.button_mode:
                stop = k + cursor.first_button_event(masks[k:])
            else:
                stop = min(m, k + window)
            ox, oy = tracker.origin()
            dragging = ball.dragging
            cur_x, cur_y, began = cursor.feed_run((sx[k:stop] - ox).tolist(), (sy[k:stop] - oy).tolist(),
                                                  tlist[k:stop])
            fed = len(cur_x)
            if fed:
                arming.press_many(masks[k:k + fed], sum(1 << (b - 1) for b in self._buttons))
                self._buttons = buttons_of(k + fed - 1)
                self._reports += fed
            last = k + fed - 1
            if began:
                # The run's last row begins a clutch drag; the rows before keep the orientation.
                q_rows[k:last] = ball.orientation
                cursor.begin_run_drag(tlist[last], self._buttons, Cursor(cur_x[-1], cur_y[-1]))
                emit(last)
            elif not dragging:
                q_rows[k:k + fed] = ball.orientation
            elif published is None:
                q_rows[k:k + fed] = ball.drag_batch(np.array([cur_x, cur_y]).T)
            else:
                # Row by row: each row's arc is what a subscriber is sent.
                drag = ball.drag
                for i, (x, y) in enumerate(zip(cur_x, cur_y), k):
                    drag(x, y)
                    emit(i)
            k += fed
            stopped = k < stop  # the cursor stopped the run at a clutch event
            if stopped and not began:
                feed_row(k)  # a clutch drag rested before row k: feed ends it
                k += 1
            window = RUN_WINDOW if stopped else min(2 * window, RUN_WINDOW_MAX)
        tracker.add_batch(xcol[committed:], ycol[committed:])

    def _feed_rows(self, columns: Mapping[str, np.ndarray], t_us: np.ndarray, valid: np.ndarray,
                   masks: np.ndarray, out: np.ndarray, published: list[Orientation] | None = None) -> np.ndarray:
        """``feed_batch`` by way of ``feed`` (encoders, pending loss estimates)."""
        names = [name for name in ("dx", "dy", "x", "y") if name in columns and name in self.axes]
        dials = [f"dial{i}" for i in range(len(self.tracker.dials))]
        cols = {name: np.asarray(columns[name]).tolist() for name in names + dials}
        times = t_us.tolist()
        mask_list = masks.tolist()
        for i in range(len(times)):
            if valid[i]:
                mask = int(mask_list[i])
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
        dragging = ball.dragging or (self.encoders is not None and self.encoders.turning)
        arc = ball.arc
        axis = ball.axis
        axes, hover = self.constraint_feedback()
        last = self._last
        if (not force and q == last.q and dragging == last.dragging and arc == last.arc and axis == last.axis
                and axes == last.axes and hover == last.hover):
            return None
        self._last = make_orientation(t_us=t, device=self.name, q=q, dragging=dragging, arc=arc, axis=axis,
                                 axes=axes, hover=hover)
        self._published += 1
        return self._last
