"""spacenavd's protocol and the motion mapping, sans-I/O: bytes in, bytes out, no sockets.

Values and statuses are those of spacenavd's proto_unix.c as described in
docs/spnav.md; the libspnav end-to-end tests are in test_spnav_libspnav.py.
"""

from __future__ import annotations

import math
import struct

import pytest

from arcball_hid.quaternion import quat_mul, quat_normalize
from arcball_hid.reports import Controls, Orientation
from arcball_hid.spnav_motion import MotionMapper, MotionScale, rotation_vector
from arcball_hid.spnav_protocol import (
    REQ_CHANGE_PROTO,
    REQ_TAG,
    DeviceAnswers,
    Req,
    SharedConfig,
    SpnavConnection,
    Uev,
    bits_float,
    decode_unit,
    encode_unit,
    float_bits,
)

ANSWERS = DeviceAnswers(name="ball (firmware_sim trackball)", path="sim", axes=6, buttons=3,
                        usb_id=(0x1209, 0xAB01), dev_type=0)
NO_DEVICE = DeviceAnswers(None, None, None, None, None, None)


def v1(answers: DeviceAnswers = ANSWERS, **kw) -> SpnavConnection:
    conn = SpnavConnection(lambda: answers, SharedConfig(), **kw)
    conn.receive_data(struct.pack("=i", REQ_TAG | REQ_CHANGE_PROTO | 1))
    assert struct.unpack("=i", conn.data_to_send())[0] == REQ_TAG | REQ_CHANGE_PROTO | 1
    return conn


def request(conn: SpnavConnection, req: int, *data: int) -> list[tuple[int, ...]]:
    conn.receive_data(encode_unit(REQ_TAG | req, *data))
    out = conn.data_to_send()
    assert len(out) % 32 == 0
    return [decode_unit(out[i:i + 32]) for i in range(0, len(out), 32)]


def string_of(units: list[tuple[int, ...]]) -> str:
    raw = b"".join(struct.pack("=6i", *u[1:7]) for u in units)
    assert units[0][7] == len(raw.split(b"\0")[0]) + 1  # first chunk: the length with its NUL
    assert all(u[7] & 0x10000 for u in units[1:])  # later ones: the continuation bit
    return raw.split(b"\0", 1)[0].decode()


def test_the_handshake_switches_to_protocol_1_and_a_higher_request_gets_our_maximum():
    conn = v1()
    assert conn.proto == 1 and conn.evmask == 0x07
    other = SpnavConnection(lambda: ANSWERS, SharedConfig())
    other.receive_data(struct.pack("=i", REQ_TAG | REQ_CHANGE_PROTO | 7))
    assert struct.unpack("=i", other.data_to_send())[0] == REQ_TAG | REQ_CHANGE_PROTO | 1
    assert other.proto == 1


def test_protocol_0_takes_float_sensitivity_words_even_split_across_reads_and_refuses_nan():
    conn = SpnavConnection(lambda: ANSWERS, SharedConfig())
    word = struct.pack("=f", 2.5)
    conn.receive_data(word[:3])
    conn.receive_data(word[3:])
    assert conn.sensitivity == 2.5 and conn.proto == 0 and conn.evmask == 0x03
    conn.receive_data(struct.pack("=f", math.nan))
    assert conn.sensitivity == 2.5 and conn.data_to_send() == b""


def test_device_queries_answer_as_spacenavd_does():
    conn = v1()
    assert string_of(request(conn, Req.DEV_NAME)) == ANSWERS.name
    assert string_of(request(conn, Req.DEV_PATH)) == "sim"
    assert request(conn, Req.DEV_NAXES)[0][1] == 6
    assert request(conn, Req.DEV_NBUTTONS)[0][1] == 3
    (usb,) = request(conn, Req.DEV_USBID)
    assert (usb[1], usb[2], usb[7]) == (0x1209, 0xAB01, 0)
    (dev_type,) = request(conn, Req.DEV_TYPE)
    assert (dev_type[0], dev_type[1], dev_type[7]) == (REQ_TAG | Req.DEV_TYPE, 0, 0)


