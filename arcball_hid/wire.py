"""The socket protocol, sans-I/O: newline-delimited JSON, one object a line.

The protocol is documented for users in ``docs/protocol.md``; this module is
its one implementation, shared by the server and the client.  It never touches
a socket, a clock or an event loop (as h11 and websockets): bytes in, events
out; messages in, bytes out.

Call order, for either side::

    conn = ServerConnection(max_line_bytes=65536)   # or ClientConnection()
    conn.receive_data(chunk)        # every chunk read from the socket
    for event in conn.events_received(): ...        # or conn.next_event() until None
    conn.send(message)              # queue a reply
    sock.write(conn.data_to_send())

Rules:

* Every line is a JSON object.  A line that is not (bad UTF-8, bad JSON, a
  ``NaN``, nesting too deep to decode, a non-object, a command with bad
  arguments, a number beyond the range of a double such as ``1e999`` or a
  400-digit integer where a number is read) becomes a ``BadRequest`` event
  (server side) or ``BadMessage`` event (client side); nothing raises, and
  the following lines parse normally.
* ``ServerConnection.send`` never raises either: a message that cannot be
  encoded (a NaN from a bug upstream) is sent as an ``internal`` error reply.
* A line longer than ``max_line_bytes`` (newline excluded) is a security limit,
  not a parse error: it produces one ``LineTooLong`` event and the connection
  is ``closed``; later data is ignored.  The I/O layer replies and hangs up.
* Lines are parsed when their event is asked for (``next_event``), not when
  their bytes arrive: ``receive_data`` only buffers and checks the limit, so an
  I/O layer that takes a few events at a time (the server serves commands in
  bounded slices) never pays for parsing thousands of pipelined lines at once.
* An integer literal of more than ``MAX_INT_DIGITS`` digits anywhere in a line
  is a ``bad_request`` (Python refuses to convert longer ones, and converting
  them costs time quadratic in their length); shorter integer ids are echoed
  exactly.
* Commands carry ``"cmd"`` and an optional ``"id"`` (any JSON scalar) that the
  reply echoes.  Unknown keys are ignored, so clients may send newer options.
* Quaternions are ``[w, x, y, z]``, unit length, in the view frame (x right,
  y up, z toward the viewer).  ``set`` input is validated here: four finite
  numbers, not all zero, normalized before it reaches the daemon, so no NaN can
  be injected through the socket.
"""

from __future__ import annotations

import abc
import dataclasses
import json
import math
import sys
from dataclasses import dataclass, field
from typing import Any, ClassVar, Union

from arcball_hid.errors import ArcballError
from arcball_hid.quaternion import quat_normalize
from arcball_hid.reports import Orientation

SOCKET_PROTOCOL_VERSION = 1
DEFAULT_MAX_LINE_BYTES = 65536

# subscribe's "rate" (Hz): below 1 mHz the interval (ns) stops being a sensible int, above
# 1 MHz it is shorter than a loop iteration; both are refused rather than half applied.
MIN_RATE_HZ = 1e-3
MAX_RATE_HZ = 1e6

Id = Union[str, int, float, bool, None]

# Error codes (the "error" field of an error message).  Stable: clients switch on them.
BAD_JSON = "bad_json"
BAD_REQUEST = "bad_request"
UNKNOWN_CMD = "unknown_cmd"
UNKNOWN_DEVICE = "unknown_device"
LINE_TOO_LONG = "line_too_long"
INTERNAL = "internal"
FORBIDDEN = "forbidden"  # a command that changes state, from a peer the endpoint lets read only
RATE_LIMITED = "rate_limited"  # more subscribes per second than the server allows; nothing changed
TOO_MANY_CLIENTS = "too_many_clients"  # the endpoint is full; the server closes the connection

# The longest integer literal read: CPython's own default limit for int(str)
# (sys.get_int_max_str_digits), stated here so that it does not depend on the interpreter.
MAX_INT_DIGITS = 4300


