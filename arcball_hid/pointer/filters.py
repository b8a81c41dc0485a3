"""Jitter removal on the cursor position, without lag in motion.

Rules of this module (libinput's ``filter.h`` is the model: a swappable stage,
time always an argument):

* Time is passed in as ``t_us`` (integer microseconds); nothing here reads a
  clock.  A time that does not advance (duplicated or reordered reports) never
  divides by zero: the stage keeps its output for that step.
* ``Filter`` is the protocol of a 2-D position filter; ``OneEuroFilter`` is
  Casiez, Roussel and Vogel's 1-euro filter (CHI 2012) with one speed for
  both axes (so a diagonal motion is not distorted); ``NoFilter`` passes through.
* ``DeadBand`` works on integer counts: the output holds until the input has
  moved more than ``band`` counts on an axis, then jumps to the input exactly;
  while the motion goes on in the same direction it follows every count, and
  jitter right after motion is taken back to where the counts stopped.
  ``band = 2`` holds through +-2 counts of sensor jitter around a rest point.
* ``PositionFilter`` is the chain the cursor uses: dead band (counts), then
  the frame's conversion to radii, then the 1-euro filter, and a *settle* rule:
  when the counts have not changed for ``settle_ms`` the output snaps to the
  exact position (so a gesture always ends exactly where the counts say, and a
  device at rest shows no drift at all).
* Reports are the samples; ``tick`` only applies the settle rule, and does
  so as of the time the rule fell due (not the tick's time), so that ticking
  often, rarely or never (``Pipeline.feed`` ticks to each report's time
  first) leaves the same state.
  The 1-euro filter's clock is the latest report's time: a reset at a tick
  (``reset(..., at_report=False)``, the settle snap in ``tick``) keeps it
  there.  A tick's time may run ahead of reports still to come (the daemon
  ticks at "last report + host time since", and a backlog read late carries
  earlier device times); were the filter's clock set to it, those reports
  would look reordered (no time passed) and the output would freeze until
  device time caught up.
"""

from __future__ import annotations

import math
from typing import Protocol

from arcball_hid.pointer.settings import FilterSettings
from arcball_hid.pointer.coords import Counts, Cursor, SensorFrame

_TWO_PI = 2.0 * math.pi


class Filter(Protocol):
    """A 2-D position filter.  Call ``reset`` to start, then ``filter`` per sample."""

    def filter(self, x: float, y: float, t_us: int) -> tuple[float, float]:
        """The filtered position after the sample (x, y) at ``t_us``."""

    def reset(self, x: float, y: float, t_us: int) -> None:
        """Forget the past: the output is (x, y) from ``t_us`` on."""


class NoFilter:
    """The identity filter (``filter.enabled = false``)."""

    __slots__ = ()

    def filter(self, x: float, y: float, t_us: int) -> tuple[float, float]:
        return x, y

    def reset(self, x: float, y: float, t_us: int) -> None:
        return None