def test_without_a_device_the_queries_fail_with_status_minus_1():
    conn = v1(NO_DEVICE)
    for req in (Req.DEV_NAME, Req.DEV_PATH, Req.DEV_NAXES, Req.DEV_NBUTTONS, Req.DEV_USBID, Req.DEV_TYPE):
        (unit,) = request(conn, req)
        assert unit[0] == REQ_TAG | req and unit[7] == -1


def test_client_settings_round_trip_and_bad_values_are_refused():
    conn = v1()
    assert request(conn, Req.SET_SENS, float_bits(0.5))[0][7] == 0
    assert bits_float(request(conn, Req.GET_SENS)[0][1]) == 0.5
    assert request(conn, Req.SET_SENS, float_bits(math.inf))[0][7] == -1
    assert conn.sensitivity == 0.5
    assert request(conn, Req.SET_EVMASK, 0x02)[0][7] == 0
    assert request(conn, Req.GET_EVMASK)[0][1] == 0x02


def test_the_shared_configuration_requests():
    conn = v1()
    cfg = conn.config
    assert request(conn, Req.SCFG_SENS, float_bits(2.0))[0][7] == 0 and cfg.sensitivity == 2.0
    assert bits_float(request(conn, Req.GCFG_SENS)[0][1]) == 2.0
    axis = [float_bits(v) for v in (1, 2, 3, 4, 5, 6)]
    assert request(conn, Req.SCFG_SENS_AXIS, *axis)[0][7] == 0
    assert [bits_float(v) for v in request(conn, Req.GCFG_SENS_AXIS)[0][1:7]] == [1, 2, 3, 4, 5, 6]
    assert request(conn, Req.SCFG_DEADZONE, 3, 12)[0][7] == 0
    assert request(conn, Req.GCFG_DEADZONE, 3)[0][2] == 12
    assert request(conn, Req.SCFG_DEADZONE, 64, 1)[0][7] == -1  # MAX_AXES
    assert request(conn, Req.SCFG_INVERT, 1, 0, 0, 0, 0, 1)[0][7] == 0
    assert request(conn, Req.GCFG_INVERT)[0][1:7] == (1, 0, 0, 0, 0, 1)
    assert request(conn, Req.SCFG_AXISMAP, 0, 6)[0][7] == -1  # an input axis is 0..5 or -1
    assert request(conn, Req.SCFG_AXISMAP, 0, -1)[0][7] == 0
    assert request(conn, Req.GCFG_AXISMAP, 0)[0][2] == -1
    assert request(conn, Req.SCFG_BNMAP, 0, 4)[0][7] == 0
    assert request(conn, Req.GCFG_BNMAP, 0)[0][2] == 4
    assert request(conn, Req.SCFG_BNACTION, 1, 7)[0][7] == -1  # MAX_BNACT
    assert request(conn, Req.SCFG_KBMAP, 0, 0x61)[0][7] == -1  # no X11 keyboard emulation
    assert request(conn, Req.SCFG_SWAPYZ, 5)[0][7] == 0 and request(conn, Req.GCFG_SWAPYZ)[0][1] == 1
    assert request(conn, Req.SCFG_LED, 3)[0][7] == -1 and request(conn, Req.SCFG_LED, 2)[0][7] == 0
    assert request(conn, Req.SCFG_GRAB, 1)[0][7] == 0 and request(conn, Req.GCFG_GRAB)[0][1] == 1
    assert request(conn, Req.SCFG_REPEAT, 40)[0][7] == 0 and request(conn, Req.GCFG_REPEAT)[0][1] == 40
    assert request(conn, Req.CFG_SAVE)[0][7] == -1  # nothing is written over the wire
    assert request(conn, Req.CFG_RESET)[0][7] == 0 and cfg.sensitivity == 1.0 and cfg.swapyz == 0
    assert string_of(request(conn, Req.GCFG_SERDEV)) == ""


def test_an_unknown_request_gets_status_minus_1_and_the_connection_goes_on():
    conn = v1()
    (unit,) = request(conn, 0x1234, 9, 9)
    assert unit[0] == REQ_TAG | 0x1234 and unit[7] == -1
    assert conn.counters["bad_requests"] == 1
    assert request(conn, Req.DEV_NAXES)[0][1] == 6