def reject_constant(name: str) -> float:
    """``json.loads(..., parse_constant=reject_constant)``: refuse NaN/Infinity/-Infinity, which
    json.loads accepts by default and JSON (RFC 8259) does not; the state file uses it too."""
    raise ValueError(f"{name} is not valid JSON")


# What can go wrong decoding one line: bad UTF-8/JSON (ValueError, UnicodeDecodeError is
# one), a literal nested deeper than the decoder's stack (RecursionError).
_DECODE_ERRORS = (ValueError, RecursionError)
# What can go wrong reading fields of a decoded object: bad values (ValueError), an
# integer literal beyond the float range meeting float() (OverflowError), wrong types.
_FIELD_ERRORS = (ValueError, OverflowError, TypeError)


class IntegerTooLong(ValueError):
    """An integer literal longer than MAX_INT_DIGITS (a bad request, not bad JSON)."""


def _parse_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise IntegerTooLong(f"an integer of more than {MAX_INT_DIGITS} digits")
    return int(text)


def _loads(line: bytes) -> Any:
    return json.loads(line.decode("utf-8"), parse_constant=reject_constant, parse_int=_parse_int)


def encode(obj: dict[str, Any]) -> bytes:
    """One JSON object as one compact line (raises ValueError on NaN/inf: a bug upstream)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode("utf-8") + b"\n"


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_scalar_id(value: Any) -> bool:
    # A float id must be finite: 1e999 decodes to inf, which no JSON encoder can echo.
    if isinstance(value, float):
        return math.isfinite(value)
    return value is None or isinstance(value, (str, int, bool))


def _finite_float(value: Any, what: str) -> float:
    """A JSON number as a finite float.  Raises ValueError naming ``what`` (bools are not numbers)."""
    if not _is_number(value):
        raise ValueError(f"{what} must be a number")
    if isinstance(value, int) and abs(value) > sys.float_info.max:
        # A long integer literal: float() would raise OverflowError.
        raise ValueError(f"{what} is out of range (beyond a double)")
    f = float(value)
    if not math.isfinite(f):
        # 1e999 and the like decode to inf (NaN/Infinity literals are refused by _loads).
        raise ValueError(f"{what} is out of range (beyond a double)")
    return f


def validate_quaternion(value: Any) -> tuple[float, float, float, float]:
    """``[w, x, y, z]`` -> a unit quaternion.  Raises ValueError saying what is wrong.

    Finite and non-zero is checked here; the scaling is ``arcball.quat_normalize``
    (the project's one normalizer, exact for huge and subnormal components alike).
    """
    if not isinstance(value, (list, tuple)) or len(value) != 4:
        raise ValueError("q must be a list of 4 numbers [w, x, y, z]")
    if not all(_is_number(c) for c in value):
        raise ValueError("q must hold numbers only")
    comps = [_finite_float(c, "q") for c in value]
    if not any(comps):
        raise ValueError("q must not be zero")
    try:
        w, x, y, z = quat_normalize(comps)
    except ArcballError as exc:  # unreachable for finite non-zero input; keep ValueError's message
        raise ValueError(f"q: {exc}") from None
    return (w, x, y, z)


# ---------------------------------------------------------------------------
# Client -> server: commands
# ---------------------------------------------------------------------------


def _opt_device(data: dict[str, Any]) -> str | None:
    device = data.get("device")
    if device is not None and not isinstance(device, str):
        raise ValueError("device must be a string")
    return device


def _command_json(command: Any) -> dict[str, Any]:
    """A command's wire form: ``cmd``, then each field that is set, in field order (tuples as lists)."""
    out: dict[str, Any] = {"cmd": command.CMD}
    for f in dataclasses.fields(command):
        value = getattr(command, f.name)
        if value is not None:
            out[f.name] = list(value) if isinstance(value, tuple) else value
    return out


@dataclass(frozen=True, slots=True)
class Subscribe:
    """Start (or change) the orientation stream: ``devices`` None = all; ``rate`` max Hz, None = every update."""

    CMD: ClassVar[str] = "subscribe"
    devices: tuple[str, ...] | None = None
    rate: float | None = None
    id: Id = None

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Subscribe:
        devices = data.get("devices")
        if isinstance(devices, str):
            devices = (devices,)
        elif devices is not None:
            if not isinstance(devices, list) or not all(isinstance(d, str) for d in devices):
                raise ValueError("devices must be a list of device names")
            if not devices:
                # [] would subscribe to nothing and still count as a subscriber.
                raise ValueError("devices must name at least one device (omit it for all devices)")
            # Each device once, in the order named: ["a"] * 5000 in one line must not make
            # the server send 5000 copies of a's current state.
            devices = tuple(dict.fromkeys(devices))
        rate = data.get("rate")
        if rate is not None:
            rate = _finite_float(rate, "rate")
            if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
                raise ValueError(f"rate must be a number of Hz from {MIN_RATE_HZ:g} to {MAX_RATE_HZ:g}")
        return cls(devices=devices, rate=rate, id=data.get("id"))

    def to_json(self) -> dict[str, Any]:
        return _command_json(self)


@dataclass(frozen=True, slots=True)
class _DeviceCommand:
    """Base of the commands whose only argument is an optional device name."""

    CMD: ClassVar[str] = ""
    device: str | None = None
    id: Id = None

    @classmethod
    def from_json(cls, data: dict[str, Any]):  # type: ignore[no-untyped-def]
        return cls(device=_opt_device(data), id=data.get("id"))

    def to_json(self) -> dict[str, Any]:
        return _command_json(self)


@dataclass(frozen=True, slots=True)
class _PlainCommand:
    """Base of the commands with no argument but the optional ``id``."""

    CMD: ClassVar[str] = ""
    id: Id = None

    @classmethod
    def from_json(cls, data: dict[str, Any]):  # type: ignore[no-untyped-def]
        return cls(id=data.get("id"))

    def to_json(self) -> dict[str, Any]:
        return _command_json(self)


@dataclass(frozen=True, slots=True)
class Unsubscribe(_PlainCommand):
    CMD: ClassVar[str] = "unsubscribe"


@dataclass(frozen=True, slots=True)
class Get(_DeviceCommand):
    """Answer one orientation message (of ``device``, default: the first device)."""

    CMD: ClassVar[str] = "get"


@dataclass(frozen=True, slots=True)
class Reset(_DeviceCommand):
    """Set the device back to the identity orientation."""

    CMD: ClassVar[str] = "reset"


@dataclass(frozen=True, slots=True)
class Set:
    """Set a device's orientation; ``q`` is validated and normalized by ``from_json``."""

    CMD: ClassVar[str] = "set"
    q: tuple[float, float, float, float]
    device: str | None = None
    id: Id = None

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Set:
        return cls(q=validate_quaternion(data.get("q")), device=_opt_device(data), id=data.get("id"))

    def to_json(self) -> dict[str, Any]:
        return _command_json(self)


@dataclass(frozen=True, slots=True)
class Status(_PlainCommand):
    CMD: ClassVar[str] = "status"


@dataclass(frozen=True, slots=True)
class Ping(_PlainCommand):
    CMD: ClassVar[str] = "ping"


DRAG_PHASES = ("begin", "move", "end", "hover")
# drag's x and y: ball radii from the centre; the web device's area reaches 2 radii, so
# the cursor can leave the circle and wrap around (the paper's wrap-around).
DRAG_REACH = 2.0
DRAG_MAX_BUTTON = 8


@dataclass(frozen=True, slots=True)
class Drag:
    """Pointer input for a ``web:`` device: the page's mouse or finger (docs/protocol.md).

    ``x``, ``y``: the cursor in ball radii from the circle's centre, x right, y up,
    finite, clamped to ``DRAG_REACH``.  ``buttons``: a bit mask, bit 0 = button 1
    (the drag button), bit 1 = button 2 ... up to ``DRAG_MAX_BUTTON``.  ``phase``
    ``begin``/``move``/``end`` press, move and release button 1 (``buttons`` adds
    the modifiers); ``hover`` moves without it (the nearest constraint arc follows).
    """

    CMD: ClassVar[str] = "drag"
    phase: str
    x: float
    y: float
    buttons: int = 0
    device: str | None = None
    id: Id = None

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Drag:
        phase = data.get("phase")
        if phase not in DRAG_PHASES:
            raise ValueError(f"phase must be one of {', '.join(DRAG_PHASES)}")
        x = _finite_float(data.get("x"), "x")
        y = _finite_float(data.get("y"), "y")
        buttons = data.get("buttons", 0)
        if isinstance(buttons, bool) or not isinstance(buttons, int) or not 0 <= buttons < 1 << DRAG_MAX_BUTTON:
            raise ValueError(f"buttons must be an integer bit mask from 0 to {(1 << DRAG_MAX_BUTTON) - 1}")
        x = max(-DRAG_REACH, min(DRAG_REACH, x))
        y = max(-DRAG_REACH, min(DRAG_REACH, y))
        return cls(phase=phase, x=x, y=y, buttons=buttons, device=_opt_device(data), id=data.get("id"))

    @property
    def button_mask(self) -> int:
        """The buttons held after this event: button 1 follows the phase, the others ``buttons``."""
        held = self.phase in ("begin", "move")
        return (self.buttons & ~1) | (1 if held else 0)

    def to_json(self) -> dict[str, Any]:
        return _command_json(self)


Command = Union[Subscribe, Unsubscribe, Get, Set, Reset, Status, Ping, Drag]
COMMANDS: dict[str, Any] = {c.CMD: c for c in (Subscribe, Unsubscribe, Get, Set, Reset, Status, Ping, Drag)}
# The commands that change state: refused with FORBIDDEN to a read-only peer.  A new
# command that changes state goes here too.  ``drag`` is not one: it is pointer input, and
# only a ``web:`` device (the page's own, which nothing else drives) takes it.
CONTROL_COMMANDS: tuple[type, ...] = (Set, Reset)


def command_from_json(data: Any) -> Command:
    """A decoded JSON value -> a command.  Raises ``RequestError`` with the code and the id."""
    if not isinstance(data, dict):
        raise RequestError(BAD_REQUEST, "a command must be a JSON object", None)
    ident = data.get("id")
    if not _is_scalar_id(ident):
        raise RequestError(BAD_REQUEST, "id must be a string, a finite number, a boolean or null", None)
    cmd = data.get("cmd")
    if not isinstance(cmd, str):
        raise RequestError(BAD_REQUEST, 'a command needs a "cmd" string', ident)
    cls = COMMANDS.get(cmd)
    if cls is None:
        known = ", ".join(COMMANDS)
        raise RequestError(UNKNOWN_CMD, f"unknown cmd {cmd!r} (known: {known})", ident)
    try:
        return cls.from_json(data)
    except _FIELD_ERRORS as exc:
        raise RequestError(BAD_REQUEST, f"{cmd}: {exc}", ident) from None


class RequestError(ValueError):
    """Internal to the parsers: why a line is not a valid command.  Never leaves this module."""

    def __init__(self, code: str, message: str, id: Id) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.id = id


# ---------------------------------------------------------------------------
# Server -> client: messages
# ---------------------------------------------------------------------------


def _point(value: Any) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ValueError("a point must be 3 numbers")
    x, y, z = (_finite_float(c, "a point") for c in value)
    return (x, y, z)


@dataclass(frozen=True, slots=True)
class Hello:
    """First line the server sends on every connection."""

    TYPE: ClassVar[str] = "hello"
    protocol: int = SOCKET_PROTOCOL_VERSION
    server: str = "arcball-hid"
    version: str = ""
    devices: tuple[str, ...] = ()
    max_line_bytes: int = DEFAULT_MAX_LINE_BYTES

    def to_json(self) -> dict[str, Any]:
        return {
            "type": self.TYPE,
            "protocol": self.protocol,
            "server": self.server,
            "version": self.version,
            "devices": list(self.devices),
            "max_line_bytes": self.max_line_bytes,
            "q_order": "wxyz",
            "frame": "x right, y up, z toward viewer",
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Hello:
        protocol = data.get("protocol")
        if not isinstance(protocol, int):
            raise ValueError("hello without an integer protocol")
        devices = data.get("devices", [])
        if not isinstance(devices, list):
            raise ValueError("hello devices must be a list")
        max_line = data.get("max_line_bytes", DEFAULT_MAX_LINE_BYTES)
        if not isinstance(max_line, int) or isinstance(max_line, bool) or max_line <= 0:
            raise ValueError("hello max_line_bytes must be a positive integer")
        return cls(
            protocol=protocol,
            server=str(data.get("server", "")),
            version=str(data.get("version", "")),
            devices=tuple(str(d) for d in devices),
            max_line_bytes=max_line,
        )


@dataclass(frozen=True, slots=True)
class OrientationMessage:
    """One device's orientation: the stream element and the reply to get/set/reset.

    ``seq`` counts the orientations the daemon published for this device (a
    conflated or rate-limited subscriber sees gaps); ``t`` is the device's own
    time of the report that produced it, in seconds.
    """

    TYPE: ClassVar[str] = "orientation"
    device: str
    seq: int
    t: float
    q: tuple[float, float, float, float]
    dragging: bool = False
    arc: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    axis: tuple[float, float, float] | None = None
    id: Id = None
    # The armed constraint's axis set and the axis a drag starting now would take (the
    # paper's highlighted arc); sent only when a constraint is armed (docs/protocol.md).
    axes: tuple[tuple[float, float, float], ...] | None = None
    hover: tuple[float, float, float] | None = None

    @classmethod
    def from_orientation(cls, o: Orientation, seq: int, id: Id = None) -> OrientationMessage:
        return cls(device=o.device, seq=seq, t=o.t_us / 1e6, q=o.q, dragging=o.dragging, arc=o.arc, axis=o.axis, id=id,
                   axes=o.axes, hover=o.hover)

    def to_orientation(self) -> Orientation:
        return Orientation(
            t_us=round(self.t * 1e6), device=self.device, q=self.q, dragging=self.dragging, arc=self.arc, axis=self.axis,
            axes=self.axes, hover=self.hover,
        )

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "type": self.TYPE,
            "device": self.device,
            "seq": self.seq,
            "t": self.t,
            "q": list(self.q),
            "dragging": self.dragging,
            "arc": [list(self.arc[0]), list(self.arc[1])] if self.arc is not None else None,
            "axis": list(self.axis) if self.axis is not None else None,
        }
        if self.axes is not None:
            out["axes"] = [list(a) for a in self.axes]
        if self.hover is not None:
            out["hover"] = list(self.hover)
        if self.id is not None:
            out["id"] = self.id
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> OrientationMessage:
        device, seq, t = data.get("device"), data.get("seq"), data.get("t")
        if not isinstance(device, str) or not isinstance(seq, int) or not _is_number(t):
            raise ValueError("orientation needs device (str), seq (int) and t (number)")
        q = data.get("q")
        if not isinstance(q, list) or len(q) != 4:
            raise ValueError("orientation q must be 4 numbers")
        q = [_finite_float(c, "orientation q") for c in q]
        t = _finite_float(t, "orientation t")
        arc = data.get("arc")
        if arc is not None:
            if not isinstance(arc, list) or len(arc) != 2:
                raise ValueError("orientation arc must be two points")
            arc = (_point(arc[0]), _point(arc[1]))
        axis = data.get("axis")
        axes = data.get("axes")
        if axes is not None:
            if not isinstance(axes, list) or not axes:
                raise ValueError("orientation axes must be a list of points")
            axes = tuple(_point(a) for a in axes)
        hover = data.get("hover")
        return cls(
            device=device,
            seq=seq,
            t=float(t),
            q=(float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            dragging=bool(data.get("dragging", False)),
            arc=arc,
            axis=_point(axis) if axis is not None else None,
            id=data.get("id"),
            axes=axes,
            hover=_point(hover) if hover is not None else None,
        )


_NAME_CACHE: dict[str, str] = {}


def _json_name(name: str) -> str:
    quoted = _NAME_CACHE.get(name)
    if quoted is None:
        quoted = _NAME_CACHE[name] = json.dumps(name)
    return quoted


def _floats(values: Any) -> str:
    # repr of a finite float is its shortest round-trip form, exactly what json.dumps writes.
    for v in values:
        if not math.isfinite(v):
            raise ValueError("NaN or infinity in an orientation")
    return ",".join([repr(v) for v in values])


def encode_orientation(o: Orientation, seq: int) -> bytes:
    """The stream line for ``o``: the same bytes as
    ``encode(OrientationMessage.from_orientation(o, seq).to_json())``, without building the
    message and its dict (the daemon encodes every orientation once, at up to 8 kHz).
    Raises ValueError on NaN/inf."""
    # One f-string of reprs (repr of a finite float is what json.dumps writes), and one
    # finiteness test on the sum: a NaN or infinity anywhere makes it non-finite.
    w, x, y, z = o.q
    t = o.t_us / 1e6
    total = w + x + y + z
    if o.arc is None:
        arc = "null"
    else:
        (a, b, c), (d, e, f) = o.arc
        total += a + b + c + d + e + f
        arc = f"[[{a!r},{b!r},{c!r}],[{d!r},{e!r},{f!r}]]"
    if o.axis is None:
        axis = "null"
    else:
        g, h, i = o.axis
        total += g + h + i
        axis = f"[{g!r},{h!r},{i!r}]"
    if not math.isfinite(total):
        # Either a value is NaN/inf (raise), or finite values overflowed the sum (go on).
        _floats((w, x, y, z, *(o.arc[0] + o.arc[1] if o.arc else ()), *(o.axis or ())))
    # The constraint feedback is rare (a constraint armed): its keys only then, so the
    # usual line carries just the keys docs/protocol.md shows for every orientation.
    extra = ""
    if o.axes is not None:
        extra = ',"axes":[' + ",".join(f"[{_floats(a)}]" for a in o.axes) + "]"
    if o.hover is not None:
        extra += f',"hover":[{_floats(o.hover)}]'
    return (
        f'{{"type":"orientation","device":{_json_name(o.device)},"seq":{int(seq)},"t":{t!r},'
        f'"q":[{w!r},{x!r},{y!r},{z!r}],"dragging":{"true" if o.dragging else "false"},"arc":{arc},"axis":{axis}'
        f'{extra}}}\n'
    ).encode("utf-8")


@dataclass(frozen=True, slots=True)
class StatusMessage:
    """Reply to ``status``: ``body`` holds devices, subscribers, uptime (see docs/protocol.md)."""

    TYPE: ClassVar[str] = "status"
    body: dict[str, Any] = field(default_factory=dict)
    id: Id = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.TYPE, **self.body}
        if self.id is not None:
            out["id"] = self.id
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> StatusMessage:
        body = {k: v for k, v in data.items() if k not in ("type", "id")}
        return cls(body=body, id=data.get("id"))


@dataclass(frozen=True, slots=True)
class Ok:
    """Acknowledges a command that has no other reply (subscribe, unsubscribe, ping)."""

    TYPE: ClassVar[str] = "ok"
    cmd: str
    devices: tuple[str, ...] = ()
    id: Id = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.TYPE, "cmd": self.cmd, "devices": list(self.devices)}
        if self.id is not None:
            out["id"] = self.id
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Ok:
        devices = data.get("devices", [])
        return cls(cmd=str(data.get("cmd", "")), devices=tuple(str(d) for d in devices or ()), id=data.get("id"))


