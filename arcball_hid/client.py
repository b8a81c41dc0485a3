"""Talk to a running daemon from Python: ``Client`` (blocking) and ``AsyncClient`` (asyncio).

Both are thin loops around ``wire.ClientConnection`` and find the socket the
way the server does (``paths.default_socket_path()``: ``$ARCBALL_HID_SOCKET``,
then ``$XDG_RUNTIME_DIR/arcball-hid.sock``).  An address ``"tcp:HOST:PORT"``
connects over TCP instead.

    with Client() as c:                       # connects, reads the hello
        print(c.get().q)                      # [w, x, y, z]
        c.set((1, 0, 0, 0))
        for msg in c.subscribe(rate=60):      # OrientationMessage, forever
            print(msg.device, msg.q)

    async with AsyncClient() as c:
        async for msg in c.subscribe(devices=["left"]):
            ...

Requests carry an ``id``; the reply with the same id is returned (orientation
messages of a subscription that arrive meanwhile are kept for the iterator).
An error reply raises ``RequestFailed`` (with ``.code``); a closed or missing
daemon raises ``ConnectionError``/``OSError``; a receive timeout raises
``TimeoutError``.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import socket
from collections import deque
from collections.abc import AsyncIterator, Iterable, Iterator
from pathlib import Path
from typing import Any

from arcball_hid import wire
from arcball_hid.errors import ArcballHidError
from arcball_hid.paths import default_socket_path, parse_hostport


# The server's lines are trusted more than a client's: a status with many devices may be long.
CLIENT_MAX_LINE_BYTES = 1 << 20


class RequestFailed(ArcballHidError):
    """The daemon answered a request with an error message."""

    def __init__(self, error: wire.Error) -> None:
        super().__init__(f"{error.error}: {error.message}")
        self.code = error.error
        self.error = error


def _parse_address(address: str | Path | None) -> tuple[str, Any]:
    """``None`` (the default socket), a path, ``unix:PATH`` or ``tcp:HOST:PORT`` -> (kind, address).
    Raises ArcballHidError for a malformed ``tcp:`` address."""
    if address is None:
        return "unix", str(default_socket_path())
    text = str(address)
    if text.startswith("tcp:"):
        try:
            return "tcp", parse_hostport(text[4:], default_host="127.0.0.1")
        except ValueError:
            raise ArcballHidError(f"{text!r}: expected tcp:HOST:PORT with a port 1..65535, e.g. tcp:127.0.0.1:7878") from None
    if text.startswith("unix:"):
        text = text[5:]
    return "unix", text


def describe_address(kind: str, address: Any) -> str:
    """Where a client connects, for messages: the socket path, or ``tcp:HOST:PORT``."""
    if kind == "tcp":
        host, port = address
        return f"tcp:[{host}]:{port}" if ":" in host else f"tcp:{host}:{port}"
    return str(address)


class _Core:
    """Shared state of both clients: the wire connection, ids, the hello and held stream messages."""

    def __init__(self, max_line_bytes: int) -> None:
        self.conn = wire.ClientConnection(max_line_bytes)
        self.hello: wire.Hello | None = None
        self.stream: deque[wire.OrientationMessage] = deque()
        self._ids = itertools.count(1)

    def next_id(self) -> int:
        return next(self._ids)

    def take_reply(self, ident: int) -> wire.Message | None:
        """Sort parsed events: hello, stream messages, replies; returns the reply with ``ident``."""
        reply = None
        for event in self.conn.events_received():
            if isinstance(event, wire.LineTooLong):
                raise ConnectionError(f"the daemon sent a line over {event.limit} bytes")
            if isinstance(event, wire.Hello):
                self.hello = event
            elif isinstance(event, wire.OrientationMessage) and event.id is None:
                self.stream.append(event)
            elif getattr(event, "id", None) == ident and ident is not None and reply is None:
                reply = event
            # Anything else (replies to requests we gave up on, unknown types) is skipped.
        return reply

    @staticmethod
    def check(reply: wire.Message) -> wire.Message:
        if isinstance(reply, wire.Error):
            raise RequestFailed(reply)
        return reply


class Client:
    """Blocking client.  Call ``connect()`` (or use ``with``) first; every method may raise
    ``OSError``/``ConnectionError``, ``TimeoutError`` or ``RequestFailed``."""

    def __init__(
        self,
        address: str | Path | None = None,
        *,
        timeout: float | None = 5.0,
        max_line_bytes: int = CLIENT_MAX_LINE_BYTES,
    ) -> None:
        self.kind, self.address = _parse_address(address)
        self._sock: socket.socket | None = None
        self._timeout = timeout
        self._core = _Core(max_line_bytes)

    @property
    def hello(self) -> wire.Hello | None:
        return self._core.hello

    @property
    def where(self) -> str:
        """The resolved address (socket path or ``tcp:HOST:PORT``), for messages."""
        return describe_address(self.kind, self.address)

    @property
    def timeout(self) -> float | None:
        """Seconds a connect or a receive may block (None: forever).  Setting it applies at once."""
        return self._timeout

    @timeout.setter
    def timeout(self, value: float | None) -> None:
        self._timeout = value
        if self._sock is not None:
            self._sock.settimeout(value)

    def connect(self) -> wire.Hello:
        family = socket.AF_UNIX if self.kind == "unix" else socket.AF_INET6 if ":" in self.address[0] else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.settimeout(self.timeout)
        try:
            sock.connect(self.address)
        except BaseException:
            sock.close()
            raise
        self._sock = sock
        while self._core.hello is None:
            self._receive()
            self._core.take_reply(-1)
        return self._core.hello

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> Client:
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _receive(self) -> None:
        if self._sock is None:
            raise ConnectionError("not connected")
        data = self._sock.recv(65536)
        if not data:
            raise ConnectionError("the daemon closed the connection")
        self._core.conn.receive_data(data)

    def request(self, command_cls: type, **fields: Any) -> wire.Message:
        """Send one command and wait for its reply (raises RequestFailed on an error reply)."""
        if self._sock is None:
            raise ConnectionError("not connected")
        ident = self._core.next_id()
        self._core.conn.send(command_cls(id=ident, **fields))
        self._sock.sendall(self._core.conn.data_to_send())
        while True:
            reply = self._core.take_reply(ident)
            if reply is not None:
                return self._core.check(reply)
            self._receive()

    def get(self, device: str | None = None) -> wire.OrientationMessage:
        return self.request(wire.Get, device=device)  # type: ignore[return-value]

    def set(self, q: Iterable[float], device: str | None = None) -> wire.OrientationMessage:
        return self.request(wire.Set, q=wire.validate_quaternion(list(q)), device=device)  # type: ignore[return-value]

    def reset(self, device: str | None = None) -> wire.OrientationMessage:
        return self.request(wire.Reset, device=device)  # type: ignore[return-value]

    def status(self) -> dict[str, Any]:
        reply = self.request(wire.Status)
        assert isinstance(reply, wire.StatusMessage)
        return reply.body

    def subscribe(
        self, devices: Iterable[str] | None = None, rate: float | None = None
    ) -> Iterator[wire.OrientationMessage]:
        """Subscribe and iterate the stream (first the current state of each device)."""
        self.request(wire.Subscribe, devices=None if devices is None else tuple(devices), rate=rate)
        return self.messages()

    def messages(self) -> Iterator[wire.OrientationMessage]:
        """The stream messages received, blocking for more (``TimeoutError`` after ``timeout``)."""
        while True:
            while self._core.stream:
                yield self._core.stream.popleft()
            self._receive()
            self._core.take_reply(-1)


class AsyncClient:
    """asyncio client: the same methods as ``Client``, as coroutines; ``subscribe`` is an async iterator."""

    def __init__(
        self,
        address: str | Path | None = None,
        *,
        timeout: float | None = 5.0,
        max_line_bytes: int = CLIENT_MAX_LINE_BYTES,
    ) -> None:
        self.kind, self.address = _parse_address(address)
        self.timeout = timeout
        self._core = _Core(max_line_bytes)
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._lock = asyncio.Lock()

    @property
    def hello(self) -> wire.Hello | None:
        return self._core.hello

    @property
    def where(self) -> str:
        """The resolved address (socket path or ``tcp:HOST:PORT``), for messages."""
        return describe_address(self.kind, self.address)

    async def connect(self) -> wire.Hello:
        if self.kind == "unix":
            opener = asyncio.open_unix_connection(self.address)
        else:
            opener = asyncio.open_connection(*self.address)
        # asyncio.timeout, not wait_for: on Python 3.11 wait_for can drop a cancellation
        # that races the result (the caller's task would run on after cancel()).
        async with asyncio.timeout(self.timeout):
            self._reader, self._writer = await opener
        while self._core.hello is None:
            await self._receive()
            self._core.take_reply(-1)
        return self._core.hello

    async def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            # The daemon may have gone first (reset, broken pipe): the connection is closed
            # either way, which is all close() promises.
            with contextlib.suppress(OSError):
                await self._writer.wait_closed()
            self._writer = None

    async def __aenter__(self) -> AsyncClient:
        await self.connect()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    async def _receive(self) -> None:
        if self._reader is None:
            raise ConnectionError("not connected")
        async with asyncio.timeout(self.timeout):  # not wait_for: see connect()
            data = await self._reader.read(65536)
        if not data:
            raise ConnectionError("the daemon closed the connection")
        self._core.conn.receive_data(data)

    async def request(self, command_cls: type, **fields: Any) -> wire.Message:
        if self._writer is None:
            raise ConnectionError("not connected")
        async with self._lock:
            ident = self._core.next_id()
            self._core.conn.send(command_cls(id=ident, **fields))
            self._writer.write(self._core.conn.data_to_send())
            await self._writer.drain()
            while True:
                reply = self._core.take_reply(ident)
                if reply is not None:
                    return self._core.check(reply)
                await self._receive()

    async def get(self, device: str | None = None) -> wire.OrientationMessage:
        return await self.request(wire.Get, device=device)  # type: ignore[return-value]

    async def set(self, q: Iterable[float], device: str | None = None) -> wire.OrientationMessage:
        return await self.request(wire.Set, q=wire.validate_quaternion(list(q)), device=device)  # type: ignore[return-value]

    async def reset(self, device: str | None = None) -> wire.OrientationMessage:
        return await self.request(wire.Reset, device=device)  # type: ignore[return-value]

    async def status(self) -> dict[str, Any]:
        reply = await self.request(wire.Status)
        assert isinstance(reply, wire.StatusMessage)
        return reply.body

    async def subscribe(
        self, devices: Iterable[str] | None = None, rate: float | None = None
    ) -> AsyncIterator[wire.OrientationMessage]:
        """Subscribe, then yield stream messages (an async generator: ``async for m in c.subscribe()``)."""
        await self.request(wire.Subscribe, devices=None if devices is None else tuple(devices), rate=rate)
        async for message in self.messages():
            yield message

    async def messages(self) -> AsyncIterator[wire.OrientationMessage]:
        while True:
            while self._core.stream:
                yield self._core.stream.popleft()
            async with self._lock:
                if not self._core.stream:
                    await self._receive()
                    self._core.take_reply(-1)
