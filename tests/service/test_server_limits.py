"""Per-client limits (command rate, subscribes), hostile input, the integer-id limit.

Real ``Server`` over real Unix sockets (the ``unix_server`` fixture, conftest.py); time
is the server's injected clock, so "tokens come back" is a step of that clock, not a wait.
"""

from __future__ import annotations

import asyncio
import json

import pytest

from helpers.sockets import LineClient, run
from arcball_hid import wire
from arcball_hid.config import config_from_dict
from arcball_hid.errors import ConfigError
from arcball_hid.service.server import Limits, TokenBucket


async def settle(server, key="commands", turns=50):
    """Let the loop run until ``server.counters[key]`` has not moved for ``turns`` short sleeps."""
    last, still = -1, 0
    while still < turns:
        await asyncio.sleep(0.002)
        now = server.counters[key]
        still = still + 1 if now == last else 0
        last = now
    return last


def test_token_bucket_is_pure_and_exact():
    b = TokenBucket(rate=100.0, burst=3, now_ns=0)
    assert [b.take(0) for _ in range(4)] == [True, True, True, False]
    assert b.wait_ns(0) == 10_000_001
    assert b.take(10_000_000) and not b.take(10_000_000)
    assert b.take(10_000_000 + 10**12) and b.tokens == 2.0  # never more than the burst


def test_a_flooding_client_is_slowed_to_the_rate_and_the_others_are_unaffected(unix_server):
    clock = {"now": 0}

    async def body():
        server = await unix_server.start(clock_ns=lambda: clock["now"],
                                         limits=Limits(command_rate=100.0, command_burst=10))
        flood = await unix_server.client()
        other = await unix_server.client()
        flood.writer.write(b'{"cmd":"ping"}\n' * 50)
        assert await settle(server) == 10  # the burst, then nothing while the clock stands
        assert server.counters["throttled"] >= 1
        await other.send({"cmd": "get", "id": "other"})  # its own bucket: served at once
        assert (await other.recv())["id"] == "other"
        clock["now"] += 50_000_000  # 50 ms at 100/s: five tokens
        assert await settle(server) == 16
        clock["now"] += 10**10  # long enough for everything (the burst caps each refill at 10)
        for _ in range(4):
            await settle(server)
            clock["now"] += 10**10
        assert server.counters["commands"] == 51
        got = [await flood.recv() for _ in range(50)]
        assert all(m["cmd"] == "ping" for m in got)  # slowed, nothing dropped

    unix_server.run(body())


def test_subscribes_beyond_their_rate_are_refused_and_change_nothing(unix_server):
    clock = {"now": 0}

    async def body():
        server = await unix_server.start(names=("a", "b"), clock_ns=lambda: clock["now"],
                                         limits=Limits(subscribe_rate=1.0, subscribe_burst=2))
        c = await unix_server.client()
        await c.send({"cmd": "subscribe", "devices": ["a"], "id": 1})
        await c.recv_until(lambda m: m.get("id") == 1)
        await c.send({"cmd": "subscribe", "devices": ["b"], "id": 2})
        await c.recv_until(lambda m: m.get("id") == 2)
        await c.send({"cmd": "subscribe", "devices": ["a"], "id": 3})
        err = await c.recv_until(lambda m: m.get("id") == 3)
        assert err["type"] == "error" and err["error"] == wire.RATE_LIMITED and "unchanged" in err["message"]
        (session,) = server.sessions
        assert session.subscribed == frozenset({"b"}) and server.counters["rate_limited"] == 1
        clock["now"] += 1_000_000_000
        await c.send({"cmd": "subscribe", "devices": ["a"], "id": 4})
        assert (await c.recv_until(lambda m: m.get("id") == 4))["devices"] == ["a"]

    unix_server.run(body())


def test_a_subscribe_naming_a_device_many_times_sends_its_state_once(unix_server):
    async def body():
        await unix_server.start(names=("a", "b"))
        c = await unix_server.client()
        await c.send({"cmd": "subscribe", "devices": ["b", "a"] * 3000, "id": 1})
        ok = await c.recv()
        assert ok["devices"] == ["b", "a"]
        assert [(await c.recv())["device"] for _ in range(2)] == ["b", "a"]
        await c.send({"cmd": "ping", "id": 2})
        assert (await c.recv())["id"] == 2  # nothing more came before it

    unix_server.run(body())


def test_integer_ids_are_echoed_exactly_up_to_the_limit_and_longer_is_a_bad_request(unix_server):
    async def body():
        await unix_server.start()
        c = await unix_server.client()
        at_limit = int("7" * wire.MAX_INT_DIGITS)
        await c.send(b'{"cmd":"ping","id":' + str(at_limit).encode() + b"}\n")
        line = await c.reader.readline()
        assert json.loads(line)["id"] == at_limit and str(at_limit).encode() in line
        await c.send(b'{"cmd":"ping","id":-' + b"9" * 5000 + b"}\n")
        err = await c.recv()
        assert err["error"] == wire.BAD_REQUEST and str(wire.MAX_INT_DIGITS) in err["message"]
        await c.send({"cmd": "ping", "id": "alive"})
        assert (await c.recv())["id"] == "alive"

    unix_server.run(body())


HOSTILE = ['q"uote', "new\nline", "nul\x00", "tab\tesc\x1b[31m", "\u2028sep\u2029", "émoji 🎛",
           "back\\slash", "</script>", "\ud800"]