@dataclass(frozen=True, slots=True)
class Error:
    """The reply to a line the server could not act on; the connection stays open (except line_too_long)."""

    TYPE: ClassVar[str] = "error"
    error: str
    message: str
    id: Id = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"type": self.TYPE, "error": self.error, "message": self.message}
        if self.id is not None:
            out["id"] = self.id
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Error:
        return cls(error=str(data.get("error", "")), message=str(data.get("message", "")), id=data.get("id"))


Message = Union[Hello, OrientationMessage, StatusMessage, Ok, Error]
MESSAGES: dict[str, Any] = {m.TYPE: m for m in (Hello, OrientationMessage, StatusMessage, Ok, Error)}


# ---------------------------------------------------------------------------
# Events that are not messages
# ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class BadRequest:
    """Server side: a line that is not a valid command.  Reply with ``to_error()``; keep the connection."""

    error: str
    message: str
    id: Id = None

    def to_error(self) -> Error:
        return Error(self.error, self.message, self.id)


@dataclass(frozen=True, slots=True)
class BadMessage:
    """Client side: a line from the server that is not a valid message (counted, skipped)."""

    message: str
    line: bytes = b""


@dataclass(frozen=True, slots=True)
class UnknownMessage:
    """Client side: a well-formed message of a type this client does not know (newer server)."""

    data: dict[str, Any]