def test_set_name_is_a_chunked_string_with_no_reply():
    conn = v1()
    name = "a libspnav client with a long name"  # 34 bytes: two chunks
    raw = name.encode() + b"\0"
    first = raw[:24].ljust(24, b"\0")
    second = raw[24:].ljust(24, b"\0")
    conn.receive_data(struct.pack("=i24si", REQ_TAG | Req.SET_NAME, first, len(raw)))
    conn.receive_data(struct.pack("=i24si", REQ_TAG | Req.SET_NAME, second, (len(raw) - 24) | 0x10000))
    assert conn.data_to_send() == b""
    assert conn.client_name == name


def test_a_client_that_never_reads_its_replies_is_cut_off():
    conn = v1()
    conn.receive_data(encode_unit(REQ_TAG | Req.DEV_NAXES) * 200)
    assert conn.overflowed


def test_motion_is_conflated_for_a_slow_client_and_the_integral_is_kept():
    conn = v1(max_events=4)
    for i in range(100):
        conn.push_motion((0.0, 0.0, 0.0, 10.0, -3.0, 0.25), i * 1000, (i + 1) * 1000)
    assert conn.pending_events() == 1 and conn.counters["motion_conflated"] == 99
    (unit,) = [decode_unit(conn.data_to_send()[i:i + 32]) for i in range(0, 32, 32)]
    assert unit[0] == Uev.MOTION and unit[7] == 100  # period: 100 device ms
    assert unit[4:7] == (10, -3, 0)  # the rate; 0.25 x 100 ms = 25 units*ms, i.e. 0.25 per ms rounds to 0


def test_rounding_is_carried_so_the_sum_of_value_times_period_is_exact_to_half_a_unit():
    conn = v1()
    total = 0.0
    sent = 0
    for i in range(1000):
        c = 0.37 + 0.2 * math.sin(i / 10)
        total += c
        conn.push_motion((0.0, 0.0, 0.0, c, 0.0, 0.0), i * 1000, (i + 1) * 1000)
        unit = decode_unit(conn.data_to_send())
        sent += unit[4] * unit[7]
        assert abs(total - sent) <= 0.5 + 1e-9
    assert total > 300


def test_a_button_event_keeps_its_place_between_motion_and_the_oldest_are_dropped_when_full():
    conn = v1(max_events=3)
    conn.push_motion((0, 0, 0, 5.0, 0, 0), 0, 1000)
    conn.push_button(0, True)
    conn.push_motion((0, 0, 0, 5.0, 0, 0), 1000, 2000)
    conn.push_button(0, False)
    out = conn.data_to_send()
    kinds = [decode_unit(out[i:i + 32])[0] for i in range(0, len(out), 32)]
    assert kinds == [Uev.PRESS, Uev.MOTION, Uev.RELEASE]
    assert conn.counters["events_dropped"] == 1


def test_a_stop_is_one_zero_event_after_motion_and_none_when_still():
    conn = v1()
    conn.push_stop(0)
    assert conn.data_to_send() == b""
    conn.push_motion((0, 0, 0, 7.0, 0, 0), 0, 1000)
    conn.push_stop(3000)
    conn.push_stop(4000)
    out = conn.data_to_send()
    units = [decode_unit(out[i:i + 32]) for i in range(0, len(out), 32)]
    assert [u[1:7] for u in units] == [(0, 0, 0, 7, 0, 0), (0, 0, 0, 0, 0, 0)]
    assert units[1][7] == 2  # 2 device ms after the motion


def test_sensitivities_invert_and_swapyz_apply_to_motion():
    conn = v1()
    conn.config.sensitivity = 2.0
    conn.config.invert = [0, 0, 0, 1, 0, 0]
    conn.config.swapyz = 1
    conn.sensitivity = 0.5
    conn.push_motion((0, 0, 0, 4.0, 6.0, 8.0), 0, 1000)
    assert decode_unit(conn.data_to_send())[1:7] == (0, 0, 0, -4, 8, 6)


def axis_angle(axis, deg):
    h = math.radians(deg) / 2
    n = math.sqrt(sum(a * a for a in axis))
    return (math.cos(h), *(a / n * math.sin(h) for a in axis))


