"""Access control by peer credentials (SO_PEERCRED), per endpoint, tested as real other users.

The tests run as root (as this project's test tiers do).  Each "other user" is a real child process (``fork``, then
``setgroups``/``setgid``/``setuid`` to an unprivileged id) that connects to the
real server over a real Unix socket whose mode (and group) let it in, sends
commands and reports the replies through a pipe.
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
import stat
import tempfile
import textwrap
from pathlib import Path

import pytest

from helpers.daemon import DaemonProcess
from helpers.sockets import LineClient, TableController, run
from arcball_hid import wire
from arcball_hid.config import loader
from arcball_hid.service import server as server_mod
from arcball_hid.service.server import Server, unix_control_policy

NOBODY, NOGROUP = 65534, 65534
OTHER = 65533  # a uid and gid no account has: a peer in no group of ours

SET = {"cmd": "set", "q": [0, 1, 0, 0], "id": "set"}
RESET = {"cmd": "reset", "id": "reset"}
READS = [{"cmd": "get", "id": "get"}, {"cmd": "status", "id": "status"}, {"cmd": "ping", "id": "ping"},
         {"cmd": "subscribe", "id": "sub"}]


def shared_dir() -> Path:
    """A short directory other users may traverse (not list): pytest's tmp_path is root's alone."""
    d = Path(tempfile.mkdtemp(prefix="abh-acc-", dir="/tmp"))
    d.chmod(0o711)
    return d


def _child(path: str, commands: list[dict], uid: int, gid: int, groups: list[int], w: int) -> None:
    os.setgroups(groups)
    os.setgid(gid)
    os.setuid(uid)
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(10)
    s.connect(path)
    f = s.makefile("rwb")
    out = {"uid": os.getuid(), "hello": json.loads(f.readline()), "replies": {}}
    for cmd in commands:
        f.write(json.dumps(cmd).encode() + b"\n")
        f.flush()
        while True:  # stream lines (after subscribe) may come before a reply
            msg = json.loads(f.readline())
            if msg.get("id") == cmd["id"]:
                out["replies"][cmd["id"]] = msg
                break
    os.write(w, json.dumps(out).encode())


def _read_all(fd: int) -> bytes:
    chunks = []
    while chunk := os.read(fd, 65536):
        chunks.append(chunk)
    return b"".join(chunks)


async def as_user(path, commands, uid, gid, groups=()) -> dict:
    """Run ``commands`` over a fresh connection to ``path`` from a child process of that uid/gid."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        code = 1
        try:
            os.close(r)
            _child(str(path), commands, uid, gid, list(groups), w)
            code = 0
        except BaseException as exc:  # reported to the parent, which fails the test with it
            os.write(w, json.dumps({"error": repr(exc)}).encode())
        finally:
            os._exit(code)
    os.close(w)
    loop = asyncio.get_running_loop()
    data = await loop.run_in_executor(None, _read_all, r)
    os.close(r)
    _, status = await loop.run_in_executor(None, os.waitpid, pid, 0)
    result = json.loads(data or b'{"error": "no output"}')
    assert "error" not in result, result
    assert os.waitstatus_to_exitcode(status) == 0
    assert result["uid"] == uid
    return result


def kinds(result: dict) -> dict[str, str]:
    return {k: (m["error"] if m["type"] == "error" else m["type"]) for k, m in result["replies"].items()}


READ_OK = {"get": "orientation", "status": "status", "ping": "ok", "sub": "ok"}


def test_owner_policy_other_uid_may_read_and_gets_forbidden_for_set_and_reset(tmp_path):
    async def body():
        d = shared_dir()
        server = Server(TableController())
        await server.listen_unix(d / "s.sock", mode=0o666, control="owner")
        other = await as_user(d / "s.sock", [SET, RESET, *READS], NOBODY, NOGROUP)
        assert kinds(other) == {"set": wire.FORBIDDEN, "reset": wire.FORBIDDEN, **READ_OK}
        assert "changes state" in other["replies"]["set"]["message"]
        assert server.counters["forbidden"] == 2
        assert server.controller.table["sim"].q == (1.0, 0.0, 0.0, 0.0)  # nothing changed
        # Root (and the owner: here the same uid) may.
        me = await LineClient.open(d / "s.sock")
        await me.recv()
        await me.send(SET)
        assert (await me.recv())["q"] == [0.0, 1.0, 0.0, 0.0]
        await me.close()
        await server.close()

    run(body())


