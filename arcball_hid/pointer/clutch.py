"""Drag sessions: when one Arcball arc begins and when it ends.

Two ways, as the config's ``drag.mode`` says:

``button``  mouse style: a drag lasts while any of ``drag.buttons`` is held.
``clutch``  trackballs and knobs, which have no "button up": motion after rest
            begins a drag (once the position has moved ``start_counts`` from
            where it rested), and ``rest_ms`` without motion ends it.

``Clutch`` is a pure state machine: the pipeline tells it the time, the
buttons and whether (and how far) the position moved; it answers ``BEGIN``,
``END`` or ``None``.  A rest-timed drag ends at ``rest_end()`` (the time of its
last motion + ``rest_ms``), whenever that is noticed: call ``tick(t_us)`` with
``t_us`` the time of each report *before* ``update`` (the pipeline does), and
whenever time passes without reports; ``tick`` then only says how soon the END
is seen, never whether it happens.  Nothing here raises.

For runs of reports: ``first_button_event(masks)`` finds, in button mode, the
first report whose buttons begin or end a drag; between events a clutch drag
only needs to know when it last moved (``moved_at``).
"""

from __future__ import annotations

import numpy as np

from arcball_hid.pointer.settings import DragSettings

BEGIN = "begin"
END = "end"


class Clutch:
    """The drag-session state machine of one device (or of its encoders)."""

    __slots__ = ("mode", "buttons", "rest_us", "start_counts", "dragging", "_t_motion", "_bits")

    def __init__(self, settings: DragSettings, mode: str | None = None) -> None:
        self.mode = mode or settings.mode
        self.buttons = frozenset(settings.buttons)
        self.rest_us = int(round(settings.rest_ms * 1000))
        self.start_counts = settings.start_counts
        self.dragging = False
        self._t_motion = 0
        self._bits = sum(1 << (b - 1) for b in self.buttons if b > 0)  # the drag buttons as a mask

    def update(self, t_us: int, buttons: tuple[int, ...], moved: bool, displacement: int) -> str | None:
        """One report.  ``moved``: the (dead-banded) position changed with this report;
        ``displacement``: counts (largest axis) from where the position rested.
        """
        if self.mode == "button":
            held = any(b in self.buttons for b in buttons)
            if held and not self.dragging:
                self.dragging = True
                return BEGIN
            if not held and self.dragging:
                self.dragging = False
                return END
            return None
        if self.dragging:
            # A drag that rested ``rest_ms`` before this report ended then: its motion
            # (if any) is no part of it.  (Call ``tick`` first to let it begin the next.)
            if self.tick(t_us) == END:
                return END
            if moved:
                self._t_motion = t_us
            return None
        if displacement >= self.start_counts:
            self.dragging = True
            self._t_motion = t_us
            return BEGIN
        return None

    def rest_end(self) -> int | None:
        """When the clutch drag in progress ends if no motion comes first (its last
        motion + ``rest_ms``); None without one (no drag, or a button drag)."""
        if self.mode == "clutch" and self.dragging:
            return self._t_motion + self.rest_us
        return None

    def tick(self, t_us: int) -> str | None:
        """Time passes: ``END`` when a clutch drag has rested for ``rest_ms`` by ``t_us``."""
        if self.mode == "clutch" and self.dragging and t_us - self._t_motion >= self.rest_us:
            self.dragging = False
            return END
        return None

    def cancel(self) -> None:
        """Forget a drag in progress (orientation set from outside, reset)."""
        self.dragging = False

    @property
    def last_motion(self) -> int:
        """The time of the clutch drag's last motion (its rest is measured from there)."""
        return self._t_motion

    def moved_at(self, t_us: int | None) -> None:
        """Reports without an event moved the clutch drag in progress, the last at ``t_us``
        (None: they did not move it)."""
        if t_us is not None and self.dragging:
            self._t_motion = t_us

    def first_button_event(self, masks: np.ndarray) -> int:
        """Button mode: the index of the first report, of button ``masks`` (bit n-1 =
        button n; uint64 or, past 64 buttons, Python ints), at which ``update`` begins or
        ends a drag; ``len(masks)`` when none does."""
        bits = self._bits
        if masks.dtype == object:
            held = np.array([m & bits != 0 for m in masks.tolist()], dtype=bool)
        else:
            held = (masks & np.uint64(bits & 0xFFFF_FFFF_FFFF_FFFF)) != 0
        changes = np.flatnonzero(held != self.dragging)
        return int(changes[0]) if len(changes) else len(masks)
