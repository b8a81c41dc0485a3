"""What the server tests share: a real ``Server`` on a Unix socket in tmp_path, its clients,
and the set-up every test repeated (start, connect and read the hello, subscribe and read
the ok and the current states), closed at the end whether the test passed or not."""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any

import pytest
from helpers.sockets import LineClient, TableController

from arcball_hid.service.server import Server


class Served:
    """Call order: ``run(body())`` once; inside ``body``: ``await start(...)``, then
    ``client()`` / ``subscriber(...)`` as often as the test needs."""

    def __init__(self, path) -> None:
        assert len(str(path)) < 100  # socket paths are limited to about 100 characters
        self.path = path
        self.server: Server | None = None
        self.clients: list[LineClient] = []

    async def start(self, names=("sim",), controller: Any = None, **kw) -> Server:
        """A server behind ``controller`` (default: a TableController of ``names``), listening."""
        self.server = Server(controller if controller is not None else TableController(names), **kw)
        await self.server.listen_unix(self.path)
        return self.server

    async def client(self) -> LineClient:
        """A connected client whose hello has been read (it is ``client.hello``)."""
        c = await LineClient.open(self.path)
        self.clients.append(c)
        c.hello = await c.recv()
        assert c.hello["type"] == "hello"
        return c

    async def subscriber(self, **subscribe) -> LineClient:
        """A client subscribed with ``subscribe`` (e.g. ``devices=[...]``, ``rate=20``) whose
        ok (``client.ok``) and current states (``client.current``) have been read."""
        c = await self.client()
        await c.send({"cmd": "subscribe", **subscribe})
        c.ok = await c.recv()
        assert c.ok["type"] == "ok", c.ok
        c.current = [await c.recv() for _ in c.ok["devices"]]
        return c

    async def close(self) -> None:
        for c in self.clients:
            await c.close()
        if self.server is not None:
            await self.server.close()

    def run(self, coro, timeout: float = 20.0) -> Any:
        """Run the test's body with an overall bound, then close every client and the server.
        Returns what the body returned."""

        async def main() -> Any:
            try:
                return await asyncio.wait_for(coro, timeout)
            finally:
                with contextlib.suppress(OSError):  # a test may have closed them itself
                    await self.close()

        return asyncio.run(main())


@pytest.fixture
def unix_server(tmp_path) -> Served:
    return Served(tmp_path / "s.sock")
