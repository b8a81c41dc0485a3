"""firmware_sim: device models (checked against hid-tools), gestures, the firmware and its fault accounting.

hid-tools (the kernel HID maintainers' parser) is the oracle for our
descriptors and reports: every packed report is read back through its
ReportDescriptor, a differential test as in hid-tools' own test_rdesc.
"""

from __future__ import annotations

import numpy as np
import pytest
from hidtools.hid import ReportDescriptor
from hypothesis import given, settings
from hypothesis import strategies as st

from arcball_hid.framing import Decoder, Hello, InputReport
from firmware_sim import Encoders, Faults, Firmware, Tablet, Trackball, Vanish, Write, gestures
from firmware_sim.__main__ import main as firmware_main
from firmware_sim.capture import read_capture
from firmware_sim.faults import FRAME_FAULTS
from firmware_sim.spec import make_firmware

MODELS = [
    Trackball(),
    Trackball(cpi=1600, wheel=True),
    Trackball(absolute=True),
    Trackball(absolute=True, report_id=2),
    Encoders(1),
    Encoders(3, counts_per_rev=24),
    Encoders(2, absolute=True),
    Tablet(),
    Tablet(width_mm=300, height_mm=200, report_id=5),
]


def hid_values(model, report: bytes) -> dict[str, list[int]]:
    """Usage name -> values, as hid-tools reads ``report`` with the model's descriptor."""
    rdesc = ReportDescriptor.from_bytes(model.descriptor)
    parsed = rdesc.get(model.report_id or 0, len(report))
    assert parsed is not None, "hid-tools found no report of this ID and size"
    values: dict[str, list[int]] = {}
    for fld in parsed.fields:
        if not fld.is_const:
            values.setdefault(fld.usage_name, []).extend(fld.get_values(report))
    return values


def motion_of(model, report: bytes) -> tuple[int, ...]:
    v = hid_values(model, report)
    return tuple(v["Dial"]) if "Dial" in v else (v["X"][0], v["Y"][0])


@pytest.mark.parametrize("model", MODELS, ids=repr)
def test_descriptor_parses_and_reports_round_trip_through_hid_tools(model):
    rdesc = ReportDescriptor.from_bytes(model.descriptor)
    assert rdesc.bytes == list(model.descriptor)
    if model.absolute and not model.clamped:
        motion = tuple((40000 + 1234 * c) % 65536 for c in range(model.channels))
    elif model.clamped:
        motion = (0, 32767)
    else:
        motion = tuple((-1) ** c * (17 + c) for c in range(model.channels))
    report = model.pack(motion, buttons=0b101)
    assert motion_of(model, report) == motion
    buttons = [v for k, vals in hid_values(model, report).items() if k.startswith("B") for v in vals]
    assert buttons == [1, 0, 1][: model.buttons]
    if model.report_id is not None:
        assert report[0] == model.report_id


def test_trackball_descriptor_states_its_cpi():
    for cpi in (400, 800, 1600, 12000):
        rdesc = ReportDescriptor.from_bytes(Trackball(cpi=cpi).descriptor)
        x = next(f for f in rdesc.get(0, 5).fields if f.usage_name == "X")
        assert (x.logical_max - x.logical_min) / (x.physical_max - x.physical_min) == cpi


@pytest.mark.parametrize("model", [Encoders(2), Encoders(1, counts_per_rev=24), Encoders(3, absolute=True)],
                         ids=repr)
def test_encoder_descriptor_states_counts_per_revolution(model):
    rdesc = ReportDescriptor.from_bytes(model.descriptor)
    size = len(model.pack((0,) * model.channels, 0))
    dial = next(f for f in rdesc.get(0, size).fields if f.usage_name == "Dial")
    degrees = (dial.physical_max - dial.physical_min) / 100  # Unit Exponent -2
    counts = dial.logical_max - dial.logical_min
    assert counts / degrees * 360 == pytest.approx(model.counts_per_rev, rel=1e-5)
    assert (dial.unit, dial.unit_exp) == (0x14, -2)  # English Rotation (degrees), 10^-2


def test_absolute_counters_carry_the_wrap_flag():
    for model in (Trackball(absolute=True), Encoders(3, absolute=True)):
        # Input (Data,Var,Abs,Wrap) = 0x81 0x0A, HID 1.11 section 6.2.2.5
        assert bytes([0x81, 0x0A]) in model.descriptor


