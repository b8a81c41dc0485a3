"""The sans-I/O socket protocol: bytes in, events out, round trips, limits, bad input."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from arcball_hid import wire
from arcball_hid.reports import Orientation


def feed(conn, data: bytes) -> list:
    conn.receive_data(data)
    return conn.events_received()


@pytest.mark.parametrize(
    "command",
    [
        wire.Subscribe(),
        wire.Subscribe(devices=("left", "right"), rate=60.0, id=7),
        wire.Unsubscribe(id="u"),
        wire.Get(),
        wire.Get(device="left", id=1),
        wire.Set(q=(1.0, 0.0, 0.0, 0.0), device="left", id="x"),
        wire.Reset(device="right"),
        wire.Status(id=3),
        wire.Ping(),
    ],
)
def test_command_round_trip_through_both_connections(command):
    client = wire.ClientConnection()
    server = wire.ServerConnection()
    client.send(command)
    data = client.data_to_send()
    assert data.endswith(b"\n") and data.count(b"\n") == 1
    assert feed(server, data) == [command]


@pytest.mark.parametrize(
    "message",
    [
        wire.Hello(devices=("sim",), version="0.1.0"),
        wire.OrientationMessage("sim", 4, 1.25, (1.0, 0.0, 0.0, 0.0)),
        wire.OrientationMessage(
            "left", 9, 0.5, (0.5, 0.5, 0.5, 0.5), dragging=True,
            arc=((0.0, 0.0, 1.0), (0.6, 0.0, 0.8)), axis=(0.0, 1.0, 0.0), id="g",
        ),
        wire.StatusMessage({"uptime": 3.5, "devices": [{"name": "sim"}]}, id=2),
        wire.Ok("subscribe", ("sim",), id=1),
        wire.Error(wire.UNKNOWN_CMD, "nope", id=5),
    ],
)
def test_message_round_trip(message):
    server = wire.ServerConnection()
    client = wire.ClientConnection()
    server.send(message)
    assert feed(client, server.data_to_send()) == [message]


def test_orientation_message_from_and_to_orientation():
    o = Orientation(t_us=1_234_567, device="sim", q=(0.0, 1.0, 0.0, 0.0), dragging=True, axis=(1.0, 0.0, 0.0))
    msg = wire.OrientationMessage.from_orientation(o, seq=12)
    assert msg.t == pytest.approx(1.234567)
    assert msg.to_orientation() == o
    line = json.loads(wire.encode(msg.to_json()))
    assert line["type"] == "orientation" and line["device"] == "sim" and line["q"] == [0.0, 1.0, 0.0, 0.0]
    assert line["arc"] is None and line["axis"] == [1.0, 0.0, 0.0]


def test_hello_states_order_and_frame():
    line = json.loads(wire.encode(wire.Hello(devices=("a",)).to_json()))
    assert line["type"] == "hello" and line["protocol"] == wire.SOCKET_PROTOCOL_VERSION == 1
    assert line["q_order"] == "wxyz" and "z toward viewer" in line["frame"]


def test_lines_split_across_chunks_and_several_in_one_chunk():
    server = wire.ServerConnection()
    data = b'{"cmd":"get","id":1}\n{"cmd":"status"}\n\n{"cmd":"ping","id":"p"}\n'
    events = []
    for i in range(len(data)):  # one byte at a time
        server.receive_data(data[i : i + 1])
        ev = server.next_event()
        while ev is not None:
            events.append(ev)
            ev = server.next_event()
    assert events == [wire.Get(id=1), wire.Status(), wire.Ping(id="p")]
    assert feed(server, data) == events


@pytest.mark.parametrize(
    ("line", "code", "ident"),
    [
        (b"not json", wire.BAD_JSON, None),
        (b"\xff\xfe", wire.BAD_JSON, None),
        (b"[1, 2]", wire.BAD_REQUEST, None),
        (b'{"id": 4}', wire.BAD_REQUEST, 4),
        (b'{"cmd": 3}', wire.BAD_REQUEST, None),
        (b'{"cmd": "fly", "id": "f"}', wire.UNKNOWN_CMD, "f"),
        (b'{"cmd": "get", "id": [1]}', wire.BAD_REQUEST, None),
        (b'{"cmd": "get", "device": 5, "id": 1}', wire.BAD_REQUEST, 1),
        (b'{"cmd": "subscribe", "rate": -1, "id": 2}', wire.BAD_REQUEST, 2),
        (b'{"cmd": "subscribe", "devices": [1]}', wire.BAD_REQUEST, None),
        (b'{"cmd": "set", "id": 9}', wire.BAD_REQUEST, 9),
        (b'{"cmd": "set", "q": [0, 0, 0, 0]}', wire.BAD_REQUEST, None),
        (b'{"cmd": "set", "q": [NaN, 0, 0, 1]}', wire.BAD_JSON, None),
        (b'{"cmd": "set", "q": [Infinity, 0, 0, 1]}', wire.BAD_JSON, None),
        (b'{"cmd": "set", "q": [1e400, 0, 0, 1]}', wire.BAD_REQUEST, None),
        (b'{"cmd": "set", "q": [1, 0, 0]}', wire.BAD_REQUEST, None),
        (b'{"cmd": "set", "q": [true, 0, 0, 0]}', wire.BAD_REQUEST, None),
        (b'{"cmd": "set", "q": "1,0,0,0"}', wire.BAD_REQUEST, None),
    ],
)
def test_malformed_lines_become_bad_request_and_parsing_continues(line, code, ident):
    server = wire.ServerConnection()
    events = feed(server, line + b'\n{"cmd":"status","id":"after"}\n')
    assert len(events) == 2
    bad, after = events
    assert isinstance(bad, wire.BadRequest) and bad.error == code and bad.id == ident
    assert bad.to_error() == wire.Error(code, bad.message, ident)
    assert after == wire.Status(id="after")
    assert server.counters == {"lines": 2, "bad": 1}
    assert not server.closed


def test_set_normalizes():
    (cmd,) = feed(wire.ServerConnection(), b'{"cmd":"set","q":[2,0,0,0]}\n')
    assert cmd == wire.Set(q=(1.0, 0.0, 0.0, 0.0))
    (cmd,) = feed(wire.ServerConnection(), b'{"cmd":"set","q":[1,1,1,1]}\n')
    assert cmd.q == pytest.approx((0.5, 0.5, 0.5, 0.5))


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=4, max_size=4))
def test_validate_quaternion_never_returns_non_unit_or_nan(q):
    try:
        out = wire.validate_quaternion(q)
    except ValueError:
        return
    assert all(math.isfinite(c) for c in out)
    assert math.isclose(math.fsum(c * c for c in out), 1.0, rel_tol=1e-9)


def test_line_at_limit_passes_and_over_limit_closes():
    limit = 64
    ok = b'{"cmd":"get","device":"' + b"a" * (limit - 25) + b'"}'
    assert len(ok) == limit  # exactly the limit
    server = wire.ServerConnection(max_line_bytes=limit)
    (event,) = feed(server, ok + b"\n")
    assert isinstance(event, wire.Get)

    server = wire.ServerConnection(max_line_bytes=limit)
    events = feed(server, b"x" * (limit + 1) + b"\n" + b'{"cmd":"status"}\n')
    assert events == [wire.LineTooLong(limit)]
    assert server.closed
    assert feed(server, b'{"cmd":"status"}\n') == []


def test_over_limit_without_newline_closes_early():
    server = wire.ServerConnection(max_line_bytes=100)
    for _ in range(10):
        server.receive_data(b"y" * 20)
    assert server.events_received() == [wire.LineTooLong(100)]
    assert server.closed


def test_client_side_bad_and_unknown_messages():
    client = wire.ClientConnection()
    events = feed(
        client,
        b'garbage\n{"no":"type"}\n{"type":"future","x":1}\n{"type":"orientation","device":"d"}\n'
        b'{"type":"ok","cmd":"ping"}\n',
    )
    assert isinstance(events[0], wire.BadMessage) and events[0].line == b"garbage"
    assert isinstance(events[1], wire.BadMessage)
    assert events[2] == wire.UnknownMessage({"type": "future", "x": 1})
    assert isinstance(events[3], wire.BadMessage)
    assert events[4] == wire.Ok("ping")
    assert client.counters["bad"] == 3


def test_encode_refuses_nan():
    with pytest.raises(ValueError):
        wire.encode({"q": [float("nan")]})


def test_send_raw_and_data_to_send_drains():
    server = wire.ServerConnection()
    assert server.data_to_send() == b""
    server.send_raw(b'{"type":"ok","cmd":"ping","devices":[]}\n')
    server.send(wire.Ok("ping"))
    data = server.data_to_send()
    assert data.count(b"\n") == 2
    assert server.data_to_send() == b""


def test_module_does_not_import_asyncio():
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(wire))
    names = {a.name for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom)) for a in n.names}
    modules = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert "asyncio" not in names and "asyncio" not in modules


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
point = st.tuples(finite, finite, finite)


@given(
    st.text(max_size=12),
    st.integers(0, 2**40),
    st.integers(-(2**53), 2**53),
    st.tuples(finite, finite, finite, finite),
    st.booleans(),
    st.none() | st.tuples(point, point),
    st.none() | point,
)
def test_fast_orientation_encoder_matches_the_generic_one(device, seq, t_us, q, dragging, arc, axis):
    o = Orientation(t_us=t_us, device=device, q=q, dragging=dragging, arc=arc, axis=axis)
    assert wire.encode_orientation(o, seq) == wire.encode(wire.OrientationMessage.from_orientation(o, seq).to_json())


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_fast_orientation_encoder_refuses_nan(bad):
    with pytest.raises(ValueError):
        wire.encode_orientation(Orientation(t_us=0, device="d", q=(bad, 0.0, 0.0, 1.0)), 1)
    with pytest.raises(ValueError):
        wire.encode_orientation(Orientation(t_us=0, device="d", q=(1.0, 0.0, 0.0, 0.0), axis=(bad, 0.0, 0.0)), 1)
    with pytest.raises(ValueError):
        arc = ((0.0, 0.0, 1.0), (0.0, bad, 1.0))
        wire.encode_orientation(Orientation(t_us=0, device="d", q=(1.0, 0.0, 0.0, 0.0), dragging=True, arc=arc), 1)


def test_fast_orientation_encoder_accepts_finite_values_whose_sum_overflows():
    # The encoder tests finiteness on the sum of all values; huge finite ones must still encode.
    o = Orientation(t_us=0, device="d", q=(1e308, 1e308, -1e308, -1e308), axis=(1e308, 1e308, 0.0))
    assert wire.encode_orientation(o, 1) == wire.encode(wire.OrientationMessage.from_orientation(o, 1).to_json())


@given(st.lists(st.binary(max_size=80), max_size=30), st.integers(8, 200))
def test_random_bytes_never_raise_and_every_line_is_one_event(chunks, limit):
    server = wire.ServerConnection(max_line_bytes=limit)
    events = []
    for chunk in chunks:
        server.receive_data(chunk)
        events += server.events_received()
    data = b"".join(chunks)
    if server.closed:
        assert isinstance(events[-1], wire.LineTooLong)
        return
    complete = [line for line in data.split(b"\n")[:-1] if line.strip()]
    assert len(events) == len(complete)
    assert all(isinstance(e, (wire.BadRequest, *wire.COMMANDS.values())) for e in events)


BIG_INT = b"1" + b"0" * 400  # a JSON integer literal beyond the range of a float


@pytest.mark.parametrize(
    ("line", "code", "ident"),
    [
        (b'{"cmd": "ping", "id": 1e999}', wire.BAD_REQUEST, None),
        (b'{"cmd": "ping", "id": -1e999}', wire.BAD_REQUEST, None),
        (b'{"cmd": "set", "id": 3, "q": [' + BIG_INT + b', 0, 0, 0]}', wire.BAD_REQUEST, 3),
        (b'{"cmd": "set", "id": 3, "q": [1e999, 0, 0, 0]}', wire.BAD_REQUEST, 3),
        (b'{"cmd": "subscribe", "id": 4, "rate": ' + BIG_INT + b"}", wire.BAD_REQUEST, 4),
        (b'{"cmd": "subscribe", "id": 4, "rate": 1e999}', wire.BAD_REQUEST, 4),
        (b'{"cmd": "subscribe", "id": 5, "rate": 1e-300}', wire.BAD_REQUEST, 5),
        (b'{"cmd": "subscribe", "id": 5, "rate": 0.0001}', wire.BAD_REQUEST, 5),
        (b'{"cmd": "subscribe", "id": 5, "rate": 1e7}', wire.BAD_REQUEST, 5),
        (b'{"cmd": "subscribe", "id": 6, "devices": []}', wire.BAD_REQUEST, 6),
        (b"[" * 5000 + b"]" * 5000, wire.BAD_JSON, None),  # nesting deeper than the decoder's stack
    ],
)
def test_out_of_range_numbers_and_edge_cases_are_bad_requests_never_exceptions(line, code, ident):
    """Structured edge cases the random-bytes property cannot produce."""
    server = wire.ServerConnection()
    events = feed(server, line + b'\n{"cmd":"ping","id":"after"}\n')
    assert len(events) == 2
    bad, after = events
    assert isinstance(bad, wire.BadRequest) and bad.error == code and bad.id == ident, bad
    assert after == wire.Ping(id="after")
    # The error reply itself must encode: an id that cannot be written back is not echoed.
    server.send(bad.to_error())
    assert server.data_to_send().endswith(b"\n")


def test_rate_limits_are_inclusive():
    for rate in (wire.MIN_RATE_HZ, wire.MAX_RATE_HZ):
        (cmd,) = feed(wire.ServerConnection(), json.dumps({"cmd": "subscribe", "rate": rate}).encode() + b"\n")
        assert cmd == wire.Subscribe(rate=float(rate))


def test_a_huge_integer_id_is_echoed_exactly():
    ident = int(BIG_INT)
    (cmd,) = feed(wire.ServerConnection(), b'{"cmd": "ping", "id": ' + BIG_INT + b"}\n")
    assert cmd == wire.Ping(id=ident)
    server = wire.ServerConnection()
    server.send(wire.Ok("ping", id=cmd.id))
    assert feed(wire.ClientConnection(), server.data_to_send()) == [wire.Ok("ping", id=ident)]


def test_server_send_never_raises_an_unencodable_message_becomes_an_internal_error():
    server = wire.ServerConnection()
    server.send(wire.OrientationMessage("sim", 1, 0.0, (float("nan"), 0.0, 0.0, 1.0), id=7))
    server.send(wire.Ok("ping", id=float("inf")))
    first, second = feed(wire.ClientConnection(), server.data_to_send())
    assert first.error == wire.INTERNAL and first.id == 7
    assert second.error == wire.INTERNAL and second.id is None


@pytest.mark.parametrize(
    "line",
    [
        b'{"type": "orientation", "device": "d", "seq": 1, "t": ' + BIG_INT + b', "q": [1, 0, 0, 0]}',
        b'{"type": "orientation", "device": "d", "seq": 1, "t": 0, "q": [' + BIG_INT + b", 0, 0, 0]}",
        b'{"type": "orientation", "device": "d", "seq": 1, "t": 1e999, "q": [1, 0, 0, 0]}',
        b'{"type": "hello", "protocol": 1, "max_line_bytes": 1e999}',
        b"[" * 5000 + b"]" * 5000,
    ],
)
def test_client_side_out_of_range_numbers_are_bad_messages(line):
    client = wire.ClientConnection()
    events = feed(client, line + b'\n{"type":"ok","cmd":"ping"}\n')
    assert isinstance(events[0], wire.BadMessage) and events[1] == wire.Ok("ping")


def test_set_normalizes_without_overflow_or_underflow():
    # The naive norm overflows to inf (and said "q must not be zero"); quat_normalize does not.
    assert wire.validate_quaternion([1e200, 1e200, 0, 0]) == pytest.approx((math.sqrt(0.5), math.sqrt(0.5), 0, 0))
    assert wire.validate_quaternion([1e200, 1e200, 1e200, 1e200]) == pytest.approx((0.5, 0.5, 0.5, 0.5))
    assert wire.validate_quaternion([5e-324, 0, 0, 0]) == (1.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="zero"):
        wire.validate_quaternion([0, 0, 0, 0])
    with pytest.raises(ValueError, match="finite|range"):
        wire.validate_quaternion([float("inf"), 0, 0, 0])
    with pytest.raises(ValueError, match="range"):
        wire.validate_quaternion([10**400, 0, 0, 0])


def test_the_serial_and_socket_protocol_versions_have_distinct_names():
    """Each protocol's version has its own name, so a grep (or an import) cannot mix them up."""
    from arcball_hid import framing

    assert wire.SOCKET_PROTOCOL_VERSION == 1 and framing.SERIAL_PROTOCOL_VERSION == 1
    assert not hasattr(wire, "PROTOCOL_VERSION") and not hasattr(framing, "PROTOCOL_VERSION")


