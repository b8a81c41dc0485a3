"""Commands served in bounded, fair slices; replies under the same backpressure as the stream.

Real ``Server`` over real Unix sockets (the ``unix_server`` fixture, conftest.py, with
``TableController`` behind it, see helpers/sockets.py).  Nothing here measures time: what is bounded is counted
(commands served per loop iteration, bytes queued for a client, counters).
"""

from __future__ import annotations

import asyncio
import json
import logging
import socket

from helpers.sockets import LineClient
from arcball_hid import wire
from arcball_hid.reports import Orientation
from arcball_hid.service.server import BATCH_WRITE_BYTES, Limits


async def raw_client(path, rcvbuf: int | None = None) -> socket.socket:
    """A client socket that reads only when the test says so (the test closes it)."""
    loop = asyncio.get_running_loop()
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    if rcvbuf:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.setblocking(False)
    await loop.sock_connect(s, str(path))
    return s


async def read_lines(s: socket.socket, n: int, timeout: float = 20.0) -> list[dict]:
    loop = asyncio.get_running_loop()
    data, out = b"", []
    while len(out) < n:
        chunk = await asyncio.wait_for(loop.sock_recv(s, 1 << 20), timeout)
        assert chunk, f"closed after {len(out)} lines"
        data += chunk
        *lines, data = data.split(b"\n")
        out += [json.loads(line) for line in lines]
    return out


def test_pipelined_commands_are_served_a_slice_per_loop_turn_and_others_run_between(unix_server):
    """15 000 pings in one write (the outside load test's stall): at most
    commands_per_turn of them are answered per loop iteration, and a subscriber gets a
    published message, another client its ping reply and a new connection its hello
    long before the flood is done."""

    async def body():
        per_turn = 16
        # The per-turn time budget is another test's (with a clock it controls): here only
        # the count bounds a slice, so a slice cut short by a slow machine cannot blur it.
        server = await unix_server.start(limits=Limits(commands_per_turn=per_turn, command_burst=100_000,
                                                       command_rate=1e9, serve_us_per_turn=100_000))
        sub = await unix_server.subscriber()
        other = await unix_server.client()
        flood = await raw_client(unix_server.path)
        n = 15_000
        replies = asyncio.ensure_future(read_lines(flood, n + 1))  # the hello and every reply
        loop = asyncio.get_running_loop()
        sending = asyncio.ensure_future(loop.sock_sendall(flood, b'{"cmd":"ping"}\n' * n))
        base = server.counters["commands"]
        while server.counters["commands"] == base:
            await asyncio.sleep(0)
        server.publish(Orientation(t_us=42, device="sim", q=(1.0, 0.0, 0.0, 0.0)))
        await other.send({"cmd": "ping", "id": "other"})
        got = asyncio.ensure_future(sub.recv())
        pong = asyncio.ensure_future(other.recv())
        newcomer = asyncio.ensure_future(LineClient.open(unix_server.path))  # its hello timed below
        served_when = {}
        per_iteration = []
        last = server.counters["commands"]
        while server.counters["commands"] - base < n + 1:
            await asyncio.sleep(0)  # one loop iteration
            now = server.counters["commands"]
            per_iteration.append(now - last)
            last = now
            for name, fut in (("sub", got), ("other", pong), ("newcomer", newcomer)):
                if fut.done() and name not in served_when:
                    served_when[name] = now - base
            if newcomer.done() and "hello" not in served_when:
                hello = asyncio.ensure_future(newcomer.result().recv())
                served_when["hello"] = -1
            if served_when.get("hello") == -1 and hello.done():
                served_when["hello"] = now - base
        assert max(per_iteration) <= per_turn + 1  # the flooder's slice, plus the other's ping
        assert (await got)["t"] == 42e-6 and (await pong)["id"] == "other"
        assert served_when["sub"] < n // 2 and served_when["other"] < n // 2
        assert 0 <= served_when["hello"] < n // 2 and hello.result()["type"] == "hello"  # new connections too
        await newcomer.result().close()
        lines = await replies
        assert [m["cmd"] for m in lines[1:]] == ["ping"] * n  # nothing lost, in order
        await sending
        flood.close()

    unix_server.run(body(), timeout=60)


