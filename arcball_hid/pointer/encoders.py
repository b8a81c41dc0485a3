"""Encoder orientation: each knob of an encoder box turns the object about its own axis.

Encoders have no drag button: a turn after rest begins a session (the encoder
clutch, ``Clutch`` in clutch mode with ``start_counts = 1``) and ``rest_ms``
without a turn ends it.  During a session the orientation is the one at its
start turned, for each encoder, by an angle proportional to that encoder's
exact integer count since the start (so turning a knob back restores the
orientation exactly).  ``axis`` is fixed to the screen (``frame = "view"``) or
turns with the object (``"body"``, the axis at the session's start); the
drag's ``detent_deg`` snaps each encoder's angle.
"""

from __future__ import annotations

import dataclasses
import math

from arcball_hid import arcball
from arcball_hid.pointer.clutch import BEGIN, END, Clutch
from arcball_hid.pointer.settings import PointerSettings

Quat = tuple[float, float, float, float]


class EncoderTurns:
    """The encoder sessions of one device and the orientations they give."""

    __slots__ = ("encoders", "detent", "clutch", "base", "q0", "turns")

    def __init__(self, settings: PointerSettings, totals: tuple[int, ...], orientation: Quat) -> None:
        self.encoders = settings.encoder[:len(totals)]
        self.detent = math.radians(settings.constraint.detent_deg)
        self.clutch = Clutch(dataclasses.replace(settings.drag, start_counts=1), mode="clutch")
        self.turns = 0  # sessions begun
        self.rebase(totals, orientation)

    @property
    def turning(self) -> bool:
        return self.clutch.dragging

    def rebase(self, totals: tuple[int, ...], orientation: Quat) -> None:
        """The next session starts from ``totals`` and ``orientation``."""
        self.base = totals
        self.q0 = orientation

    def feed(self, t: int, totals: tuple[int, ...], moved: bool, ball: arcball.Arcball) -> None:
        """One report's encoder totals (``moved``: any of them changed): turn ``ball``."""
        displacement = max((abs(a - b) for a, b in zip(totals, self.base)), default=0)
        event = self.clutch.update(t, (), moved, displacement)
        if event == BEGIN:
            self.q0 = ball.orientation
            self.turns += 1
        if self.clutch.dragging and moved:
            ball.set_orientation(self.orientation(totals))
        elif event == END:
            self.rebase(totals, ball.orientation)

    def rest_end(self) -> int | None:
        """When the session in progress ends if no turn comes first (None: no session)."""
        return self.clutch.rest_end()

    def end_rest(self, t: int, totals: tuple[int, ...], orientation: Quat) -> None:
        """The session rested until ``t`` (``rest_end()``): it ends there."""
        self.clutch.tick(t)
        self.rebase(totals, orientation)

    def cancel(self) -> None:
        self.clutch.cancel()

    def orientation(self, totals: tuple[int, ...]) -> Quat:
        """The session's start orientation turned by each encoder's count since the start."""
        q0 = self.q0
        q = q0
        detent = self.detent
        for enc, total, base in zip(self.encoders, totals, self.base):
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