@pytest.mark.parametrize("axis, expected_sign", [((1, 0, 0), (1, 0, 0)), ((0, 1, 0), (0, 1, 0)),
                                                 ((0, 0, 1), (0, 0, -1))])
def test_a_rotation_about_each_view_axis_maps_to_spacenavd_axes_and_signs(axis, expected_sign):
    """Ours: x right, y up, z toward the viewer.  spacenavd's z points into the screen."""
    scale = MotionScale(full_scale=350.0, full_scale_dps=180.0)
    mapper = MotionMapper(scale)
    q0 = (1.0, 0.0, 0.0, 0.0)
    assert mapper.feed(Orientation(t_us=0, device="d", q=q0, dragging=True)) is None
    # 1.8 degrees in 10 ms = 180 degrees/s: the full-scale speed, so the rate is 350.
    step = mapper.feed(Orientation(t_us=10_000, device="d", q=axis_angle(axis, 1.8), dragging=True))
    conn = v1()
    conn.push_motion(step.contrib, step.t_prev_us, step.t_us)
    unit = decode_unit(conn.data_to_send())
    assert unit[1:4] == (0, 0, 0) and unit[7] == 10
    assert unit[4:7] == tuple(350 * s for s in expected_sign)


def test_a_jump_without_a_drag_sends_no_motion_and_the_end_of_a_drag_asks_for_a_stop():
    mapper = MotionMapper(MotionScale())
    q1 = axis_angle((0, 1, 0), 5)
    mapper.feed(Orientation(t_us=0, device="d", q=(1, 0, 0, 0)))
    assert mapper.feed(Orientation(t_us=1000, device="d", q=q1)) is None  # a `set`: not a hand
    mapper.feed(Orientation(t_us=2000, device="d", q=q1, dragging=True))
    end = mapper.feed(Orientation(t_us=3000, device="d", q=quat_mul(axis_angle((0, 1, 0), 1), q1)))
    assert end is not None and end.stop and end.contrib[4] > 0


def test_the_step_is_the_rotation_from_the_old_to_the_new_orientation_in_the_view_frame():
    q_old = quat_normalize((0.9, 0.2, -0.3, 0.1))
    delta = axis_angle((0.3, -0.5, 0.8), 2.0)
    q_new = quat_mul(delta, q_old)
    mapper = MotionMapper(MotionScale())
    mapper.feed(Orientation(t_us=0, device="d", q=q_old, dragging=True))
    step = mapper.feed(Orientation(t_us=1000, device="d", q=q_new, dragging=True))
    k = MotionScale().per_radian
    rv = rotation_vector(delta)
    assert step.contrib[3:] == pytest.approx((rv[0] * k, rv[1] * k, -rv[2] * k), rel=1e-9)


def test_wheel_counts_map_to_the_configured_translation_axis():
    mapper = MotionMapper(MotionScale(translate={"wheel": "z", "hwheel": "-x"}, translate_gain=10.0))
    step = mapper.feed_controls(Controls(t_us=5000, device="d", axes=(("wheel", 3), ("hwheel", 2))))
    assert step.contrib[:3] == (-20.0, 0.0, -30.0)  # our +z (toward the viewer) is spacenavd's -z
    assert mapper.feed_controls(Controls(t_us=6000, device="d", buttons=(1,))) is None


def test_a_handshake_answered_too_late_for_libspnav_stays_in_protocol_0():
    """libspnav waits 300 ms, then goes on in protocol 0: a later answer would misalign every event."""
    conn = SpnavConnection(lambda: ANSWERS, SharedConfig(), connected_at=10.0)
    conn.receive_data(struct.pack("=i", REQ_TAG | REQ_CHANGE_PROTO | 1), now=10.35)
    assert conn.proto == 0 and conn.data_to_send() == b"" and conn.counters["late_handshakes"] == 1
    conn.receive_data(struct.pack("=f", 1.0), now=10.36)  # what libspnav sends after its timeout
    assert conn.proto == 0 and conn.sensitivity == 1.0
    prompt = SpnavConnection(lambda: ANSWERS, SharedConfig(), connected_at=10.0)
    prompt.receive_data(struct.pack("=i", REQ_TAG | REQ_CHANGE_PROTO | 1), now=10.05)
    assert prompt.proto == 1


