"""The ``hid-recorder`` text format (``.hid``): reader and writer, as hid-tools and the Rust hid-recorder use it.

Format summary, as both public implementations write and read it (hid-tools,
https://gitlab.freedesktop.org/libevdev/hid-tools: ``hidtools/hidraw.py``
``HidrawDevice.dump``, ``hidtools/cli/record.py`` and ``cli/replay.py``; the Rust
hid-recorder, https://github.com/hidutils/hid-recorder: ``src/main.rs`` and
``src/hidrecording.rs``; ``docs/hid.md`` "Recordings" has the details): one
line per record, a 2-character tag and a space; ``#`` lines are comments.

    D: <index>                          device index in a multi-device file
    R: <len> <hex bytes>                report descriptor (may be wrapped over lines)
    N: <name>                           device name
    I: <bus> <vid> <pid>                all hex, no padding required
    P: <phys>                           optional
    E: <sec>.<usec> <len> <hex bytes>   input report, time relative to the first event
    B: ...                              Rust, HID-BPF capture of the same reports (kept apart)

Rules of this module:

* Reading is tolerant the way both tools are: lines are stripped, unknown tags
  and blank lines skipped, ``I:`` ids unpadded, ``R:`` continuation lines (hex
  only, as mail clients wrap them) joined until the byte count is reached.
* A header that cannot be read (``R:`` count wrong, ``I:`` not hex, ``D:`` not a
  number) raises ``RecordingError`` naming the line.  A bad ``E:`` line (garbage,
  count mismatch, a recording cut off mid-line) is skipped and listed in
  ``Recording.warnings``: one torn line must not lose a long recording.
* Events belong to the last ``D:`` seen (device 0 without any).
* Speed: replay goes through whole recordings at once, so the reader does
  the regular ``E:`` lines with numpy (lines of one length that share one layout
  are parsed as a matrix) and only the rest line by line.  Events are kept
  packed (``PackedReports``); ``RecordedDevice.events`` are built on request.
* Writing follows hid-tools (``hidtools/hidraw.py`` ``dump``): ``#`` dump of the
  descriptor, ``R:``, ``N:``, ``I:`` (``%x %04x %04x``), ``P:`` when known, then
  ``E: %06d.%06d <len> <hex>``; ``D:`` lines only in multi-device files, before
  each header and whenever the device of the next event changes.
"""

from __future__ import annotations

import io
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np
from numpy.lib.stride_tricks import as_strided

from arcball_hid.errors import DescriptorError, RecordingError
from arcball_hid.hidspec import usages as hut
from arcball_hid.hidspec.descriptor import (
    CONSTANT, RELATIVE, VARIABLE, WRAP, CollectionType, GlobalTag, ItemType, LocalTag, MainTag, parse_items,
)
from arcball_hid.reports import DeviceInfo, RawReport

_HEX_LUT = np.full(256, 255, dtype=np.uint8)
for _i, _c in enumerate(b"0123456789abcdef"):
    _HEX_LUT[_c] = _i
for _i, _c in enumerate(b"ABCDEF"):
    _HEX_LUT[_c] = 10 + _i


