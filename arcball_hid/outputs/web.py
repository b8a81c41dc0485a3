"""The viewer page's endpoint: HTTP for the page's files, WebSocket for the socket protocol.

    http://127.0.0.1:PORT/        the viewer page (files shipped in ``web_page/``)
    ws://127.0.0.1:PORT/ws        docs/protocol.md, one JSON message a text message

Why the sans-I/O ``websockets.server.ServerProtocol`` under an
``asyncio.Protocol`` rather than websockets' asyncio server: the WebSocket
connection must be the Unix socket's session, not a copy of it.  The daemon
hands in a ``session_factory`` (its ``ClientSession``: the same wire
objects, the same bounded, conflated backlog); each accepted connection gets
one, attached to ``MessageTransport``, a transport shim whose ``write`` sends
each NDJSON line as one text message and whose flow control (write buffer,
``pause_writing``, ``pause_reading``) is the real TCP transport's.  A tab in the
background that stops reading therefore fills the TCP buffer up to the
session's high-water mark and from then on costs one conflated line per
device, as a slow Unix subscriber does.  websockets' own server would put its
own queue and task between the two.  (This module imports nothing from the
service: the factory is passed in.)

Rules:

* A request for ``/ws`` is a WebSocket handshake.  Its ``Origin`` must be one
  of ``origins`` (by default the page's own: http://127.0.0.1:PORT,
  http://localhost:PORT, the named host's) or absent (a program, not a
  browser page); any other gets HTTP 403 before the upgrade, so a page from
  another site the user visits cannot read the stream or drive the device.
* Every request's ``Host`` must be one of the origins' names when the endpoint
  is bound to a loopback address (``host_allowed``: a rebound DNS name gets
  HTTP 403), so another site cannot read even the page.
* Other GETs are the page's files, by name from ``PAGE_FILES``; anything else
  is a 404.  Each HTTP response closes its connection (no keep-alive: the
  page is five files, fetched once).
* The request is answered before anything a client sent behind it in the
  same read is looked at: frames sent without waiting for the 101 are
  answered after it, and a second pipelined request is never read.
* Text messages larger than ``max_message_bytes`` close the connection (the
  WebSocket form of the socket's ``line_too_long``); binary messages are
  refused with close code 1003.  Nothing a peer sends raises here.
"""

from __future__ import annotations

import asyncio
import email.utils
import logging
from collections.abc import Callable, Sequence
from importlib import resources
from typing import Any

from websockets.datastructures import Headers
from websockets.frames import CloseCode, Frame, Opcode
from websockets.http11 import Request, Response
from websockets.protocol import OPEN
from websockets.server import ServerProtocol
from websockets.typing import Origin

from arcball_hid.errors import OutputError

log = logging.getLogger("arcball_hid.outputs.web")

WS_PATH = "/ws"
# The page's files: URL path -> (file in web_page/, content type).
PAGE_FILES: dict[str, tuple[str, str]] = {
    "/": ("index.html", "text/html; charset=utf-8"),
    "/index.html": ("index.html", "text/html; charset=utf-8"),
    "/viewer.js": ("viewer.js", "text/javascript; charset=utf-8"),
    "/arcball-hid.js": ("arcball-hid.js", "text/javascript; charset=utf-8"),
    "/three.module.min.js": ("three.module.min.js", "text/javascript; charset=utf-8"),
    "/three.LICENSE": ("three.LICENSE", "text/plain; charset=utf-8"),
}
# Where the connection's marker is, in get_extra_info: the daemon's control policy asks it.
EXTRA_WEBSOCKET = "websocket_origin"
LOOPBACK = ("127.0.0.1", "::1", "localhost")


def page_file(name: str) -> bytes:
    return resources.files("arcball_hid.outputs").joinpath("web_page", name).read_bytes()


def default_origins(host: str, port: int) -> list[str]:
    """The origins of the endpoint's own page: what a browser sends when it loads it here."""
    names = ["127.0.0.1", "localhost", "[::1]"] if host in LOOPBACK or host in ("0.0.0.0", "::") else []
    if host not in LOOPBACK and host not in ("0.0.0.0", "::"):
        names.append(f"[{host}]" if ":" in host else host)
    return [f"http://{name}:{port}" for name in names]