# ---------------------------------------------------------------- drag and the constraint feedback


@given(
    st.tuples(finite, finite, finite, finite),
    st.none() | st.lists(point, min_size=1, max_size=4).map(tuple),
    st.none() | point,
)
def test_fast_encoder_matches_the_generic_one_with_axes_and_hover(q, axes, hover):
    o = Orientation(t_us=5, device="web", q=q, axes=axes, hover=hover)
    line = wire.encode_orientation(o, 3)
    assert line == wire.encode(wire.OrientationMessage.from_orientation(o, 3).to_json())
    back = wire.OrientationMessage.from_json(json.loads(line)).to_orientation()
    assert back == o


def test_without_a_constraint_the_orientation_line_has_no_new_keys():
    # Old clients and the golden streams see exactly the line they always did.
    line = wire.encode_orientation(Orientation(t_us=0, device="d", q=(1.0, 0.0, 0.0, 0.0)), 1)
    assert b"axes" not in line and b"hover" not in line


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_fast_encoder_refuses_nan_in_the_feedback(bad):
    with pytest.raises(ValueError):
        wire.encode_orientation(Orientation(t_us=0, device="d", q=(1.0, 0.0, 0.0, 0.0), hover=(bad, 0.0, 1.0)), 1)
    with pytest.raises(ValueError):
        wire.encode_orientation(Orientation(t_us=0, device="d", q=(1.0, 0.0, 0.0, 0.0),
                                            axes=((1.0, 0.0, 0.0), (0.0, bad, 0.0))), 1)