def test_model_parameters_are_validated():
    for bad in (lambda: Encoders(4), lambda: Trackball(cpi=10), lambda: Tablet(width_mm=0),
                lambda: Trackball(report_id=0)):
        with pytest.raises(ValueError):
            bad()


# -- gestures ---------------------------------------------------------------------
@pytest.mark.parametrize("name", gestures.NAMES)
@pytest.mark.parametrize("rate", [125, 8000])
def test_every_gesture_builds_and_is_deterministic(name, rate):
    g1 = gestures.make(name, rate, seed=7)
    g2 = gestures.make(name, rate, seed=7)
    assert len(g1) > 0 and g1.position.shape == (len(g1), 2)
    assert np.array_equal(g1.position, g2.position) and np.array_equal(g1.buttons, g2.buttons)
    assert np.all(np.diff(g1.t_us) > 0)
    assert np.array_equal(np.cumsum(g1.deltas(), axis=0), g1.counts())


@pytest.mark.parametrize("name", ["circle", "loop", "lissajous", "demo"])
def test_closed_gestures_end_where_they_began(name):
    g = gestures.make(name, 1000)
    assert tuple(g.counts()[-1]) == (0, 0)
    assert np.abs(g.position).max() > 100


def test_random_walk_depends_on_the_seed():
    a, b = (gestures.make("random_walk", 500, seed=s).position for s in (1, 2))
    assert not np.array_equal(a, b)


def test_flick_covers_the_radius_in_50_ms_then_stops():
    g = gestures.make("flick", 1000, radius=400, flick_ms=50, hold_s=0.2)
    assert g.position[49, 0] == 400 and g.position[48, 0] < 400 and g.position[24, 0] == pytest.approx(200)
    assert np.all(g.counts()[50:, 0] == 400)


def test_rim_drag_goes_past_the_rim_and_slow_drag_is_slow():
    g = gestures.make("rim_drag", 1000, radius=400, overshoot=1.5)
    assert np.hypot(*g.position[-1]) == pytest.approx(600)
    slow = gestures.make("slow_drag", 125)
    assert np.abs(slow.deltas()).max() <= 2


def test_gesture_errors():
    with pytest.raises(ValueError, match="rate"):
        gestures.make("rest", 100)
    with pytest.raises(ValueError, match="unknown gesture"):
        gestures.make("wiggle")
    with pytest.raises(ValueError, match="circle"):
        gestures.make("circle", radius_mm=3)


# -- firmware over a clean link ----------------------------------------------------
def decode_stream(wire: bytes) -> tuple[list[Hello], list[InputReport], Decoder]:
    decoder = Decoder()
    decoder.receive_data(wire)
    events = decoder.events_received()
    return ([e for e in events if isinstance(e, Hello)],
            [e for e in events if isinstance(e, InputReport)], decoder)


@pytest.mark.parametrize("model", MODELS, ids=repr)
def test_clean_stream_delivers_every_report_with_the_truth(model):
    g = gestures.make("lissajous", 500, seed=1, radius=300)
    fw = Firmware(model, g)
    hellos, reports, decoder = decode_stream(fw.stream())
    assert hellos[0].descriptor == model.descriptor and hellos[0].name == model.name
    assert [r.data for r in reports] == fw.truth.reports
    assert [r.t_us for r in reports] == fw.truth.t_us
    assert decoder.counters["lost"] == decoder.counters["corrupt"] == 0
    motion = np.array([motion_of(model, r.data) for r in reports])
    if not model.absolute:
        assert tuple(motion.sum(axis=0)) == fw.truth.counts[-1]
    elif model.clamped:
        assert tuple(motion[-1] - 16384) == fw.truth.reported[-1]
    else:
        assert tuple(motion[-1]) == tuple(c % 65536 for c in fw.truth.counts[-1])


