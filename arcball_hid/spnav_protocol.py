"""spacenavd's client protocol, one connection, sans-I/O (``docs/spnav.md`` is its description).

Rules of this module (as ``framing.py`` and ``wire.py`` have theirs):

* One ``SpnavConnection`` per accepted client.  The I/O layer calls
  ``receive_data(bytes)`` with whatever the socket gave, then writes
  ``data_to_send()``; the stream side calls ``push_motion`` /
  ``push_button`` / ``push_stop``.  Nothing here touches a socket, a clock
  or an event loop: device time comes in as ``t_us`` arguments.
* Every unit on the wire is eight ``int32`` in host byte order (32 bytes),
  except protocol 0's client side, which sends single 4-byte words (a
  float sensitivity, or the magic that asks for protocol 1).
* Bad input is answered, never raised: an unknown request gets status -1
  as spacenavd gives it; a string that is too long is cut at
  ``MAX_STRING``; a NaN or infinite float is refused.  Only the I/O layer
  closes a connection (on EOF).
* Bounded: replies wait in ``_replies`` (a client that sends requests and
  never reads is cut off at ``MAX_REPLY_BYTES``: ``overflowed`` is set and
  the adapter closes it); events wait in ``_events``, at most
  ``max_events``.  Motion is conflated: consecutive motion pushed while the
  client is not reading merges into the one pending motion event, so a
  client that never reads holds at most one motion plus ``max_events``
  button events; what cannot be kept is counted in ``counters``.
* Replies go out ahead of events that are still waiting here (libspnav
  reads the next 32 bytes after a request as its reply); events already
  handed to the socket cannot be called back, as with spacenavd.  A new
  client (``connected_at`` given) gets no event before its first word or
  ``HOLD_S``: libspnav takes the first 4 bytes it reads for the answer to
  its handshake, and an event there would shift every later one.
* Integer values are made from float contributions with the rounding
  error carried to the next event (per axis), so the sum of
  ``value * period`` over the events a client gets equals the sum of what
  was pushed, to within half a unit of the last event with a period.
"""

from __future__ import annotations

import math
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

EVENT_SIZE = 32  # struct reqresp / the event record: int32 type + int32 data[7]
_UNIT = struct.Struct("=8i")  # host byte order, as both ends write raw structs
_WORD = struct.Struct("=i")
_FLOAT = struct.Struct("=f")
INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1

MAX_PROTO_VER = 1
REQ_TAG = 0x7FAA0000
REQ_CHANGE_PROTO = 0x5500
STRING_CHUNK = 24  # bytes of a string per 32-byte unit (data[0..5])
STRING_CONT_BIT = 0x10000
MAX_STRING = 4096  # longest client name we keep; longer ones are cut (spacenavd has no limit)
MAX_REPLY_BYTES = 64 * EVENT_SIZE
# libspnav waits 300 ms for the answer to its handshake (measured from its connect; we
# count from our accept, which comes after it): answer only well within that.
HANDSHAKE_DEADLINE_S = 0.2
HOLD_S = 0.35  # how long a new client's events wait for its first word (libspnav waits 0.3 s)
MAX_AXES = 64  # spacenavd's cfgfile.h limits for device-axis and button indexes
MAX_BUTTONS = 64
MAX_BNACT = 7


class Uev(IntEnum):
    """Event types of the 32-byte events the server sends (``data[0]``)."""

    MOTION = 0
    PRESS = 1
    RELEASE = 2
    DEV = 3
    CFG = 4
    RAWAXIS = 5
    RAWBUTTON = 6


class EvMask(IntEnum):
    MOTION = 0x01
    BUTTON = 0x02
    DEV = 0x04
    CFG = 0x08
    RAWAXIS = 0x10
    RAWBUTTON = 0x20


EVMASK_V0 = EvMask.MOTION | EvMask.BUTTON  # what a protocol-0 client gets
EVMASK_V1 = EvMask.MOTION | EvMask.BUTTON | EvMask.DEV  # default after the switch to protocol 1


