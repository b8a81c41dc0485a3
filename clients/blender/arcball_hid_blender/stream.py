"""A non-blocking client of the arcball-hid daemon's socket, standard library only (docs/protocol.md).

Made for a UI loop (Blender's timers): ``poll()`` reads what is there and
returns at once, never waits; the socket is found as the daemon finds it
(arcball_hid/paths.py: ``$ARCBALL_HID_SOCKET``, else
``$XDG_RUNTIME_DIR/arcball-hid.sock``, else
``<tempdir>/arcball-hid-<uid>/arcball-hid.sock``).  ``Stream`` keeps only the
newest orientation of each device (a UI draws the latest state, not a log).
Lines it cannot read are counted and skipped, as the protocol asks of clients.
"""

from __future__ import annotations

import json
import math
import os
import socket
import tempfile
from dataclasses import dataclass

MAX_LINE = 1 << 20  # longer lines (none the daemon sends to a subscriber) are dropped whole


def default_socket_path(environ=None) -> str:
    env = os.environ if environ is None else environ
    if env.get("ARCBALL_HID_SOCKET"):
        return env["ARCBALL_HID_SOCKET"]
    if env.get("XDG_RUNTIME_DIR"):
        return os.path.join(env["XDG_RUNTIME_DIR"], "arcball-hid.sock")
    uid = os.getuid() if hasattr(os, "getuid") else 0
    return os.path.join(tempfile.gettempdir(), f"arcball-hid-{uid}", "arcball-hid.sock")


@dataclass
class Orientation:
    device: str
    seq: int
    t: float
    q: tuple[float, float, float, float]
    dragging: bool


class Stream:
    """One connection.  ``connect()`` (raises OSError), then ``poll()`` as often as you like."""

    def __init__(self, path: str = "") -> None:
        self.path = path or default_socket_path()
        self.sock: socket.socket | None = None
        self.devices: list[str] = []
        self.latest: dict[str, Orientation] = {}
        self.bad_lines = 0
        self._buf = b""
        self._skipping = False

    @property
    def connected(self) -> bool:
        return self.sock is not None

    def connect(self, devices: list[str] | None = None, rate: float = 0.0) -> None:
        """Connect and subscribe without waiting (the hello comes with poll).  Raises OSError."""
        self.close()
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            # Non-blocking before the connect: a daemon whose backlog is full would otherwise
            # hold the connect (and Blender's UI) until it accepts; EAGAIN is an OSError here
            # like a refused connection, so the caller just tries again later.
            sock.setblocking(False)
            sock.connect(self.path)
            cmd: dict = {"cmd": "subscribe", "id": 1}
            if devices:
                cmd["devices"] = list(devices)
            if rate > 0:
                cmd["rate"] = rate
            sock.sendall(json.dumps(cmd).encode() + b"\n")  # a few bytes: fits the empty send buffer
        except OSError:
            sock.close()
            raise
        self.sock = sock
        self._buf, self._skipping = b"", False

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None

    def poll(self) -> bool:
        """Read everything waiting; False when the connection is gone (then closed)."""
        if self.sock is None:
            return False
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return True
            except OSError:
                self.close()
                return False
            if not data:
                self.close()
                return False
            self._feed(data)

    def _feed(self, data: bytes) -> None:
        self._buf += data
        while True:
            nl = self._buf.find(b"\n")
            if nl < 0:
                if len(self._buf) > MAX_LINE:
                    self._buf, self._skipping = b"", True
                    self.bad_lines += 1
                return
            line, self._buf = self._buf[:nl], self._buf[nl + 1:]
            if self._skipping:
                self._skipping = False
                continue
            if line.strip():
                self._line(line)

    def _line(self, line: bytes) -> None:
        try:
            msg = json.loads(line)
        except (ValueError, UnicodeDecodeError, RecursionError):
            self.bad_lines += 1
            return
        if not isinstance(msg, dict):
            self.bad_lines += 1
            return
        kind = msg.get("type")
        if kind == "hello" and isinstance(msg.get("devices"), list):
            self.devices = [d for d in msg["devices"] if isinstance(d, str)]
        elif kind == "orientation":
            o = _orientation(msg)
            if o is None:
                self.bad_lines += 1
            else:
                self.latest[o.device] = o


def _orientation(msg: dict) -> Orientation | None:
    q, device, seq, t = msg.get("q"), msg.get("device"), msg.get("seq"), msg.get("t")
    if not (isinstance(q, list) and len(q) == 4 and isinstance(device, str) and isinstance(seq, int)
            and isinstance(t, (int, float))):
        return None
    try:
        values = tuple(float(v) for v in q)
    except (TypeError, ValueError):
        return None
    if not all(math.isfinite(v) for v in values) or isinstance(q[0], bool):
        return None
    return Orientation(device, seq, float(t), values, bool(msg.get("dragging")))  # type: ignore[arg-type]
