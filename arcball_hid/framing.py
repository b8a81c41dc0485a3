"""Serial frame codec: COBS framing, CRC-32 integrity, sequence tracking (sans-I/O).

The wire protocol is specified in ``docs/serial-protocol.md``; this module is
its reference implementation and the document's test vectors run through it.

Rules of this module (as h11's ``_state.py`` states its own):

* No I/O, no clock, no asyncio, no pyserial.  Bytes in, events out.
* Call order for the reading side::

      decoder = Decoder()                 # limits are arguments (security limits)
      decoder.receive_data(chunk)         # any number of times, any chunking
      for event in decoder.events_received():
          ...                             # Hello | InputReport | DescriptorRequest | BadFrame

  ``receive_data`` never raises on bad input: every rejected chunk becomes a
  ``BadFrame`` event and a counter increment.  Only a wrong *argument type*
  (not bytes-like) raises ``TypeError``.
* The writing side is ``Encoder``: each method returns the complete wire bytes
  of one frame (COBS-encoded, with its trailing 0x00 delimiter), numbering
  frames with its own wrapping 32-bit sequence counter.
* The strict helpers ``cobs_decode`` and ``parse_frame`` raise
  ``arcball_hid.errors.FrameError``; the Decoder catches that and counts it.
* A Decoder reads one direction (``direction``): the host's reads device-to-host
  types (< 0x80), the device's host-to-device types (>= 0x80).  A frame of the
  other direction (a tty echoing the host's own request back) is ``unsupported``
  and touches no sequence state: its number is the other side's counter.
* Sequence numbers (docs/serial-protocol.md 1.6): a HELLO restarts tracking
  (``SequenceTracker.observe_hello``); a CRC-valid version-1 frame of this
  direction that is not understood (unknown type, malformed HELLO) still takes
  its number, since the device numbered it; a frame of another version touches
  nothing.

Counters (``Decoder.counters``, plain ints, cumulative):

    frames_ok      valid frames delivered as events (duplicates excluded)
    corrupt        non-empty chunks rejected (COBS, length, CRC, oversize)
    bytes_skipped  every received byte that is not part of a delivered or
                   duplicate frame (rejected chunks, their delimiters, empty
                   chunks' delimiters, bytes dropped while oversize)
    lost           sequence numbers never seen (a late frame takes its number back)
    duplicated     frames whose sequence number was already seen (dropped)
    reordered      frames that arrived after a higher sequence number (delivered)
    resyncs        sequence jumped back beyond the reorder window (tracking restarted)
    unsupported    CRC-valid frames of another protocol version, an unknown type,
                   a type of the other direction, or a malformed HELLO
    oversize       chunks longer than ``max_frame`` (also counted in corrupt)
    hellos         Hello frames delivered (also counted in frames_ok)
    bytes          every byte received
"""

from __future__ import annotations

import enum
import struct
import zlib
from dataclasses import dataclass

from arcball_hid.errors import FrameError
from arcball_hid.reports import fast_constructor

SERIAL_PROTOCOL_VERSION = 1
DELIMITER = 0x00
HEADER = struct.Struct("<BBII")  # version, type, seq, t_us
CRC = struct.Struct("<I")
HEADER_SIZE = HEADER.size  # 10
MIN_FRAME = HEADER_SIZE + CRC.size  # 14: a frame with an empty body
MAX_NAME = 63
DEFAULT_MAX_FRAME = 4096  # longest COBS chunk (without delimiter) the decoder buffers
DEFAULT_REORDER_WINDOW = 64
SEQ_MOD = 1 << 32


class UnsupportedFrame(FrameError):
    """A CRC-valid frame this implementation does not understand (version, type, HELLO layout).

    Not line damage, so the Decoder counts it as ``unsupported``, not ``corrupt``.
    """