class MessageTransport(asyncio.Transport):
    """What a session writes NDJSON to: each line one WebSocket text message.

    Flow control is the TCP transport's (the session's buffer limits, its
    pause_writing via ``WebConnection``); the session writes whole lines only.
    """

    def __init__(self, conn: WebConnection) -> None:
        super().__init__()
        self._conn = conn

    def write(self, data: bytes | bytearray | memoryview) -> None:
        conn = self._conn
        if conn.proto.state is not OPEN:
            return
        send = conn.proto.send_text
        for line in bytes(data).split(b"\n"):
            if line:
                send(line)
        conn.flush()

    def is_closing(self) -> bool:
        tcp = self._conn.tcp
        return tcp is None or tcp.is_closing() or self._conn.proto.state is not OPEN

    def close(self) -> None:
        self._conn.close(CloseCode.GOING_AWAY)

    def abort(self) -> None:
        if self._conn.tcp is not None:
            self._conn.tcp.abort()

    def get_extra_info(self, name: str, default: Any = None) -> Any:
        if name == EXTRA_WEBSOCKET:
            return self._conn.origin or "none"
        tcp = self._conn.tcp
        return tcp.get_extra_info(name, default) if tcp is not None else default

    def set_write_buffer_limits(self, high: int | None = None, low: int | None = None) -> None:
        if self._conn.tcp is not None:
            self._conn.tcp.set_write_buffer_limits(high, low)

    def get_write_buffer_size(self) -> int:
        return self._conn.tcp.get_write_buffer_size() if self._conn.tcp is not None else 0

    def pause_reading(self) -> None:
        if self._conn.tcp is not None:
            self._conn.tcp.pause_reading()

    def resume_reading(self) -> None:
        if self._conn.tcp is not None and not self._conn.tcp.is_closing():
            self._conn.tcp.resume_reading()

    def is_reading(self) -> bool:
        return self._conn.tcp is not None and self._conn.tcp.is_reading()


