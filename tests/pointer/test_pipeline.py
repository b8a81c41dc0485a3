"""The pointer stage end to end: reports in, orientations out, for each device kind."""

from __future__ import annotations

import dataclasses
import math
import random

import pytest

from devices.axes import CTR, ENC, REL, TAB, TAB_MM
from arcball_hid import arcball
from arcball_hid.config import ConstraintSettings, DragSettings, EncoderSettings, FilterSettings, \
    PointerSettings, load_profile
from arcball_hid.pointer.pipeline import Pipeline
from arcball_hid.reports import PointerReport


FRONT = (0.0, 0.0, 1.0)
CLEAN = FilterSettings(enabled=False, dead_band=0)


def deg(a, b) -> float:
    return math.degrees(arcball.quat_angle(a, b))


def front(q):
    return arcball.quat_rotate(q, FRONT)


class Driver:
    """Feeds a pipeline reports at a fixed rate (the device's clock, in microseconds)."""

    def __init__(self, pipe: Pipeline, rate_hz: int = 1000) -> None:
        self.pipe = pipe
        self.dt = 1_000_000 // rate_hz
        self.t = 0
        self.outs = []

    def report(self, **kw):
        self.t += self.dt
        o = self.pipe.feed(PointerReport(t_us=self.t, **kw))
        if o is not None:
            self.outs.append(o)
        return o

    def rest(self, ms: int, **kw):
        for _ in range(ms * 1000 // self.dt):
            self.report(**kw)


def mouse(**kw) -> Pipeline:
    settings = dataclasses.replace(load_profile("mouse"), counts_per_radius=2000.0, **kw)
    return Pipeline("mouse", REL, settings)


def drag_rel(d: Driver, path, buttons=(1,)):
    """Drag along integer (dx, dy) HID steps with buttons held, then release."""
    for dx, dy in path:
        d.report(buttons=buttons, dx=dx, dy=dy)
    d.report(buttons=(), dx=0, dy=0)


# ---------------------------------------------------------------- the y-direction convention


def assert_turned(q, direction):
    f = front(q)
    if direction == "right":
        assert f[0] > 0.1 and abs(f[1]) < 1e-9
    else:
        assert f[1] > 0.1 and abs(f[0]) < 1e-9


@pytest.mark.parametrize("direction, dx, dy", [("right", 10, 0), ("up", 0, -10)])
def test_mouse_right_turns_front_right_up_turns_it_up(direction, dx, dy):
    d = Driver(mouse())
    drag_rel(d, [(dx, dy)] * 50)
    assert_turned(d.pipe.orientation.q, direction)


@pytest.mark.parametrize("direction, dx, dy", [("right", 10, 0), ("up", 0, -10)])
def test_trackball_right_turns_front_right_up_turns_it_up(direction, dx, dy):
    # HID y grows downward: rolling the ball away from you (up) reports negative dy.
    pipe = Pipeline("ball", REL, dataclasses.replace(load_profile("trackball"), counts_per_radius=2000.0))
    d = Driver(pipe)
    for _ in range(50):
        d.report(dx=dx, dy=dy)
    d.rest(400)
    assert not pipe.arcball.dragging  # the clutch ended the drag
    assert_turned(pipe.orientation.q, direction)


@pytest.mark.parametrize("direction, x, y", [("right", 2500, 2000), ("up", 2000, 1500)])
def test_tablet_right_turns_front_right_up_turns_it_up(direction, x, y):
    pipe = Pipeline("tablet", TAB, load_profile("tablet"))
    d = Driver(pipe)
    d.report(x=2000, y=2000)            # hovering at the center
    d.report(buttons=(1,), x=2000, y=2000)
    for i in range(1, 51):
        d.report(buttons=(1,), x=2000 + (x - 2000) * i // 50, y=2000 + (y - 2000) * i // 50)
    d.report(buttons=(), x=x, y=y)
    assert_turned(pipe.orientation.q, direction)
    # The circle is inscribed in the tablet: half the side is one radius.
    assert pipe.frame.counts_per_radius == 2000.0


@pytest.mark.parametrize("direction, knob", [("right", 1), ("up", 0)])
def test_encoder_box_right_knob_turns_right_tilt_knob_turns_up(direction, knob):
    pipe = Pipeline("knobs", ENC, load_profile("encoders"))
    d = Driver(pipe)
    for _ in range(8):
        dials = [0, 0, 0]
        dials[knob] = 1
        d.report(dials=tuple(dials))
    assert_turned(pipe.orientation.q, direction)
    assert deg(pipe.orientation.q, arcball.IDENTITY) == pytest.approx(8 * 360 / 96)


def test_counter_firmware_right_and_up():
    pipe = Pipeline("ctr", CTR, dataclasses.replace(load_profile("trackball"), counts_per_radius=2000.0))
    d = Driver(pipe)
    for i in range(51):
        d.report(x=100 + 10 * i, y=-5)
    d.rest(400)
    assert_turned(pipe.orientation.q, "right")


# ---------------------------------------------------------------- sensitivity and exactness


def test_one_radius_of_counts_is_half_a_turn_of_arc():
    # Center to rim is a 90 degree arc, which the paper's half-length arcs make 180 degrees.
    d = Driver(mouse(filter=CLEAN))
    drag_rel(d, [(20, 0)] * 100)
    assert deg(d.pipe.orientation.q, arcball.IDENTITY) == pytest.approx(180.0)


def test_sensitivity_from_cpi_and_size():
    settings = dataclasses.replace(load_profile("mouse"), cpi=800, radius_mm=25.4, filter=CLEAN)
    d = Driver(Pipeline("m", REL, settings))
    drag_rel(d, [(8, 0)] * 100)  # 800 counts = one inch = one radius
    assert deg(d.pipe.orientation.q, arcball.IDENTITY) == pytest.approx(180.0)


def test_closed_loop_restores_start_orientation_clean():
    rng = random.Random(3)
    d = Driver(mouse(filter=FilterSettings()))  # filters on: the release is still exact
    path = [(rng.randint(-9, 9), rng.randint(-9, 9)) for _ in range(500)]
    back = [(-dx, -dy) for dx, dy in reversed(path)]
    start = d.pipe.orientation.q
    for dx, dy in path + back:
        d.report(buttons=(1,), dx=dx, dy=dy)
    d.rest(50, buttons=(1,))
    assert d.pipe.arcball.dragging
    assert deg(d.pipe.orientation.q, start) < 1e-9
    d.report()
    assert deg(d.pipe.orientation.q, start) < 1e-9


def test_counter_loop_under_heavy_loss_restores_exactly():
    """Absolute counters: 30 % of reports lost, the loop still closes exactly."""
    rng = random.Random(11)
    pipe = Pipeline("ctr", CTR, dataclasses.replace(load_profile("trackball"), counts_per_radius=2000.0))
    d = Driver(pipe)
    pos = [0]
    for _ in range(400):
        pos.append(pos[-1] + rng.randint(0, 12))
    pos += list(reversed(pos))
    d.report(x=0, y=0)
    start = pipe.orientation.q
    for i, p in enumerate(pos):
        if i == 0 or rng.random() > 0.3:
            d.report(x=(p + 32768) % 65536 - 32768, y=(-p // 2 + 32768) % 65536 - 32768)
    d.rest(50, x=0, y=0)
    assert deg(pipe.orientation.q, start) < 1e-9


def test_rest_jitter_during_drag_no_motion_no_drift():
    """+-1 count of sensor jitter for 20 s with the button held: the orientation never moves."""
    rng = random.Random(2)
    d = Driver(mouse())
    for _ in range(100):
        d.report(buttons=(1,), dx=5, dy=0)
    d.rest(100, buttons=(1,))
    at_rest = d.pipe.orientation.q
    pos = (0, 0)
    for _ in range(20_000):
        target = (rng.randint(-1, 1), rng.randint(-1, 1))
        d.report(buttons=(1,), dx=target[0] - pos[0], dy=target[1] - pos[1])
        pos = target
    assert d.pipe.orientation.q == at_rest


def test_wrap_around_is_unlimited_and_continuous():
    def steps(wrap, n):
        d = Driver(mouse(filter=CLEAN, wrap=wrap))
        qs = []
        for _ in range(n):
            d.report(buttons=(1,), dx=2, dy=1)
            qs.append(d.pipe.orientation.q)
        return [deg(a, b) for a, b in zip(qs, qs[1:])]

    # A step of s radii moves the sphere point by at most sqrt(2 s) of arc on each side of the
    # rim (the mapping is steepest there): re-entering at the opposite point adds no jump.
    s = math.hypot(2, 1) / 2000
    wrapped = steps(True, 10_000)  # 11 radii along the diagonal
    assert max(wrapped) <= math.degrees(2 * 2 * math.sqrt(2 * s))
    assert max(steps(False, 894)) < max(wrapped)  # (the bound is not loose: the rim is that steep)
    assert sum(wrapped) > 5 * 360  # far more than one drag could turn without wrap-around


def test_no_wrap_stops_at_the_silhouette():
    d = Driver(mouse(filter=CLEAN, wrap=False))
    drag_rel(d, [(20, 0)] * 300)  # 3 radii right: the cursor stays on the silhouette
    assert deg(d.pipe.orientation.q, arcball.IDENTITY) == pytest.approx(180.0)


# ---------------------------------------------------------------- constraints and detents


def rotation_axis(q):
    v = q[1:]
    n = math.sqrt(sum(c * c for c in v))
    return tuple(c / n for c in v)


def test_modifier_button_constrains_to_nearest_view_axis():
    d = Driver(mouse(filter=CLEAN))  # mouse profile: button 2 = view axes
    for _ in range(10):
        d.report(dx=30, dy=0)       # hover to the right: nearest view arc is the y axis' great circle
    d.report(buttons=(2,))
    drag_rel(d, [(5, -7)] * 40, buttons=(1, 2))
    ax = rotation_axis(d.pipe.orientation.q)
    assert abs(abs(ax[1]) - 1.0) < 1e-12
    assert d.outs[-2].axis is not None and abs(d.outs[-2].axis[1]) == 1.0


def test_body_axes_follow_the_object():
    q90 = arcball.quat_from_axis_angle((0.0, 0.0, 1.0), math.pi / 2)  # body x now points up
    settings = dataclasses.replace(load_profile("mouse"), counts_per_radius=2000.0, filter=CLEAN,
                                   constraint=ConstraintSettings(body_button=3))
    pipe = Pipeline("m", REL, settings, orientation=q90)
    d = Driver(pipe)
    d.report(dx=600, dy=0)  # hover right of the center: the nearest body arc is about body x (= view y)
    drag_rel(d, [(10, 0)] * 30, buttons=(1, 3))
    turn = arcball.quat_mul(pipe.orientation.q, arcball.quat_conjugate(q90))
    ax = rotation_axis(turn)
    assert abs(abs(ax[1]) - 1.0) < 1e-9


def test_world_and_config_axes():
    tilt = arcball.quat_from_axis_angle((1.0, 0.0, 0.0), math.radians(30))
    world = ConstraintSettings(world_button=2, world_orientation=tilt)
    d = Driver(Pipeline("m", REL, dataclasses.replace(load_profile("mouse"), counts_per_radius=2000.0,
                                                      filter=CLEAN, constraint=world)))
    d.report(dx=1600, dy=0)  # hover well right of the center: the nearest world arc is about world y
    drag_rel(d, [(10, 0)] * 30, buttons=(1, 2))
    ax = rotation_axis(d.pipe.orientation.q)
    world_y = arcball.quat_rotate(tilt, (0.0, 1.0, 0.0))
    assert abs(abs(sum(a * b for a, b in zip(ax, world_y))) - 1.0) < 1e-9

    diag = (2 ** -0.5, 2 ** -0.5, 0.0)
    cfg = ConstraintSettings(config_button=2, config_axes=(diag,))
    d = Driver(Pipeline("m", REL, dataclasses.replace(load_profile("mouse"), filter=CLEAN, constraint=cfg)))
    drag_rel(d, [(10, 3)] * 30, buttons=(1, 2))
    ax = rotation_axis(d.pipe.orientation.q)
    assert abs(abs(sum(a * b for a, b in zip(ax, diag))) - 1.0) < 1e-9


def test_persistent_toggle():
    settings = dataclasses.replace(load_profile("trackball"), counts_per_radius=2000.0, filter=CLEAN)
    pipe = Pipeline("ball", REL, settings)
    d = Driver(pipe)
    d.report(buttons=(3,))   # toggle on (trackball profile: button 3)
    d.report(buttons=())
    assert pipe.persistent
    for _ in range(30):
        d.report(dx=7, dy=-3)
    assert pipe.arcball.axis is not None and pipe.status()["constraint"] == "view"
    d.rest(400)
    d.report(buttons=(3,))   # toggle off
    d.report(buttons=())
    for _ in range(30):
        d.report(dx=7, dy=-3)
    assert pipe.arcball.axis is None and pipe.status()["toggles"] == 2


def test_detents_snap_the_angle():
    settings = dataclasses.replace(load_profile("mouse"), filter=CLEAN,
                                   constraint=ConstraintSettings(detent_deg=15.0))
    d = Driver(Pipeline("m", REL, settings))
    drag_rel(d, [(7, 0)] * 37)
    angle = deg(d.pipe.orientation.q, arcball.IDENTITY)
    assert angle % 15 == pytest.approx(0, abs=1e-6) or angle % 15 == pytest.approx(15, abs=1e-6)
    assert angle > 0


def test_each_encoder_turns_about_its_own_axis_and_back_exactly():
    enc = (EncoderSettings(axis=(1.0, 0.0, 0.0), counts_per_turn=24),
           EncoderSettings(axis=(0.0, 0.0, 1.0), counts_per_turn=24, frame="body"))
    settings = dataclasses.replace(load_profile("encoders"), encoder=enc)
    pipe = Pipeline("knobs", {k: ENC[k] for k in ("dial0", "dial1")}, settings)
    d = Driver(pipe)
    for _ in range(6):
        d.report(dials=(1, 0))
    assert rotation_axis(pipe.orientation.q) == pytest.approx((1.0, 0.0, 0.0))
    assert deg(pipe.orientation.q, arcball.IDENTITY) == pytest.approx(90.0)
    d.rest(400)
    q1 = pipe.orientation.q
    for _ in range(3):
        d.report(dials=(0, 1))
    turn = arcball.quat_mul(pipe.orientation.q, arcball.quat_conjugate(q1))
    body_z = arcball.quat_rotate(q1, (0.0, 0.0, 1.0))  # the body frame turned with the object
    assert rotation_axis(turn) == pytest.approx(body_z)
    for _ in range(3):
        d.report(dials=(0, -1))
    assert pipe.orientation.q == pytest.approx(q1, abs=1e-15)


def test_encoder_detents():
    settings = dataclasses.replace(load_profile("encoders"), constraint=ConstraintSettings(detent_deg=15.0))
    d = Driver(Pipeline("knobs", ENC, settings))
    for _ in range(5):
        d.report(dials=(1, 0, 0))  # 5 * 3.75 = 18.75 degrees -> 15
    assert deg(d.pipe.orientation.q, arcball.IDENTITY) == pytest.approx(15.0)


# ---------------------------------------------------------------- sessions, losses, commands


def test_clutch_begins_at_rest_point_and_returns_to_center():
    settings = dataclasses.replace(load_profile("trackball"), counts_per_radius=2000.0)
    pipe = Pipeline("ball", REL, settings)
    d = Driver(pipe)
    for _ in range(100):
        d.report(dx=5, dy=0)
    d.rest(100)
    assert pipe.arcball.dragging
    # 500 counts from the rest point: exactly the rotation from center to 0.25 radii.
    p1 = arcball.map_to_sphere(0.25, 0.0, (0.0, 0.0), 1.0)
    expected = arcball.quat_normalize(arcball.quat_from_ball_points((0.0, 0.0, 1.0), p1))
    assert pipe.orientation.q == pytest.approx(expected, abs=1e-15)
    d.rest(300)
    assert not pipe.arcball.dragging and pipe.tracker.counts() == (0, 0)  # back at the center
    assert pipe.status()["drags"] == 1


def test_tick_ends_a_rested_drag_without_reports():
    settings = dataclasses.replace(load_profile("trackball"), counts_per_radius=2000.0)
    pipe = Pipeline("ball", REL, settings)
    d = Driver(pipe)
    for _ in range(50):
        d.report(dx=5, dy=1)
    assert pipe.arcball.dragging
    o = pipe.tick(d.t + 40_000)     # the filter settles exactly
    assert o is not None and o.dragging
    o = pipe.tick(d.t + 300_000)    # rest ends the drag
    assert o is not None and not o.dragging


@pytest.mark.parametrize("stall_ms", [40, 300])
@pytest.mark.parametrize("profile", ["trackball", "mouse"])
def test_a_tick_ahead_of_late_reports_does_not_freeze_the_output(stall_ms, profile):
    """The daemon ticks at "last report time + host time since"; when the host reads a backlog
    late (a stall of the writer or of the machine), that tick time runs ahead of the device
    times of the reports still to come.  The settle snap (40 ms) or the rest end and return to
    center (300 ms) at the tick must not make those reports look reordered to the 1-euro
    filter: each one moves the ball, so each one changes the orientation.
    (Before the fix the output froze until device time passed the tick: at 8 kHz, 320 reports
    without a new orientation for 40 ms, the daemon bench's "39482 of 40000 published".)"""
    settings = dataclasses.replace(load_profile(profile), counts_per_radius=2000.0)
    pipe = Pipeline("ball", REL, settings)
    d = Driver(pipe, rate_hz=8000)
    for i in range(800):
        d.report(dx=3, dy=i % 2, buttons=(1,))
    assert pipe.tick(d.t + stall_ms * 1000) is not None  # settled (40 ms) or ended (300 ms, trackball)
    before = len(d.outs)
    for i in range(800):
        d.report(dx=3, dy=i % 2, buttons=(1,))  # the backlog: device times from before the tick
    assert len(d.outs) - before == 800
    assert pipe.orientation.dragging


def test_losses_counted_and_filled():
    settings = dataclasses.replace(load_profile("mouse"), filter=CLEAN, fill_lost=True)
    pipe = Pipeline("m", REL, settings)
    # The count and the estimate, both from the report after the gap.
    pipe.feed(PointerReport(t_us=1, dx=4, dy=0, lost_before=3))
    s = pipe.status()
    assert s["lost"] == 3 and s["filled"] == 3 and s["counts"] == [16, 0]
    plain = Pipeline("m", REL, dataclasses.replace(settings, fill_lost=False))
    plain.feed(PointerReport(t_us=1, dx=4, dy=0, lost_before=2))
    assert plain.status()["lost"] == 2 and plain.status()["filled"] == 0 and plain.status()["counts"] == [4, 0]
    plain.feed(PointerReport(t_us=2, dx=1, dy=0, late=True))  # a reordered frame turned up late: its loss is given back
    assert plain.status()["lost"] == 1


def test_a_late_report_replaces_the_estimate_of_its_loss():
    """fill_lost with a reordering transport: frames 2 and 3 of 1..4 swapped on the wire.
    Frame 3 arrives with a gap before it (frame 2 counted lost: estimated as frame 3's
    delta), then frame 2 arrives late: its real motion replaces the estimate, so the
    totals are exactly the device's and nothing is left estimated; without the
    correction frame 2's motion would count twice."""
    settings = dataclasses.replace(load_profile("mouse"), filter=CLEAN, fill_lost=True)
    deltas = {1: (5, 1), 2: (7, -2), 3: (3, 4), 4: (1, 1)}
    pipe = Pipeline("m", REL, settings)
    for seq, lost_before, late in ((1, 0, False), (3, 1, False), (2, 0, True), (4, 0, False)):
        dx, dy = deltas[seq]
        pipe.feed(PointerReport(t_us=seq * 1000, dx=dx, dy=dy, lost_before=lost_before, late=late))
        if seq == 3:  # (status counts are in the sphere frame: HID y grows downwards)
            assert pipe.status()["filled"] == 1 and pipe.status()["counts"] == [5 + 3 + 3, -(1 + 4 + 4)]
    s = pipe.status()
    assert s["counts"] == [sum(d[0] for d in deltas.values()), -sum(d[1] for d in deltas.values())]
    assert s["filled"] == 0 and s["lost"] == 0
    # A real loss among them keeps its estimate: 2 lost for good, 3 late after 4.
    pipe = Pipeline("m", REL, settings)
    for seq, lost_before, late in ((1, 0, False), (4, 2, False), (3, 0, True)):
        dx, dy = deltas[seq]
        pipe.feed(PointerReport(t_us=seq * 1000, dx=dx, dy=dy, lost_before=lost_before, late=late))
    assert pipe.status()["filled"] == 1  # frame 2, estimated as frame 4's delta
    assert pipe.status()["counts"] == [5 + 1 + 1 + 3, -(1 + 1 + 1 + 4)]


def test_set_orientation_reset_and_no_change_is_none():
    d = Driver(mouse())
    assert d.report() is None  # nothing changed
    o = d.pipe.set_orientation((2.0, 0.0, 0.0, 0.0), 5)
    assert o.q == (1.0, 0.0, 0.0, 0.0) and o.t_us == 5
    q = arcball.quat_from_axis_angle((0.0, 1.0, 0.0), 1.0)
    assert d.pipe.set_orientation(q, 6).q == pytest.approx(q)
    drag_rel(d, [(5, 5)] * 20)
    assert d.pipe.reset(7).q == (1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        d.pipe.set_orientation((0.0, 0.0, 0.0, 0.0), 8)


def test_garbage_values_never_publish_nan():
    rng = random.Random(9)
    pipes = [mouse(), Pipeline("c", CTR, load_profile("trackball")), Pipeline("t", TAB, load_profile("tablet")),
             Pipeline("k", ENC, load_profile("encoders"))]
    for pipe in pipes:
        t = 0
        for _ in range(3000):
            t += rng.choice((-500, 0, 1, 1000, 10**7))
            kw = {}
            if "dx" in pipe.axes:
                kw = {"dx": rng.randint(-32768, 32767), "dy": rng.choice((None, rng.randint(-32768, 32767)))}
            elif "x" in pipe.axes:
                kw = {"x": rng.randint(-40000, 40000), "y": rng.randint(-40000, 40000)}
            else:
                kw = {"dials": tuple(rng.randint(-127, 127) for _ in range(rng.randint(0, 4)))}
            o = pipe.feed(PointerReport(t_us=t, buttons=tuple(sorted(rng.sample(range(1, 6), rng.randint(0, 3)))),
                                        **kw))
            if rng.random() < 0.05:
                pipe.tick(t + rng.randint(0, 10**6))
            q = pipe.orientation.q
            assert all(math.isfinite(c) for c in q)
            assert abs(math.fsum(c * c for c in q) - 1.0) < 1e-9


def test_drag_settings_override_profile():
    settings = dataclasses.replace(load_profile("mouse"), filter=CLEAN, drag=DragSettings(buttons=(3,)))
    d = Driver(Pipeline("m", REL, settings))
    drag_rel(d, [(10, 0)] * 10, buttons=(1,))
    assert d.pipe.orientation.q == (1.0, 0.0, 0.0, 0.0)
    drag_rel(d, [(10, 0)] * 10, buttons=(3,))
    assert d.pipe.orientation.q != (1.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("dx_mm, dy_mm", [(67.5, 0.0), (0.0, -67.5)])
def test_tablet_circle_is_round_on_the_surface(dx_mm, dy_mm):
    """216 x 135 mm over 0..32767 on both axes: 67.5 mm right or up is the rim either way."""
    settings = dataclasses.replace(load_profile("tablet"), filter=CLEAN)
    pipe = Pipeline("tablet", TAB_MM, settings)
    d = Driver(pipe)
    cx, cy = 16383, 16383
    d.report(x=cx, y=cy)
    d.report(buttons=(1,), x=cx, y=cy)
    tx, ty = cx + round(dx_mm * 32767 / 216), cy + round(dy_mm * 32767 / 135)
    for i in range(1, 21):
        d.report(buttons=(1,), x=cx + (tx - cx) * i // 20, y=cy + (ty - cy) * i // 20)
    d.report(buttons=(), x=tx, y=ty)
    assert deg(pipe.orientation.q, arcball.IDENTITY) == pytest.approx(180.0, abs=0.5)


def test_rotated_sensor_frame():
    """A trackball sensor mounted a quarter turn round: its y motion is the user's x."""
    settings = dataclasses.replace(load_profile("mouse"), counts_per_radius=2000.0, filter=CLEAN,
                                   rotation_deg=90.0)
    d = Driver(Pipeline("ball", REL, settings))
    drag_rel(d, [(0, 10)] * 50)  # the sensor sees "down"; rotated 90 degrees ccw that is "right"
    assert_turned(d.pipe.orientation.q, "right")
    settings = dataclasses.replace(settings, rotation_deg=0.0, swap_xy=True)
    d = Driver(Pipeline("ball", REL, settings))
    drag_rel(d, [(0, 10)] * 50)  # swapped: the sensor's y is the cursor's x
    assert_turned(d.pipe.orientation.q, "right")


def test_clutch_without_return_to_center_keeps_the_cursor():
    settings = dataclasses.replace(load_profile("trackball"), counts_per_radius=2000.0,
                                   drag=DragSettings(mode="clutch", rest_ms=100, return_to_center=False))
    pipe = Pipeline("ball", REL, settings)
    d = Driver(pipe)
    for _ in range(40):
        d.report(dx=10, dy=0)
    d.rest(200)
    assert not pipe.arcball.dragging and pipe.tracker.counts() == (400, 0)


def test_hover_axis_highlights_the_arc_a_click_would_pick():
    settings = dataclasses.replace(load_profile("mouse"), counts_per_radius=2000.0, filter=CLEAN)
    pipe = Pipeline("m", REL, settings)
    d = Driver(pipe)
    d.report(dx=600, dy=0)
    assert pipe.hover_axis() is None                      # nothing armed: free rotation
    d.report(buttons=(2,))                                # the view-axes modifier held
    assert pipe.hover_axis() == (0.0, 1.0, 0.0)           # right of center: the y axis' arc
    assert pipe.status()["hover_axis"] == [0.0, 1.0, 0.0]
    d.report(buttons=(1, 2))
    assert pipe.arcball.dragging and pipe.hover_axis() == pipe.arcball.axis == (0.0, 1.0, 0.0)


def test_status_changes_no_state():
    """status() (hover_axis) is a getter: the Arcball's constraint stays as the last drag left it."""
    settings = dataclasses.replace(load_profile("mouse"), counts_per_radius=2000.0, filter=CLEAN,
                                   constraint=ConstraintSettings(view_button=2, persistent=True, axes="body"))
    pipe = Pipeline("m", REL, settings)
    d = Driver(pipe)
    d.report(dx=600, dy=-300)
    before = (pipe.arcball.axes, pipe.arcball.constrain, pipe.arcball.orientation, pipe.arcball.arc)
    status = pipe.status()
    assert status["hover_axis"] is not None               # a body axis is armed by the toggle
    d.report(buttons=(2,))
    assert pipe.status()["hover_axis"] == [0.0, 1.0, 0.0]  # the view modifier: y is nearest
    assert (pipe.arcball.axes, pipe.arcball.constrain, pipe.arcball.orientation, pipe.arcball.arc) == before


# ---------------------------------------------------------------- the constraint feedback (axes, hover)


def test_an_armed_constraint_publishes_its_axes_and_the_nearest_before_the_drag():
    settings = dataclasses.replace(load_profile("tablet"), counts_per_radius=1000.0, filter=CLEAN,
                                   constraint=ConstraintSettings(view_button=2))
    d = Driver(Pipeline("tab", TAB, settings))
    d.report(x=2000, y=2000)
    assert d.pipe.orientation.axes is None and d.pipe.orientation.hover is None
    o = d.report(x=2350, y=1450, buttons=(2,))  # cursor (0.35, 0.55) with the modifier held: armed
    assert o is not None and o.axes == arcball.VIEW_AXES
    picked = arcball.nearest_axis(arcball.map_to_sphere(0.35, 0.55, (0.0, 0.0), 1.0), arcball.VIEW_AXES)
    assert o.hover == arcball.VIEW_AXES[picked] == d.pipe.hover_axis()
    o = d.report(x=2350, y=1450, buttons=(1, 2))  # the drag begins on that axis
    assert o.axis == o.hover == arcball.VIEW_AXES[picked] and o.axes == arcball.VIEW_AXES
    d.report(x=2350, y=1450, buttons=())
    o = d.report(x=2360, y=1450, buttons=())
    assert d.pipe.orientation.axes is None and d.pipe.orientation.hover is None