def test_a_client_that_does_not_read_its_replies_is_not_read_and_its_backlog_stays_bounded(unix_server):
    """Thousands of status commands from a client that never reads: the daemon stops
    serving and reading it once its buffer is over high_water (replies bounded by
    high_water plus one batch, input by one read), and when it finally reads it gets
    every reply, in order."""

    async def body():
        high_water = 16 * 1024
        server = await unix_server.start(high_water=high_water,
                                         limits=Limits(command_burst=100_000, command_rate=1e9))
        loop = asyncio.get_running_loop()
        s = await raw_client(unix_server.path, rcvbuf=4096)
        while not server.sessions:
            await asyncio.sleep(0.001)
        (session,) = server.sessions
        session.transport.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
        n = 3000
        request = b'{"cmd":"status"}\n'
        sending = asyncio.ensure_future(loop.sock_sendall(s, request * n))
        reply_size = len(wire.encode(wire.StatusMessage(server.status()).to_json())) + 64
        worst_buffer = worst_input = 0
        stable = 0
        last = -1
        while stable < 200:  # until the server has stopped serving this client
            await asyncio.sleep(0)
            worst_buffer = max(worst_buffer, session.transport.get_write_buffer_size())
            worst_input = max(worst_input, session.conn.buffered_bytes)
            now = server.counters["commands"]
            stable = stable + 1 if now == last else 0
            last = now
        assert session.paused
        assert server.counters["commands"] < n
        assert worst_buffer <= high_water + BATCH_WRITE_BYTES + reply_size
        assert worst_input <= 256 * 1024 + len(request)  # one read of the transport at most
        assert server.counters["over_budget"] == 0
        lines = await read_lines(s, n + 1)
        assert [m["type"] for m in lines] == ["hello"] + ["status"] * n
        await sending
        s.close()

    unix_server.run(body(), timeout=60)


def test_a_client_over_its_budget_is_aborted_counted_and_logged_once(unix_server, caplog):
    async def body():
        # A budget below the high-water mark: backpressure cannot keep this client in it.
        server = await unix_server.start(
            high_water=256 * 1024,
            limits=Limits(client_budget_bytes=8 * 1024, command_burst=100_000, command_rate=1e9))
        good = await unix_server.client()
        loop = asyncio.get_running_loop()
        s = await raw_client(unix_server.path, rcvbuf=4096)
        while len(server.sessions) < 2:
            await asyncio.sleep(0.001)
        for x in server.sessions:
            x.transport.get_extra_info("socket").setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4096)
        with caplog.at_level(logging.WARNING, logger="arcball_hid.service.server"):
            sending = asyncio.ensure_future(loop.sock_sendall(s, b'{"cmd":"status"}\n' * 2000))
            while server.counters["over_budget"] == 0:
                await asyncio.sleep(0.001)
            while len(server.sessions) > 1:
                await asyncio.sleep(0.001)
        assert server.counters["over_budget"] == 1
        assert sum("over the budget" in r.getMessage() for r in caplog.records) == 1
        sending.cancel()
        await good.send({"cmd": "ping", "id": 1})
        assert (await good.recv())["id"] == 1  # the others are unaffected
        s.close()

    unix_server.run(body(), timeout=60)