@dataclass(frozen=True, slots=True)
class LineTooLong:
    """Either side: the peer sent a line over the limit; the connection is now closed."""

    limit: int


# ---------------------------------------------------------------------------
# The connection objects
# ---------------------------------------------------------------------------


class _LineConnection(abc.ABC):
    """Shared buffering: split lines, enforce the limit, queue output.

    ``receive_data`` only appends to the buffer and checks the unterminated tail
    against the limit; ``next_event`` finds and parses one line at a time.  The
    buffer therefore holds what the I/O layer has read and not yet asked events
    for: an I/O layer that stops reading while events wait keeps it bounded.
    """

    # Consumed bytes are dropped from the front of the buffer once there are this many.
    _COMPACT_BYTES = 64 * 1024

    def __init__(self, max_line_bytes: int = DEFAULT_MAX_LINE_BYTES) -> None:
        if max_line_bytes <= 0:
            raise ValueError("max_line_bytes must be positive")
        self.max_line_bytes = max_line_bytes
        self.closed = False
        self.counters: dict[str, int] = {"lines": 0, "bad": 0}
        self._buffer = bytearray()
        self._pos = 0  # start of the next line not yet turned into an event
        self._tail = 0  # start of the unterminated last line (after the last newline seen)
        self._overflow = False  # the unterminated tail is over the limit: LineTooLong once we get there
        self._out: list[bytes] = []
        self._out_bytes = 0

    def receive_data(self, data: bytes) -> None:
        """Feed bytes read from the peer.  Never raises; results come out of the event methods."""
        if self.closed or self._overflow or not data:
            return
        buf = self._buffer
        old = len(buf)
        buf += data
        nl = buf.rfind(b"\n", old)  # only the new bytes are searched: linear in what arrives
        if nl >= 0:
            self._tail = nl + 1
        if len(buf) - self._tail > self.max_line_bytes:
            # Too long whatever comes next: keep the complete lines before it, drop the rest.
            self._overflow = True
            del buf[self._tail:]

    @property
    def buffered_bytes(self) -> int:
        """Bytes received and not yet turned into events (complete lines and the unterminated tail)."""
        return len(self._buffer) - self._pos

    def _too_long(self) -> LineTooLong:
        self.closed = True
        self._buffer.clear()
        self._pos = self._tail = 0
        return LineTooLong(self.max_line_bytes)

    def next_event(self) -> Any | None:
        """The next event, or None when more data is needed (or the connection is closed)."""
        buf = self._buffer
        while not self.closed:
            pos = self._pos
            nl = buf.find(b"\n", pos)
            if nl < 0:
                if self._overflow:
                    return self._too_long()
                if pos:
                    del buf[:pos]
                    self._tail -= pos
                    self._pos = 0
                return None
            if nl - pos > self.max_line_bytes:
                return self._too_long()
            line = bytes(buf[pos:nl])
            self._pos = nl + 1
            if self._pos >= self._COMPACT_BYTES:
                del buf[: self._pos]
                self._tail -= self._pos
                self._pos = 0
            if line.strip():
                self.counters["lines"] += 1
                return self._parse_line(line)
        return None

    def events_received(self) -> list[Any]:
        """All events of the data received so far, in order (and forget them)."""
        events = []
        while (event := self.next_event()) is not None:
            events.append(event)
        return events

    @abc.abstractmethod
    def _parse_line(self, line: bytes) -> Any:
        """One complete line (no newline) -> one event."""

    def send_raw(self, line: bytes) -> None:
        """Queue an already encoded line (the server encodes a broadcast once for every client)."""
        self._out.append(line)
        self._out_bytes += len(line)

    @property
    def bytes_to_send(self) -> int:
        """How many bytes ``data_to_send`` would return now."""
        return self._out_bytes

    def data_to_send(self) -> bytes:
        """Everything queued by send()/send_raw(), to be written to the socket now."""
        if not self._out:
            return b""
        data = b"".join(self._out)
        self._out.clear()
        self._out_bytes = 0
        return data


