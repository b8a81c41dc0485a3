"""The Python client (sync and asyncio) against the real server over a real Unix socket."""

from __future__ import annotations

import asyncio
import json

import pytest

from helpers.sockets import TableController, ThreadedServer, run
from arcball_hid.client import AsyncClient, Client, RequestFailed
from arcball_hid.errors import ArcballHidError
from arcball_hid.reports import Orientation
from arcball_hid.service.server import Server


@pytest.fixture
def served(tmp_path):
    srv = ThreadedServer(tmp_path / "c.sock", names=("left", "right"))
    yield srv
    srv.stop()


def test_sync_client_commands(served):
    with Client(served.path) as c:
        assert c.hello.protocol == 1 and c.hello.devices == ("left", "right")
        assert c.get().device == "left"
        assert c.get("right").q == (1.0, 0.0, 0.0, 0.0)
        moved = c.set((0, 2, 0, 0), device="right")
        assert moved.q == (0.0, 1.0, 0.0, 0.0) and moved.seq == 1
        assert c.get("right").q == (0.0, 1.0, 0.0, 0.0)
        assert c.reset("right").q == (1.0, 0.0, 0.0, 0.0)
        st = c.status()
        assert st["clients"] == 1 and [d["name"] for d in st["devices"]] == ["left", "right"]
        with pytest.raises(RequestFailed) as info:
            c.get("ghost")
        assert info.value.code == "unknown_device"
        with pytest.raises(ValueError):
            c.set((0, 0, 0, 0))  # refused locally, before it is sent
        assert c.get().device == "left"  # still usable after the error


def test_sync_client_subscribe_iterates_stream(served):
    with Client(served.path, timeout=5) as c:
        stream = c.subscribe(devices=["right"])
        first = next(stream)
        assert first.device == "right" and first.seq == 0
        for i in range(1, 6):
            served.call(served.server.publish, Orientation(t_us=i * 1000, device="right", q=(1.0, 0.0, 0.0, 0.0)))
            served.call(served.server.publish, Orientation(t_us=i * 1000, device="left", q=(1.0, 0.0, 0.0, 0.0)))
        got = [next(stream) for _ in range(5)]
        assert [m.seq for m in got] == [1, 2, 3, 4, 5] and {m.device for m in got} == {"right"}
        assert got[-1].t == pytest.approx(0.005)
        # A request in the middle of a stream still gets its own reply.
        assert c.get("left").seq == 5


def test_client_finds_socket_from_environment(served, monkeypatch):
    monkeypatch.setenv("ARCBALL_HID_SOCKET", str(served.path))
    with Client() as c:
        assert c.hello.devices == ("left", "right")


def test_client_connection_errors(tmp_path):
    with pytest.raises(OSError):
        Client(tmp_path / "missing.sock").connect()
    with pytest.raises(ConnectionError):
        Client(tmp_path / "x.sock").get()


def test_async_client(tmp_path):
    async def body():
        path = tmp_path / "a.sock"
        server = Server(TableController(("sim",)))
        await server.listen_unix(path)
        async with AsyncClient(path) as c:
            assert c.hello.devices == ("sim",)
            assert (await c.set((0, 0, 1, 0))).q == (0.0, 0.0, 1.0, 0.0)
            assert (await c.get()).q == (0.0, 0.0, 1.0, 0.0)
            assert (await c.reset()).q == (1.0, 0.0, 0.0, 0.0)
            assert (await c.status())["subscribers"] == 0
            with pytest.raises(RequestFailed):
                await c.get("nope")
            stream = c.subscribe(rate=1000)
            assert (await anext(stream)).seq == 2
            server.publish(Orientation(t_us=7, device="sim", q=(0.0, 0.0, 0.0, 1.0), dragging=True))
            msg = await anext(stream)
            assert msg.seq == 3 and msg.dragging and msg.q == (0.0, 0.0, 0.0, 1.0)
            await stream.aclose()
        await server.close()

    run(body())


def test_async_client_over_tcp():
    async def body():
        server = Server(TableController(("sim",)))
        port = await server.listen_tcp("127.0.0.1", 0)
        async with AsyncClient(f"tcp:127.0.0.1:{port}") as c:
            assert (await c.get()).device == "sim"

        def blocking() -> str:
            with Client(f"tcp:127.0.0.1:{port}") as c:
                return c.get().device

        assert await asyncio.get_running_loop().run_in_executor(None, blocking) == "sim"
        await server.close()

    asyncio.run(asyncio.wait_for(body(), 20))


def cli(capsys, *args: str) -> tuple[int, str, str]:
    """The real CLI entry point, in this process."""
    from arcball_hid.cli import main

    code = main(list(args))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("command", ["ctl", "subscribe"])
def test_a_malformed_tcp_address_is_a_message_not_a_traceback(command, capsys):
    """``--socket tcp:nohost`` is a usage message naming the expected form, not a ValueError traceback."""
    args = ["--socket", "tcp:nohost"] + (["get"] if command == "ctl" else [])
    code, _, err = cli(capsys, command, *args)
    assert code == 2
    assert "tcp:HOST:PORT" in err and "Traceback" not in err
    with pytest.raises(ArcballHidError, match="tcp:HOST:PORT"):
        Client("tcp:127.0.0.1:notaport")


@pytest.mark.parametrize("command", ["ctl", "subscribe"])
def test_cannot_reach_names_the_resolved_socket_path(command, tmp_path, monkeypatch, capsys):
    """The error names the socket path it tried (resolved from the environment), not just "the default"."""
    missing = tmp_path / "nobody-here.sock"
    monkeypatch.setenv("ARCBALL_HID_SOCKET", str(missing))
    code, _, err = cli(capsys, command, *(["get"] if command == "ctl" else []))
    assert code == 1
    assert str(missing) in err and "default socket" in err


def test_ctl_set_normalizes_huge_components(served, capsys):
    """``ctl set 1e200 1e200 0 0`` normalizes (its squared norm overflows; it is not zero)."""
    code, out, err = cli(capsys, "ctl", "--socket", str(served.path), "set", "1e200", "1e200", "0", "0")
    assert code == 0, err
    assert json.loads(out)["q"] == pytest.approx([0.5**0.5, 0.5**0.5, 0.0, 0.0])
    code, _, err = cli(capsys, "ctl", "--socket", str(served.path), "set", "0", "0", "0", "0")
    assert code == 2 and "zero" in err


@pytest.mark.timeout(10)
def test_client_timeout_property_applies_to_the_connected_socket(served):
    """Setting ``Client.timeout`` reaches the connected socket (subscribe relies on it).
    (Connected with no timeout: if setting one did not reach the socket, the read would hang.)"""
    with Client(served.path, timeout=None) as c:
        c.timeout = 0.05
        assert c.timeout == 0.05
        c.subscribe()  # ok and the current state arrive; then nothing is published
        with pytest.raises(TimeoutError):
            for _ in range(10):
                next(c.messages())
        c.timeout = None
        assert c.timeout is None


def test_tcp_addresses_share_one_parser():
    assert Client("tcp:[::1]:7878").address == ("::1", 7878)
    assert Client("tcp::7878").address == ("127.0.0.1", 7878)
    assert Client("tcp:localhost:1").where == "tcp:localhost:1"
    assert Client("tcp:[::1]:7878").where == "tcp:[::1]:7878"


def test_importing_the_client_does_not_import_numpy():
    """A program that only subscribes (a viewer, a Blender script) imports the client
    module alone: it must not pull in numpy (slow to import) by way of wire -> arcball."""
    import subprocess
    import sys

    code = "import sys, arcball_hid.client; print('numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "False"