class WebConnection(asyncio.Protocol):
    """One TCP connection: an HTTP request for a file, or a WebSocket carrying a session."""

    def __init__(self, endpoint: WebEndpoint) -> None:
        self.endpoint = endpoint
        self.proto = ServerProtocol(origins=endpoint.origins, max_size=endpoint.max_message_bytes)
        self.tcp: asyncio.Transport | None = None
        self.session: asyncio.Protocol | None = None
        self.origin: str | None = None
        self._fragments: list[bytes] = []
        self._head_done = False  # the request's head (up to its blank line) was fed and answered
        self._head_tail = b""  # the head's last bytes so far: its blank line may span two reads

    # -- asyncio.Protocol ---------------------------------------------------------
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # No isinstance check: uvloop's TCP transport is not an asyncio.Transport subclass.
        self.tcp = transport  # type: ignore[assignment]
        self.endpoint.connections.add(self)

    def data_received(self, data: bytes) -> None:
        if not self._head_done:
            # websockets' parser reads on past the request into frames at once, before the
            # request is answered: a pipelined ping's pong would go out ahead of the 101, and
            # a second pipelined request (parsed as a bad frame, which closes the protocol)
            # would make send_response fail an assertion.  So the head alone goes first and
            # is answered; what follows it is read after.
            probe = self._head_tail + data
            end = probe.find(b"\r\n\r\n")  # websockets takes no other line ending
            if end < 0:
                self._head_tail = probe[-3:]
                self._receive(data)
                return
            self._head_done = True
            cut = end + 4 - len(self._head_tail)
            self._receive(data[:cut])
            data = data[cut:]
            if not data:
                return
        self._receive(data)

    def _receive(self, data: bytes) -> None:
        self.proto.receive_data(data)
        for event in self.proto.events_received():
            if isinstance(event, Request):
                self._on_request(event)
            elif isinstance(event, Frame):
                self._on_frame(event)
        self.flush()

    def eof_received(self) -> bool:
        self.proto.receive_eof()
        self.flush()
        return False

    def connection_lost(self, exc: Exception | None) -> None:
        self.endpoint.connections.discard(self)
        session, self.session = self.session, None
        self.tcp = None
        if session is not None:
            session.connection_lost(exc)

    def pause_writing(self) -> None:
        if self.session is not None:
            self.session.pause_writing()

    def resume_writing(self) -> None:
        if self.session is not None:
            self.session.resume_writing()

    # -- HTTP -------------------------------------------------------------------------
    def _on_request(self, request: Request) -> None:
        hosts = request.headers.get_all("Host")
        if not self.endpoint.host_allowed(hosts):
            self.endpoint.counters["bad_host"] += 1
            log.warning("web: refused a request for host %r: not a name of this endpoint (DNS rebinding?)",
                        ", ".join(hosts))
            self.proto.send_response(_response(403, "Forbidden", b"host not allowed\n", "text/plain; charset=utf-8"))
            return
        path = request.path.partition("?")[0]
        if path == WS_PATH:
            response = self.proto.accept(request)
            self.proto.send_response(response)
            if response.status_code != 101:
                self.endpoint.counters["refused"] += 1
                # get_all: Headers.get raises on a repeated Origin (refused above for it).
                log.warning("web: refused a WebSocket (%d %s) origin=%r", response.status_code,
                            response.reason_phrase, ", ".join(request.headers.get_all("Origin")) or None)
                return
            self.origin = request.headers.get("Origin")
            self.endpoint.counters["websockets"] += 1
            self.flush()  # the 101 goes out before the session's hello
            self.session = self.endpoint.session_factory()
            self.session.connection_made(MessageTransport(self))
            return
        self.proto.send_response(self.endpoint.file_response(path))

    # -- WebSocket ----------------------------------------------------------------------
    def _on_frame(self, frame: Frame) -> None:
        # Pings, pongs and the closing handshake are the protocol object's business.
        if frame.opcode is Opcode.BINARY or (frame.opcode is Opcode.CONT and not self._fragments):
            self.close(CloseCode.UNSUPPORTED_DATA)
            return
        if frame.opcode not in (Opcode.TEXT, Opcode.CONT):
            return
        self._fragments.append(bytes(frame.data))
        if not frame.fin:
            return
        message = b"".join(self._fragments)
        self._fragments.clear()
        if self.session is not None:
            # One message is one line of the socket protocol (a newline inside it splits it,
            # exactly as on the socket).
            self.session.data_received(message + b"\n")

    def close(self, code: int = CloseCode.GOING_AWAY) -> None:
        if self.proto.state is OPEN:
            self.proto.send_close(code)
        self.flush()
        if self.tcp is not None and not self.tcp.is_closing():
            self.tcp.close()

    def flush(self) -> None:
        """Write what the protocol object has for the wire; an EOF marker closes our side."""
        tcp = self.tcp
        chunks = self.proto.data_to_send()
        if tcp is None or tcp.is_closing() or not chunks:
            return
        # One write for all the frames (a read's batch of lines is one write, as on the socket).
        eof = b"" in chunks  # SEND_EOF: the response is complete, or the closing handshake is
        data = b"".join(chunks)
        if data:
            tcp.write(data)
        if eof:
            tcp.close()