def test_a_step_stamped_before_the_newest_time_anchors_anew_instead_of_piling_up():
    conn = v1()
    periods = []
    for t_prev, t in ((0, 1000), (1000, 5000), (5000, 3000), (3000, 4000), (4000, 6000)):  # 5000: a tick's estimate
        conn.push_motion((0, 0, 0, 1.0, 0, 0), t_prev, t)
        out = conn.data_to_send()
        if out:
            periods.append(decode_unit(out)[7])
    # The step back to 3000 anchors anew (spanning no time), so the rate stays what the steps
    # give; the overshoot's 2 ms are counted twice in the periods, never piled into one event.
    assert periods == [1, 4, 1, 2]


def test_a_new_client_gets_no_event_before_its_handshake_or_the_hold_time():
    conn = SpnavConnection(lambda: ANSWERS, SharedConfig(), connected_at=5.0)
    conn.push_motion((0, 0, 0, 3.0, 0, 0), 0, 1000)
    assert conn.data_to_send() == b"" and conn.pending_events() == 0
    conn.receive_data(struct.pack("=i", REQ_TAG | REQ_CHANGE_PROTO | 1), now=5.01)
    out = conn.data_to_send()
    assert struct.unpack_from("=i", out)[0] == REQ_TAG | REQ_CHANGE_PROTO | 1  # the answer first
    assert decode_unit(out[4:])[0] == Uev.MOTION and len(out) == 36
    quiet = SpnavConnection(lambda: ANSWERS, SharedConfig(), connected_at=5.0)  # an old client: says nothing
    quiet.push_motion((0, 0, 0, 3.0, 0, 0), 0, 1000)
    assert not quiet.release(5.2) and quiet.data_to_send() == b""
    assert quiet.release(5.4) and len(quiet.data_to_send()) == 32
    late = SpnavConnection(lambda: ANSWERS, SharedConfig(), connected_at=5.0)
    late.push_motion((0, 0, 0, 3.0, 0, 0), 0, 1000)
    late.receive_data(struct.pack("=i", REQ_TAG | REQ_CHANGE_PROTO | 1), now=5.25)  # too late to answer
    assert late.data_to_send() == b""  # and still holding: libspnav may be reading its answer
    late.receive_data(struct.pack("=f", 1.0), now=5.31)  # its timeout's float: it reads events now
    assert len(late.data_to_send()) == 32


def test_a_reconnect_starts_a_new_time_base_with_no_pile_up():
    """The firmware's clock restarts at a reconnect: the new times are not time going back."""
    mapper = MotionMapper(MotionScale())
    conn = v1()
    events = []

    def feed(t, deg):
        step = mapper.feed(Orientation(t_us=t, device="d", q=axis_angle((0, 1, 0), deg), dragging=True))
        if step is not None:
            conn.push_motion(step.contrib, step.t_prev_us, step.t_us)
            out = conn.data_to_send()
            if out:
                events.append(decode_unit(out))

    for i in range(1, 601):  # 600 ms of turning at 180 degrees/s: 0.18 degrees per ms
        feed(i * 1000, 0.18 * i)
    mapper.new_time_base()
    conn.new_time_base()
    before = len(events)
    for i in range(1, 11):  # the device is back, its clock from 0
        feed(i * 1000, 0.18 * (600 + i))
    after = events[before:]
    # The first step spans no time: it waits and goes out with the next (two steps in one
    # millisecond), then the rate it turns at: no 600 ms backlog piled into one event.
    assert [e[7] for e in after] == [1] * 9
    assert abs(after[0][5] - 700) <= 1 and all(abs(e[5] - 350) <= 1 for e in after[1:])


def test_the_protocol_and_the_mapping_do_no_io():
    import ast
    import inspect

    from arcball_hid import spnav_motion, spnav_protocol

    for module in (spnav_protocol, spnav_motion):
        tree = ast.parse(inspect.getsource(module))
        names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not names & {"asyncio", "socket", "selectors", "time", "os"}, (module.__name__, names)
