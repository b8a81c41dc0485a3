"""Every declared test device drives the pointer stage: bytes -> decoder -> pipeline -> orientation.

libinput's way (``litest_add(test, LITEST_TRACKBALL, LITEST_ANY)``): one behaviour,
run on every device that has the feature it needs, read off the declarations in
``tests/devices`` (``AXES``, ``BUTTONS``, ``fake_report``) and their descriptors.
Each report is packed by the declaration and decoded by the real
``PointerDecoder``; what is expected comes from a plain ``Arcball`` or from the
geometry of the circle, not from the pipeline.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from devices import ALL_DEVICES
from arcball_hid import arcball
from arcball_hid.config import load_profile
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.pointer.pipeline import Pipeline
from arcball_hid.reports import RawReport

CPR = 2000.0  # counts per radius for the relative devices


def with_features(*axes: str, buttons: bool = False) -> list[type]:
    return [cls for cls in ALL_DEVICES if set(axes) <= set(cls.AXES) and (cls.BUTTONS >= 1 or not buttons)]


RELATIVE = with_features("dx", "dy", buttons=True)
ABSOLUTE = [cls for cls in with_features("x", "y", buttons=True) if "dx" not in cls.AXES]
DIALS = [cls for cls in ALL_DEVICES if any(a.startswith("dial") for a in cls.AXES)]
WHEELS = with_features("wheel")


class Device:
    """A declared device behind its real decoder, feeding a pipeline at 1 kHz."""

    def __init__(self, cls: type, settings) -> None:
        self.dev = cls()
        self.decoder = PointerDecoder(cls.descriptor())
        self.pipe = Pipeline(cls.NAME, self.decoder.axes, settings)
        self.t = 0

    def send(self, **values) -> None:
        self.t += 1000
        report = self.decoder.decode(RawReport(t_us=self.t, data=self.dev.fake_report(**values)))
        assert report is not None, "the declaration's report does not decode"
        self.pipe.feed(report)

    def step_limit(self, axis: str) -> int:
        """The largest value one report can carry on ``axis`` (its logical maximum)."""
        return self.decoder.axes[axis].logical_max


def predicted(x: float, y: float) -> tuple[float, float, float, float]:
    """What a plain Arcball gives for a drag from the center to (x, y) radii."""
    ball = arcball.Arcball(wrap=True)
    ball.begin(0.0, 0.0)
    return ball.drag(x, y)


@pytest.mark.parametrize("cls", RELATIVE, ids=lambda c: c.__name__)
@pytest.mark.parametrize("direction", ["right", "up"])
def test_held_button_drag_turns_as_the_arcball_predicts(cls, direction):
    """N counts with button 1 held, then a rest past settle_ms: to the right, a turn about +y;
    up (HID dy negative), about -x; by exactly the Arcball's angle for N / CPR radii."""
    d = Device(cls, dataclasses.replace(load_profile("mouse"), counts_per_radius=CPR))
    n, step = 600, min(10, d.step_limit("dx"))
    move = {"right": dict(dx=step), "up": dict(dy=-step)}[direction]
    for _ in range(n // step):
        d.send(buttons=(1,), **move)
    for _ in range(40):
        d.send(buttons=(1,))
    q = d.pipe.orientation.q
    want = predicted(n / CPR, 0.0) if direction == "right" else predicted(0.0, n / CPR)
    assert q == want
    angle = 2 * math.acos(q[0])
    assert angle == pytest.approx(2 * math.asin(n / CPR), abs=1e-12)  # half-length arcs: twice the arc
    axis = [c / math.sin(angle / 2) for c in q[1:]]
    assert axis == pytest.approx([0.0, 1.0, 0.0] if direction == "right" else [-1.0, 0.0, 0.0], abs=1e-12)
    d.send()  # release: the drag ends where it was
    assert not d.pipe.orientation.dragging and d.pipe.orientation.q == want


@pytest.mark.parametrize("cls", RELATIVE, ids=lambda c: c.__name__)
def test_motion_without_a_drag_button_turns_nothing(cls):
    d = Device(cls, dataclasses.replace(load_profile("mouse"), counts_per_radius=CPR))
    step = min(10, d.step_limit("dx"))
    for _ in range(50):
        d.send(dx=step, dy=-step)
    assert d.pipe.orientation.q == arcball.IDENTITY and d.pipe.status()["counts"] == [50 * step, 50 * step]


def rim_points(decoder: PointerDecoder) -> dict[str, tuple[tuple[int, int], tuple[float, float, float]]]:
    """Logical positions on an absolute device and the sphere points they must map to: the
    circle is inscribed in the active area, so its center is the sphere's front and the
    middles of its edges are rim points (a square area: the circle touches all four)."""
    x, y = decoder.axes["x"], decoder.axes["y"]
    mx, my = (x.logical_min + x.logical_max) // 2, (y.logical_min + y.logical_max) // 2
    half = math.sqrt(0.75)
    qx = mx + (x.logical_max - x.logical_min) // 4  # halfway from the center to the right edge
    return {
        "center": ((mx, my), (0.0, 0.0, 1.0)),
        "right edge": ((x.logical_max, my), (1.0, 0.0, 0.0)),
        "top edge": ((mx, y.logical_min), (0.0, 1.0, 0.0)),  # HID y grows downward
        "left edge": ((x.logical_min, my), (-1.0, 0.0, 0.0)),
        "halfway right": ((qx, my), (0.5, 0.0, half)),
    }


@pytest.mark.parametrize("cls", ABSOLUTE, ids=lambda c: c.__name__)
@pytest.mark.parametrize("target", ["right edge", "top edge", "left edge", "halfway right"])
def test_absolute_positions_map_to_the_predicted_sphere_points(cls, target):
    """Press at the center of the active area, move to ``target``: the drag's rubber-band arc
    runs from the front of the sphere to the predicted point (within one count)."""
    d = Device(cls, load_profile("tablet"))
    points = rim_points(d.decoder)
    x, y = d.decoder.axes["x"], d.decoder.axes["y"]
    assert (x.logical_max - x.logical_min) == (y.logical_max - y.logical_min), "a square active area"
    one_count = 2.0 / (x.logical_max - x.logical_min)
    (cx, cy), front = points["center"]
    (tx, ty), want = points[target]
    d.send(x=cx, y=cy)
    d.send(buttons=(1,), x=cx, y=cy)
    for i in range(1, 21):
        d.send(buttons=(1,), x=cx + (tx - cx) * i // 20, y=cy + (ty - cy) * i // 20)
    for _ in range(40):
        d.send(buttons=(1,), x=tx, y=ty)
    o = d.pipe.orientation
    assert o.dragging and o.arc is not None
    p0, p1 = o.arc
    assert p0 == pytest.approx(front, abs=one_count)
    assert p1 == pytest.approx(want, abs=2 * math.sqrt(one_count))  # near the rim z = sqrt(1 - r^2) is steep
    assert o.q == pytest.approx(arcball.quat_from_ball_points(p0, p1), abs=1e-12)


@pytest.mark.parametrize("cls", DIALS, ids=lambda c: c.__name__)
def test_each_dial_turns_about_its_configured_axis(cls):
    """Every dial with an ``[[encoder]]`` entry: N counts turn the object by N / counts_per_turn
    of degrees_per_turn about that entry's axis; dials past the entries turn nothing."""
    settings = load_profile("encoders")
    dials = [a for a in cls.AXES if a.startswith("dial")]
    for i, name in enumerate(dials):
        d = Device(cls, settings)
        info = d.decoder.axes[name]
        values = [0] * len(dials)
        n = 12
        if info.relative:
            for _ in range(n):
                values[i] = 1
                d.send(dials=tuple(values))
        else:  # an absolute (wrapping) dial: the first report is its reference
            d.send(dials=tuple(values))
            for k in range(1, n + 1):
                values[i] = k
                d.send(dials=tuple(values))
        q = d.pipe.orientation.q
        if i >= len(settings.encoder):
            assert q == arcball.IDENTITY
            continue
        enc = settings.encoder[i]
        angle = math.radians(enc.degrees_per_turn) * n / enc.counts_per_turn
        assert q == pytest.approx(arcball.quat_from_axis_angle(enc.axis, -angle if enc.invert else angle), abs=1e-12)
        assert d.pipe.orientation.dragging  # the encoder session is in progress


@pytest.mark.parametrize("cls", WHEELS, ids=lambda c: c.__name__)
def test_a_wheel_alone_turns_nothing(cls):
    """The wheel is decoded (``PointerReport.wheel``) but is no input of the pointer stage."""
    d = Device(cls, dataclasses.replace(load_profile("mouse"), counts_per_radius=CPR))
    for _ in range(30):
        d.send(buttons=(1,), wheel=1)
    assert d.pipe.orientation.q == arcball.IDENTITY and d.pipe.status()["counts"] == [0, 0]


def test_every_declared_device_is_driven_by_some_behaviour():
    """A new declaration with pointer axes cannot slip past these tests unnoticed."""
    covered = set(RELATIVE) | set(ABSOLUTE) | set(DIALS)
    assert covered == set(ALL_DEVICES)