@dataclass(frozen=True, slots=True)
class PackedReports:
    """Many reports in flat arrays: report ``i`` is ``flat[starts[i]:starts[i] + lengths[i]]``."""

    t_us: np.ndarray  # int64
    device: np.ndarray  # int64, the D: index
    flat: np.ndarray  # uint8
    starts: np.ndarray  # int64
    lengths: np.ndarray  # int64

    def __len__(self) -> int:
        return len(self.t_us)

    def data(self, i: int) -> bytes:
        s = int(self.starts[i])
        return self.flat[s:s + int(self.lengths[i])].tobytes()

    def to_list(self) -> list[bytes]:
        blob = self.flat.tobytes()
        return [blob[s:s + n] for s, n in zip(self.starts.tolist(), self.lengths.tolist())]

    def reports(self) -> list[RawReport]:
        return [RawReport(t, d, dev) for t, d, dev in zip(self.t_us.tolist(), self.to_list(), self.device.tolist())]

    def select(self, mask: np.ndarray) -> "PackedReports":
        return PackedReports(self.t_us[mask], self.device[mask], self.flat, self.starts[mask], self.lengths[mask])

    @classmethod
    def from_reports(cls, reports: Sequence[RawReport]) -> "PackedReports":
        lengths = np.fromiter((len(r.data) for r in reports), dtype=np.int64, count=len(reports))
        starts = np.zeros(len(reports), dtype=np.int64)
        if len(reports) > 1:
            np.cumsum(lengths[:-1], out=starts[1:])
        return cls(
            t_us=np.fromiter((r.t_us for r in reports), dtype=np.int64, count=len(reports)),
            device=np.fromiter((r.device for r in reports), dtype=np.int64, count=len(reports)),
            flat=np.frombuffer(b"".join(r.data for r in reports), dtype=np.uint8),
            starts=starts,
            lengths=lengths,
        )


@dataclass(frozen=True, slots=True)
class RecordedDevice:
    index: int
    info: DeviceInfo
    events: list[RawReport]


@dataclass
class _Header:
    name: str = ""
    descriptor: bytes | None = None
    bus: int = 0x03
    vendor_id: int = 0
    product_id: int = 0
    phys: str = ""


@dataclass
class Recording:
    """A parsed ``.hid`` file.  Build with ``Recording.from_text(text)`` or ``Recording.parse(path)``.

    ``packed`` holds every E: event of every device in file order; ``bpf`` the
    B: events (Rust HID-BPF capture, not replayed by default); ``warnings`` the
    skipped lines.
    """

    infos: dict[int, DeviceInfo]
    packed: PackedReports
    bpf: list[RawReport] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    # -- named constructors and their inverse ---------------------------------------
    @classmethod
    def from_text(cls, text: str) -> "Recording":
        return cls.from_bytes(text.encode("utf-8"))

    @classmethod
    def parse(cls, path: str | Path) -> "Recording":
        """Read a file.  Raises RecordingError (message names file and line) or OSError."""
        data = Path(path).read_bytes()
        try:
            return cls.from_bytes(data)
        except RecordingError as exc:
            raise RecordingError(f"{path}: {exc}") from None

    @classmethod
    def from_bytes(cls, data: bytes) -> "Recording":
        return _Reader(data).read()

    @classmethod
    def from_devices(cls, devices: Iterable[RecordedDevice]) -> "Recording":
        devices = list(devices)
        events = sorted((e for d in devices for e in ((RawReport(r.t_us, r.data, d.index)) for r in d.events)),
                        key=lambda r: r.t_us)
        return cls({d.index: d.info for d in devices}, PackedReports.from_reports(events))

    def to_text(self) -> str:
        out = io.StringIO()
        writer = RecordingWriter(out, [self.infos[i] for i in sorted(self.infos)], relative=False)
        for report in self.packed.reports():
            writer.write(report)
        return out.getvalue()

    # -- views ---------------------------------------------------------------------------
    @property
    def devices(self) -> list[RecordedDevice]:
        by_device: dict[int, list[RawReport]] = {i: [] for i in self.infos}
        for report in self.packed.reports():
            by_device.setdefault(report.device, []).append(report)
        return [RecordedDevice(i, self.infos.get(i, DeviceInfo(name="", report_descriptor=b"")), by_device[i])
                for i in sorted(by_device)]

    def packed_for(self, device: int) -> PackedReports:
        return self.packed.select(self.packed.device == device)

    def __len__(self) -> int:
        return len(self.packed)