class OneEuroFilter:
    """The 1-euro filter on a 2-D position (positions in radii, speeds in radii/s).

    cutoff = ``min_cutoff_hz`` + ``beta`` * speed, where speed is the low-passed
    (``d_cutoff_hz``) magnitude of the velocity: slow motion is smoothed hard,
    fast motion passes with little lag.
    """

    __slots__ = ("min_cutoff_hz", "beta", "d_cutoff_hz", "_t", "_x", "_y", "_dx", "_dy")

    def __init__(self, min_cutoff_hz: float = 1.0, beta: float = 0.0, d_cutoff_hz: float = 1.0) -> None:
        if not (min_cutoff_hz > 0 and d_cutoff_hz > 0 and beta >= 0):
            raise ValueError("1-euro filter: min_cutoff_hz and d_cutoff_hz must be > 0, beta >= 0")
        self.min_cutoff_hz = float(min_cutoff_hz)
        self.beta = float(beta)
        self.d_cutoff_hz = float(d_cutoff_hz)
        self._t: int | None = None
        self._x = self._y = 0.0
        self._dx = self._dy = 0.0

    def reset(self, x: float, y: float, t_us: int) -> None:
        self._t = t_us
        self._x, self._y = x, y
        self._dx = self._dy = 0.0

    def filter(self, x: float, y: float, t_us: int) -> tuple[float, float]:
        if self._t is None:
            self.reset(x, y, t_us)
            return x, y
        dt = (t_us - self._t) * 1e-6
        if dt <= 0.0:
            return self._x, self._y  # no time passed (or a reordered report): keep the output
        self._t = t_us
        # Velocity against the previous *filtered* value, as in the paper.  Each alpha is the
        # exponential low-pass's 1 / (1 + tau / dt) with tau = 1 / (2 pi cutoff).
        ad = 1.0 / (1.0 + 1.0 / (_TWO_PI * self.d_cutoff_hz * dt))
        self._dx += ad * ((x - self._x) / dt - self._dx)
        self._dy += ad * ((y - self._y) / dt - self._dy)
        cutoff = self.min_cutoff_hz + self.beta * math.hypot(self._dx, self._dy)
        a = 1.0 / (1.0 + 1.0 / (_TWO_PI * cutoff * dt))
        self._x += a * (x - self._x)
        self._y += a * (y - self._y)
        return self._x, self._y


class DeadBand:
    """Integer dead band with hysteresis and backlash, per axis.

    An axis holds until its input has moved more than ``band`` counts, then jumps
    to the input exactly.  Once moving, a further step *in the same direction*
    within ``follow_us`` of the last one is followed at once (so slow, steady
    motion is not held back by the band); a reversal needs the band again.
    Sensor jitter at rest reverses all the time, so it stays inside the band.

    The rest point: a step that comes after a report in which the axis's input
    did not change may be jitter rather than motion (right after a drag stops,
    the first jitter count in the drag's direction looks like one more count of
    it).  Such a step is followed, but the axis remembers where it rested (its
    *anchor*) until the motion has gone more than ``band`` past it; a reversal
    to within ``band`` of the anchor before then takes the steps back: the axis
    returns to the anchor and is at rest, so jitter after a drag is held at the point where
    the counts stopped, as jitter without a drag is.
    """

    __slots__ = ("band", "follow_us", "x", "y", "sx", "sy", "tx", "ty", "ax", "ay", "px", "py", "lx", "ly")

    def __init__(self, band: int, follow_us: int = 0) -> None:
        if band < 0:
            raise ValueError("dead band must be >= 0 counts")
        self.band = int(band)
        self.follow_us = int(follow_us)
        self.reset(0, 0)

    def reset(self, x: int, y: int) -> None:
        self.x, self.y = x, y
        self.sx = self.sy = 0  # direction of the last motion per axis (0 = at rest)
        self.tx = self.ty = 0  # time of the last step per axis
        self.ax = self.ay = None  # where the axis rested before steps that may be jitter
        self.px = self.py = False  # the axis's input did not change at the last report
        self.lx, self.ly = x, y  # the last input

    def filter(self, x: int, y: int, t_us: int = 0) -> tuple[int, int]:
        """The held position after input (x, y) at ``t_us``."""
        band = self.band
        d = x - self.x
        if d:
            s = 1 if d > 0 else -1
            if s == self.sx and t_us - self.tx < self.follow_us:
                if self.ax is None and self.px:
                    self.ax = self.x
                self.x, self.tx = x, t_us
                if self.ax is not None and abs(x - self.ax) > band:
                    self.ax = None
            elif self.ax is not None and s != self.sx and abs(x - self.ax) <= band:
                self.x, self.sx, self.ax = self.ax, 0, None
            elif abs(d) > band:
                self.x, self.sx, self.tx, self.ax = x, s, t_us, None
        self.px = x == self.lx
        self.lx = x
        d = y - self.y
        if d:
            s = 1 if d > 0 else -1
            if s == self.sy and t_us - self.ty < self.follow_us:
                if self.ay is None and self.py:
                    self.ay = self.y
                self.y, self.ty = y, t_us
                if self.ay is not None and abs(y - self.ay) > band:
                    self.ay = None
            elif self.ay is not None and s != self.sy and abs(y - self.ay) <= band:
                self.y, self.sy, self.ay = self.ay, 0, None
            elif abs(d) > band:
                self.y, self.sy, self.ty, self.ay = y, s, t_us, None
        self.py = y == self.ly
        self.ly = y
        return self.x, self.y


