"""Relative or absolute device values -> an exact, integer cursor position.

Rules of this module:

* Integers only.  Each axis keeps a Python ``int`` total; nothing here rounds.
  The float step (``SensorFrame.to_cursor``) comes after, on the sum.
* Three kinds of planar device, told apart by the descriptor (``AxisInfo``):
  ``relative`` (REL_X/REL_Y deltas: the totals are sums), ``counter`` (absolute
  counters with the HID Wrap flag, as firmware that never loses motion sends:
  each new value is unwrapped by the modular difference to the last one, so a
  lost or duplicated report costs nothing), ``absolute`` (tablets: the value
  *is* the position, centered on the logical range).
* Encoders (``dial0``, ``dial1``, ...) are tracked the same way, one total each.
* Call order: ``feed(report)`` per report (returns whether anything moved), then
  read ``counts()`` / ``dial_totals``; ``recenter()`` when the cursor returns
  to the center.  With ``fill_lost``, a report's ``lost_before`` (the gap before it)
  has its motion estimated from that report, and a ``late`` report (one of those,
  arriving after all) replaces its estimate; ``expect_lost(n)`` asks for an
  estimate directly.
  Nothing here raises, for any axes a descriptor can declare; values outside
  the logical range are taken as they come (the decoder already counted
  anything malformed).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping

import numpy as np

from arcball_hid.pointer.coords import Counts, SensorFrame
from arcball_hid.reports import AxisInfo, PointerReport

# The kinds of device, one vocabulary everywhere (``Tracker.kind``, ``Pipeline.kind``,
# the ``status`` command, the docs): the three planar kinds, then devices without a
# planar pair.
RELATIVE = "relative"  # REL_X/REL_Y deltas (mice, trackballs)
COUNTER = "counter"  # absolute counters with the HID Wrap flag
ABSOLUTE = "absolute"  # the value is the position (tablets)
ENCODERS = "encoders"  # dials only (an encoder box)
NONE = "none"  # nothing the pointer stage uses
ESTIMATES_KEPT = 64  # the serial framing's reorder window: no report comes later than that


def axis_kind(info: AxisInfo) -> str:
    """``relative``, ``counter`` (absolute with Wrap) or ``absolute``."""
    if info.relative:
        return RELATIVE
    return COUNTER if info.wrap else ABSOLUTE


def planar_fields(axes: Mapping[str, AxisInfo]) -> tuple[str, str] | None:
    """The PointerReport fields the cursor comes from: ``("dx", "dy")``, ``("x", "y")`` or None."""
    if "dx" in axes and "dy" in axes:
        return ("dx", "dy")
    if "x" in axes and "y" in axes:
        return ("x", "y")
    return None


def axes_kind(axes: Mapping[str, AxisInfo]) -> str | None:
    """The planar pair's kind (``Tracker.kind``), None without one."""
    fields = planar_fields(axes)
    if fields is None:
        return None
    kx, ky = (AxisAccumulator(axes[name]).kind for name in fields)
    # A quirky descriptor may mix kinds; each axis still accumulates by its own
    # rule, and the pair is handled as relative (it can be recentered).
    return kx if kx == ky else RELATIVE


def device_kind(axes: Mapping[str, AxisInfo]) -> str:
    """What the axes say the device is: one of the planar kinds, ``encoders`` or ``none``."""
    kind = axes_kind(axes)
    if kind is not None:
        return kind
    return ENCODERS if _dial_names(axes) else NONE


def wrap_delta(value: int, last: int, span: int) -> int:
    """Modular difference of a wrapping counter: the step in ``[-span//2, span - span//2)``."""
    half = span // 2
    return (value - last + half) % span - half