class _Reader:
    """One pass over a file: numpy for regular E: lines, a line loop for everything else."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.raw = np.frombuffer(data, dtype=np.uint8)
        self.warnings: list[str] = []

    def read(self) -> Recording:
        raw = self.raw
        newlines = np.flatnonzero(raw == 10)
        starts = np.concatenate(([0], newlines + 1)).astype(np.int64)
        ends = np.concatenate((newlines, [len(raw)])).astype(np.int64)
        lengths = ends - starts
        padded = np.concatenate((raw, np.zeros(4, dtype=np.uint8)))
        c0, c1, c2 = padded[starts], padded[starts + 1], padded[starts + 2]
        event = (lengths >= 8) & (c0 == ord("E")) & (c1 == ord(":")) & (c2 == ord(" "))
        comment = (lengths > 0) & (c0 == ord("#"))
        fast = self._fast_events(np.flatnonzero(event), starts, lengths)
        done = np.zeros(len(starts), dtype=bool)
        done[fast["line"]] = True
        done |= comment | (lengths == 0)
        slow_lines = np.flatnonzero(~done)
        return self._slow_pass(slow_lines, starts, ends, fast)

    def _fast_events(self, lines: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> dict:
        """Parse E: lines that share a layout with others of their length; the rest go line by line."""
        parts = {"line": [], "t_us": [], "flat": [], "starts": [], "lengths": []}
        base = 0
        if len(lines):
            line_lengths = lengths[lines]
            for length in np.flatnonzero(np.bincount(line_lengths)):  # the distinct lengths, ascending
                group = lines[line_lengths == length]
                parsed = self._parse_group(group, starts, int(length))
                if parsed is None:
                    continue
                ok, t_us, data = parsed
                m, n = data.shape
                parts["line"].append(group[ok])
                parts["t_us"].append(t_us)
                parts["flat"].append(data.ravel())
                parts["starts"].append(base + np.arange(m, dtype=np.int64) * n)
                parts["lengths"].append(np.full(m, n, dtype=np.int64))
                base += m * n
        out = {}
        for key, chunks in parts.items():
            dtype = np.uint8 if key == "flat" else np.int64
            out[key] = np.concatenate(chunks).astype(dtype, copy=False) if chunks else np.zeros(0, dtype=dtype)
        return out

    GROUP_CHUNK = 1 << 15  # lines per matrix: bounds the index matrix (lines x length x 8 bytes)

    def _parse_group(self, group: np.ndarray, starts: np.ndarray, length: int):
        """All E: lines of one length, parsed with the layout of the first of them (None: no usable layout)."""
        template = self.raw[starts[group[0]]:starts[group[0]] + length]
        spaces = np.flatnonzero(template == 32)
        if len(spaces) < 3 or spaces[0] != 2:
            return None
        stamp = template[3:spaces[1]]
        if not (stamp == 46).any():
            return None
        dot = 3 + int(np.flatnonzero(stamp == 46)[0])
        hex0 = int(spaces[2]) + 1
        nbytes = (length - hex0 + 1) // 3
        if (length - hex0 + 1) % 3 or not np.array_equal(spaces[2:], np.arange(hex0 - 1, length, 3)):
            return None
        if dot - 3 > 12 or spaces[1] - dot - 1 > 12:
            return None  # absurd digit counts: let the line loop report them
        oks, times, datas = [], [], []
        columns = np.arange(length)
        for at in range(0, len(group), self.GROUP_CHUNK):
            firsts = starts[group[at:at + self.GROUP_CHUNK]]
            if len(firsts) > 1 and (np.diff(firsts) == length + 1).all():
                # Consecutive lines (the usual file: one report layout, times of one width):
                # the matrix is a strided view of the file, no index matrix, no copy.
                mat = as_strided(self.raw[firsts[0]:], shape=(len(firsts), length), strides=(length + 1, 1),
                                 writeable=False)
            else:
                mat = self.raw[firsts[:, None] + columns]
            # Spaces and the dot where the first line has them; every other byte is checked
            # as a digit or a hex digit below (a space there fails those checks).
            ok = (mat[:, spaces] == 32).all(axis=1) & (mat[:, dot] == 46)

            def number(a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
                digits = mat[:, a:b].astype(np.int64) - 48
                good = ((digits >= 0) & (digits <= 9)).all(axis=1)
                return digits @ (10 ** np.arange(b - a - 1, -1, -1, dtype=np.int64)), good

            sec, good_sec = number(3, dot)
            usec, good_usec = number(dot + 1, int(spaces[1]))
            count, good_count = number(int(spaces[1]) + 1, int(spaces[2]))
            hi = _HEX_LUT[mat[:, hex0::3]]
            lo = _HEX_LUT[mat[:, hex0 + 1::3]]
            ok &= good_sec & good_usec & good_count & (count == nbytes) & ((hi | lo) < 16).all(axis=1)
            oks.append(ok)
            t_us, data = sec * 1_000_000 + usec, (hi << 4) | lo
            if not ok.all():
                t_us, data = t_us[ok], data[ok]
            times.append(t_us)
            datas.append(data)
        return np.concatenate(oks), np.concatenate(times), np.concatenate(datas)

    def _line(self, starts: np.ndarray, ends: np.ndarray, i: int) -> str:
        return self.data[starts[i]:ends[i]].decode("utf-8", errors="replace").strip()

    def _slow_pass(self, lines: np.ndarray, starts: np.ndarray, ends: np.ndarray, fast: dict) -> Recording:
        headers: dict[int, _Header] = {}
        device = 0
        device_marks: list[tuple[int, int]] = []  # (line index, device) for every D:
        slow_events: list[tuple[int, int, bytes]] = []  # (line index, t_us, data)
        bpf: list[RawReport] = []
        pending_r: tuple[int, int, list[str]] | None = None  # (line no, expected count, hex parts)

        def finish_r() -> None:
            nonlocal pending_r
            if pending_r is None:
                return
            lineno, count, parts = pending_r
            pending_r = None
            try:
                descriptor = bytes.fromhex(" ".join(parts))
            except ValueError:
                raise RecordingError(f"line {lineno}: R: holds something that is not hex") from None
            if len(descriptor) != count:
                raise RecordingError(f"line {lineno}: R: says {count} bytes but has {len(descriptor)}")
            headers.setdefault(device, _Header()).descriptor = descriptor

        for i in lines.tolist():
            line = self._line(starts, ends, i)
            lineno = i + 1
            if not line or line.startswith("#"):
                continue
            if pending_r is not None:
                tokens = line.split()
                if all(len(t) == 2 for t in tokens) and _is_hex(line):
                    pending_r[2].extend(tokens)  # a wrapped R: line continues
                    if len(pending_r[2]) >= pending_r[1]:
                        finish_r()
                    continue
                finish_r()
            tag, _, rest = line.partition(" ")
            rest = rest.strip()
            if tag == "D:":
                try:
                    device = int(rest)
                except ValueError:
                    raise RecordingError(f"line {lineno}: D: needs a device number, got {rest!r}") from None
                device_marks.append((i, device))
                headers.setdefault(device, _Header())
            elif tag == "R:":
                count_text, _, hexes = rest.partition(" ")
                try:
                    count = int(count_text)
                except ValueError:
                    raise RecordingError(f"line {lineno}: R: needs '<length> <hex bytes>'") from None
                pending_r = (lineno, count, hexes.split())
                if len(pending_r[2]) >= count:
                    finish_r()
            elif tag == "N:":
                headers.setdefault(device, _Header()).name = rest
            elif tag == "P:":
                headers.setdefault(device, _Header()).phys = rest
            elif tag == "I:":
                fields = rest.split()
                try:
                    bus, vid, pid = (int(x, 16) for x in fields[:3])
                    if len(fields) != 3:
                        raise ValueError
                except ValueError:
                    raise RecordingError(f"line {lineno}: I: needs '<bus> <vendor> <product>' in hex, got {rest!r}") from None
                h = headers.setdefault(device, _Header())
                h.bus, h.vendor_id, h.product_id = bus, vid, pid
            elif tag in ("E:", "B:"):
                parsed = _parse_event(rest)
                if isinstance(parsed, str):
                    self.warnings.append(f"line {lineno}: {tag} {parsed}; skipped")
                elif tag == "E:":
                    slow_events.append((i, parsed[0], parsed[1]))
                else:
                    bpf.append(RawReport(parsed[0], parsed[1], device))
            # any other tag: ignored, as both tools do
        finish_r()

        infos: dict[int, DeviceInfo] = {}
        for index, h in sorted(headers.items()):
            if h.descriptor is None:
                continue
            infos[index] = DeviceInfo(name=h.name, report_descriptor=h.descriptor, bus=h.bus,
                                      vendor_id=h.vendor_id, product_id=h.product_id, phys=h.phys)
        if not infos:
            raise RecordingError("no R: (report descriptor) line: not a hid-recorder file")
        packed = self._merge(fast, slow_events, device_marks)
        missing = sorted(set(np.unique(packed.device).tolist()) - set(infos))
        if missing:
            raise RecordingError(f"events for device(s) {missing} but no R: descriptor for them")
        return Recording(infos, packed, bpf, self.warnings)

    @staticmethod
    def _merge(fast: dict, slow: list[tuple[int, int, bytes]], marks: list[tuple[int, int]]) -> PackedReports:
        line = fast["line"]
        t_us = fast["t_us"]
        flat = fast["flat"]
        starts = fast["starts"]
        lengths = fast["lengths"]
        if slow:
            blob = b"".join(d for _, _, d in slow)
            slow_lengths = np.array([len(d) for _, _, d in slow], dtype=np.int64)
            slow_starts = len(flat) + np.concatenate(([0], np.cumsum(slow_lengths)[:-1])).astype(np.int64)
            line = np.concatenate((line, np.array([i for i, _, _ in slow], dtype=np.int64)))
            t_us = np.concatenate((t_us, np.array([t for _, t, _ in slow], dtype=np.int64)))
            flat = np.concatenate((flat, np.frombuffer(blob, dtype=np.uint8)))
            starts = np.concatenate((starts, slow_starts))
            lengths = np.concatenate((lengths, slow_lengths))
        order = np.argsort(line, kind="stable")
        line, t_us, starts, lengths = line[order], t_us[order], starts[order], lengths[order]
        device = np.zeros(len(line), dtype=np.int64)
        if marks:
            mark_lines = np.array([m for m, _ in marks], dtype=np.int64)
            mark_devices = np.array([d for _, d in marks], dtype=np.int64)
            k = np.searchsorted(mark_lines, line) - 1
            device = np.where(k >= 0, mark_devices[np.maximum(k, 0)], 0)
        return PackedReports(t_us, device, flat, starts, lengths)


def _is_hex(text: str) -> bool:
    try:
        bytes.fromhex(text)
    except ValueError:
        return False
    return True


def _parse_event(rest: str) -> tuple[int, bytes] | str:
    """``"000001.000002 3 01 02 03"`` -> ``(1000002, b"\\x01\\x02\\x03")``, or what is wrong with it."""
    parts = rest.split(None, 2)
    if len(parts) < 2:
        return "needs '<sec>.<usec> <len> <hex bytes>'"
    stamp, count_text = parts[0], parts[1]
    sec, dot, usec = stamp.partition(".")
    try:
        t_us = int(sec) * 1_000_000 + (int(usec) if dot else 0)
        count = int(count_text)
        data = bytes.fromhex(parts[2]) if len(parts) > 2 else b""
    except ValueError:
        return f"unreadable event {rest[:40]!r}"
    if t_us < 0:
        return "negative time"
    if len(data) != count:
        return f"says {count} bytes but has {len(data)}"
    return t_us, data


def descriptor_comment_lines(descriptor: bytes) -> list[str]:
    """A human-readable dump of the descriptor, one ``#`` line per item (for the file header)."""
    try:
        items = parse_items(descriptor)
    except DescriptorError as exc:
        return [f"# (descriptor not readable: {exc})"]
    lines = []
    page = 0
    depth = 0
    for item in items:
        hexes = ", ".join(f"0x{b:02x}" for b in item.raw)
        name = item.name.replace("_", " ").title().replace("Report Id", "Report ID")
        value = ""
        if item.type == ItemType.GLOBAL and item.tag == GlobalTag.USAGE_PAGE:
            page = item.udata & 0xFFFF
            value = f" ({hut.PAGE_NAMES.get(page, f'0x{page:02x}')})"
        elif item.type == ItemType.LOCAL and item.tag in (LocalTag.USAGE, LocalTag.USAGE_MINIMUM, LocalTag.USAGE_MAXIMUM):
            usage = item.udata if len(item.data) == 4 else (page << 16) | item.udata
            value = f" ({hut.usage_name(usage) if item.tag == LocalTag.USAGE else item.udata})"
        elif item.type == ItemType.MAIN and item.tag == MainTag.COLLECTION:
            kind = item.udata & 0xFF
            value = f" ({CollectionType(kind).name.replace('_', ' ').title() if kind in CollectionType._value2member_map_ else hex(kind)})"
        elif item.type == ItemType.MAIN and item.tag in (MainTag.INPUT, MainTag.OUTPUT, MainTag.FEATURE):
            flags = item.udata
            words = ["Cnst" if flags & CONSTANT else "Data", "Var" if flags & VARIABLE else "Arr",
                     "Rel" if flags & RELATIVE else "Abs"] + (["Wrap"] if flags & WRAP else [])
            value = f" ({','.join(words)})"
        elif item.data:
            signed = item.type == ItemType.GLOBAL and item.tag in (GlobalTag.LOGICAL_MINIMUM, GlobalTag.PHYSICAL_MINIMUM)
            value = f" ({item.sdata if signed else item.udata})"
        if item.type == ItemType.MAIN and item.tag == MainTag.END_COLLECTION:
            depth = max(depth - 1, 0)
        lines.append(f"# {hexes + ',':<30} // {' ' * depth}{name}{value}  {item.offset}")
        if item.type == ItemType.MAIN and item.tag == MainTag.COLLECTION:
            depth += 1
    return lines


