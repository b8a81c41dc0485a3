"""The socket server, in-process, over a real Unix socket in tmp_path.

Behind the server sits ``TableController`` (tests/helpers/sockets.py): the
smallest real ``Controller``; the full daemon is tested in test_daemon*.py.
The ``unix_server`` fixture (conftest.py) starts the server, connects and
subscribes clients, and closes everything at the end; the tests of other ways
to listen (a stale or live socket file, TCP, systemd's socket, groups) make
their own ``Server``.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import socket
import stat

import pytest

from helpers.sockets import LineClient, TableController, run
from arcball_hid import wire
from arcball_hid.errors import ArcballHidError
from arcball_hid.reports import Orientation
from arcball_hid.service.server import BATCH_WRITE_BYTES, Server, SocketInUse


def sock_path(tmp_path):
    path = tmp_path / "s.sock"
    assert len(str(path)) < 100
    return path


def orient(device="sim", t_us=1000, q=(1.0, 0.0, 0.0, 0.0), **kw):
    return Orientation(t_us=t_us, device=device, q=q, **kw)


def test_hello_and_socket_mode(unix_server):
    async def body():
        await unix_server.start(names=("left", "right"))
        hello = (await unix_server.client()).hello
        assert hello["type"] == "hello" and hello["protocol"] == 1
        assert hello["devices"] == ["left", "right"] and hello["q_order"] == "wxyz"
        assert stat.S_IMODE(os.stat(unix_server.path).st_mode) == 0o600
        await unix_server.close()
        assert not unix_server.path.exists()

    unix_server.run(body())


def test_subscribe_receive_and_filter_by_device(unix_server):
    async def body():
        server = await unix_server.start(names=("left", "right"))
        both = await unix_server.subscriber(id=1)
        assert both.ok == {"type": "ok", "cmd": "subscribe", "devices": ["left", "right"], "id": 1}
        initial = both.current
        assert {m["device"] for m in initial} == {"left", "right"} and all(m["seq"] == 0 for m in initial)
        left = await unix_server.subscriber(devices=["left"], id="L")
        assert left.ok["devices"] == ["left"] and [m["device"] for m in left.current] == ["left"]

        server.publish(orient("right", 2_000_000, (0.0, 1.0, 0.0, 0.0)))
        server.publish(orient("left", 2_500_000, (0.0, 0.0, 1.0, 0.0), dragging=True,
                              arc=((0.0, 0.0, 1.0), (0.0, 0.6, 0.8)), axis=(1.0, 0.0, 0.0)))
        m1, m2 = await both.recv(), await both.recv()
        assert (m1["device"], m1["seq"], m1["t"], m1["q"]) == ("right", 1, 2.0, [0.0, 1.0, 0.0, 0.0])
        assert m2["device"] == "left" and m2["dragging"] is True and m2["arc"] == [[0, 0, 1], [0, 0.6, 0.8]]
        assert m2["axis"] == [1.0, 0.0, 0.0] and "id" not in m2
        only = await left.recv()
        assert only["device"] == "left" and only["seq"] == 1

        await both.send({"cmd": "subscribe", "devices": ["nope"], "id": 3})
        err = await both.recv()
        assert err["type"] == "error" and err["error"] == "unknown_device" and err["id"] == 3
        await both.send({"cmd": "unsubscribe", "id": 4})
        assert (await both.recv())["cmd"] == "unsubscribe"
        server.publish(orient("left"))
        await both.send({"cmd": "ping", "id": 5})
        assert await both.recv() == {"type": "ok", "cmd": "ping", "devices": [], "id": 5}

    unix_server.run(body())


def test_get_set_reset_and_set_validation(unix_server):
    async def body():
        await unix_server.start()
        watcher = await unix_server.subscriber()
        c = await unix_server.client()

        await c.send({"cmd": "get", "id": "g"})
        got = await c.recv()
        assert got["type"] == "orientation" and got["id"] == "g" and got["q"] == [1.0, 0.0, 0.0, 0.0]

        await c.send({"cmd": "set", "q": [0, 0, 0, 3], "id": 2})
        reply = await c.recv()
        assert reply["q"] == [0.0, 0.0, 0.0, 1.0] and reply["id"] == 2 and reply["seq"] == 1
        pushed = await watcher.recv()
        assert pushed["q"] == [0.0, 0.0, 0.0, 1.0] and pushed["seq"] == 1

        for bad in ([0, 0, 0, 0], [1, 2], "x", [10**400, 0, 0, 0]):  # [1e308, 1e308, 0, 0] is valid (normalizes)
            await c.send({"cmd": "set", "q": bad, "id": "bad"})
            err = await c.recv()
            assert err["type"] == "error" and err["error"] == "bad_request" and err["id"] == "bad"
        await c.send(b'{"cmd": "set", "q": [NaN, 0, 0, 1]}\n')
        assert (await c.recv())["error"] == "bad_json"
        await c.send({"cmd": "get"})
        assert (await c.recv())["q"] == [0.0, 0.0, 0.0, 1.0]  # no bad set got through

        await c.send({"cmd": "reset", "id": 9})
        assert (await c.recv())["q"] == [1.0, 0.0, 0.0, 0.0]
        assert (await watcher.recv())["seq"] == 2
        await c.send({"cmd": "get", "device": "ghost", "id": 1})
        assert (await c.recv())["error"] == "unknown_device"

    unix_server.run(body())


def test_status_counts_clients_subscribers_and_errors(unix_server):
    async def body():
        server = await unix_server.start()
        a = await unix_server.client()
        await unix_server.subscriber()
        await a.send(b"nonsense\n")
        await a.recv()
        server.publish(orient())
        await a.send({"cmd": "status", "id": "s"})
        st = await a.recv()
        assert st["type"] == "status" and st["id"] == "s"
        assert st["clients"] == 2 and st["subscribers"] == 1
        assert st["server"]["bad_requests"] == 1 and st["server"]["published"] == 1
        assert st["devices"] == [{"name": "sim", "connected": True}]
        assert st["uptime"] >= 0

    unix_server.run(body())


def test_malformed_line_keeps_connection_and_oversized_closes(unix_server):
    async def body():
        await unix_server.start(max_line_bytes=1024)
        c = await unix_server.client()
        for junk in (b"{\n", b"[]\n", b'{"cmd":"warp","id":1}\n', b"\xff\n"):
            await c.send(junk)
            assert (await c.recv())["type"] == "error"
        await c.send({"cmd": "ping", "id": 2})
        assert (await c.recv())["cmd"] == "ping"
        await c.send(b'{"cmd":"get","pad":"' + b"x" * 2000 + b'"}\n')
        err = await c.recv()
        assert err["error"] == "line_too_long"
        assert await asyncio.wait_for(c.reader.read(), 5) == b""  # closed by the server
        # The server itself is fine.
        await unix_server.client()  # its hello is checked there

    unix_server.run(body())


def test_slow_subscriber_is_conflated_bounded_and_does_not_stall_others(unix_server):
    """A client that never reads: the fast one gets every message, the slow one's
    backlog stays bounded (transport buffer under the high-water mark plus one
    batch, one pending line per device) and when it finally reads, the last
    thing it gets is the latest state of each device."""

    async def body():
        loop = asyncio.get_running_loop()
        high_water = 16 * 1024
        server = await unix_server.start(names=("a", "b"), high_water=high_water)
        slow_sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        slow_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        slow_sock.setblocking(False)
        await loop.sock_connect(slow_sock, str(unix_server.path))
        await loop.sock_sendall(slow_sock, b'{"cmd":"subscribe"}\n')
        while server.status()["subscribers"] < 1:
            await asyncio.sleep(0.005)
        (slow,) = server.sessions

        fast = await unix_server.subscriber()

        n, batch = 20000, 100
        seqs = {"a": [], "b": []}
        max_buffer = max_pending = 0
        for start_i in range(0, n, batch):
            for i in range(start_i, start_i + batch):
                server.publish(orient("a" if i % 2 else "b", (i + 1) * 125))
            # Pace on the fast reader only: it must get every line, whatever the slow one does.
            for _ in range(batch):
                msg = await fast.recv()
                seqs[msg["device"]].append(msg["seq"])
            max_buffer = max(max_buffer, slow.transport.get_write_buffer_size())
            max_pending = max(max_pending, len(slow.pending))
        assert seqs["a"] == list(range(1, n // 2 + 1)) and seqs["b"] == list(range(1, n // 2 + 1))
        assert slow.paused and slow.counters["conflated"] > n // 2
        assert max_pending <= 2
        line_size = len(wire.encode(wire.OrientationMessage.from_orientation(orient("a", n * 125), n).to_json()))
        assert max_buffer <= high_water + batch * line_size

        # Now the slow one reads everything: the last message per device is the latest state.
        last = {}
        data = b""
        deadline = loop.time() + 10
        while last != {"a": n // 2, "b": n // 2} and loop.time() < deadline:
            chunk = await asyncio.wait_for(loop.sock_recv(slow_sock, 65536), 5)
            assert chunk, "server closed the slow client"
            data += chunk
            *lines, data = data.split(b"\n")
            for line in lines:
                msg = json.loads(line)
                if msg.get("type") == "orientation":
                    last[msg["device"]] = msg["seq"]
        assert last == {"a": n // 2, "b": n // 2}
        slow_sock.close()

    unix_server.run(body(), timeout=60)


def test_a_huge_batch_cannot_push_a_slow_subscriber_far_past_high_water(unix_server):
    """publish_batch with hundreds of orientations (the read after a long stall) to a
    client that does not read and is not paused yet: its transport buffer stays within
    the high-water mark plus BATCH_WRITE_BYTES and the rest of the batch is conflated
    (one pending line), while a client that reads gets every line in order."""

    async def body():
        loop = asyncio.get_running_loop()
        high_water = 16 * 1024
        server = await unix_server.start(names=("a",), high_water=high_water)
        slow_sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        slow_sock.setblocking(False)
        await loop.sock_connect(slow_sock, str(unix_server.path))
        await loop.sock_sendall(slow_sock, b'{"cmd":"subscribe"}\n')
        while server.status()["subscribers"] < 1:
            await asyncio.sleep(0.005)
        (slow,) = server.sessions
        # A small kernel send buffer on the server's side of the slow connection: the
        # batch lands in the transport's buffer almost at once, as with a full socket.
        slow.transport.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
        fast = await unix_server.subscriber()
        assert not slow.paused and slow.transport.get_write_buffer_size() == 0
        n = 600  # about 70 kB of lines, in one batch
        server.publish_batch([orient("a", (i + 1) * 125) for i in range(n)])
        assert slow.transport.get_write_buffer_size() <= high_water + BATCH_WRITE_BYTES + 512  # a line < 512 B
        assert slow.paused and len(slow.pending) == 1 and slow.counters["conflated"] > n // 2
        assert [(await fast.recv())["seq"] for _ in range(n)] == list(range(1, n + 1))
        slow_sock.close()

    unix_server.run(body(), timeout=30)


def test_a_batch_reaches_full_rate_choosy_and_rate_limited_subscribers_alike(unix_server):
    """publish_batch of a multi-device read: full-rate subscribers of every device get
    every line in order (the joined runs), one subscribed to a single device gets only its
    lines (line by line), a rate-limited one gets the latest; every line is counted as
    sent once per subscriber that got it, and the runs path writes the same bytes as
    ``publish`` would."""

    async def body():
        server = await unix_server.start(names=("a", "b"))
        full = [await unix_server.subscriber() for _ in range(2)]
        only_b = await unix_server.subscriber(devices=["b"])
        slow_rate = await unix_server.subscriber(rate=1)
        n = 300  # about 35 kB: several runs of BATCH_WRITE_BYTES
        batch = [orient("a" if i % 3 else "b", (i + 1) * 125, dragging=True,
                        arc=((0.0, 0.0, 1.0), (0.0, 0.6, 0.8))) for i in range(n)]
        server.publish_batch(batch)
        expected = []
        seqs = {"a": 0, "b": 0}
        for o in batch:
            seqs[o.device] += 1
            expected.append((o.device, seqs[o.device], o.t_us / 1e6))
        for c in full:
            got = [await c.recv() for _ in range(n)]
            assert [(m["device"], m["seq"], m["t"]) for m in got] == expected
        got_b = [await only_b.recv() for _ in range(seqs["b"])]
        assert [(m["device"], m["seq"]) for m in got_b] == [e[:2] for e in expected if e[0] == "b"]
        latest = await slow_rate.recv_until(lambda m: m.get("seq") == seqs["a"] and m["device"] == "a", timeout=5)
        assert latest["t"] == max(e[2] for e in expected if e[0] == "a")
        sent = {("rate" if s.min_interval_ns else "all" if s.all_devices else "b"): [] for s in server.sessions}
        for s in server.sessions:
            sent["rate" if s.min_interval_ns else "all" if s.all_devices else "b"].append(s.counters["sent"])
        # The stream lines only (the initial states are replies): every one, once each.
        assert sent["all"] == [n, n] and sent["b"] == [seqs["b"]]
        assert sent["rate"][0] <= 4  # one per device at most per second, the latest

    unix_server.run(body(), timeout=30)


def test_runs_join_lines_into_write_sized_pieces():
    from arcball_hid.service.server import Numbered, _runs

    def encoded(line: bytes) -> Numbered:
        update = Numbered(orient(), 1)
        update._line = line  # lines of chosen lengths: the joining is what is tested here
        return update

    lines = [bytes([65 + i % 26]) * (700 + i) for i in range(40)]
    items = [("a", encoded(line)) for line in lines]
    runs = _runs(items)
    assert b"".join(r for r, _, _ in runs) == b"".join(lines)
    assert [first for _, first, _ in runs] == [0] + [after for _, _, after in runs[:-1]]
    assert runs[-1][2] == len(items)
    for run_bytes, first, after in runs[:-1]:
        assert len(run_bytes) >= BATCH_WRITE_BYTES > len(run_bytes) - len(lines[after - 1])
    assert _runs([("a", encoded(b"x\n"))]) == [(b"x\n", 0, 1)]


def test_updates_are_encoded_only_when_taken_and_a_slow_rate_sees_what_full_rate_saw(unix_server, monkeypatch):
    """Work only for what someone takes: with only a 50 Hz subscriber, 1000 updates cost
    one encoding per line it gets, not 1000; and each line is the update published under
    its seq."""
    from arcball_hid.service import server as server_module

    calls = []
    real = wire.encode_orientation
    monkeypatch.setattr(server_module.wire, "encode_orientation",
                        lambda o, seq: calls.append(seq) or real(o, seq))
    clock = [0]

    async def body():
        server = await unix_server.start(clock_ns=lambda: clock[0])
        slow = await unix_server.subscriber(rate=50)
        calls.clear()
        for i in range(1000):  # 1 kHz for one second of the server's clock
            clock[0] = i * 1_000_000
            server.publish_batch([orient(t_us=i, q=(1.0, 0.0, 0.0, 0.0))])
            if i % 100 == 0:
                await asyncio.sleep(0)
        clock[0] += 1_000_000_000  # the rate limit's interval is over: the held newest goes out
        slow_lines = []
        with contextlib.suppress(asyncio.TimeoutError):  # drained: the test goes on
            while True:
                slow_lines.append(await slow.recv(timeout=0.2))
        return slow_lines, len(calls)

    slow_lines, encodings = unix_server.run(body())
    assert 40 <= len(slow_lines) <= 55 and encodings == len(slow_lines)
    seqs = [m["seq"] for m in slow_lines]
    assert seqs == sorted(seqs) and seqs[-1] == 1000  # the newest is never lost
    # Each is the very update a full-rate subscriber got under that seq (update i, t = i us).
    for m in slow_lines:
        assert m["t"] == (m["seq"] - 1) / 1e6


def test_rate_limited_subscriber_gets_latest_at_most_rate(unix_server):
    async def body():
        server = await unix_server.start()
        c = await unix_server.subscriber(rate=20)
        for i in range(1, 101):
            server.publish(orient(t_us=i))
        msg = await c.recv_until(lambda m: m.get("seq") == 100, timeout=5)
        assert msg["t"] == 100 / 1e6
        st = server.status()
        assert st["server"]["conflated"] > 50

    unix_server.run(body())


def test_stale_socket_replaced_live_socket_kept_file_refused(tmp_path):
    async def body():
        path = sock_path(tmp_path)
        # A stale socket file: bound, then its owner died without unlinking.
        stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        stale.bind(str(path))
        stale.close()
        assert path.exists()
        first = Server(TableController())
        await first.listen_unix(path)
        c = await LineClient.open(path)
        assert (await c.recv())["type"] == "hello"

        second = Server(TableController())
        with pytest.raises(SocketInUse):
            await second.listen_unix(path)
        d = await LineClient.open(path)  # the first still serves on it
        assert (await d.recv())["type"] == "hello"
        await c.close()
        await d.close()
        await first.close()

        other = tmp_path / "plain"
        other.write_text("not a socket")
        with pytest.raises(ArcballHidError):
            await Server(TableController()).listen_unix(other)
        assert other.read_text() == "not a socket"

    run(body())


def test_tcp_loopback_only_unless_allowed(tmp_path):
    async def body():
        server = Server(TableController())
        with pytest.raises(ArcballHidError, match="loopback"):
            await server.listen_tcp("0.0.0.0", 0)
        port = await server.listen_tcp("127.0.0.1", 0)
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        hello = json.loads(await asyncio.wait_for(reader.readline(), 5))
        assert hello["type"] == "hello"
        writer.close()
        await server.close()

    run(body())


def test_adopt_listening_socket_like_systemd(tmp_path):
    async def body():
        path = sock_path(tmp_path)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.bind(str(path))
        sock.listen(8)
        server = Server(TableController())
        await server.adopt(sock)
        c = await LineClient.open(path)
        assert (await c.recv())["type"] == "hello"
        await c.close()
        await server.close()

    run(body())


def test_socket_group_must_exist(tmp_path):
    async def body():
        with pytest.raises(ArcballHidError, match="group"):
            await Server(TableController()).listen_unix(sock_path(tmp_path), group="no-such-group-xyz")

    run(body())


def test_encode_once_is_what_the_wire_module_parses(tmp_path):
    """The broadcast bytes parse back to the published orientation."""
    o = orient("sim", 5_000_000, (0.5, 0.5, 0.5, 0.5), dragging=True, axis=(0.0, 0.0, 1.0))
    line = wire.encode(wire.OrientationMessage.from_orientation(o, 3).to_json())
    client = wire.ClientConnection()
    client.receive_data(line)
    (msg,) = client.events_received()
    assert msg.to_orientation() == o and msg.seq == 3


def test_socket_group_and_mode(tmp_path):
    import grp

    group = grp.getgrgid(os.getgid()).gr_name  # our own group: chown to it needs no privilege

    async def body():
        server = Server(TableController())
        await server.listen_unix(sock_path(tmp_path), mode=0o660, group=group)
        st = os.stat(sock_path(tmp_path))
        assert stat.S_IMODE(st.st_mode) == 0o660 and st.st_gid == os.getgid()
        await server.close()

    run(body())


def test_controller_failure_is_an_internal_error_reply_not_a_dropped_connection(unix_server):
    class Broken(TableController):
        def reset(self, device):
            raise RuntimeError("boom")

    async def body():
        await unix_server.start(controller=Broken())
        c = await unix_server.client()
        await c.send({"cmd": "reset", "id": 1})
        err = await c.recv()
        assert err["error"] == "internal" and "boom" in err["message"] and err["id"] == 1
        await c.send({"cmd": "ping", "id": 2})
        assert (await c.recv())["id"] == 2

    unix_server.run(body())


BIG_INT = "1" + "0" * 400  # a JSON integer beyond the range of a double


def test_overflowing_numbers_get_error_replies_and_the_connection_stays(unix_server):
    """``id: 1e999`` (inf) and 400-digit integers are bad requests, answered; the connection stays."""

    async def body():
        server = await unix_server.start()
        c = await unix_server.client()
        lines = [
            b'{"cmd":"ping","id":1e999}\n',
            b'{"cmd":"set","id":2,"q":[' + BIG_INT.encode() + b',0,0,0]}\n',
            b'{"cmd":"subscribe","id":3,"rate":' + BIG_INT.encode() + b"}\n",
            b'{"cmd":"set","id":4,"q":[1e999,0,0,0]}\n',
        ]
        for i, line in enumerate(lines):
            await c.send(line)
            err = await c.recv()
            assert err["type"] == "error" and err["error"] == "bad_request", err
            assert err.get("id") == (None if i == 0 else i + 1)
        await c.send({"cmd": "ping", "id": "alive"})
        assert await c.recv() == {"type": "ok", "cmd": "ping", "devices": [], "id": "alive"}
        assert server.status()["subscribers"] == 0

    unix_server.run(body())


def test_set_with_huge_finite_components_normalizes(unix_server):
    """[1e200, 1e200, 0, 0] is a valid direction (its squared norm overflows, it is not zero)."""

    async def body():
        await unix_server.start()
        c = await unix_server.client()
        await c.send({"cmd": "set", "q": [1e200, 1e200, 0, 0], "id": 1})
        reply = await c.recv()
        assert reply["type"] == "orientation"
        assert reply["q"] == pytest.approx([0.5**0.5, 0.5**0.5, 0.0, 0.0])

    unix_server.run(body())


@pytest.mark.parametrize("request_", [{"rate": 1e-300}, {"rate": 1e300}, {"devices": []}, {"devices": ["nosuch"]}])
def test_a_refused_subscribe_changes_nothing(unix_server, request_):
    """The error reply comes alone: no current state, no stream (nothing half applied)."""

    async def body():
        server = await unix_server.start()
        c = await unix_server.client()
        await c.send({"cmd": "subscribe", "id": 1, **request_})
        err = await c.recv()
        assert err["type"] == "error" and err["id"] == 1 and err["error"] in ("bad_request", "unknown_device")
        assert server.status()["subscribers"] == 0
        server.publish(orient(t_us=5))
        await c.send({"cmd": "ping", "id": 2})
        # The next line is the ping's reply: neither the current state nor the publish was streamed.
        assert (await c.recv())["id"] == 2

    unix_server.run(body())


def test_a_refused_subscribe_keeps_the_previous_subscription(unix_server):
    async def body():
        server = await unix_server.start(names=("left", "right"))
        c = await unix_server.subscriber(devices=["left"], id=1)
        assert [m["device"] for m in c.current] == ["left"]
        await c.send({"cmd": "subscribe", "devices": ["right", "nosuch"], "id": 2})
        assert (await c.recv())["error"] == "unknown_device"
        server.publish(orient(device="right", t_us=1))
        server.publish(orient(device="left", t_us=2))
        msg = await c.recv()
        assert msg["device"] == "left" and msg["t"] == 2 / 1e6

    unix_server.run(body())


def test_a_reply_that_cannot_be_encoded_is_an_internal_error_and_subscribe_is_not_applied(unix_server):
    """A NaN from behind the controller (a bug) must not tear down the transport or half-subscribe."""

    class NaNController(TableController):
        def orientation(self, device):
            return Orientation(t_us=0, device=device, q=(float("nan"), 0.0, 0.0, 1.0))

    async def body():
        server = await unix_server.start(controller=NaNController())
        c = await unix_server.client()
        await c.send({"cmd": "get", "id": 1})
        err = await c.recv()
        assert err["error"] == "internal" and err["id"] == 1
        await c.send({"cmd": "subscribe", "id": 2})
        err = await c.recv()
        assert err["error"] == "internal" and err["id"] == 2
        assert server.status()["subscribers"] == 0
        await c.send({"cmd": "ping", "id": 3})
        assert (await c.recv())["id"] == 3

    unix_server.run(body())


def test_sessions_use_the_servers_clock(unix_server):
    """The rate limiter compares times of one clock, the injected one."""
    fake = {"now": 0}

    async def body():
        server = await unix_server.start(clock_ns=lambda: fake["now"])
        c = await unix_server.subscriber(rate=10)  # the next message is due at fake time 0.1 s
        fake["now"] = 200_000_000  # 0.2 s later on the server's clock
        server.publish(orient(t_us=7))
        # With time.monotonic_ns() in the session, "due" would be hours ahead of the fake clock.
        msg = await c.recv(timeout=2.0)
        assert msg["t"] == 7 / 1e6

    unix_server.run(body())


def test_a_read_only_connection_gets_forbidden_for_set_and_reset_and_may_read(unix_server):
    async def body():
        server = await unix_server.start()
        server.control_policy = lambda transport: False  # the endpoint lets this peer read only
        c = await unix_server.client()
        for cmd in ({"cmd": "set", "q": [0, 1, 0, 0], "id": 1}, {"cmd": "reset", "id": 2}):
            await c.send(cmd)
            reply = await c.recv_until(lambda m: m.get("id") == cmd["id"])
            assert reply["type"] == "error" and reply["error"] == wire.FORBIDDEN
        await c.send({"cmd": "get", "id": 3})
        got = await c.recv_until(lambda m: m.get("id") == 3)
        assert got["type"] == "orientation" and got["q"] == [1.0, 0.0, 0.0, 0.0]  # nothing changed
        assert server.counters["forbidden"] == 2

    unix_server.run(body())