class ServerConnection(_LineConnection):
    """The server's side of one client connection.

    Events: a command dataclass (``Subscribe``, ``Get``, ...), ``BadRequest``
    (reply with its ``to_error()``), or ``LineTooLong`` (send the error, then close).
    """

    def _parse_line(self, line: bytes) -> Command | BadRequest:
        try:
            data = _loads(line)
        except IntegerTooLong as exc:
            self.counters["bad"] += 1
            return BadRequest(BAD_REQUEST, f"{exc} (integers, ids included, may have up to {MAX_INT_DIGITS})")
        except _DECODE_ERRORS as exc:
            self.counters["bad"] += 1
            return BadRequest(BAD_JSON, f"not a JSON line: {_describe(exc)}")
        try:
            return command_from_json(data)
        except RequestError as exc:
            self.counters["bad"] += 1
            return BadRequest(exc.code, exc.message, exc.id)

    def send(self, message: Message) -> None:
        """Queue ``message``.  Never raises: one that cannot be encoded (NaN or infinity, a bug
        upstream) is replaced by an ``internal`` error reply carrying its id if that encodes."""
        try:
            line = encode(message.to_json())
        except _FIELD_ERRORS as exc:
            self.counters["unencodable"] = self.counters.get("unencodable", 0) + 1
            ident = getattr(message, "id", None)
            reply = Error(INTERNAL, f"reply could not be encoded: {exc}", ident if _is_scalar_id(ident) else None)
            try:
                line = encode(reply.to_json())
            except _FIELD_ERRORS:  # the id itself cannot be encoded: answer without it
                line = encode(Error(INTERNAL, f"reply could not be encoded: {exc}").to_json())
        self.send_raw(line)


def _describe(exc: BaseException) -> str:
    if isinstance(exc, RecursionError):
        return "nested too deeply"
    return str(exc)


class ClientConnection(_LineConnection):
    """The client's side.  Events: messages (``Hello``, ``OrientationMessage``, ...),
    ``UnknownMessage``, ``BadMessage`` or ``LineTooLong``."""

    def _parse_line(self, line: bytes) -> Message | BadMessage | UnknownMessage:
        try:
            data = _loads(line)
        except _DECODE_ERRORS as exc:
            self.counters["bad"] += 1
            return BadMessage(f"not a JSON line: {_describe(exc)}", line)
        if not isinstance(data, dict) or not isinstance(data.get("type"), str):
            self.counters["bad"] += 1
            return BadMessage('a message must be an object with a "type"', line)
        cls = MESSAGES.get(data["type"])
        if cls is None:
            return UnknownMessage(data)
        try:
            return cls.from_json(data)
        except _FIELD_ERRORS as exc:
            self.counters["bad"] += 1
            return BadMessage(f"{data['type']}: {exc}", line)

    def send(self, command: Command) -> None:
        self.send_raw(encode(command.to_json()))