def test_all_clients_together_get_at_most_the_turns_serving_time_then_wait_for_the_next(unix_server):
    """Three clients pipelining at once, a clock that advances 100 us per reading: with
    serve_us_per_turn = 500 the loop serves about five commands per iteration in all
    (not 3 x commands_per_turn), and every client keeps being served (round robin)."""
    clock = {"now": 0}

    def ticking() -> int:
        clock["now"] += 100_000
        return clock["now"]

    async def body():
        server = await unix_server.start(clock_ns=ticking,
                                         limits=Limits(commands_per_turn=32, serve_us_per_turn=500,
                                                       command_rate=1e9, command_burst=100_000))
        loop = asyncio.get_running_loop()
        n = 300
        clients = [await raw_client(unix_server.path) for _ in range(3)]
        while len(server.sessions) < 3:
            await asyncio.sleep(0.001)
        readers = [asyncio.ensure_future(read_lines(c, n + 1)) for c in clients]
        for c in clients:
            await loop.sock_sendall(c, b'{"cmd":"ping"}\n' * n)
        per_iteration, last = [], server.counters["commands"]
        while server.counters["commands"] < 3 * n:
            await asyncio.sleep(0)
            now = server.counters["commands"]
            per_iteration.append(now - last)
            last = now
        assert max(per_iteration) <= 8  # 500 us of 100 us commands, and one over at each slice's end
        served = sorted(s.counters["slices"] for s in server.sessions)
        assert served[0] >= n // 8  # everyone got slices all along, none starved
        for r in readers:
            assert len(await r) == n + 1
        for c in clients:
            c.close()

    unix_server.run(body(), timeout=60)


def test_status_does_not_look_at_every_client_on_every_call(unix_server, monkeypatch):
    """max_client_backlog looks at every client: with 50 clients and 200 status commands
    pipelined, it was 10 000 looks (the load test's O(clients) per status); now it is
    sampled once per BACKLOG_SAMPLE_NS of the server's clock.  subscribers is exact."""
    from arcball_hid.service import server as server_mod

    looks = {"n": 0}
    original = server_mod.ClientSession.backlog_bytes

    def counted(self):
        looks["n"] += 1
        return original(self)

    monkeypatch.setattr(server_mod.ClientSession, "backlog_bytes", counted)
    clock = {"now": 0}

    async def body():
        server = await unix_server.start(clock_ns=lambda: clock["now"])
        subs = [await unix_server.subscriber() for _ in range(10)]
        idle = [await unix_server.client() for _ in range(39)]
        c = await unix_server.client()
        c.writer.write(b'{"cmd":"status"}\n' * 200)
        replies = [await c.recv() for _ in range(200)]
        assert all(r["clients"] == 50 and r["subscribers"] == 10 for r in replies)
        assert looks["n"] < 200  # one sample of the 50, plus the budget check of each slice (its own client)
        await subs[0].send({"cmd": "unsubscribe"})
        await subs[0].recv()
        await subs[1].close()
        while len(server.sessions) > 49:
            await asyncio.sleep(0.001)
        assert server.status()["subscribers"] == 8

    unix_server.run(body(), timeout=60)


def test_a_client_that_pipelines_then_shuts_its_side_gets_every_reply_then_eof(unix_server):
    """``printf 'cmd\\n' x500 | socat - UNIX-CONNECT:...``: the slices must not lose the
    commands that wait behind the first one when the client's EOF comes."""

    async def body():
        await unix_server.start(limits=Limits(commands_per_turn=8))
        loop = asyncio.get_running_loop()
        s = await raw_client(unix_server.path)
        await loop.sock_sendall(s, b'{"cmd":"ping","id":1}\n' * 500)
        s.shutdown(socket.SHUT_WR)
        lines = await read_lines(s, 501)
        assert [m["type"] for m in lines] == ["hello"] + ["ok"] * 500
        assert await asyncio.wait_for(loop.sock_recv(s, 10), 5) == b""  # then the server closes
        s.close()

    unix_server.run(body())


def test_a_throttled_client_is_woken_once_per_slice_of_tokens_not_per_token(unix_server):
    """At 100 commands/s, 5 per slice, 60 pipelined pings: the burst (10), then about one
    wake-up per 5 tokens.  Waking per token was 50 wake-ups here, and on uvloop (timers
    in whole milliseconds) a spin: 280 000 wake-ups in 8 s under bench_load's flood."""

    async def body():
        server = await unix_server.start(limits=Limits(command_rate=100.0, command_burst=10, commands_per_turn=5))
        c = await unix_server.client()
        c.writer.write(b'{"cmd":"ping"}\n' * 60)
        got = [await c.recv(timeout=10) for _ in range(60)]
        assert all(m["cmd"] == "ping" for m in got)
        assert 1 <= server.counters["throttled"] <= 12

    unix_server.run(body())