class FrameType(enum.IntEnum):
    """The ``type`` byte.  Device-to-host types are < 0x80, host-to-device >= 0x80."""

    HELLO = 0x01  # device -> host: identity + HID report descriptor
    INPUT_REPORT = 0x02  # device -> host: one HID input report
    GET_DESCRIPTOR = 0x81  # host -> device: please send HELLO again


# -- events (frozen, slotted) --------------------------------------------------
@dataclass(frozen=True, slots=True)
class Hello:
    """The device describes itself.  ``descriptor`` is a standard HID report descriptor."""

    seq: int
    t_us: int
    descriptor: bytes
    name: str = ""
    vendor_id: int = 0
    product_id: int = 0
    protocol: int = SERIAL_PROTOCOL_VERSION


@dataclass(frozen=True, slots=True)
class InputReport:
    """One HID input report exactly as a USB device would send it (report ID first if used).

    ``t_us`` is the device timestamp, unwrapped from the wire's 32 bits to an
    unbounded int (first frame's raw value is the origin of the unwrapping).
    ``lost_before`` is the number of sequence numbers newly found missing just
    before this frame (0 in a clean stream); ``late`` is True for a reordered frame.
    """

    seq: int
    t_us: int
    data: bytes
    lost_before: int = 0
    late: bool = False


_make_input_report = fast_constructor(InputReport)  # one per frame: the decoder's hot path


@dataclass(frozen=True, slots=True)
class DescriptorRequest:
    """Host asks the device to send HELLO again (seen by the device side's Decoder)."""

    seq: int
    t_us: int


@dataclass(frozen=True, slots=True)
class BadFrame:
    """A chunk between delimiters that was rejected.  ``size`` excludes the delimiter."""

    reason: str
    size: int


FrameEvent = Hello | InputReport | DescriptorRequest | BadFrame


