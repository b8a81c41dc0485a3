"""Helpers shared by the socket tests (not collected: no test_ prefix).

``TableController`` stands in for the daemon behind the server: a dict of
device -> Orientation.  It is not a fake of anything this machine lacks; it is
the smallest real implementation of ``server.Controller``, so the server can be
tested on its own over a real Unix socket.  The daemon tests use the real
daemon with real devices.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Any

from arcball_hid.reports import Orientation


class TableController:
    def __init__(self, names=("sim",)) -> None:
        self.table = {n: Orientation(t_us=0, device=n, q=(1.0, 0.0, 0.0, 0.0)) for n in names}

    def device_names(self) -> list[str]:
        return list(self.table)

    def orientation(self, device: str) -> Orientation:
        return self.table[device]

    def set_orientation(self, device: str, q) -> Orientation:
        o = Orientation(t_us=self.table[device].t_us, device=device, q=tuple(q))
        self.table[device] = o
        return o

    def reset(self, device: str) -> Orientation:
        return self.set_orientation(device, (1.0, 0.0, 0.0, 0.0))

    def status(self) -> dict[str, Any]:
        return {"devices": [{"name": n, "connected": True} for n in self.table]}


class LineClient:
    """A raw NDJSON client over asyncio streams, for tests that need byte-level control."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader, self.writer = reader, writer
        # What the set-up read (tests/service/conftest.py): the hello, a subscribe's ok and the
        # current states that follow it.
        self.hello: dict[str, Any] | None = None
        self.ok: dict[str, Any] | None = None
        self.current: list[dict[str, Any]] = []

    @classmethod
    async def open(cls, path) -> LineClient:
        reader, writer = await asyncio.open_unix_connection(str(path), limit=1 << 20)
        return cls(reader, writer)

    @classmethod
    async def subscribed(cls, path) -> tuple[LineClient, dict[str, Any]]:
        """Connect and subscribe to the one device a daemon has: (client, the current state it sent)."""
        client = await cls.open(path)
        await client.recv()  # hello
        await client.send({"cmd": "subscribe"})
        await client.recv()  # ok
        return client, await client.recv()

    async def send(self, obj: Any) -> None:
        data = obj if isinstance(obj, bytes) else json.dumps(obj).encode() + b"\n"
        self.writer.write(data)
        await self.writer.drain()

    async def recv(self, timeout: float = 5.0) -> dict[str, Any]:
        line = await asyncio.wait_for(self.reader.readline(), timeout)
        if not line:
            raise ConnectionError("closed")
        return json.loads(line)

    async def recv_until(self, pred, timeout: float = 5.0) -> dict[str, Any]:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while True:
            msg = await self.recv(max(0.01, deadline - loop.time()))
            if pred(msg):
                return msg

    async def close(self) -> None:
        self.writer.close()
        # Tests close after the server may have hung up (line_too_long): closed is closed.
        with contextlib.suppress(OSError):
            await self.writer.wait_closed()


def run(coro, timeout: float = 20.0):
    """Run one async test body with an overall bound."""
    return asyncio.run(asyncio.wait_for(coro, timeout))


class ThreadedServer:
    """A real ``Server`` on its own event loop in a thread, for blocking clients."""

    def __init__(self, path, names=("sim",), **kw) -> None:
        import threading

        from arcball_hid.service.server import Server

        self.path = path
        self.controller = TableController(names)
        self.loop = asyncio.new_event_loop()
        self.server = Server(self.controller, **kw)
        ready = threading.Event()

        def main() -> None:
            asyncio.set_event_loop(self.loop)
            self.loop.run_until_complete(self.server.listen_unix(path))
            ready.set()
            self.loop.run_forever()

        self.thread = threading.Thread(target=main, daemon=True)
        self.thread.start()
        assert ready.wait(10)

    def call(self, fn, *args):
        """Run ``fn(*args)`` on the server's loop and return its result."""
        import concurrent.futures

        fut: concurrent.futures.Future = concurrent.futures.Future()

        def go() -> None:
            try:
                fut.set_result(fn(*args))
            except BaseException as exc:  # pragma: no cover - surfaced to the test
                fut.set_exception(exc)

        self.loop.call_soon_threadsafe(go)
        return fut.result(10)

    def stop(self) -> None:
        asyncio.run_coroutine_threadsafe(self.server.close(), self.loop).result(10)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(10)
        self.loop.close()
