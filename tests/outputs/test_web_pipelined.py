"""``WebConnection`` fed what a client sends in one read, no sockets: a request with more
behind it (frames, a second request), and a refused upgrade with a repeated Origin.

websockets' sans-I/O parser reads past a request into frames before the request is
answered; the endpoint must answer first.  The session here is the smallest asyncio
Protocol that records what it is given (the endpoint takes any session factory).
"""

from __future__ import annotations

import asyncio
import base64
import logging

from websockets.frames import Frame, Opcode
from websockets.streams import StreamReader

from arcball_hid.outputs.web import WebConnection, WebEndpoint, default_origins

HOST, PORT = "127.0.0.1", 8765
KEY = base64.b64encode(b"0123456789abcdef").decode()


def upgrade(*extra: str) -> bytes:
    lines = ["GET /ws HTTP/1.1", f"Host: {HOST}:{PORT}", "Upgrade: websocket", "Connection: Upgrade",
             f"Sec-WebSocket-Key: {KEY}", "Sec-WebSocket-Version: 13", *extra]
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


def client_frame(opcode: Opcode, data: bytes) -> bytes:
    return Frame(opcode, data).serialize(mask=True, extensions=[])


class Recorder(asyncio.Protocol):
    def __init__(self) -> None:
        self.lines: list[bytes] = []

    def connection_made(self, transport) -> None:
        transport.write(b'{"type":"hello"}\n')

    def data_received(self, data: bytes) -> None:
        self.lines.append(data)

    def connection_lost(self, exc) -> None:
        return None


class Wire(asyncio.Transport):
    """The TCP side, in memory."""

    def __init__(self) -> None:
        super().__init__()
        self.out = bytearray()
        self.closed = False

    def write(self, data) -> None:
        self.out += data

    def close(self) -> None:
        self.closed = True

    def is_closing(self) -> bool:
        return self.closed

    def set_write_buffer_limits(self, high=None, low=None) -> None:
        return None


def connect() -> tuple[WebConnection, Wire, list[Recorder]]:
    sessions: list[Recorder] = []
    endpoint = WebEndpoint(HOST, PORT, lambda: sessions.append(Recorder()) or sessions[-1])
    endpoint.origins = [*default_origins(HOST, PORT), None]  # what start() sets once bound
    conn, wire = WebConnection(endpoint), Wire()
    conn.connection_made(wire)
    return conn, wire, sessions


def server_frames(data: bytes) -> list[Frame]:
    reader = StreamReader()
    reader.feed_data(data)
    frames = []
    while reader.buffer:
        parser = Frame.parse(reader.read_exact, mask=False)
        try:
            next(parser)
        except StopIteration as done:
            frames.append(done.value)
        else:
            raise AssertionError("truncated frame")
    return frames


def test_frames_in_the_same_read_as_the_upgrade_are_answered_after_the_101():
    conn, wire, sessions = connect()
    conn.data_received(upgrade() + client_frame(Opcode.PING, b"hi") + client_frame(Opcode.TEXT, b'{"cmd":"ping"}'))
    head, _, rest = bytes(wire.out).partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 101 ")
    frames = server_frames(rest)
    assert [(f.opcode, bytes(f.data)) for f in frames] == [(Opcode.TEXT, b'{"type":"hello"}'), (Opcode.PONG, b"hi")]
    assert sessions[0].lines == [b'{"cmd":"ping"}\n']


def test_the_request_head_split_across_reads_at_its_blank_line():
    conn, wire, sessions = connect()
    data = upgrade() + client_frame(Opcode.PING, b"x")
    split = data.index(b"\r\n\r\n") + 3  # "\r\n\r" | "\n" + the ping
    conn.data_received(data[:split])
    conn.data_received(data[split:])
    head, _, rest = bytes(wire.out).partition(b"\r\n\r\n")
    assert head.startswith(b"HTTP/1.1 101 ")
    assert [f.opcode for f in server_frames(rest)] == [Opcode.TEXT, Opcode.PONG]


def test_two_pipelined_requests_get_the_first_answer_and_a_close():
    conn, wire, _ = connect()
    host = f"Host: {HOST}:{PORT}\r\n".encode()
    conn.data_received(b"GET /favicon.ico HTTP/1.1\r\n" + host + b"\r\nGET /nope HTTP/1.1\r\n" + host + b"\r\n")
    assert bytes(wire.out).startswith(b"HTTP/1.1 204 ") and bytes(wire.out).count(b"HTTP/1.1") == 1
    assert wire.closed


def test_a_repeated_origin_is_refused_and_logged(caplog):
    conn, wire, sessions = connect()
    with caplog.at_level(logging.WARNING, logger="arcball_hid.outputs.web"):
        conn.data_received(upgrade(f"Origin: http://{HOST}:{PORT}", "Origin: http://evil.example"))
    assert bytes(wire.out).startswith(b"HTTP/1.1 400 ") and wire.closed and not sessions
    assert "http://evil.example" in caplog.text