def test_relative_fields_carry_motion_too_fast_for_one_report():
    # 2000 counts in 100 ms at 125 Hz: far more than an 8-bit Dial can carry per report.
    g = gestures.concat(gestures.make("drag", 125, dx=2000, dy=-1500, duration_s=0.1),
                        gestures.make("rest", 125, duration_s=0.5))
    fw = Firmware(Encoders(2), g)
    _, reports, _ = decode_stream(fw.stream())
    motion = np.array([motion_of(fw.model, r.data) for r in reports])
    assert np.abs(motion).max() == 127
    assert tuple(motion.sum(axis=0)) == fw.truth.counts[-1] == (2000, -1500)


def test_loop_continues_from_where_the_gesture_ended():
    fw = Firmware(Trackball(), gestures.make("drag", 125, dx=100, duration_s=0.08), loop=True)
    writes = []
    for action in fw.actions():
        writes.append(action)
        if len(writes) > 31:
            break
    assert fw.truth.counts[9] == (100, 0) and fw.truth.counts[19] == (200, 0)
    assert fw.truth.t_us[10] == 88_000


def test_start_values_exercise_wrapping():
    fw = Firmware(Trackball(), gestures.make("drag", 1000, duration_s=0.1),
                  first_seq=0xFFFFFFF0, start_t_us=0xFFFF0000)
    _, reports, decoder = decode_stream(fw.stream())
    assert len(reports) == 100 and decoder.counters["lost"] == 0
    assert reports[-1].t_us == 0xFFFF0000 + 100_000


def test_host_request_triggers_a_hello_before_the_next_report():
    fw = Firmware(Trackball(), gestures.make("rest", 1000, duration_s=0.05))
    actions = fw.actions()
    next(actions)  # boot
    next(actions)
    from arcball_hid.framing import Encoder
    fw.receive_data(Encoder().descriptor_request(5))
    hellos, reports, _ = decode_stream(next(actions).data)
    assert len(hellos) == 1 and len(reports) == 1
    assert fw.injected["hello_requests"] == 1 and fw.injected["hellos_sent"] == 2


# -- faults, accounted exactly (in memory; tests/serial/test_serial_faults.py does it over a pty) ----
@pytest.mark.parametrize("fault", FRAME_FAULTS)
def test_each_frame_fault_is_counted_exactly(fault):
    fw = Firmware(Trackball(), gestures.make("random_walk", 1000, seed=3, duration_s=0.6),
                  Faults(seed=11, **{fault: 0.08}))
    hellos, reports, decoder = decode_stream(fw.stream())
    injected = fw.injected[{"drop": "dropped", "duplicate": "duplicated", "reorder": "reordered",
                            "corrupt": "corrupted", "insert": "inserted", "truncate": "truncated",
                            "garbage": "garbage_bursts"}[fault]]
    assert injected > 10
    assert {k: decoder.counters[k] for k in fw.expected} == fw.expected
    assert [r.seq for r in reports] == fw.delivered
    by_seq = dict(zip(fw.truth.seq, fw.truth.reports, strict=True))
    assert all(by_seq[r.seq] == r.data for r in reports), "a damaged frame was accepted"
    c = decoder.counters
    if fault == "drop":
        assert c["lost"] == injected and c["corrupt"] == 0
    elif fault == "duplicate":
        assert c["duplicated"] == injected and c["lost"] == 0
    elif fault == "reorder":
        assert c["reordered"] == injected and c["lost"] == 0
    elif fault in ("corrupt", "insert", "truncate"):
        assert c["corrupt"] == c["lost"] == injected
    else:
        assert c["corrupt"] >= c["lost"] and c["bytes_skipped"] >= fw.injected["garbage_bytes"]


def test_fault_streams_are_independent():
    g = gestures.make("rest", 1000, duration_s=0.5)
    alone = Firmware(Trackball(), g, Faults(seed=4, drop=0.1))
    alone.stream()
    mixed = Firmware(Trackball(), g, Faults(seed=4, drop=0.1, timestamp_jitter=0.5, jitter=0.3))
    mixed.stream()
    assert alone.injected["dropped"] == mixed.injected["dropped"]


def test_sensor_jitter_and_quantization_change_what_is_reported():
    g = gestures.make("circle", 1000, radius=200)
    fw = Firmware(Trackball(), g, Faults(seed=5, jitter=0.1, jitter_counts=2, quantize=4))
    _, reports, _ = decode_stream(fw.stream())
    motion = np.array([motion_of(fw.model, r.data) for r in reports])
    assert tuple(motion.sum(axis=0)) == fw.truth.reported[-1]
    assert fw.injected["jittered"] > 50 and fw.injected["quantized"] > 100
    quantized_only = Firmware(Trackball(), g, Faults(quantize=4))
    _, reports, _ = decode_stream(quantized_only.stream())
    assert all(v % 4 == 0 for r in reports for v in motion_of(fw.model, r.data))