def _server_event(line: bytes):
    conn = wire.ServerConnection()
    conn.receive_data(line + b"\n")
    return conn.next_event()


def test_drag_is_parsed_clamped_and_its_button_follows_the_phase():
    ev = _server_event(b'{"cmd":"drag","phase":"begin","x":0.25,"y":-3,"buttons":2,"device":"web","id":1}')
    assert ev == wire.Drag(phase="begin", x=0.25, y=-wire.DRAG_REACH, buttons=2, device="web", id=1)
    assert ev.button_mask == 3  # button 1 held (the drag) and the modifier
    assert _server_event(b'{"cmd":"drag","phase":"end","x":0,"y":0,"buttons":3}').button_mask == 2
    assert _server_event(b'{"cmd":"drag","phase":"hover","x":0,"y":0}').button_mask == 0


@pytest.mark.parametrize("line", [
    b'{"cmd":"drag","phase":"begin","x":0}',
    b'{"cmd":"drag","phase":"push","x":0,"y":0}',
    b'{"cmd":"drag","phase":"move","x":"1","y":0}',
    b'{"cmd":"drag","phase":"move","x":1e999,"y":0}',
    b'{"cmd":"drag","phase":"move","x":0,"y":0,"buttons":256}',
    b'{"cmd":"drag","phase":"move","x":0,"y":0,"buttons":true}',
    b'{"cmd":"drag","phase":"move","x":0,"y":0,"device":7}',
])
def test_bad_drags_are_bad_requests(line):
    ev = _server_event(line)
    assert isinstance(ev, wire.BadRequest) and ev.error == wire.BAD_REQUEST


def test_drag_is_not_a_control_command():
    assert wire.Drag not in wire.CONTROL_COMMANDS
