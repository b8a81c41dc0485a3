"""The simulated firmware: a device model playing a gesture through a fault injector, as wire bytes.

Sans-I/O like the host side: the firmware never touches a file descriptor or
a clock.  It produces *actions* for a runner (``firmware_sim.pty`` writes them
to a pseudo-terminal, ``firmware_sim.capture`` to a file) and consumes what the
host sends back::

    fw = Firmware(Trackball(), gestures.make("circle", 1000, seed=1), Faults(drop=0.1, seed=2))
    for action in fw.actions():        # Write(data, t_us) | Stall(ms) | Vanish(ms)
        ...                            # runner carries it out
        fw.receive_data(host_bytes)    # whenever the host wrote something (GET_DESCRIPTOR)

    fw.truth       # Truth: per input report seq, t_us, true and reported cumulative counts, bytes
    fw.injected    # what the injector did: dropped, duplicated, reordered, corrupted, ...
    fw.expected    # the counters an exact reader must end with (frames_ok, corrupt, lost, ...)
    fw.delivered   # seqs of the input reports a reader must deliver, in wire order

``Firmware.stream()`` runs the whole (finite) gesture and returns the bytes,
for captures and tests.  With ``loop=True`` the gesture repeats forever (each
repetition continuing from where the last ended) and ``record=False`` keeps
memory flat for long runs (truth and delivered are then not kept).

How ``expected`` is known exactly: the firmware tracks the provenance of every
byte it emits.  Untouched frames are "clean", everything else is "dirty"; a
chunk between two zero bytes is valid for the host iff it is exactly one clean
frame.  Random garbage could, with probability about 2**-32 per chunk, form a
valid frame; that is the only approximation.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

from arcball_hid.framing import SEQ_MOD, Decoder, DescriptorRequest, Encoder
from firmware_sim.faults import FaultRolls, Faults
from firmware_sim.gestures import Gesture, report_times
from firmware_sim.models import DeviceModel


@dataclass(frozen=True, slots=True)
class Write:
    """Send ``data``; ``t_us`` is the device time it is due (for real-time pacing)."""

    data: bytes
    t_us: int


@dataclass(frozen=True, slots=True)
class Stall:
    ms: int


@dataclass(frozen=True, slots=True)
class Vanish:
    ms: int


Action = Write | Stall | Vanish


@dataclass
class Truth:
    """Ground truth, one entry per input report generated (sent or not)."""

    seq: list[int] = field(default_factory=list)
    t_us: list[int] = field(default_factory=list)  # nominal sample time
    sent_t_us: list[int] = field(default_factory=list)  # after timestamp jitter
    counts: list[tuple[int, ...]] = field(default_factory=list)  # true cumulative counts per channel
    reported: list[tuple[int, ...]] = field(default_factory=list)  # cumulative counts the report carries
    buttons: list[int] = field(default_factory=list)
    reports: list[bytes] = field(default_factory=list)  # the HID input report bytes

    def index_of(self, seq: int) -> int:
        return self._index[seq]

    def __post_init__(self) -> None:
        self._index: dict[int, int] = {}

    def _add(self, seq, t_us, sent_t_us, counts, reported, buttons, report) -> None:
        self._index[seq] = len(self.seq)
        self.seq.append(seq)
        self.t_us.append(t_us)
        self.sent_t_us.append(sent_t_us)
        self.counts.append(counts)
        self.reported.append(reported)
        self.buttons.append(buttons)
        self.reports.append(report)


class _Accountant:
    """Follows the emitted bytes as the host will split them, to know the exact expected counters."""

    def __init__(self, record: bool) -> None:
        self.record = record
        self.pending = 0  # dirty bytes since the last zero byte
        self.expected = dict.fromkeys(
            ("frames_ok", "corrupt", "bytes_skipped", "lost", "duplicated", "reordered", "hellos", "bytes"), 0)
        self.delivered: list[int] = []
        self._segment_start: int | None = None
        self._highest = 0  # offset from segment start of the highest seq seen
        self._seen: set[int] = set()  # offsets seen, only the recent ones (see _remember)
        self._seen_count = 0

    def new_segment(self) -> None:
        """The host reconnected: a fresh decoder, fresh sequence tracking."""
        self._close_segment()
        self.pending = 0

    def _close_segment(self) -> None:
        if self._segment_start is not None:
            self.expected["lost"] += self._highest + 1 - self._seen_count
        self._segment_start, self._highest, self._seen, self._seen_count = None, 0, set(), 0

    def dirty(self, data: bytes) -> None:
        self.expected["bytes"] += len(data)
        start = 0
        while (zero := data.find(b"\x00", start)) >= 0:
            length = self.pending + zero - start
            if length:
                self.expected["corrupt"] += 1
            self.expected["bytes_skipped"] += length + 1
            self.pending = 0
            start = zero + 1
        self.pending += len(data) - start

    def clean(self, wire: bytes, seq: int, is_hello: bool) -> None:
        self.expected["bytes"] += len(wire)
        if self.pending:  # dirty bytes with no zero after them: this frame is destroyed with them
            self.expected["corrupt"] += 1
            self.expected["bytes_skipped"] += self.pending + len(wire)
            self.pending = 0
            return
        if self._segment_start is None:
            self._segment_start = seq
        offset = (seq - self._segment_start) % SEQ_MOD
        if offset in self._seen:
            self.expected["duplicated"] += 1
            return
        if offset < self._highest:
            self.expected["reordered"] += 1
        self._highest = max(self._highest, offset)
        self._remember(offset)
        self.expected["frames_ok"] += 1
        if is_hello:
            self.expected["hellos"] += 1
        elif self.record:
            self.delivered.append(seq)

    def _remember(self, offset: int) -> None:
        # Faults reorder and duplicate only adjacent frames, so old numbers are never seen again:
        # keep the set small for a firmware that loops for hours.
        self._seen.add(offset)
        self._seen_count += 1
        if len(self._seen) > 4096:
            horizon = self._highest - 1024
            self._seen = {o for o in self._seen if o >= horizon}

    def final(self) -> dict[str, int]:
        result = dict(self.expected)
        if self._segment_start is not None:
            result["lost"] += self._highest + 1 - self._seen_count
        return result


class Firmware:
    """A device model driven by a gesture, emitting framed, fault-injected bytes.  See module docstring.

    ``first_seq``/``start_t_us`` set the initial sequence number and device
    clock (to exercise wrapping).  Raises ValueError for a gesture/model mismatch.
    """

    def __init__(self, model: DeviceModel, gesture: Gesture, faults: Faults | None = None, *,
                 loop: bool = False, record: bool = True, first_seq: int = 0, start_t_us: int = 0) -> None:
        self.model = model
        self.gesture = gesture
        self.faults = faults or Faults()
        self.loop = loop
        self.record = record
        self.start_t_us = start_t_us
        self.truth = Truth()
        self.injected: dict[str, int] = dict.fromkeys((
            "reports", "dropped", "duplicated", "reordered", "corrupted", "inserted", "truncated",
            "garbage_bursts", "garbage_bytes", "jittered", "quantized", "timestamp_jittered",
            "stalls", "vanishes", "hellos_sent", "hello_requests"), 0)
        self._encoder = Encoder(first_seq)
        self._rolls = FaultRolls(self.faults)
        self._acc = _Accountant(record)
        self._host = None  # a Decoder for host requests, made on first use
        self._hello_pending = False
        self._counts = gesture.counts()
        self._buttons = gesture.buttons
        self._times = report_times(len(gesture), gesture.rate_hz)

    # -- host -> device ---------------------------------------------------------
    def receive_data(self, data: bytes) -> None:
        """Bytes the host wrote.  A GET_DESCRIPTOR makes the next action start with a HELLO."""
        if self._host is None:
            self._host = Decoder(track_sequence=False, direction="host_to_device")
        self._host.receive_data(data)
        for event in self._host.events_received():
            if isinstance(event, DescriptorRequest):
                self.injected["hello_requests"] += 1
                self._hello_pending = True

    # -- results ----------------------------------------------------------------
    @property
    def expected(self) -> dict[str, int]:
        return self._acc.final()

    @property
    def delivered(self) -> list[int]:
        return list(self._acc.delivered)

    def hello_frame(self, t_us: int) -> bytes:
        m = self.model
        return self._encoder.hello(t_us, m.descriptor, m.name, m.vendor_id, m.product_id)

    # -- device -> host ---------------------------------------------------------
    def stream(self) -> bytes:
        """Every byte of a finite run (stalls ignored, a vanish continues the stream)."""
        if self.loop:
            raise ValueError("stream() needs a finite gesture (loop=False)")
        return b"".join(a.data for a in self.actions() if isinstance(a, Write))

    def actions(self) -> Iterator[Action]:
        """Boot (0x00 + HELLO), then one step per input report; see module docstring."""
        f = self.faults
        n = len(self.gesture)
        t_boot = self.start_t_us
        yield Write(self._boot(t_boot), t_boot)
        held: tuple[bytes, int] | None = None
        sensor = _SensorState(self.model)
        index = 0
        while self.loop or index < n:
            out = bytearray()
            t_nominal, counts, buttons = self._sample(index)
            if self._hello_pending:
                out += self._clean_hello(t_nominal)
            wire, seq = self._report_frame(index, t_nominal, counts, buttons, sensor)
            guard = index < f.guard or (not self.loop and index >= n - f.guard)
            fault = self._rolls.frame_fault(allowed=not guard and held is None)
            port_ok = not guard and held is None and fault is None
            if held is not None:
                out += self._clean(wire, seq) + self._clean(*held)
                self.injected["reordered"] += 1
                held = None
            elif fault == "reorder":
                held = (wire, seq)
            else:
                out += self._apply(fault, wire, seq)
            if out:
                yield Write(bytes(out), t_nominal)
            stall, vanish = self._rolls.fires("stall"), self._rolls.fires("vanish")
            if port_ok and vanish:
                self.injected["vanishes"] += 1
                self._acc.new_segment()
                yield Vanish(f.vanish_ms)
                out = self._boot(t_nominal)  # a replugged device boots: sync byte + HELLO
                yield Write(out, t_nominal)
            elif port_ok and stall:
                self.injected["stalls"] += 1
                yield Stall(f.stall_ms)
            index += 1
        if held is not None:  # unreachable with guard >= 1; kept so no frame is ever forgotten
            yield Write(self._clean(*held), self.start_t_us)

    # -- internals ----------------------------------------------------------
    def _boot(self, t_us: int) -> bytes:
        self._hello_pending = False
        self._acc.dirty(b"\x00")
        return b"\x00" + self._clean_hello(t_us)

    def _clean_hello(self, t_us: int) -> bytes:
        self._hello_pending = False
        seq = self._encoder.seq
        wire = self.hello_frame(t_us)
        self.injected["hellos_sent"] += 1
        self._acc.clean(wire, seq, is_hello=True)
        return wire

    def _clean(self, wire: bytes, seq: int) -> bytes:
        self._acc.clean(wire, seq, is_hello=False)
        return wire

    def _sample(self, index: int) -> tuple[int, tuple[int, ...], int]:
        n = len(self.gesture)
        cycle, j = divmod(index, n)
        base = self._counts[-1] * cycle
        xy = self._counts[j] + base
        t = self.start_t_us + int(self._times[j]) + cycle * int(self._times[-1])
        counts = tuple(int(xy[c % 2]) for c in range(self.model.channels))
        return t, counts, int(self._buttons[j])

    def _report_frame(self, index, t_nominal, counts, buttons, sensor) -> tuple[bytes, int]:
        f, rolls = self.faults, self._rolls
        # Sensor: quantize the true counts, then add jitter that stays (a real sensor's error does).
        measured = tuple(f.quantize * (c // f.quantize) for c in counts)
        true_delta = tuple(c - p for c, p in zip(counts, sensor.true, strict=True))
        measured_delta = tuple(m - p for m, p in zip(measured, sensor.quantized, strict=True))
        if measured_delta != true_delta:
            self.injected["quantized"] += 1
        sensor.quantized, sensor.true = measured, counts
        if rolls.fires("jitter"):
            rng = rolls.rng["jitter"]
            axis = rng.randrange(len(counts))
            noise = rng.choice([v for v in range(-f.jitter_counts, f.jitter_counts + 1) if v])
            sensor.offset[axis] += noise
            self.injected["jittered"] += 1
        measured = tuple(m + o for m, o in zip(measured, sensor.offset, strict=True))
        report, reported = sensor.pack(measured, buttons)
        t_sent = t_nominal
        if rolls.fires("timestamp_jitter"):
            rng = rolls.rng["timestamp_jitter"]
            t_sent += rng.choice([v for v in range(-f.timestamp_jitter_us, f.timestamp_jitter_us + 1) if v])
            self.injected["timestamp_jittered"] += 1
        seq = self._encoder.seq
        wire = self._encoder.input_report(t_sent, report)
        self.injected["reports"] += 1
        if self.record:
            self.truth._add(seq, t_nominal, t_sent, counts, reported, buttons, report)
        return wire, seq

    def _apply(self, fault: str | None, wire: bytes, seq: int) -> bytes:
        """The bytes to send for one frame under ``fault`` (None = clean)."""
        if fault is None:
            return self._clean(wire, seq)
        rng = self._rolls.rng[fault]
        body = bytearray(wire[:-1])  # the stuffed frame without its delimiter
        if fault == "drop":
            self.injected["dropped"] += 1
            return b""
        if fault == "duplicate":
            self.injected["duplicated"] += 1
            return self._clean(wire, seq) + self._clean(wire, seq)
        if fault == "corrupt":
            pos = rng.randrange(len(body))
            body[pos] = rng.choice([v for v in range(1, 256) if v != body[pos]])
            self.injected["corrupted"] += 1
        elif fault == "insert":
            pos = rng.randrange(len(body) + 1)
            body[pos:pos] = bytes(rng.randrange(1, 256) for _ in range(rng.randrange(1, 5)))
            self.injected["inserted"] += 1
        elif fault == "truncate":
            del body[rng.randrange(1, len(body)):]
            self.injected["truncated"] += 1
        elif fault == "garbage":
            burst = bytes(rng.randrange(256) for _ in range(rng.randrange(1, self.faults.garbage_max + 1)))
            self.injected["garbage_bursts"] += 1
            self.injected["garbage_bytes"] += len(burst)
            self._acc.dirty(burst)
            return burst + self._clean(wire, seq)
        data = bytes(body) + b"\x00"
        self._acc.dirty(data)
        return data


class _SensorState:
    """What the sensor has measured and sent so far, and how the model carries it."""

    def __init__(self, model: DeviceModel) -> None:
        self.model = model
        channels = model.channels
        self.true = (0,) * channels
        self.quantized = (0,) * channels
        self.offset = [0] * channels  # accumulated jitter
        self.sent = [0] * channels  # cumulative counts carried by relative reports so far

    def pack(self, measured: tuple[int, ...], buttons: int) -> tuple[bytes, tuple[int, ...]]:
        """(report bytes, cumulative counts the report conveys)."""
        model = self.model
        if model.absolute:
            values = tuple(model.reported(m) for m in measured)
            if model.clamped:  # a surface: positions clamp at its edges, relative to its centre
                return model.pack(values, buttons), tuple(v - model.reported(0) for v in values)
            return model.pack(values, buttons), measured
        lo, hi = model.delta_limits
        deltas = []
        for c, m in enumerate(measured):
            # A sensor whose motion exceeds one report's field sends the rest in later reports.
            d = min(max(m - self.sent[c], lo), hi)
            self.sent[c] += d
            deltas.append(d)
        return model.pack(tuple(deltas), buttons), tuple(self.sent)