# -- COBS (Cheshire & Baker 1999) ---------------------------------------------
def cobs_encode(data: bytes) -> bytes:
    """COBS-encode ``data`` (result contains no 0x00; the delimiter is not appended)."""
    out = bytearray()
    parts = bytes(data).split(b"\x00")
    for index, part in enumerate(parts):
        # Each zero-free run becomes blocks of at most 254 bytes behind a code byte.
        while len(part) >= 254:
            out.append(0xFF)
            out += part[:254]
            part = part[254:]
            if not part and index == len(parts) - 1:
                return bytes(out)  # the data ends on a full block: no final code byte (minimal COBS)
        out.append(len(part) + 1)
        out += part
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of ``cobs_encode``.  Raises FrameError on a zero byte or a short block."""
    if 0 in data:  # one scan in C instead of one per block
        raise FrameError(f"COBS: zero byte at offset {bytes(data).index(0)}")
    # In place: each code byte after the first stands where the decoded zero goes (the
    # zero that ends the block before it), so overwrite the code bytes with 0 and drop the
    # first.  Frames up to 254 bytes (every input report) never need anything else.
    out = bytearray(data)
    i, n = 0, len(out)
    while i < n:
        code = out[i]
        if code == 0xFF:  # a full block: no zero after it; the general walk handles that
            return _cobs_decode_blocks(data)
        if i + code > n:
            raise FrameError(f"COBS: block at offset {i} needs {code - 1} bytes, {n - i - 1} left")
        out[i] = 0
        i += code
    del out[:1]
    return bytes(out)


def _cobs_decode_blocks(data: bytes) -> bytes:
    """``cobs_decode`` block by block (any frame, including 254-byte runs)."""
    parts = []
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        end = i + code
        if end > n:
            raise FrameError(f"COBS: block at offset {i} needs {code - 1} bytes, {n - i - 1} left")
        parts.append(data[i + 1:end])
        i = end
        if code != 0xFF and i < n:
            parts.append(b"\x00")
    return b"".join(parts)


# -- frames -------------------------------------------------------------------
def frame_payload(frame_type: int, seq: int, t_us: int, body: bytes = b"") -> bytes:
    """The un-stuffed frame: header, body, CRC-32 (zlib.crc32) of header+body, little-endian."""
    head = HEADER.pack(SERIAL_PROTOCOL_VERSION, frame_type, seq % SEQ_MOD, t_us % SEQ_MOD) + body
    return head + CRC.pack(zlib.crc32(head))


def encode_frame(frame_type: int, seq: int, t_us: int, body: bytes = b"") -> bytes:
    """Wire bytes of one frame: COBS(frame_payload(...)) + 0x00."""
    return cobs_encode(frame_payload(frame_type, seq, t_us, body)) + b"\x00"


def hello_body(descriptor: bytes, name: str = "", vendor_id: int = 0, product_id: int = 0) -> bytes:
    """HELLO body: vendor_id u16, product_id u16, name_len u8, name, descriptor_len u16, descriptor."""
    raw_name = name.encode("utf-8")
    if len(raw_name) > MAX_NAME:
        raise FrameError(f"HELLO: name is {len(raw_name)} bytes, at most {MAX_NAME}")
    if len(descriptor) > 0xFFFF:
        raise FrameError(f"HELLO: descriptor is {len(descriptor)} bytes, at most 65535")
    return (
        struct.pack("<HHB", vendor_id, product_id, len(raw_name))
        + raw_name
        + struct.pack("<H", len(descriptor))
        + bytes(descriptor)
    )


def _check_frame(payload: bytes) -> tuple[int, int, int, bytes]:
    """Length, CRC and version of an un-stuffed frame -> (type, seq, t_us, body).  Raises FrameError."""
    if len(payload) < MIN_FRAME:
        raise FrameError(f"too short: {len(payload)} bytes, at least {MIN_FRAME}")
    if zlib.crc32(memoryview(payload)[:-CRC.size]) != int.from_bytes(payload[-CRC.size:], "little"):
        raise FrameError("CRC mismatch")
    version, frame_type, seq, t_us = HEADER.unpack_from(payload)
    if version != SERIAL_PROTOCOL_VERSION:
        raise UnsupportedFrame(f"unsupported protocol version {version}")
    return frame_type, seq, t_us, payload[HEADER_SIZE:-CRC.size]


def parse_frame(payload: bytes) -> Hello | InputReport | DescriptorRequest:
    """Parse one un-stuffed frame (raw 32-bit seq and t_us).  Raises FrameError naming the fault.

    The CRC is checked first: damage raises FrameError, a CRC-valid frame this
    implementation does not support raises its subclass UnsupportedFrame.
    """
    frame_type, seq, t_us, body = _check_frame(payload)
    if frame_type == FrameType.INPUT_REPORT:
        return InputReport(seq, t_us, bytes(body))
    if frame_type == FrameType.HELLO:
        if len(body) < 5:
            raise UnsupportedFrame("HELLO: body too short")
        vendor_id, product_id, name_len = struct.unpack_from("<HHB", body)
        if name_len > MAX_NAME or len(body) < 5 + name_len + 2:
            raise UnsupportedFrame("HELLO: bad name length")
        name = body[5:5 + name_len].decode("utf-8", errors="replace")
        (desc_len,) = struct.unpack_from("<H", body, 5 + name_len)
        descriptor = body[7 + name_len:]
        if len(descriptor) != desc_len:
            raise UnsupportedFrame(f"HELLO: descriptor length {desc_len} but {len(descriptor)} bytes follow")
        return Hello(seq, t_us, bytes(descriptor), name, vendor_id, product_id, SERIAL_PROTOCOL_VERSION)
    if frame_type == FrameType.GET_DESCRIPTOR:
        return DescriptorRequest(seq, t_us)
    raise UnsupportedFrame(f"unknown frame type 0x{frame_type:02x}")


class Encoder:
    """Builds wire frames, numbering them 0, 1, 2, ... (wrapping at 2**32).

    Each method returns the complete wire bytes of one frame; ``seq`` overrides
    the counter for that frame only (fault injection, tests).  Times are
    microseconds from the caller's clock; only their low 32 bits are sent.
    """

    def __init__(self, first_seq: int = 0) -> None:
        self.seq = first_seq % SEQ_MOD

    def _next(self, seq: int | None) -> int:
        if seq is not None:
            return seq % SEQ_MOD
        seq, self.seq = self.seq, (self.seq + 1) % SEQ_MOD
        return seq

    def hello(self, t_us: int, descriptor: bytes, name: str = "", vendor_id: int = 0,
              product_id: int = 0, *, seq: int | None = None) -> bytes:
        body = hello_body(descriptor, name, vendor_id, product_id)
        return encode_frame(FrameType.HELLO, self._next(seq), t_us, body)

    def input_report(self, t_us: int, data: bytes, *, seq: int | None = None) -> bytes:
        return encode_frame(FrameType.INPUT_REPORT, self._next(seq), t_us, bytes(data))

    def descriptor_request(self, t_us: int = 0, *, seq: int | None = None) -> bytes:
        return encode_frame(FrameType.GET_DESCRIPTOR, self._next(seq), t_us)


# -- sequence and time tracking ------------------------------------------------
class SequenceTracker:
    """Classifies 32-bit wrapping sequence numbers: new, late (reordered), duplicate, resync.

    Keeps the highest number seen and a bitmask of which of the ``window``
    numbers at and below it have arrived.  A jump ahead by d counts d-1 as lost;
    a number behind the highest but inside the window is either a duplicate
    (bit set) or a late frame (bit clear: it takes its "lost" back).  Anything
    further behind (more than ``window`` back, i.e. a device that restarted its
    counter without a HELLO) restarts tracking and counts a resync.
    """

    def __init__(self, window: int = DEFAULT_REORDER_WINDOW) -> None:
        if not 1 <= window < SEQ_MOD // 2:
            raise ValueError(f"reorder window {window} out of range")
        self.window = window
        self.highest: int | None = None
        self._mask = 0
        self.lost = self.duplicated = self.reordered = self.resyncs = 0

    def observe_hello(self, seq: int) -> tuple[str, int]:
        """A HELLO: the device may have restarted its counter (docs/serial-protocol.md 1.5.5).

        A HELLO at most ``window`` ahead of the highest number continues the
        numbering (the device answered a GET_DESCRIPTOR mid-stream) and is observed
        like any frame, so the gap before it is still lost and earlier frames
        arriving after it are still late.  Any other number, behind or far ahead,
        restarts tracking at the HELLO: ("restart", 0), nothing lost, no resync.
        """
        if self.highest is not None:
            ahead = (seq - self.highest) % SEQ_MOD
            if 0 < ahead <= self.window:
                return self.observe(seq)
        self.highest, self._mask = seq, 1
        return "restart", 0

    def observe(self, seq: int) -> tuple[str, int]:
        """Returns (kind, newly_lost) with kind in "new", "late", "duplicate", "resync"."""
        if self.highest is None:
            self.highest, self._mask = seq, 1
            return "new", 0
        ahead = (seq - self.highest) % SEQ_MOD
        if ahead and ahead < SEQ_MOD // 2:
            self.highest = seq
            # A jump of a window or more shifts every bit out; shifting by it would build an
            # integer of ``ahead`` bits first (256 MiB for a jump of 2**31).
            self._mask = ((self._mask << ahead) | 1) & ((1 << self.window) - 1) if ahead < self.window else 1
            self.lost += ahead - 1
            return "new", ahead - 1
        behind = (self.highest - seq) % SEQ_MOD
        if behind >= self.window:
            self.resyncs += 1
            self.highest, self._mask = seq, 1
            return "resync", 0
        bit = 1 << behind
        if self._mask & bit:
            self.duplicated += 1
            return "duplicate", 0
        self._mask |= bit
        self.reordered += 1
        self.lost -= 1
        return "late", 0


class TimeUnwrapper:
    """Unwraps the 32-bit microsecond timestamp (wraps every ~71.6 min) to an unbounded int.

    Each timestamp is placed at the signed 32-bit difference from the previous
    one, so small backward steps (jitter, late frames) stay small.  After
    ``restart()`` (the device restarted: its clock is a new one) the next
    timestamp is placed at the last time given, and the ones after it count on
    from there: host times never jump back or ahead across a device restart.
    """

    def __init__(self) -> None:
        self._raw: int | None = None
        self._t = 0
        self._started = False

    def restart(self) -> None:
        """The sender's clock restarted: the next timestamp continues from the last time."""
        self._raw = None

    def unwrap(self, raw: int) -> int:
        if self._raw is None:
            self._raw = raw
            if not self._started:  # the very first timestamp is its own time
                self._started, self._t = True, raw
            return self._t
        diff = (raw - self._raw) % SEQ_MOD
        if diff >= SEQ_MOD // 2:
            diff -= SEQ_MOD
        self._raw = raw
        self._t += diff
        return self._t