class AxisAccumulator:
    """One axis: an exact integer total from relative deltas or a wrapping counter.

    ``total`` for a relative axis is the sum of deltas; for a counter it is the
    unwrapped counter relative to its first value; for an absolute axis it is
    the value minus the middle of the logical range.
    """

    __slots__ = ("kind", "span", "mid", "last", "total")

    def __init__(self, info: AxisInfo) -> None:
        self.kind = axis_kind(info)
        self.span = info.logical_max - info.logical_min + 1
        if self.kind == COUNTER and self.span < 2:
            self.kind = ABSOLUTE  # a "counter" with no range to wrap in: take its values as they are
        self.mid = (info.logical_min + info.logical_max) // 2
        self.last: int | None = None
        self.total = 0

    def add(self, value: int) -> int:
        """Take one reported value; returns the change of ``total`` (an int)."""
        if self.kind == RELATIVE:
            self.total += value
            return value
        if self.kind == COUNTER:
            if self.last is None:  # the first value is the reference: no motion yet
                self.last = value
                return 0
            step = wrap_delta(value, self.last, self.span)
            self.last = value
            self.total += step
            return step
        step = (value - self.mid) - self.total
        self.total = value - self.mid
        return step

    def totals_after(self, values: np.ndarray) -> np.ndarray:
        """Totals after each of ``values`` (int64), exactly as ``add`` one by one would
        leave them; changes nothing (``add_batch`` takes them)."""
        values = values.astype(np.int64)
        if self.kind == RELATIVE:
            return self.total + np.cumsum(values)
        if self.kind == COUNTER:
            if not len(values):
                return values
            prev = np.empty_like(values)
            prev[0] = values[0] if self.last is None else self.last
            prev[1:] = values[:-1]
            half = self.span // 2
            steps = (values - prev + half) % self.span - half
            return self.total + np.cumsum(steps)
        return values - self.mid

    def add_batch(self, values: np.ndarray) -> np.ndarray:
        """``add`` on each of ``values`` (int64): the totals after each."""
        out = self.totals_after(values)
        if len(out):
            self.total = int(out[-1])
            if self.kind == COUNTER:
                self.last = int(values[-1])
        return out