class Req(IntEnum):
    """Protocol-1 requests (the low 16 bits of ``type``; the high ones are REQ_TAG)."""

    SET_NAME = 0x1000
    SET_SENS = 0x1001
    GET_SENS = 0x1002
    SET_EVMASK = 0x1003
    GET_EVMASK = 0x1004
    DEV_NAME = 0x2000
    DEV_PATH = 0x2001
    DEV_NAXES = 0x2002
    DEV_NBUTTONS = 0x2003
    DEV_USBID = 0x2004
    DEV_TYPE = 0x2005
    SCFG_SENS = 0x3000
    GCFG_SENS = 0x3001
    SCFG_SENS_AXIS = 0x3002
    GCFG_SENS_AXIS = 0x3003
    SCFG_DEADZONE = 0x3004
    GCFG_DEADZONE = 0x3005
    SCFG_INVERT = 0x3006
    GCFG_INVERT = 0x3007
    SCFG_AXISMAP = 0x3008
    GCFG_AXISMAP = 0x3009
    SCFG_BNMAP = 0x300A
    GCFG_BNMAP = 0x300B
    SCFG_BNACTION = 0x300C
    GCFG_BNACTION = 0x300D
    SCFG_KBMAP = 0x300E
    GCFG_KBMAP = 0x300F
    SCFG_SWAPYZ = 0x3010
    GCFG_SWAPYZ = 0x3011
    SCFG_LED = 0x3012
    GCFG_LED = 0x3013
    SCFG_GRAB = 0x3014
    GCFG_GRAB = 0x3015
    SCFG_SERDEV = 0x3016
    GCFG_SERDEV = 0x3017
    SCFG_REPEAT = 0x3018
    GCFG_REPEAT = 0x3019
    CFG_SAVE = 0x3FFE
    CFG_RESTORE = 0x3FFF
    CFG_RESET = 0x4000


def float_bits(value: float) -> int:
    """A float as the int32 whose bytes it occupies (how the protocol carries floats)."""
    return _WORD.unpack(_FLOAT.pack(value))[0]


def bits_float(word: int) -> float:
    return _FLOAT.unpack(_WORD.pack(word))[0]


def encode_unit(kind: int, *data: int) -> bytes:
    """One 32-byte unit: ``kind`` then up to seven int32 (missing ones are 0)."""
    values = [kind, *data] + [0] * (7 - len(data))
    return _UNIT.pack(*values)


def decode_unit(unit: bytes) -> tuple[int, ...]:
    return _UNIT.unpack(unit)


def encode_string(req_type: int, text: str) -> bytes:
    """A string reply: 24-byte chunks, ``data[6]`` = bytes remaining (with the continuation bit after the first).

    The length counts the terminating NUL, as libspnav's receiver expects.
    """
    raw = text.encode("utf-8", "replace")[: MAX_STRING - 1] + b"\0"
    out = bytearray()
    remaining = len(raw)
    first = True
    pos = 0
    while remaining > 0:
        chunk = raw[pos:pos + STRING_CHUNK].ljust(STRING_CHUNK, b"\0")
        header = remaining if first else remaining | STRING_CONT_BIT
        out += struct.pack("=i24si", req_type, chunk, header)
        pos += STRING_CHUNK
        remaining -= STRING_CHUNK
        first = False
    return bytes(out)


# ---------------------------------------------------------------------------
# What the server knows, shared by its connections
# ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class DeviceAnswers:
    """What the device queries answer (``None``: no such device now -> status -1)."""

    name: str | None
    path: str | None
    axes: int | None
    buttons: int | None
    usb_id: tuple[int, int] | None  # (vendor, product); None when either is 0
    dev_type: int | None