COUNTER_NAMES = (
    "frames_ok", "corrupt", "bytes_skipped", "lost", "duplicated", "reordered",
    "resyncs", "unsupported", "oversize", "hellos", "bytes",
)


class Decoder:
    """Sans-I/O frame decoder.  See the module docstring for call order and counters.

    ``max_frame`` bounds the bytes buffered for one chunk (a longer chunk is
    counted oversize and dropped up to the next delimiter); ``reorder_window``
    is how far back a late frame is still recognised; ``track_sequence=False``
    turns sequence checking off (the device side of a link, which sees only the
    host's occasional requests); ``direction`` is which frames this side reads:
    ``"device_to_host"`` (the host, default) or ``"host_to_device"`` (a device).
    """

    def __init__(self, *, max_frame: int = DEFAULT_MAX_FRAME,
                 reorder_window: int = DEFAULT_REORDER_WINDOW, track_sequence: bool = True,
                 direction: str = "device_to_host") -> None:
        if max_frame < MIN_FRAME + 2:
            raise ValueError(f"max_frame {max_frame} is below the smallest frame")
        if direction not in ("device_to_host", "host_to_device"):
            raise ValueError(f"direction {direction!r}: expected 'device_to_host' or 'host_to_device'")
        self.max_frame = max_frame
        self._from_host = direction == "host_to_device"
        self.counters: dict[str, int] = dict.fromkeys(COUNTER_NAMES, 0)
        self._tracker = SequenceTracker(reorder_window) if track_sequence else None
        # Sequence counts of the trackers reset() replaced: the counters stay cumulative.
        self._base = dict.fromkeys(("lost", "reordered", "resyncs", "duplicated"), 0)
        self._time = TimeUnwrapper()
        self._buf = bytearray()
        self._discarding = False
        self._events: list[FrameEvent] = []

    def receive_data(self, data: bytes) -> None:
        """Feed received bytes (any chunking).  Never raises on content."""
        data = bytes(data)
        c = self.counters
        c["bytes"] += len(data)
        start = 0
        while True:
            zero = data.find(b"\x00", start)
            if zero < 0:
                rest = data[start:]
                if self._discarding:
                    c["bytes_skipped"] += len(rest)
                elif rest:
                    self._buf += rest
                    if len(self._buf) > self.max_frame:
                        self._reject("oversize", len(self._buf), delimiter=False)
                        c["oversize"] += 1
                        self._buf.clear()
                        self._discarding = True
                return
            piece = data[start:zero]
            start = zero + 1
            if self._discarding:
                c["bytes_skipped"] += len(piece) + 1
                self._discarding = False
                continue
            if self._buf:
                self._buf += piece
                chunk = bytes(self._buf)
                self._buf.clear()
            else:
                chunk = piece
            if len(chunk) > self.max_frame:
                c["oversize"] += 1
                self._reject("oversize", len(chunk))
            elif chunk:
                self._chunk(chunk)
            else:
                c["bytes_skipped"] += 1  # an empty chunk: a sync 0x00, not an error

    def events_received(self) -> list[FrameEvent]:
        """Return and forget the events decoded so far, in wire order."""
        events, self._events = self._events, []
        return events

    def reset(self) -> None:
        """Forget the partial chunk and sequence/time state (after a reconnect); counters stay."""
        self._buf.clear()
        self._discarding = False
        if self._tracker is not None:
            self._sync_sequence_counters()
            for name in self._base:
                self._base[name] = self.counters[name]
            self._tracker = SequenceTracker(self._tracker.window)
        self._time = TimeUnwrapper()

    # -- internals ---------------------------------------------------------
    def _reject(self, reason: str, size: int, *, delimiter: bool = True) -> None:
        self.counters["corrupt"] += 1
        self.counters["bytes_skipped"] += size + delimiter
        self._events.append(BadFrame(reason, size))

    def _chunk(self, chunk: bytes) -> None:
        c = self.counters
        try:
            payload = cobs_decode(chunk)
            frame_type, seq, t_raw, body = _check_frame(payload)
        except UnsupportedFrame as exc:  # another version: its header is not ours to read
            self._unsupported(str(exc), len(chunk))
            return
        except FrameError as exc:
            self._reject(str(exc), len(chunk))
            return
        if (frame_type >= 0x80) != self._from_host:
            # The other direction's frame (an echo of our own): the other side's counter.
            self._unsupported(f"frame type 0x{frame_type:02x} goes the other way", len(chunk))
            return
        try:
            # Input reports are the hot path (up to 8000/s): no intermediate event object.
            frame = None if frame_type == FrameType.INPUT_REPORT else parse_frame(payload)
        except UnsupportedFrame as exc:
            # The device numbered it: it takes its number (not lost), but is not delivered.
            if self._tracker is not None:
                if self._tracker.observe(seq)[0] == "resync":
                    self._time.restart()  # as below: the next delivered frame's clock is a new one
                self._sync_sequence_counters()
            self._unsupported(str(exc), len(chunk))
            return
        lost_now, late = 0, False
        if self._tracker is not None:
            if isinstance(frame, Hello):
                kind, lost_now = self._tracker.observe_hello(seq)
            else:
                kind, lost_now = self._tracker.observe(seq)
            if lost_now or kind != "new":  # the next frame in order changes no sequence counter
                self._sync_sequence_counters()
                if kind in ("restart", "resync"):
                    # The device restarted, and its clock with its counter: without this its
                    # times would go back by how long it had run (a filter holding still
                    # until they caught up), or jump ahead past 2**31 us.
                    self._time.restart()
            if kind == "duplicate":
                return
            late = kind == "late"
        t_us = self._time.unwrap(t_raw)
        c["frames_ok"] += 1
        if frame is None:
            self._events.append(_make_input_report(seq, t_us, body, lost_now, late))
        elif isinstance(frame, Hello):
            c["hellos"] += 1
            self._events.append(Hello(seq, t_us, frame.descriptor, frame.name,
                                      frame.vendor_id, frame.product_id, frame.protocol))
        else:
            self._events.append(DescriptorRequest(seq, t_us))

    def _unsupported(self, reason: str, size: int) -> None:
        self.counters["unsupported"] += 1
        self.counters["bytes_skipped"] += size + 1
        self._events.append(BadFrame(reason, size))

    def _sync_sequence_counters(self) -> None:
        t, c, base = self._tracker, self.counters, self._base
        assert t is not None
        c["lost"], c["reordered"] = base["lost"] + t.lost, base["reordered"] + t.reordered
        c["resyncs"], c["duplicated"] = base["resyncs"] + t.resyncs, base["duplicated"] + t.duplicated