def test_hostile_request_values_get_one_valid_json_line_each(unix_server):
    async def body():
        await unix_server.start()
        c = await unix_server.client()
        requests = []
        for value in HOSTILE:
            requests += [{"cmd": "get", "device": value, "id": value}, {"cmd": value, "id": value},
                         {"cmd": "subscribe", "devices": [value], "id": value},
                         {"cmd": "set", "q": [value, 0, 0, 0], "id": value}]
        for req in requests:
            c.writer.write(json.dumps(req).encode() + b"\n")
        c.writer.write(b'{"cmd":"ping","id":"end"}\n')
        lines = []
        while True:
            line = await asyncio.wait_for(c.reader.readline(), 5)
            assert line.endswith(b"\n") and line.count(b"\n") == 1 and line.isascii()
            msg = json.loads(line)
            lines.append(msg)
            if msg.get("id") == "end":
                break
        assert [m["id"] for m in lines[:-1]] == [r["id"] for r in requests]
        assert all(m["type"] == "error" for m in lines[:-1])

    unix_server.run(body())


def test_hostile_device_names_are_escaped_as_data(unix_server):
    async def body():
        names = tuple(h for h in HOSTILE if h != "\ud800")  # config names are valid Unicode text
        server = await unix_server.start(names=names)
        c = await unix_server.client()
        assert c.hello["devices"] == list(names)  # the hello parsed as one line: the names escaped
        await c.send({"cmd": "subscribe", "id": 1})
        msgs = [await c.recv() for _ in range(1 + len(names))]
        assert [m["device"] for m in msgs[1:]] == list(names)
        for name in names:
            await c.send({"cmd": "get", "device": name, "id": name})
            assert (await c.recv())["device"] == name
        from arcball_hid.reports import Orientation

        for name in names:
            server.publish(Orientation(t_us=1, device=name, q=(1.0, 0.0, 0.0, 0.0)))
        for name in names:
            line = await c.reader.readline()
            assert line.count(b"\n") == 1 and json.loads(line)["device"] == name
        await c.send({"cmd": "status", "id": "s"})
        st_line = await c.reader.readline()
        assert [d["name"] for d in json.loads(st_line)["devices"]] == list(names)

    unix_server.run(body())


@pytest.mark.parametrize("key, value, expected", [
    ("control", "root", "one of 'owner', 'group', 'anyone'"),
    ("tcp_control", "yes", "true or false"),
    ("max_clients", 0, ">= 1"),
    ("command_rate", 0, ">= 1"),
    ("client_budget_bytes", 1000, ">= 131,072"),
])
def test_bad_limit_values_are_config_errors_naming_the_key(key, value, expected):
    with pytest.raises(ConfigError) as info:
        config_from_dict({"daemon": {key: value}}, "my.toml")
    text = str(info.value)
    assert "my.toml" in text and f"daemon.{key}" in text and expected in text


def test_the_real_daemon_with_hostile_device_names_from_the_config(tmp_path):
    """Names with quotes, newlines, NUL, ESC, U+2028 and non-ASCII from a TOML config:
    every reply is one valid JSON line naming the device exactly, the state file keeps
    them, and every log line stays one logfmt record."""
    from helpers.daemon import DaemonProcess, short_dir

    d = short_dir()
    names = ['q"uote\nline', "nul\x00esc\x1b[31m", "\u00e9moji \U0001f39b \u2028"]
    toml = "".join(f'[[device]]\nname = {json.dumps(n, ensure_ascii=False)}\nurl = "sim?gesture=rest"\n\n' for n in names)
    (d / "c.toml").write_text(toml, encoding="utf-8")
    daemon = DaemonProcess(d, "--config", str(d / "c.toml")).start()
    try:
        async def body():
            c = await LineClient.open(daemon.socket)
            hello = await c.reader.readline()
            assert json.loads(hello)["devices"] == names
            for i, name in enumerate(names):
                await c.send({"cmd": "set", "device": name, "q": [1, i, 0, 0], "id": name})
                line = await c.reader.readline()
                while json.loads(line).get("id") != name:
                    line = await c.reader.readline()
                assert line.count(b"\n") == 1 and line.isascii() and json.loads(line)["device"] == name
            await c.send({"cmd": "status", "id": "s"})
            st = json.loads(await c.reader.readline())
            assert [dev["name"] for dev in st["devices"]] == names
            await c.close()

        run(body())
    finally:
        assert daemon.stop() == 0
    state = json.loads(daemon.state.read_text())
    assert sorted(state["devices"]) == sorted(names)
    lines = daemon.log_text().splitlines()
    assert lines and all(line.startswith("ts=") for line in lines), lines


def test_the_daemon_exits_2_on_a_bad_limit_naming_file_key_and_expected(tmp_path):
    import subprocess
    import sys

    from helpers.daemon import ROOT

    path = tmp_path / "bad.toml"
    path.write_text('[daemon]\ncontrol = "everyone"\n')
    proc = subprocess.run([sys.executable, "-m", "arcball_hid", "run", "--config", str(path),
                           "--socket", str(tmp_path / "s.sock"), "--state", str(tmp_path / "st.json")],
                          capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    assert proc.returncode == 2
    assert str(path) in proc.stderr and "daemon.control" in proc.stderr and "'owner', 'group', 'anyone'" in proc.stderr