@dataclass
class SharedConfig:
    """spacenavd's global configuration that clients may set (one per server, like its ``cfg``).

    Applied to motion: ``sensitivity``, ``sens_trans``, ``sens_rot``,
    ``invert``, ``swapyz``; to buttons: ``map_button``.  The rest is kept and
    answered, and does nothing here (see docs/spnav.md).
    """

    sensitivity: float = 1.0
    sens_trans: list[float] = field(default_factory=lambda: [1.0] * 3)
    sens_rot: list[float] = field(default_factory=lambda: [1.0] * 3)
    deadzone: list[int] = field(default_factory=lambda: [0] * MAX_AXES)
    invert: list[int] = field(default_factory=lambda: [0] * 6)
    map_axis: list[int] = field(default_factory=lambda: [i if i < 6 else -1 for i in range(MAX_AXES)])
    map_button: list[int] = field(default_factory=lambda: list(range(MAX_BUTTONS)))
    bnact: list[int] = field(default_factory=lambda: [0] * MAX_BUTTONS)
    swapyz: int = 0
    led: int = 0
    grab: int = 0
    repeat_msec: int = -1
    serial_dev: str = ""

    def reset(self) -> None:
        fresh = SharedConfig()
        for name in self.__dataclass_fields__:
            setattr(self, name, getattr(fresh, name))

    def axis_gain(self) -> tuple[float, ...]:
        """The multiplier of each output axis x y z rx ry rz (global, per-axis, inverted)."""
        sens = (*self.sens_trans, *self.sens_rot)
        return tuple(self.sensitivity * sens[i] * (-1.0 if self.invert[i] else 1.0) for i in range(6))

    def swap(self, values: tuple[float, ...]) -> tuple[float, ...]:
        if not self.swapyz:
            return values
        x, y, z, rx, ry, rz = values
        return (x, z, y, rx, rz, ry)


# ---------------------------------------------------------------------------
# One connection
# ---------------------------------------------------------------------------


@dataclass(slots=True)
class _Motion:
    """A motion event not yet handed to the socket: contributions (value x ms) and device times."""

    contrib: list[float]
    t_first_us: int  # device time of the orientation before the first step merged in
    t_last_us: int
    merged: int = 1
    stop: bool = False  # a zero event: later motion does not merge into it
    restart: bool = False  # the first in a new device time base: its period starts there