class Tracker:
    """The planar cursor (counts) and the encoder totals of one device."""

    def __init__(self, axes: Mapping[str, AxisInfo], frame: SensorFrame) -> None:
        self.frame = frame
        self.kind = axes_kind(axes)  # RELATIVE, COUNTER, ABSOLUTE, or None without a planar pair
        self.x: AxisAccumulator | None = None
        self.y: AxisAccumulator | None = None
        self._fields = planar_fields(axes)
        if self._fields is not None:
            self.x, self.y = AxisAccumulator(axes[self._fields[0]]), AxisAccumulator(axes[self._fields[1]])
        self.dials = tuple(AxisAccumulator(axes[name]) for name in _dial_names(axes))
        # The origin (in HID-frame totals) is where the cursor is at the center.
        self.origin_x = 0
        self.origin_y = 0
        self.fill_lost = False  # estimate the motion of lost reports (the pipeline's fill_lost)
        self._pending_lost = 0
        self.filled = 0  # reports whose motion is an estimate (``expect_lost``) in the totals now
        # The estimates in the totals, newest last, so that a lost report which turns up
        # late after all replaces its estimate with its real motion.  Bounded: a report can
        # come that late only within the transport's reorder window (framing: 64 frames).
        self._estimates: deque[tuple[int | None, int | None]] = deque(maxlen=ESTIMATES_KEPT)

    @property
    def fields(self) -> tuple[str, str] | None:
        """The PointerReport fields the cursor comes from (``("dx", "dy")`` or ``("x", "y")``)."""
        return self._fields

    def feed(self, report: PointerReport) -> tuple[bool, bool]:
        """Take one report: (the cursor moved, an encoder moved)."""
        moved = False
        if report.lost_before and self.fill_lost:
            self._pending_lost += report.lost_before  # the gap right before this report
        if self._fields is not None:
            vx = getattr(report, self._fields[0])
            vy = getattr(report, self._fields[1])
            if vx is not None or vy is not None:
                if report.late and self._estimates:
                    # A report counted lost, whose motion was estimated, arrived after all:
                    # its real motion takes the place of the estimate (the most recent one:
                    # a late report belongs to the latest gaps), so nothing counts twice.
                    ex, ey = self._estimates.pop()
                    vx = None if vx is None else vx - (ex or 0)
                    vy = None if vy is None else vy - (ey or 0)
                    self.filled -= 1
                elif self._pending_lost:
                    if self.kind == RELATIVE:
                        # The lost reports carried motion we never saw: repeat this delta
                        # for each (constant-velocity estimate), still in integers.
                        n = self._pending_lost
                        self._estimates.extend([(vx, vy)] * min(n, ESTIMATES_KEPT))
                        vx = None if vx is None else vx * (n + 1)
                        vy = None if vy is None else vy * (n + 1)
                        self.filled += n
                    self._pending_lost = 0  # absolute positions lose nothing to estimate
                dx = self.x.add(vx) if vx is not None else 0
                dy = self.y.add(vy) if vy is not None else 0
                moved = bool(dx or dy)
        dial_moved = False
        if self.dials and report.dials:
            for acc, value in zip(self.dials, report.dials):
                if acc.add(value):
                    dial_moved = True
        return moved, dial_moved

    def add_batch(self, xs: np.ndarray, ys: np.ndarray) -> None:
        """``feed`` on many reports that carry both cursor fields and no loss: their
        values (``fields`` order) as int64 columns.  (Not while an estimate is pending.)"""
        self.x.add_batch(xs)
        self.y.add_batch(ys)

    def totals_after(self, xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The cursor's HID-frame totals after each row ``add_batch`` would take; changes nothing."""
        return self.x.totals_after(xs), self.y.totals_after(ys)

    @property
    def estimating(self) -> bool:
        """A loss is waiting for the next report to estimate its motion (``fill_lost``)."""
        return bool(self._pending_lost)

    def expect_lost(self, n: int) -> None:
        """The transport lost ``n`` reports just before the next one: estimate their motion from
        it.  (``feed`` does this itself for a report's ``lost_before`` when ``fill_lost`` is set.)"""
        self._pending_lost += max(0, n)

    def raw_counts(self) -> Counts:
        """The cursor in HID-frame counts from the origin (integers)."""
        if self.x is None:
            return Counts(0, 0)
        return Counts(self.x.total - self.origin_x, self.y.total - self.origin_y)

    def counts(self) -> Counts:
        """The cursor in sphere-frame counts from the center (integers)."""
        return self.frame.orient(self.raw_counts())

    def origin(self) -> Counts:
        """The center, as sphere-frame counts of the totals (``counts()`` is the totals' less this)."""
        return self.frame.orient(Counts(self.origin_x, self.origin_y))

    def recenter(self) -> None:
        """Put the cursor back at the center (relative and counter devices; tablets are absolute)."""
        if self.x is not None and self.kind != ABSOLUTE:
            self.origin_x, self.origin_y = self.x.total, self.y.total

    @property
    def dial_totals(self) -> tuple[int, ...]:
        return tuple(acc.total for acc in self.dials)


def _dial_names(axes: Mapping[str, AxisInfo]) -> list[str]:
    names = []
    i = 0
    while f"dial{i}" in axes:
        names.append(f"dial{i}")
        i += 1
    return names


def tablet_counts_per_radius(axes: Mapping[str, AxisInfo]) -> tuple[float, float]:
    """Counts per radius (x, y) of an absolute pointer: the circle inscribed in its area.

    With physical ranges in the descriptor the circle is round on the surface
    (radius = half the shorter physical side, in each axis's own counts); without
    them, half the shorter logical side on both axes.
    """
    x, y = axes["x"], axes["y"]
    lx, ly = x.logical_max - x.logical_min, y.logical_max - y.logical_min
    px, py = x.physical_max - x.physical_min, y.physical_max - y.physical_min
    if px > 0 and py > 0:
        r = min(px, py) / 2.0
        return r * lx / px, r * ly / py
    r = min(lx, ly) / 2.0
    return r, r
