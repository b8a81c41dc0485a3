"""The pointer stage fed by the real simulated firmware, frame decoder and HID decoder.

firmware_sim plays a seeded gesture with known true counts; its wire bytes go
through ``framing.Decoder`` and ``PointerDecoder`` (in process: the frame faults
are the same bytes a pty would carry, and the pty path is tested by the serial
suite).  The reference is a plain ``Arcball`` on the true path.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from arcball_hid import arcball
from arcball_hid.config import load_profile
from arcball_hid.framing import Decoder, Hello, InputReport
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.pointer.pipeline import Pipeline
from arcball_hid.reports import RawReport
from firmware_sim import Faults, Firmware, Trackball, gestures
from firmware_sim.gestures import Gesture
from firmware_sim.truth import true_orientations

CPR = 2000
MODERATE = dict(drop=0.01, duplicate=0.005, reorder=0.001, corrupt=0.0167)
HARSH = {k: v * 5 for k, v in MODERATE.items()}


def framed(g: Gesture, lead: int = 100, tail: int = 200) -> Gesture:
    """A rest before the press (the device is plugged in first) and a held rest at the end."""
    pos = np.vstack([np.zeros((lead, 2)), g.position, np.repeat(g.position[-1:], tail, axis=0)])
    buttons = np.concatenate([np.zeros(lead, np.int64), np.ones(len(g.position) + tail, np.int64)])
    return Gesture(g.name, g.rate_hz, g.seed, pos, buttons, {})


def reference(counts, buttons):
    return true_orientations(counts, buttons, CPR)


def play(g: Gesture, absolute: bool, faults: dict, **settings):
    fw = Firmware(Trackball(absolute=absolute), g, Faults(seed=7, **faults))
    dec = Decoder()
    dec.receive_data(fw.stream())
    st = dataclasses.replace(load_profile("mouse"), counts_per_radius=float(CPR), **settings)
    ref = reference(fw.truth.counts, fw.truth.buttons)
    pipe, hid, errors = None, None, []
    for ev in dec.events_received():
        if isinstance(ev, Hello):
            hid = PointerDecoder(ev.descriptor)
            pipe = Pipeline("sim", hid.axes, st)
        elif isinstance(ev, InputReport):
            # Per frame, as the serial source passes them on: the gap before it (counted, and
            # estimated with fill_lost), or a late frame giving one back.
            pipe.feed(hid.decode(RawReport(ev.t_us, ev.data, lost_before=ev.lost_before, late=ev.late)))
            errors.append(math.degrees(arcball.quat_angle(pipe.orientation.q, ref[fw.truth.index_of(ev.seq)])))
    return fw, dec, pipe, ref, np.array(errors)


GESTURES = [("circle", dict(radius=800, hz=1.0)), ("lissajous", dict(radius=800, hz=1.0)),
            ("flick", dict(radius=2000, hold_s=0.1)), ("rim_drag", dict(radius=2000, overshoot=1.5))]


@pytest.mark.parametrize("name, params", GESTURES)
def test_absolute_counters_under_harsh_faults_end_exactly(name, params):
    g = framed(gestures.make(name, 1000, seed=3, **params))
    fw, dec, pipe, ref, err = play(g, True, HARSH)
    assert fw.injected["dropped"] > 0 and dec.counters["corrupt"] > 0
    assert math.degrees(arcball.quat_angle(pipe.orientation.q, ref[-1])) < 1e-6


@pytest.mark.parametrize("name, params", GESTURES)
def test_moderate_profile_rms_error(name, params):
    g = framed(gestures.make(name, 1000, seed=4, **params))
    *_, err = play(g, True, MODERATE)
    assert math.sqrt(np.mean(err ** 2)) <= 0.2


def test_relative_firmware_with_losses_counts_them_exactly_and_errs_by_what_was_lost():
    g = framed(gestures.make("circle", 1000, seed=5, radius=800, hz=1.0))
    fw, dec, pipe, ref, err = play(g, False, dict(drop=0.01))
    assert fw.injected["dropped"] > 5
    assert pipe.status()["lost"] == fw.injected["dropped"] == fw.expected["lost"]
    # The pipeline's end is exactly Arcball on the true path minus the lost deltas.
    kept = set(fw.delivered)
    deltas = np.diff(np.array(fw.truth.counts), axis=0, prepend=np.zeros((1, 2), np.int64))
    seen = np.cumsum([d if s in kept else (0, 0) for s, d in zip(fw.truth.seq, deltas)], axis=0)
    expected = reference(seen.tolist(), fw.truth.buttons)[-1]
    assert math.degrees(arcball.quat_angle(pipe.orientation.q, expected)) < 1e-9
    assert math.degrees(arcball.quat_angle(pipe.orientation.q, ref[-1])) > 1e-3  # the loss shows


def test_relative_fill_lost_reduces_the_error():
    g = framed(gestures.make("circle", 1000, seed=5, radius=800, hz=1.0))
    *_, plain = play(g, False, dict(drop=0.05))
    *_, filled = play(g, False, dict(drop=0.05), fill_lost=True)
    assert plain[-1] > 0.05 and filled[-1] < plain[-1] / 3


@pytest.mark.parametrize("drop", [0.0, 0.1, 0.3])
def test_closed_loops_restore_the_start(drop):
    for name, params in GESTURES[:2]:
        g = framed(gestures.make(name, 1000, seed=6, **params))
        _, _, pipe, _, _ = play(g, True, dict(drop=drop))
        assert math.degrees(arcball.quat_angle(pipe.orientation.q, (1.0, 0.0, 0.0, 0.0))) < 1e-9


def test_flick_reaches_ninety_percent_within_10_ms_of_the_truth():
    g = framed(gestures.make("flick", 1000, seed=1, radius=2000, flick_ms=50, hold_s=0.1))
    fw = Firmware(Trackball(absolute=True), g)
    dec = Decoder()
    dec.receive_data(fw.stream())
    ref = reference(fw.truth.counts, fw.truth.buttons)
    final = arcball.quat_angle(ref[-1], (1, 0, 0, 0))
    t_ref = next(t for t, q in zip(fw.truth.t_us, ref) if arcball.quat_angle(q, (1, 0, 0, 0)) >= 0.9 * final)
    hid = pipe = None
    t_pub = None
    for ev in dec.events_received():
        if isinstance(ev, Hello):
            hid = PointerDecoder(ev.descriptor)
            pipe = Pipeline("f", hid.axes, dataclasses.replace(load_profile("mouse"), counts_per_radius=2000.0))
        elif isinstance(ev, InputReport):
            pipe.feed(hid.decode_bytes(ev.data, ev.t_us))
            if t_pub is None and arcball.quat_angle(pipe.orientation.q, (1, 0, 0, 0)) >= 0.9 * final:
                t_pub = fw.truth.t_us[fw.truth.index_of(ev.seq)]
    assert t_pub is not None and t_pub - t_ref <= 10_000


def test_slow_sampling_device_20_hz():
    fine = gestures.make("lissajous", 1000, seed=2, radius=800, hz=0.5)
    coarse = Gesture("lissajous", 20, 2, fine.position[49::50].copy(), fine.buttons[49::50].copy(), {})
    fw, dec, pipe, ref, err = play(framed(coarse, lead=2, tail=4), True, MODERATE)
    assert math.degrees(arcball.quat_angle(pipe.orientation.q, ref[-1])) < 1e-6
    assert math.sqrt(np.mean(err ** 2)) <= 0.2