class WebEndpoint:
    """Listens on ``host:port`` for the page and its WebSocket.  Call order: ``await start()``
    (binds; ``url`` is set), then ``await close()``."""

    def __init__(self, host: str, port: int, session_factory: Callable[[], asyncio.Protocol], *,
                 allowed_origins: Sequence[str] = (), max_message_bytes: int = 65536,
                 fallback_port: bool = False) -> None:
        self.host = host
        self.port = port
        self.session_factory = session_factory
        self.allowed_origins = tuple(allowed_origins)
        self.max_message_bytes = max_message_bytes
        self.fallback_port = fallback_port
        self.origins: list[Origin | None] = []
        self.connections: set[WebConnection] = set()
        self.counters = {"websockets": 0, "refused": 0, "files": 0, "not_found": 0, "bad_host": 0}
        self._server: asyncio.AbstractServer | None = None
        self._files: dict[str, bytes] = {}

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        if host in ("0.0.0.0", "[::]"):
            host = "127.0.0.1"
        return f"http://{host}:{self.port}/"

    async def start(self) -> None:
        """Bind and listen.  Raises OutputError when the address cannot be had (with
        ``fallback_port``, a port in use gives way to any free one)."""
        loop = asyncio.get_running_loop()
        try:
            self._server = await loop.create_server(lambda: WebConnection(self), host=self.host, port=self.port)
        except OSError as exc:
            if not self.fallback_port:
                raise OutputError(f"web endpoint {self.host}:{self.port}: {exc.strerror or exc}") from None
            log.info("web: port %d is taken (%s); taking a free one", self.port, exc.strerror)
            try:
                self._server = await loop.create_server(lambda: WebConnection(self), host=self.host, port=0)
            except OSError as exc2:
                raise OutputError(f"web endpoint {self.host}: {exc2.strerror or exc2}") from None
        self.port = int(self._server.sockets[0].getsockname()[1])
        self.origins = [*default_origins(self.host, self.port), *self.allowed_origins, None]
        if self.host not in LOOPBACK:
            log.warning("web: listening on %s, not a loopback address: reachable from other machines", self.host)
        log.info("web: serving %s", self.url)

    async def close(self) -> None:
        """Stop listening and close every connection (a WebSocket with 1001 going away)."""
        if self._server is None:
            return
        self._server.close()
        for conn in list(self.connections):
            conn.close(CloseCode.GOING_AWAY)
        await self._server.wait_closed()
        self._server = None

    def host_allowed(self, hosts: Sequence[str]) -> bool:
        """May a request with these ``Host`` headers be answered?

        DNS rebinding: a page of another site whose name the attacker then points at
        127.0.0.1 reaches a loopback endpoint as its own origin, with its own name in
        ``Host``.  A loopback endpoint therefore answers only the names of its
        origins (127.0.0.1, localhost, [::1] and the configured ones, with the port).
        One bound elsewhere is reachable by any name on purpose; a request with no
        ``Host`` comes from a program, not a browser (browsers always send one).
        """
        if self.host not in LOOPBACK or not hosts:
            return True
        if len(hosts) > 1:
            return False
        names = {origin.partition("://")[2].lower() for origin in self.origins if origin is not None}
        names |= {name.removesuffix(":80") for name in names}  # a browser leaves out http's own port
        return hosts[0].strip().lower() in names

    def file_response(self, path: str) -> Response:
        if path == "/favicon.ico":  # browsers ask for it; the page has none
            return _response(204, "No Content", b"", "text/plain; charset=utf-8")
        entry = PAGE_FILES.get(path)
        if entry is None:
            self.counters["not_found"] += 1
            return _response(404, "Not Found", b"not found\n", "text/plain; charset=utf-8")
        name, content_type = entry
        body = self._files.get(name)
        if body is None:
            try:
                body = self._files[name] = page_file(name)
            except OSError as exc:  # a broken install: say so to the browser, keep the daemon
                log.error("web: page file %s missing: %s", name, exc)
                return _response(500, "Internal Server Error", b"page file missing\n", "text/plain; charset=utf-8")
        self.counters["files"] += 1
        return _response(200, "OK", body, content_type)

    def status(self) -> dict[str, Any]:
        return {
            "url": self.url,
            "ws": self.url.replace("http://", "ws://", 1) + WS_PATH.lstrip("/"),
            "origins": [o for o in self.origins if o is not None],
            "connections": len(self.connections),
            "counters": dict(self.counters),
        }


def _response(status: int, phrase: str, body: bytes, content_type: str) -> Response:
    headers = Headers([
        ("Date", email.utils.formatdate(usegmt=True)),
        ("Connection", "close"),
        ("Content-Length", str(len(body))),
        ("Content-Type", content_type),
        ("Cache-Control", "no-cache"),
        ("X-Content-Type-Options", "nosniff"),
        # The page is only ever shown here, never framed by another site.
        ("X-Frame-Options", "DENY"),
        # The page runs only its own files: its scripts and the WebSocket from this origin,
        # its one inline <style>; nothing from elsewhere, no forms, no <base>.
        ("Content-Security-Policy", "default-src 'self'; style-src 'self' 'unsafe-inline'; connect-src 'self'; "
                                    "base-uri 'none'; form-action 'none'; frame-ancestors 'none'"),
        # Cross-origin isolation: the page's clock then has microsecond resolution (the
        # latency stamps), and no other site's window can hold a reference to it.
        ("Cross-Origin-Opener-Policy", "same-origin"),
        ("Cross-Origin-Embedder-Policy", "require-corp"),
    ])
    return Response(status, phrase, headers, body)