def test_timestamp_jitter_is_delivered_as_sent():
    fw = Firmware(Trackball(), gestures.make("drag", 1000), Faults(seed=6, timestamp_jitter=0.2))
    _, reports, _ = decode_stream(fw.stream())
    assert [r.t_us for r in reports] == fw.truth.sent_t_us
    moved = sum(a != b for a, b in zip(fw.truth.t_us, fw.truth.sent_t_us, strict=True))
    assert moved == fw.injected["timestamp_jittered"] > 50


def test_fault_settings_are_validated():
    with pytest.raises(ValueError):
        Faults(drop=1.5)
    with pytest.raises(ValueError, match="unknown fault"):
        Faults.from_options({"dorp": "0.1"})


# -- options and the command line -------------------------------------------------
def test_make_firmware_from_string_options():
    fw = make_firmware({"device": "encoders", "encoders": "3", "absolute": "1", "gesture": "circle",
                        "rate": "250", "g_radius": "50", "drop": "0.1", "fault_seed": "3"})
    assert isinstance(fw.model, Encoders) and fw.model.count == 3 and fw.model.absolute
    assert fw.gesture.rate_hz == 250 and fw.faults.drop == 0.1 and fw.faults.seed == 3
    with pytest.raises(ValueError, match="unknown option"):
        make_firmware({"colour": "red"})
    with pytest.raises(ValueError, match="device"):
        make_firmware({"device": "joystick"})


def test_capture_command_writes_the_stream(tmp_path, capsys):
    out = tmp_path / "drag.bin"
    assert firmware_main(["--capture", str(out), "--opt", "gesture=drag", "--opt", "rate=500"]) == 0
    reference = make_firmware({"gesture": "drag", "rate": "500"}).stream()
    assert read_capture(out) == reference
    assert "250 reports" in capsys.readouterr().out
    assert firmware_main(["--capture", str(out), "--opt", "bogus=1"]) == 2


fault_rates = st.floats(min_value=0.0, max_value=0.15)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), drop=fault_rates, duplicate=fault_rates, reorder=fault_rates,
       corrupt=fault_rates, insert=fault_rates, truncate=fault_rates, garbage=fault_rates,
       vanish=st.floats(0.0, 0.05), rate=st.sampled_from([125, 1000, 8000]))
def test_property_expected_counters_are_exact_for_any_fault_mix(seed, drop, duplicate, reorder, corrupt,
                                                                insert, truncate, garbage, vanish, rate):
    """Whatever the mix, a correct decoder ends with exactly fw.expected (per host connection)."""
    faults = Faults(seed=seed, drop=drop, duplicate=duplicate, reorder=reorder, corrupt=corrupt,
                    insert=insert, truncate=truncate, garbage=garbage, vanish=vanish)
    fw = Firmware(Trackball(), gestures.make("random_walk", rate, seed=seed, duration_s=120 / rate), faults)
    decoders, current, reports = [], Decoder(), []
    for action in fw.actions():
        if isinstance(action, Vanish):  # the host reconnects: a fresh decoder
            decoders.append(current)
            current = Decoder()
        elif isinstance(action, Write):
            current.receive_data(action.data)
            reports += [e for e in current.events_received() if isinstance(e, InputReport)]
    decoders.append(current)
    totals = {k: sum(d.counters[k] for d in decoders) for k in fw.expected}
    assert totals == fw.expected
    assert [r.seq for r in reports] == fw.delivered


def test_a_looping_firmware_keeps_memory_flat():
    fw = Firmware(Trackball(), gestures.make("circle", 8000, radius=50), Faults(seed=1, drop=0.05),
                  loop=True, record=False)
    actions = fw.actions()
    for _ in range(20000):
        next(actions)
    assert len(fw._acc._seen) <= 4096 and not fw.truth.seq and not fw.delivered
    assert fw.expected["lost"] == fw.injected["dropped"] > 0