def test_the_owner_is_allowed_others_are_not_root_always(tmp_path):
    """A daemon owned by another uid than root: its owner may control, a third uid may not."""

    async def body():
        d = shared_dir()
        server = Server(TableController())
        server.control_policy = unix_control_policy("owner", owner_uid=NOBODY, group_gid=None)
        await server.listen_unix(d / "s.sock", mode=0o666)  # control=None: the server's policy
        owner = await as_user(d / "s.sock", [SET, {"cmd": "get", "id": "get"}], NOBODY, NOGROUP)
        assert kinds(owner) == {"set": "orientation", "get": "orientation"}
        third = await as_user(d / "s.sock", [RESET, {"cmd": "get", "id": "get"}], OTHER, OTHER)
        assert kinds(third) == {"reset": wire.FORBIDDEN, "get": "orientation"}
        assert third["replies"]["get"]["q"] == [0.0, 1.0, 0.0, 0.0]  # the owner's set stands
        me = await LineClient.open(d / "s.sock")
        await me.recv()
        await me.send(RESET)
        assert (await me.recv())["q"] == [1.0, 0.0, 0.0, 0.0]  # root
        await me.close()
        await server.close()

    run(body())


def test_group_policy_lets_the_sockets_group_control_by_primary_or_supplementary_gid(tmp_path):
    async def body():
        d = shared_dir()
        server = Server(TableController())
        await server.listen_unix(d / "s.sock", mode=0o666, group="nogroup", control="group")
        assert os.stat(d / "s.sock").st_gid == NOGROUP
        primary = await as_user(d / "s.sock", [SET], OTHER, NOGROUP)
        supplementary = await as_user(d / "s.sock", [RESET], OTHER, OTHER, groups=[NOGROUP])
        outsider = await as_user(d / "s.sock", [SET, *READS], OTHER, OTHER)
        assert kinds(primary) == {"set": "orientation"}
        assert kinds(supplementary) == {"reset": "orientation"}
        assert kinds(outsider) == {"set": wire.FORBIDDEN, **READ_OK}
        await server.close()

    run(body())


def test_group_mode_socket_keeps_outsiders_out_entirely(tmp_path):
    """With socket_mode 0o660 the kernel refuses a peer outside the group before any policy."""

    async def body():
        d = shared_dir()
        server = Server(TableController())
        await server.listen_unix(d / "s.sock", mode=0o660, group="nogroup", control="group")
        member = await as_user(d / "s.sock", [SET], OTHER, NOGROUP)
        assert kinds(member) == {"set": "orientation"}
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                os.close(r)
                os.setgroups([])
                os.setgid(OTHER)
                os.setuid(OTHER)
                s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
                try:
                    s.connect(str(d / "s.sock"))
                    os.write(w, b"connected")
                except PermissionError:
                    os.write(w, b"refused")
                code = 0
            finally:
                os._exit(code)
        os.close(w)
        loop = asyncio.get_running_loop()
        assert await loop.run_in_executor(None, _read_all, r) == b"refused"
        os.close(r)
        await loop.run_in_executor(None, os.waitpid, pid, 0)
        await server.close()

    run(body())


def test_anyone_policy_lets_every_peer_control(tmp_path):
    async def body():
        d = shared_dir()
        server = Server(TableController())
        await server.listen_unix(d / "s.sock", mode=0o666, control="anyone")
        other = await as_user(d / "s.sock", [SET], OTHER, OTHER)
        assert kinds(other) == {"set": "orientation"}
        await server.close()

    run(body())


def test_tcp_is_read_only_unless_configured(tmp_path):
    async def body():
        server = Server(TableController())
        port = await server.listen_tcp("127.0.0.1", 0)
        port_rw = await server.listen_tcp("127.0.0.1", 0, control=True)
        for p, expect in ((port, wire.FORBIDDEN), (port_rw, "orientation")):
            reader, writer = await asyncio.open_connection("127.0.0.1", p)
            await reader.readline()
            writer.write(json.dumps(SET).encode() + b"\n")
            reply = json.loads(await asyncio.wait_for(reader.readline(), 5))
            assert (reply.get("error") or reply["type"]) == expect
            writer.write(b'{"cmd":"get","id":1}\n')
            assert json.loads(await asyncio.wait_for(reader.readline(), 5))["type"] == "orientation"
            writer.close()
        await server.close()

    run(body())