class RecordingWriter:
    """Writes a ``.hid`` file as it is recorded: headers now, one ``E:`` line per ``write()``.

    ``relative=True`` (recording live): times are written relative to the first
    event, as both tools do.  ``relative=False`` writes ``t_us`` as given (for
    ``Recording.to_text``, whose times are already relative).
    """

    def __init__(self, stream: TextIO, devices: Sequence[DeviceInfo], *, relative: bool = True,
                 flush: bool = False) -> None:
        self.stream = stream
        self.multi = len(devices) > 1
        self.relative = relative
        self.flush = flush
        self._t0: int | None = None
        self._last_device = 0 if not self.multi else -1
        self.count = 0
        for index, info in enumerate(devices):
            if self.multi:
                stream.write(f"D: {index}\n")
            self._write_header(info)
        stream.write("################################################################################\n"
                     "#\n"
                     "# Recorded events below in format:\n"
                     "# E: <seconds>.<microseconds> <length-in-bytes> [bytes ...]\n"
                     "#\n")
        if flush:
            stream.flush()

    def _write_header(self, info: DeviceInfo) -> None:
        s = self.stream
        s.write(f"# {info.name}\n")
        for line in descriptor_comment_lines(info.report_descriptor):
            s.write(line + "\n")
        s.write(f"R: {len(info.report_descriptor)} {info.report_descriptor.hex(' ')}\n")
        s.write(f"N: {info.name}\n")
        s.write(f"I: {info.bus:x} {info.vendor_id:04x} {info.product_id:04x}\n")
        if info.phys:
            s.write(f"P: {info.phys}\n")

    def write(self, report: RawReport) -> None:
        if self._t0 is None:
            self._t0 = report.t_us if self.relative else 0
        if self.multi and report.device != self._last_device:
            self.stream.write(f"D: {report.device}\n")
            self._last_device = report.device
        t = max(report.t_us - self._t0, 0)
        self.stream.write(f"E: {t // 1_000_000:06d}.{t % 1_000_000:06d} {len(report.data)} {report.data.hex(' ')}\n")
        self.count += 1
        if self.flush:
            self.stream.flush()

    def comment(self, text: str) -> None:
        for line in text.splitlines() or [""]:
            self.stream.write(f"# {line}\n")
