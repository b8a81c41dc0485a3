"""The daemon's event loop choice: the standard loop or uvloop, same behaviour."""

from __future__ import annotations

import asyncio

import pytest
from helpers.daemon import DaemonProcess, short_dir
from helpers.sockets import LineClient, TableController

from arcball_hid.config import config_from_dict
from arcball_hid.errors import ConfigError
from arcball_hid.reports import Orientation
from arcball_hid.service import loop
from arcball_hid.service.server import Server


def test_names_and_errors():
    assert loop.loop_factory("asyncio") is asyncio.SelectorEventLoop
    import uvloop  # a dependency of the package where it builds (not Windows)

    assert loop.loop_factory("auto") is uvloop.new_event_loop
    assert loop.loop_factory("uvloop") is uvloop.new_event_loop
    with pytest.raises(ConfigError, match="daemon.event_loop: got 'trio'"):
        loop.loop_factory("trio")
    with pytest.raises(ConfigError, match="daemon.event_loop"):
        config_from_dict({"daemon": {"event_loop": "trio"}})


@pytest.mark.parametrize("name", ["asyncio", "uvloop"])
def test_the_server_streams_and_answers_on_either_loop(tmp_path, name):
    """The same server on both loops: hello, subscribe, a published batch, set (uvloop's
    transports are not asyncio.Transport subclasses; the server duck-types them)."""

    async def body():
        assert loop.loop_name(asyncio.get_running_loop()) == name
        server = Server(TableController())
        path = tmp_path / "s.sock"
        await server.listen_unix(path)
        c = await LineClient.open(path)
        assert (await c.recv())["type"] == "hello"
        await c.send({"cmd": "subscribe"})
        await c.recv()  # ok
        await c.recv()  # the current state
        server.publish_batch([Orientation(t_us=t, device="sim", q=(1.0, 0.0, 0.0, 0.0)) for t in (5, 6, 7)])
        got = [await c.recv() for _ in range(3)]
        assert [m["seq"] for m in got] == [1, 2, 3]
        await c.send({"cmd": "set", "q": [0, 0, 1, 0], "id": 9})
        reply = await c.recv_until(lambda m: m.get("id") == 9)
        assert reply["q"] == [0.0, 0.0, 1.0, 0.0]
        await c.close()
        await server.close()

    loop.run(asyncio.wait_for(body(), 20), name)


@pytest.mark.parametrize("name", ["asyncio", "uvloop"])
def test_the_daemon_says_which_loop_it_runs(name):
    d = DaemonProcess(short_dir(), "--event-loop", name).start()
    try:
        from arcball_hid.client import Client

        with Client(d.socket) as c:
            assert c.status()["event_loop"] == name
    finally:
        d.stop()
