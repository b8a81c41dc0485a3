"""The pointer stage's settings: frozen dataclasses, pure (no TOML, no files).

Every setting has exactly one home, a field here, with its default, allowed
values and one-line description in the field's metadata (``setting()``).  The
config loader (``arcball_hid.config``) checks TOML tables against these fields
and builds the dataclasses; the pointer stages only read them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

AXIS_SETS = ("view", "body", "world", "config")
DRAG_MODES = ("button", "clutch")
ENCODER_FRAMES = ("view", "body")


def setting(default: Any, doc: str, *, choices: tuple[Any, ...] | None = None,
             min: float | None = None, max: float | None = None,
             min_exclusive: bool = False, length: int | None = None,
             unit: bool = False) -> Any:
    """A dataclass field carrying what the parser needs to check its value."""
    meta = {"doc": doc, "choices": choices, "min": min, "max": max,
            "min_exclusive": min_exclusive, "length": length, "unit": unit}
    if isinstance(default, (list, dict)):
        raise TypeError("mutable default")  # pragma: no cover - programming error
    return field(default=default, metadata=meta)


def nested(cls: type, doc: str) -> Any:
    return field(default_factory=cls, metadata={"doc": doc})


@dataclass(frozen=True, slots=True)
class FilterSettings:
    """``[device.filter]``: jitter removal on the cursor position (filters.py)."""

    enabled: bool = setting(True, "run the 1-euro filter (false = raw position, no lag at all)")
    min_cutoff_hz: float = setting(30.0, "1-euro cutoff at zero speed (lower = less jitter, more lag when slow)",
                                    min=0.0, min_exclusive=True)
    beta: float = setting(1000.0, "1-euro speed coefficient, per radius/second (higher = less lag when fast)",
                           min=0.0)
    d_cutoff_hz: float = setting(50.0, "cutoff of the speed estimate the 1-euro filter uses",
                                  min=0.0, min_exclusive=True)
    dead_band: int = setting(2, "counts the position must move before the output follows (0 = off); "
                              "steady motion is then followed count by count (steps within settle_ms)", min=0)
    settle_ms: float = setting(30.0, "after this long without new counts the output snaps to the exact position",
                                min=0.0)


@dataclass(frozen=True, slots=True)
class DragSettings:
    """``[device.drag]``: when a drag (one Arcball arc) begins and ends (clutch.py)."""

    mode: str = setting("button", "button = drag while a drag button is held (mouse style); "
                         "clutch = motion after rest begins a drag, rest ends it (trackball)", choices=DRAG_MODES)
    buttons: tuple[int, ...] = setting((1,), "HID button numbers (1 = primary) that drag in button mode")
    rest_ms: float = setting(250.0, "clutch: this long without motion ends the drag", min=0.0, min_exclusive=True)
    start_counts: int = setting(3, "clutch: counts of motion (beyond the dead band) that begin a drag", min=1)
    return_to_center: bool = setting(False, "the cursor returns to the circle's center when a drag ends")


@dataclass(frozen=True, slots=True)
class ConstraintSettings:
    """``[device.constraint]``: rotation about one axis (the paper's constraint mode)."""

    axes: str = setting("view", "axis set of the persistent constraint toggle", choices=AXIS_SETS)
    config_axes: tuple[tuple[float, float, float], ...] = setting(
        ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
        "the \"config\" axis set: axes in view coordinates (x right, y up, z toward the viewer)", length=3)
    world_orientation: tuple[float, float, float, float] = setting(
        (1.0, 0.0, 0.0, 0.0), "the world frame as a quaternion (w, x, y, z) in view coordinates "
        "(identity = world axes are the view axes)", length=4, unit=True)
    persistent: bool = setting(False, "start with the persistent constraint on")
    toggle_button: int = setting(0, "button that toggles the persistent constraint (0 = none)", min=0)
    view_button: int = setting(0, "modifier button: held at drag start, constrain to the view axes (0 = none)",
                                min=0)
    body_button: int = setting(0, "modifier button for the body axes (0 = none)", min=0)
    world_button: int = setting(0, "modifier button for the world axes (0 = none)", min=0)
    config_button: int = setting(0, "modifier button for the config axes (0 = none)", min=0)
    detent_deg: float = setting(0.0, "snap the drag's angle to multiples of this (0 = off)", min=0.0, max=180.0)


@dataclass(frozen=True, slots=True)
class EncoderSettings:
    """One ``[[device.encoder]]``: an encoder of an encoder box (dial0, dial1, ... in order)."""

    axis: tuple[float, float, float] = setting((0.0, 0.0, 1.0), "axis this encoder turns about (right-handed: "
                                                "positive counts turn counter-clockwise seen from its tip)",
                                                length=3, unit=True)
    frame: str = setting("view", "view = the axis is fixed to the screen; body = it turns with the object",
                          choices=ENCODER_FRAMES)
    counts_per_turn: int = setting(96, "encoder counts per knob revolution", min=1)
    degrees_per_turn: float = setting(360.0, "object rotation per knob revolution", min=0.0, min_exclusive=True)
    invert: bool = setting(False, "reverse the sense of rotation")


@dataclass(frozen=True, slots=True)
class PointerSettings:
    """The pointer stage of one device: counts -> cursor -> Arcball (pipeline.py)."""

    # Upper bounds far past any real sensor or hand, so the counts per radius stay finite.
    cpi: int = setting(1000, "sensor counts per inch (used when counts_per_radius = 0)", min=1, max=1_000_000)
    radius_mm: float = setting(50.8, "how far the hand moves for one radius of the virtual sphere",
                                min=0.0, min_exclusive=True, max=10_000.0)
    counts_per_radius: float = setting(0.0, "counts for one radius; 0 = cpi * radius_mm / 25.4 "
                                        "(tablets: 0 = half the shorter side)", min=0.0, max=1e12)
    swap_xy: bool = setting(False, "exchange the sensor's x and y")
    invert_x: bool = setting(False, "reverse x (after the swap)")
    invert_y: bool = setting(False, "reverse y (after the swap; HID y down is already turned up)")
    rotation_deg: float = setting(0.0, "rotation of the sensor frame, counter-clockwise, after swap/invert",
                                   min=-360.0, max=360.0)
    wrap: bool = setting(True, "the paper's wrap-around: leaving the circle re-enters at the opposite point")
    fill_lost: bool = setting(False, "relative devices: repeat the next delta for each report the transport "
                               "says was lost (an estimate, counted in status)")
    filter: FilterSettings = nested(FilterSettings, "jitter filter")
    drag: DragSettings = nested(DragSettings, "drag sessions")
    constraint: ConstraintSettings = nested(ConstraintSettings, "constraints and detents")
    encoder: tuple[EncoderSettings, ...] = setting(
        # Positive counts (a knob turned clockwise) tilt the front up, pan it right,
        # roll the top to the right: right-handed turns about -x, +y and -z.
        (EncoderSettings(axis=(-1.0, 0.0, 0.0)), EncoderSettings(axis=(0.0, 1.0, 0.0)),
         EncoderSettings(axis=(0.0, 0.0, -1.0))),
        "encoder boxes: one table per encoder, in dial order")

    def radius_counts(self) -> float:
        """Counts per radius for relative devices (the configured value or cpi * radius_mm / 25.4)."""
        if self.counts_per_radius > 0:
            return float(self.counts_per_radius)
        return self.cpi * self.radius_mm / 25.4