def test_adopted_sockets_get_the_same_policy(tmp_path):
    """A socket bound by someone else (systemd) and handed over: Unix by credentials, TCP read-only."""

    async def body():
        d = shared_dir()
        path = d / "sd.sock"
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.bind(str(path))
        os.chmod(path, 0o666)
        sock.listen(8)
        tcp = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        tcp.bind(("127.0.0.1", 0))
        tcp.listen(8)
        port = tcp.getsockname()[1]
        server = Server(TableController())
        await server.adopt(sock, control="owner")
        await server.adopt(tcp)
        other = await as_user(path, [SET, {"cmd": "get", "id": "get"}], NOBODY, NOGROUP)
        assert kinds(other) == {"set": wire.FORBIDDEN, "get": "orientation"}
        me = await LineClient.open(path)
        await me.recv()
        await me.send(SET)
        assert (await me.recv())["type"] == "orientation"
        await me.close()
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        await reader.readline()
        writer.write(json.dumps(RESET).encode() + b"\n")
        assert json.loads(await asyncio.wait_for(reader.readline(), 5))["error"] == wire.FORBIDDEN
        writer.close()
        await server.close()

    run(body())


def test_endpoints_count_their_own_clients_and_a_web_like_endpoint_sets_its_own_policy(tmp_path):
    """Each listener is its own Endpoint (max_clients apiece); an adapter that is not a
    listener makes one with ``Server.endpoint`` and hands it to ``ClientSession``."""

    async def body():
        d = shared_dir()
        server = Server(TableController())
        await server.listen_unix(d / "a.sock", control="owner", max_clients=1)
        await server.listen_unix(d / "b.sock", control="owner", max_clients=1)
        a = await LineClient.open(d / "a.sock")
        b = await LineClient.open(d / "b.sock")
        assert (await a.recv())["type"] == "hello" and (await b.recv())["type"] == "hello"
        extra = await LineClient.open(d / "a.sock")
        refused = await extra.recv()
        assert refused["error"] == wire.TOO_MANY_CLIENTS and "at most 1" in refused["message"]
        assert await asyncio.wait_for(extra.reader.read(), 5) == b""
        await a.close()
        while server.endpoints[0].clients:
            await asyncio.sleep(0.005)
        again = await LineClient.open(d / "a.sock")
        assert (await again.recv())["type"] == "hello"
        assert server.counters["too_many_clients"] == 1 and len(server.sessions) == 2
        read_only = server.endpoint("web", lambda _t: False, max_clients=4)
        session = server_mod.ClientSession(server, read_only)
        assert session.endpoint is read_only and read_only.clients == 0
        for c in (again, b, extra):
            await c.close()
        await server.close()

    run(body())


def test_control_modes_are_the_same_in_the_config_and_the_server():
    assert loader.CONTROL_MODES == server_mod.CONTROL_MODES
    assert loader.DaemonConfig().control == "owner" and loader.DaemonConfig().tcp_control is False


def test_the_real_daemon_refuses_set_from_another_user_and_takes_it_from_root():
    d = shared_dir()
    (d / "c.toml").write_text(textwrap.dedent("""
        [daemon]
        socket_mode = 0o666
        control = "owner"

        [[device]]
        name = "sim"
        url = "sim?gesture=rest"
    """))
    daemon = DaemonProcess(d, "--config", str(d / "c.toml")).start()
    try:
        async def body():
            other = await as_user(daemon.socket, [SET, RESET, *READS], NOBODY, NOGROUP)
            assert kinds(other) == {"set": wire.FORBIDDEN, "reset": wire.FORBIDDEN, **READ_OK}

        run(body())
        with daemon.client() as c:
            assert c.set((0.0, 0.0, 1.0, 0.0)).q == pytest.approx((0.0, 0.0, 1.0, 0.0))
            st = c.status()
        assert st["server"]["forbidden"] == 2
        assert stat.S_IMODE(os.stat(daemon.socket).st_mode) == 0o666
    finally:
        assert daemon.stop() == 0