class PositionFilter:
    """Dead band -> counts to radii -> 1-euro, with the settle rule (see the module rules).

    Call ``reset(counts, t_us)`` when the cursor jumps (start, return to center),
    ``feed(counts, t_us)`` per report, ``tick(t_us)`` when time passes without
    reports.  ``held`` is the dead-banded integer position: a change of it is
    what the clutch calls motion.  ``feed_many`` is ``tick`` then ``feed`` on
    each of many reports.
    """

    __slots__ = ("frame", "settings", "band", "euro", "settle_us", "raw", "held", "out",
                 "_t_raw", "_t_held", "_snapped", "_t_report")

    def __init__(self, settings: FilterSettings, frame: SensorFrame) -> None:
        self.frame = frame
        self.settings = settings
        self.settle_us = int(round(settings.settle_ms * 1000))
        # Steady motion is followed within the settle time of its last step.
        self.band = DeadBand(settings.dead_band, self.settle_us)
        self.euro: Filter = (OneEuroFilter(settings.min_cutoff_hz, settings.beta, settings.d_cutoff_hz)
                             if settings.enabled else NoFilter())
        self._t_report = 0  # the latest report's time: the 1-euro filter's clock
        self.reset(Counts(0, 0), 0)

    def reset(self, counts: Counts, t_us: int, at_report: bool = True) -> Cursor:
        """The cursor jumps to ``counts`` at ``t_us``.  ``at_report`` false: the jump is
        not part of a report (a tick ended a drag, a command): the 1-euro's clock stays at
        the latest report's time (see the module rules)."""
        self.raw = counts
        self.band.reset(counts.x, counts.y)
        self.held = counts
        self.out = self.frame.to_cursor(counts)
        if at_report:
            self._t_report = max(self._t_report, t_us)
        self.euro.reset(self.out.x, self.out.y, t_us if at_report else self._t_report)
        self._t_raw = self._t_held = t_us
        self._snapped = True
        return self.out

    def feed(self, counts: Counts, t_us: int) -> Cursor:
        """The filtered cursor after new counts at ``t_us``."""
        if counts != self.raw:
            self.raw = counts
            self._t_raw = t_us
        if t_us > self._t_report:
            self._t_report = t_us
        raw = self.raw
        still = t_us - self._t_raw >= self.settle_us
        hx, hy = self.band.filter(raw.x, raw.y, t_us)
        if still and (hx != raw.x or hy != raw.y):
            # The counts have stayed put inside the band: that is where the device rests.
            self.band.reset(raw.x, raw.y)
            hx, hy = raw.x, raw.y
        held = Counts(hx, hy)
        if held != self.held:
            self.held = held
            self._t_held = t_us
        target = self.frame.to_cursor(held)
        if not self.settings.enabled or (still and held == raw) or t_us - self._t_held >= self.settle_us:
            if not self._snapped or self.out != target:
                self.euro.reset(target.x, target.y, t_us)
            self.out = target
            self._snapped = held == raw
            return target
        self._snapped = False
        x, y = self.euro.filter(target.x, target.y, t_us)
        self.out = Cursor(x, y)
        return self.out

    def tick(self, t_us: int) -> Cursor | None:
        """Time passes without reports: what the settle rule makes due by ``t_us``; the
        new output if that changed it, else None.

        ``settle_ms`` after the held position last changed, the output snaps to it
        (the 1-euro forgets its lag); ``settle_ms`` after the counts last changed,
        the dead band lets go and the output is exactly the counts.  Each happens as
        of the time it fell due, so one late tick leaves what many early ones would.
        """
        if self._snapped:
            return None
        before = self.out
        release = self._t_raw + self.settle_us
        if t_us >= release:
            raw = self.raw
            if self.held != raw:
                # The counts have stayed put inside the band: that is where the device rests.
                self.band.reset(raw.x, raw.y)
                self.held = raw
                self._t_held = release
        elif t_us - self._t_held < self.settle_us:
            return None
        target = self.frame.to_cursor(self.held)
        self.euro.reset(target.x, target.y, self._t_report)
        self.out = target
        self._snapped = self.held == self.raw
        return target if target != before else None

    def feed_many(self, xs: list[int], ys: list[int], ts: list[int], *,
                  away: tuple[int, int, int] | None = None,
                  still: tuple[int, int] | None = None) -> tuple[list[float], list[float], int | None]:
        """``tick(t)`` then ``feed(Counts(x, y), t)`` on each row, bit for bit: the output
        cursors (x list, y list), one per row fed.

        Two optional stops, for a caller that must act on a row (the clutch does):
        ``away=(x, y, n)`` stops *after* the first row whose held position is ``n`` or
        more counts (largest axis) from ``(x, y)``; ``still=(t_moved, us)`` stops
        *before* the first row that comes ``us`` or more after the last time the held
        position moved with a report (``t_moved`` before the first row).  Fewer outputs
        than rows mean a stop; the third value is the last such time of motion
        (None without ``still``).

        The same steps as ``tick``, ``feed``, ``DeadBand.filter`` and
        ``OneEuroFilter.filter``, in the same order, with the state in locals: one
        Python loop per run of reports instead of a call per stage per report.
        """
        band, euro, frame = self.band, self.euro, self.frame
        width, follow, settle = band.band, band.follow_us, self.settle_us
        enabled = self.settings.enabled
        still_at_change = settle <= 0  # "t - t_raw >= settle" on a row whose counts changed (t_raw = t)
        two_pi = _TWO_PI
        mincut = beta = two_pi_dcut = 0.0
        et, ex, ey, edx, edy = 0, 0.0, 0.0, 0.0, 0.0
        if enabled:
            mincut, beta = euro.min_cutoff_hz, euro.beta
            two_pi_dcut = two_pi * euro.d_cutoff_hz  # (two_pi * dcut) * dt: the scalar filter's order
            et, ex, ey, edx, edy = euro._t, euro._x, euro._y, euro._dx, euro._dy
        scale, y_scale = float(frame.counts_per_radius), float(frame.y_counts_per_radius)
        rotate = frame.quarter_turns is None
        ca = sa = 0.0
        if rotate:
            angle = math.radians(frame.rotation_deg)
            ca, sa = math.cos(angle), math.sin(angle)
        hypot = math.hypot
        watch_away = away is not None
        away_x, away_y, away_n = away if watch_away else (0, 0, 0)
        watch_still = still is not None
        t_moved, still_us = still if watch_still else (0, 0)
        last_step = 0  # the 1-euro's last time step (us); dt (s) and its speed alpha ad go with it
        dt = ad = 0.0

        rx, ry = self.raw
        hx, hy = self.held
        gx, gy = frame.to_cursor(self.held)
        ocx, ocy = self.out
        t_raw, t_held, snapped, t_rep = self._t_raw, self._t_held, self._snapped, self._t_report
        bx, by, bsx, bsy, btx, bty = band.x, band.y, band.sx, band.sy, band.tx, band.ty
        # The band's last input is always the filter's raw position (it is fed nothing else).
        bax, bay, bpx, bpy = band.ax, band.ay, band.px, band.py
        n = len(ts)
        out_x = [0.0] * n
        out_y = [0.0] * n
        k = 0
        for t, cx, cy in zip(ts, xs, ys):
            if watch_still and t - t_moved >= still_us:
                break
            # ---- tick(t)
            if not snapped:
                if t - t_raw >= settle:
                    if hx != rx or hy != ry:
                        bx, by, bsx, bsy, btx, bty = rx, ry, 0, 0, 0, 0  # band.reset(rx, ry)
                        bax = bay = None
                        bpx = bpy = False
                        hx, hy = rx, ry
                        t_held = t_raw + settle
                        gx = hx / scale  # frame.to_cursor: int / float converts the int as float() does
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
            # ---- feed(Counts(cx, cy), t)
            if cx != rx or cy != ry:
                px, py = cx == rx, cy == ry  # the band's "input did not change", per axis
                rx, ry = cx, cy
                t_raw = t
                at_rest = still_at_change
            else:
                px = py = True
                at_rest = t - t_raw >= settle
            if t > t_rep:
                t_rep = t
            # ---- DeadBand.filter(rx, ry, t)
            d = rx - bx
            if d:
                s = 1 if d > 0 else -1
                if s == bsx and t - btx < follow:
                    if bax is None and bpx:
                        bax = bx
                    bx, btx = rx, t
                    if bax is not None and abs(rx - bax) > width:
                        bax = None
                elif bax is not None and s != bsx and -width <= rx - bax <= width:
                    bx, bsx, bax = bax, 0, None
                elif d > width or -d > width:
                    bx, bsx, btx, bax = rx, s, t, None
            d = ry - by
            if d:
                s = 1 if d > 0 else -1
                if s == bsy and t - bty < follow:
                    if bay is None and bpy:
                        bay = by
                    by, bty = ry, t
                    if bay is not None and abs(ry - bay) > width:
                        bay = None
                elif bay is not None and s != bsy and -width <= ry - bay <= width:
                    by, bsy, bay = bay, 0, None
                elif d > width or -d > width:
                    by, bsy, bty, bay = ry, s, t, None
            bpx, bpy = px, py
            if at_rest and (bx != rx or by != ry):
                bx, by, bsx, bsy, btx, bty = rx, ry, 0, 0, 0, 0  # band.reset(rx, ry)
                bax = bay = None
                bpx = bpy = False
            if bx != hx or by != hy:
                hx, hy = bx, by
                t_held = t
                t_moved = t
                gx = hx / scale
                gy = hy / y_scale
                if rotate:
                    gx, gy = ca * gx - sa * gy, sa * gx + ca * gy
            if not enabled or (at_rest and hx == rx and hy == ry) or t - t_held >= settle:
                if enabled and (not snapped or ocx != gx or ocy != gy):
                    et, ex, ey, edx, edy = t, gx, gy, 0.0, 0.0
                ocx, ocy = gx, gy
                snapped = hx == rx and hy == ry
            else:
                # ---- OneEuroFilter.filter(gx, gy, t)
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
            out_x[k] = ocx
            out_y[k] = ocy
            k += 1
            if watch_away and (abs(hx - away_x) >= away_n or abs(hy - away_y) >= away_n):
                break
        if k < n:
            del out_x[k:], out_y[k:]
        self.raw = Counts(rx, ry)
        self.held = Counts(hx, hy)
        self.out = Cursor(ocx, ocy)
        self._t_raw, self._t_held, self._snapped, self._t_report = t_raw, t_held, snapped, t_rep
        band.x, band.y, band.sx, band.sy, band.tx, band.ty = bx, by, bsx, bsy, btx, bty
        band.ax, band.ay, band.px, band.py, band.lx, band.ly = bax, bay, bpx, bpy, rx, ry
        if enabled:
            euro._t, euro._x, euro._y, euro._dx, euro._dy = et, ex, ey, edx, edy
        return out_x, out_y, (t_moved if watch_still else None)