class SpnavConnection:
    """One client.  Call ``receive_data`` with its bytes, ``push_*`` with the stream, then
    ``data_to_send()`` and write all of it.  ``closing`` tells the adapter to close."""

    def __init__(self, answers: Callable[[], DeviceAnswers], config: SharedConfig, *,
                 max_events: int = 256, connected_at: float | None = None) -> None:
        self._answers = answers
        self.config = config
        self.max_events = max_events
        self.proto = 0
        self.evmask = int(EVMASK_V0)
        self.sensitivity = 1.0
        self.client_name = ""
        self._name_buf: bytearray | None = None
        self._name_expect = 0
        self._inbuf = bytearray()
        self._replies = bytearray()
        self._events: deque[bytes | _Motion] = deque()
        # Rounding carried per axis (value x ms not yet given to the client) and the device
        # time of the last motion event handed out, for its period.
        self._residual = [0.0] * 6
        self._last_sent_us: int | None = None
        self._seen_us: int | None = None  # the device time of the last step pushed
        self._restart = False
        self.moving = False  # a non-zero motion went out since the last zero event
        self.overflowed = False
        self.connected_at = connected_at  # host seconds at accept (None: no handshake deadline)
        # Events wait until the client's first word (the handshake, or an old client's
        # sensitivity) or HOLD_S: libspnav reads the first 4 bytes after connecting as the
        # handshake's answer, and an event there would be taken for it.
        self.holding = connected_at is not None
        self._now: float | None = None
        self.counters = {"late_handshakes": 0, "requests": 0, "bad_requests": 0, "events": 0, "motion_conflated": 0,
                         "events_dropped": 0, "sensitivity_v0": 0}

    # -- bytes in ------------------------------------------------------------------
    def receive_data(self, data: bytes, now: float | None = None) -> None:
        """Feed what the socket read (``now``: host seconds, for the handshake deadline);
        replies (if any) are then in ``data_to_send()``."""
        self._now = now
        self._inbuf += data
        while True:
            if self.proto == 0:
                if len(self._inbuf) < 4:
                    return
                word = _WORD.unpack_from(self._inbuf)[0]
                del self._inbuf[:4]
                self._on_word_v0(word)
            else:
                if len(self._inbuf) < EVENT_SIZE:
                    return
                unit = _UNIT.unpack_from(self._inbuf)
                del self._inbuf[:EVENT_SIZE]
                self._on_request(unit)
            if len(self._replies) > MAX_REPLY_BYTES:
                self.overflowed = True  # requests faster than it reads replies: the adapter closes
                self._inbuf.clear()
                return

    def release(self, now: float) -> bool:
        """End the hold once HOLD_S passed with no word from the client (an old client that
        sends nothing).  Returns True when events may now go out."""
        if self.holding and self.connected_at is not None and now - self.connected_at >= HOLD_S:
            self.holding = False
            return True
        return False

    def _on_word_v0(self, word: int) -> None:
        # A protocol-0 client sends 4-byte floats (its sensitivity); libspnav >= 0.3 first
        # sends this magic, which an old spacenavd would have read as a NaN float.
        if (word & 0xFFFFFF00) == ((REQ_TAG | REQ_CHANGE_PROTO) & 0xFFFFFF00):
            if (self.connected_at is not None and self._now is not None
                    and self._now - self.connected_at > HANDSHAKE_DEADLINE_S):
                # libspnav gives up after 300 ms and goes on in protocol 0; an answer that
                # reaches it later would shift every event by 4 bytes.  Too late to answer:
                # stay in protocol 0, as an old spacenavd would (it read a NaN sensitivity).
                # Events keep waiting (until its float, or HOLD_S): it may still be reading.
                self.counters["late_handshakes"] += 1
                return
            self.holding = False  # the answer goes first, the events after it
            wanted = word & 0xFF
            self.proto = min(wanted, MAX_PROTO_VER)
            reply = word if wanted <= MAX_PROTO_VER else (REQ_TAG | REQ_CHANGE_PROTO | MAX_PROTO_VER)
            self._replies += _WORD.pack(reply)
            if self.proto > 0:
                self.evmask = int(EVMASK_V1)
            return
        self.holding = False  # an old client's first float, or libspnav's after its timeout
        sens = bits_float(word)
        if math.isfinite(sens):
            self.sensitivity = sens
            self.counters["sensitivity_v0"] += 1

    def _on_request(self, unit: tuple[int, ...]) -> None:
        self.counters["requests"] += 1
        rtype, data = unit[0], list(unit[1:])
        handler = _HANDLERS.get(rtype & 0xFFFF)
        if handler is None:
            self.counters["bad_requests"] += 1
            self._reply(rtype, data, -1)
            return
        handler(self, rtype, data)

    def _reply(self, rtype: int, data: list[int], status: int) -> None:
        data = (data + [0] * 7)[:7]
        data[6] = status
        self._replies += _UNIT.pack(rtype, *(_clamp32(v) for v in data))

    def _fail(self, rtype: int, data: list[int]) -> None:
        self.counters["bad_requests"] += 1
        self._reply(rtype, data, -1)

    # -- per-client settings ---------------------------------------------------------
    def _set_name(self, rtype: int, data: list[int]) -> None:
        # No reply: libspnav sends the chunks and does not wait (spacenavd answers nothing).
        header = data[6]
        if header < 0:
            self.counters["bad_requests"] += 1
            return
        remaining = header & 0xFFFF
        chunk = struct.pack("=6i", *data[:6])
        if not header & STRING_CONT_BIT:
            self._name_buf, self._name_expect = bytearray(), remaining
        elif self._name_buf is None or remaining != self._name_expect:
            self.counters["bad_requests"] += 1  # a continuation out of order: drop the string
            self._name_buf = None
            return
        take = min(remaining, STRING_CHUNK)
        if len(self._name_buf) < MAX_STRING:
            self._name_buf += chunk[:take]
        self._name_expect -= take
        if self._name_expect <= 0:
            self.client_name = bytes(self._name_buf).split(b"\0", 1)[0].decode("utf-8", "replace")[:MAX_STRING]
            self._name_buf = None

    def _set_sens(self, rtype: int, data: list[int]) -> None:
        value = bits_float(data[0])
        if not math.isfinite(value):
            self._fail(rtype, data)
            return
        self.sensitivity = value
        self._reply(rtype, data, 0)

    def _get_sens(self, rtype: int, data: list[int]) -> None:
        data[0] = float_bits(self.sensitivity)
        self._reply(rtype, data, 0)

    def _set_evmask(self, rtype: int, data: list[int]) -> None:
        self.evmask = data[0]
        self._reply(rtype, data, 0)

    def _get_evmask(self, rtype: int, data: list[int]) -> None:
        data[0] = self.evmask
        self._reply(rtype, data, 0)

    # -- device queries --------------------------------------------------------------
    def _dev_string(self, rtype: int, data: list[int]) -> None:
        answers = self._answers()
        text = answers.name if (rtype & 0xFFFF) == Req.DEV_NAME else answers.path
        if text is None:
            self._fail(rtype, data)
            return
        self._replies += encode_string(rtype, text)

    def _dev_int(self, rtype: int, data: list[int]) -> None:
        answers = self._answers()
        value = {Req.DEV_NAXES: answers.axes, Req.DEV_NBUTTONS: answers.buttons,
                 Req.DEV_TYPE: answers.dev_type}[Req(rtype & 0xFFFF)]
        if value is None:
            self._fail(rtype, data)
            return
        data[0] = value
        self._reply(rtype, data, 0)

    def _dev_usbid(self, rtype: int, data: list[int]) -> None:
        usb_id = self._answers().usb_id
        if usb_id is None:
            self._fail(rtype, data)
            return
        data[0], data[1] = usb_id
        self._reply(rtype, data, 0)

    # -- the shared configuration ------------------------------------------------------
    def _cfg(self, rtype: int, data: list[int]) -> None:
        cfg = self.config
        req = Req(rtype & 0xFFFF)
        ok = True
        if req == Req.SCFG_SENS:
            value = bits_float(data[0])
            ok = math.isfinite(value)
            if ok:
                cfg.sensitivity = value
        elif req == Req.GCFG_SENS:
            data[0] = float_bits(cfg.sensitivity)
        elif req == Req.SCFG_SENS_AXIS:
            values = [bits_float(v) for v in data[:6]]
            ok = all(math.isfinite(v) for v in values)
            if ok:
                cfg.sens_trans, cfg.sens_rot = values[:3], values[3:]
        elif req == Req.GCFG_SENS_AXIS:
            data[:6] = [float_bits(v) for v in (*cfg.sens_trans, *cfg.sens_rot)]
        elif req in (Req.SCFG_DEADZONE, Req.GCFG_DEADZONE):
            ok = 0 <= data[0] < MAX_AXES
            if ok and req == Req.SCFG_DEADZONE:
                cfg.deadzone[data[0]] = data[1]
            elif ok:
                data[1] = cfg.deadzone[data[0]]
        elif req == Req.SCFG_INVERT:
            cfg.invert = [1 if v else 0 for v in data[:6]]
        elif req == Req.GCFG_INVERT:
            data[:6] = list(cfg.invert)
        elif req == Req.SCFG_AXISMAP:
            ok = 0 <= data[0] < MAX_AXES and -1 <= data[1] < 6
            if ok:
                cfg.map_axis[data[0]] = data[1]
        elif req == Req.GCFG_AXISMAP:
            ok = 0 <= data[0] < MAX_AXES
            if ok:
                data[1] = cfg.map_axis[data[0]]
        elif req == Req.SCFG_BNMAP:
            ok = 0 <= data[0] < MAX_BUTTONS and 0 <= data[1] < MAX_BUTTONS
            if ok:
                cfg.map_button[data[0]] = data[1]
        elif req == Req.GCFG_BNMAP:
            ok = 0 <= data[0] < MAX_BUTTONS
            if ok:
                data[1] = cfg.map_button[data[0]]
        elif req == Req.SCFG_BNACTION:
            ok = 0 <= data[0] < MAX_BUTTONS and 0 <= data[1] < MAX_BNACT
            if ok:
                cfg.bnact[data[0]] = data[1]
        elif req == Req.GCFG_BNACTION:
            ok = 0 <= data[0] < MAX_BUTTONS
            if ok:
                data[1] = cfg.bnact[data[0]]
        elif req in (Req.SCFG_KBMAP, Req.GCFG_KBMAP):
            ok = False  # keyboard emulation needs X11: spacenavd built without it answers -1 too
        elif req == Req.SCFG_SWAPYZ:
            cfg.swapyz = 1 if data[0] else 0
        elif req == Req.GCFG_SWAPYZ:
            data[0] = cfg.swapyz
        elif req == Req.SCFG_LED:
            ok = 0 <= data[0] < 3
            if ok:
                cfg.led = data[0]
        elif req == Req.GCFG_LED:
            data[0] = cfg.led
        elif req == Req.SCFG_GRAB:
            cfg.grab = 1 if data[0] else 0
        elif req == Req.GCFG_GRAB:
            data[0] = cfg.grab
        elif req == Req.SCFG_REPEAT:
            cfg.repeat_msec = data[0]
        elif req == Req.GCFG_REPEAT:
            data[0] = cfg.repeat_msec
        elif req == Req.CFG_SAVE:
            ok = False  # our configuration is the TOML file; nothing is written over the wire
        elif req in (Req.CFG_RESTORE, Req.CFG_RESET):
            cfg.reset()
        if ok:
            self._reply(rtype, data, 0)
        else:
            self._fail(rtype, data)

    def _serdev(self, rtype: int, data: list[int]) -> None:
        if (rtype & 0xFFFF) == Req.GCFG_SERDEV:
            self._replies += encode_string(rtype, self.config.serial_dev)
            return
        # SCFG_SERDEV is a string upload like SET_NAME (no reply); we have no serial
        # spaceball to open, so the chunks are read and ignored.
        if data[6] < 0:
            self.counters["bad_requests"] += 1

    # -- the stream side ----------------------------------------------------------
    def push_motion(self, contrib: tuple[float, ...], t_prev_us: int, t_us: int) -> None:
        """One orientation step: ``contrib`` is value x milliseconds per axis (x y z rx ry rz,
        spacenavd's frame, before sensitivities); device times before and after it."""
        if not self.evmask & EvMask.MOTION:
            return
        if self._seen_us is not None and t_us < self._seen_us:
            # Time went back: a reconnect's new clock, or a step after one stamped with the
            # runner's estimate of the device's time that queued reports undercut (a stall).
            # Anchor anew at this step, spanning no time: otherwise its motion would wait for
            # the newest time and then go out as one event of a rate many times too high.
            self._restart, t_prev_us = True, t_us
        self._seen_us = t_us
        gain = self.config.axis_gain()
        scaled = self.config.swap(tuple(c * g * self.sensitivity for c, g in zip(contrib, gain)))
        last = self._events[-1] if self._events else None
        if isinstance(last, _Motion) and not last.stop and not self._restart:
            for i in range(6):
                last.contrib[i] += scaled[i]
            last.t_last_us = t_us
            last.merged += 1
            self.counters["motion_conflated"] += 1
        else:
            self._queue(_Motion(list(scaled), t_prev_us, t_us, restart=self._restart))
            self._restart = False
        if any(scaled):
            self.moving = True

    def new_time_base(self) -> None:
        """The device reconnected: the next motion starts its own period (not merged with older)."""
        self._restart = True
        self._seen_us = None

    def push_stop(self, t_us: int) -> None:
        """The device stopped: a zero motion event (once per stop), as a released puck gives."""
        if not self.moving or not self.evmask & EvMask.MOTION:
            return
        last = self._events[-1] if self._events else None
        if isinstance(last, _Motion) and last.stop:
            return
        self._queue(_Motion([0.0] * 6, t_us, t_us, stop=True))
        self.moving = False

    def push_button(self, bnum: int, press: bool) -> None:
        if not self.evmask & EvMask.BUTTON:
            return
        mapped = self.config.map_button[bnum] if 0 <= bnum < MAX_BUTTONS else bnum
        self._queue(encode_unit(Uev.PRESS if press else Uev.RELEASE, mapped, 1 if press else 0))

    def _queue(self, item: bytes | _Motion) -> None:
        if len(self._events) >= self.max_events:
            # Keep the newest: drop the oldest waiting event (the client is far behind).
            self._events.popleft()
            self.counters["events_dropped"] += 1
        self._events.append(item)

    # -- bytes out ----------------------------------------------------------------
    def data_to_send(self, max_events: int | None = None) -> bytes:
        """Replies first, then up to ``max_events`` waiting events (all when None)."""
        out = bytes(self._replies)
        self._replies.clear()
        if not self._events or self.holding:
            return out
        parts = [out]
        ready = self.pending_events()
        n = ready if max_events is None else min(max_events, ready)
        for _ in range(n):
            item = self._events.popleft()
            parts.append(self._motion_bytes(item) if isinstance(item, _Motion) else item)
            self.counters["events"] += 1
        return b"".join(parts)

    def pending_events(self) -> int:
        """Events ready to go out: none while holding, and not a last motion event that would
        have no whole device millisecond (it waits to merge with the next step, so no event
        claims a sub-millisecond span; a button or a stop after it sends it as it is)."""
        if self.holding:
            return 0
        n = len(self._events)
        last = self._events[-1] if n else None
        if isinstance(last, _Motion) and not last.stop and self._period_of(last) == 0:
            n -= 1
        return n

    def _period_of(self, m: _Motion) -> int:
        prev = self._last_sent_us
        if prev is None or m.restart or m.t_last_us < prev - 1_000_000:
            prev = m.t_first_us
        return max(0, m.t_last_us // 1000 - prev // 1000)

    def _motion_bytes(self, m: _Motion) -> bytes:
        # period: device milliseconds since the last motion event this client got, from the
        # floor of both times, so the periods of a run add up to its device time exactly.
        prev = self._last_sent_us
        if prev is None or m.restart or m.t_last_us < prev - 1_000_000:
            # The first event, or a new time base (a reconnect; or, unannounced, a clock
            # that went back by more than a second).
            prev = m.t_first_us
        period = self._period_of(m)
        self._last_sent_us = max(prev, m.t_last_us)
        # The rate for an event with no whole millisecond: over at least 1 ms, so two steps
        # stamped alike cannot make a rate a thousand times full scale.
        dt_ms = max((m.t_last_us - m.t_first_us) / 1000.0, 1.0)
        if m.stop:
            # Zeros; the rounding stays carried for the next motion, so a step that went out
            # with period 0 just before the stop is not lost.
            return _UNIT.pack(Uev.MOTION, 0, 0, 0, 0, 0, 0, period)
        values = []
        for i in range(6):
            want = self._residual[i] + m.contrib[i]
            if period > 0:
                v = _clamp32(round(want / period))
                self._residual[i] = want - v * period
            else:
                # No whole millisecond passed: send the rate (what clients that ignore period
                # use) and carry all of it, so the next event with a period gives it back.
                v = _clamp32(round(m.contrib[i] / dt_ms))
                self._residual[i] = want
            values.append(v)
        return _UNIT.pack(Uev.MOTION, *values, period)

    def status(self) -> dict[str, Any]:
        return {"proto": self.proto, "name": self.client_name, "evmask": self.evmask,
                "sensitivity": self.sensitivity, "pending": len(self._events), **self.counters}


def _clamp32(v: int) -> int:
    return max(INT32_MIN, min(INT32_MAX, int(v)))


_HANDLERS: dict[int, Callable[[SpnavConnection, int, list[int]], None]] = {
    Req.SET_NAME: SpnavConnection._set_name,
    Req.SET_SENS: SpnavConnection._set_sens,
    Req.GET_SENS: SpnavConnection._get_sens,
    Req.SET_EVMASK: SpnavConnection._set_evmask,
    Req.GET_EVMASK: SpnavConnection._get_evmask,
    Req.DEV_NAME: SpnavConnection._dev_string,
    Req.DEV_PATH: SpnavConnection._dev_string,
    Req.DEV_NAXES: SpnavConnection._dev_int,
    Req.DEV_NBUTTONS: SpnavConnection._dev_int,
    Req.DEV_TYPE: SpnavConnection._dev_int,
    Req.DEV_USBID: SpnavConnection._dev_usbid,
    Req.SCFG_SERDEV: SpnavConnection._serdev,
    Req.GCFG_SERDEV: SpnavConnection._serdev,
}
_HANDLERS.update({r: SpnavConnection._cfg for r in Req if 0x3000 <= r <= 0x4000
                  and r not in (Req.SCFG_SERDEV, Req.GCFG_SERDEV)})
