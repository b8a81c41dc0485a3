"""``arcball-hid replay FILE.hid``: a hid-recorder file through the whole pipeline, as fast as possible.

Output (stdout), one JSON object per line:

* default: per input report that carries pointer fields, ``{"t": seconds from
  the recording, "device": D: index, "q": [w, x, y, z]}``: the orientation the
  daemon would publish after that report;
* ``--final``: only the last of those (per device, in device order);
* ``--events``: the decoded reports instead, ``{"t", "device", "buttons"}``
  plus ``"dx"``, ``"dy"``, ``"wheel"``, ``"hwheel"``, ``"x"``, ``"y"``,
  ``"dials"`` where the device has them.

Reports of report IDs without pointer fields (a keyboard's consumer keys),
and torn or garbage reports, give no line; they are counted on stderr.

Settings (``--config``): the ``[[device]]`` whose url is ``replay:`` this file,
else the one whose ``hid:VID:PID`` matches the recorded device, else the only
one, else the built-in defaults with the quirk profile matched on vid/pid/name.

Speed: the file is read with numpy (``hidspec.recording``), decoded in
batches (``PointerDecoder.decode_packed``), fed with ``Pipeline.feed_batch``
and formatted per chunk of rows, so a million reports take seconds.  A
progress bar goes to stderr when stderr is a terminal.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TextIO

import numpy as np

from arcball_hid.errors import ArcballHidError
from arcball_hid.hidspec.decode import PointerDecoder, buttons_from_mask
from arcball_hid.hidspec.recording import PackedReports, Recording
from arcball_hid.reports import DeviceInfo

NAME = "replay"
HELP = "replay a hid-recorder file through the pipeline, printing orientations (or --events)"

CHUNK = 1 << 16


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE.hid", help="a hid-recorder recording (hid-tools or Rust hid-recorder)")
    parser.add_argument("--config", metavar="FILE", help="config file whose [[device]] settings apply (default: built-ins)")
    what = parser.add_mutually_exclusive_group()
    what.add_argument("--final", action="store_true", help="print only the last orientation")
    what.add_argument("--events", action="store_true", help="print the decoded reports instead of orientations")
    parser.add_argument("--device", type=int, metavar="N", help="replay only device N (the D: index)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar even on a terminal")


def device_settings(config, info: DeviceInfo, path: Path):
    """(name, PointerSettings) for the recorded device, per the rules in the module docstring."""
    from arcball_hid.config import DeviceConfig
    from arcball_hid.sources.base import split_url

    chosen = None
    for dev in config.devices:
        scheme, rest, _ = split_url(dev.url)
        if scheme == "replay" and Path(rest).expanduser().resolve() == path.resolve():
            chosen = dev
            break
    if chosen is None:
        for dev in config.devices:
            scheme, rest, _ = split_url(dev.url)
            parts = rest.split(":")
            if scheme in ("hid", "usb") and len(parts) >= 2:
                try:
                    if (int(parts[0], 16), int(parts[1], 16)) == (info.vendor_id, info.product_id):
                        chosen = dev
                        break
                except ValueError:
                    continue
    if chosen is None and len(config.devices) == 1:
        chosen = config.devices[0]
    if chosen is None:
        chosen = DeviceConfig(name=info.name or path.stem, url=f"replay:{path}")
    return chosen.name, chosen.settings_for(info)


class _Progress:
    """A one-line progress bar on a terminal; nothing otherwise."""

    def __init__(self, total: int, stream: TextIO, enabled: bool) -> None:
        self.total, self.stream = total, stream
        self.enabled = enabled and total > CHUNK and stream.isatty()
        self.done = 0

    def advance(self, n: int) -> None:
        self.done += n
        if self.enabled:
            width = 40
            filled = width * self.done // max(self.total, 1)
            self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total}")
            self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")


# -- JSON lines, built as matrices of 4-byte words with numpy ---------------------------
# Formatting floats one by one (repr) costs more than decoding and the pipeline
# together, so each chunk of lines is built as a matrix: one row per line, one
# column per 4 bytes of it (a uint32 word), looked up in tables of the ASCII
# text of 0..9999, with NUL bytes where a field is shorter (the sign of a
# positive number, leading zeros, padding of literals); the NULs are dropped
# at the end (``bytes.translate``).  Times are exact (integer microseconds ->
# "s.uuuuuu"); q components are rounded to Q_DECIMALS fixed decimals
# (``rint(q * 1e12)``, error at most 5e-13).

Q_DECIMALS = 12


def _word_table(texts: list[str]) -> np.ndarray:
    """uint32 words of 4-character ASCII texts (native byte order: the bytes land in text order)."""
    return np.frombuffer("".join(texts).encode("ascii"), dtype=np.uint32)


def _words(text: str) -> list[np.uint32]:
    """A literal as uint32 words, NUL-padded at the front to a multiple of 4 bytes."""
    return list(_word_table([text.rjust(-(-len(text) // 4) * 4, "\0")]))


_DIGITS4 = _word_table([f"{i:04d}" for i in range(10_000)])  # "0000".."9999"
_NUMBER4 = _word_table([f"{i}".rjust(4, "\0") for i in range(10_000)])  # no leading zeros: "\0\0\0" "7"
_BLANK = _NUMBER4.dtype.type(0)  # a leading group of zeros: nothing at all
_DOT2 = _word_table([f".{i:02d}\0" for i in range(100)])  # ".00\0"..".99\0"
# "[" or "," then "-" or NUL, the units digit and the point: indexed by negative * 10 + units.
_HEADS = {prefix: _word_table([f"{prefix}{sign}{units}." for sign in ("\0", "-") for units in range(10)])
          for prefix in "[,"}


def _number_words(values: np.ndarray) -> list[np.ndarray]:
    """Non-negative int64 values as columns of uint32 words of their decimal digits (no leading zeros)."""
    top = int(values.max()) if len(values) else 0
    groups = -(-len(str(top)) // 4)
    columns = []
    leading = None  # rows whose higher groups were all zero
    for g in range(groups - 1, -1, -1):
        part = values // 10 ** (4 * g) % 10_000
        if leading is None:
            columns.append(_NUMBER4[part] if g == 0 else np.where(part == 0, _BLANK, _NUMBER4[part]))
            leading = part == 0
        else:
            short = _NUMBER4[part] if g == 0 else np.where(part == 0, _BLANK, _NUMBER4[part])
            columns.append(np.where(leading, short, _DIGITS4[part]))
            leading &= part == 0
    return columns


def _text(columns: list) -> str:
    """Rows of uint32 words (each column an array or one constant word) as ASCII text, NULs dropped.

    The matrix is filled column by column as rows of its transpose (contiguous
    writes; filling the columns of a row-major matrix was 4x slower), then
    written out row-major by ``tobytes`` of the transposed view.
    """
    n = max(len(c) for c in columns if isinstance(c, np.ndarray))
    matrix = np.empty((len(columns), n), dtype=np.uint32)
    for j, column in enumerate(columns):
        matrix[j] = column
    return matrix.T.tobytes().translate(None, b"\0").decode("ascii")


def q_lines(t_us: np.ndarray, device: int, q: np.ndarray) -> str:
    """``{"t":1.234567,"device":0,"q":[w,x,y,z]}`` lines (newline-terminated) for rows of (t_us, q).

    ``t_us`` non-negative integer microseconds; ``q`` rows of components in [-1, 1].
    """
    n = len(t_us)
    if not n:
        return ""
    t_us = np.asarray(t_us, dtype=np.int64)
    # Components as rows (4, n): every column operation below runs on contiguous memory.
    scaled = np.rint(np.ascontiguousarray(np.asarray(q, dtype=np.float64).T) * 10.0 ** Q_DECIMALS).astype(np.int64)
    mag = np.abs(scaled)
    units = mag // 10 ** Q_DECIMALS  # unit quaternion: 0 or 1
    fraction = mag - units * 10 ** Q_DECIMALS
    head = units + np.where(scaled < 0, 10, 0)
    high = fraction // 10 ** 8
    fraction -= high * 10 ** 8
    middle = fraction // 10_000
    low = fraction - middle * 10_000
    micro = t_us % 1_000_000
    hundreds = micro // 10_000
    columns = [*_words('{"t":'), *_number_words(t_us // 1_000_000), _DOT2[hundreds],
               _DIGITS4[micro - hundreds * 10_000], *_words(f',"device":{device},"q":')]
    for k in range(4):
        columns += [_HEADS["[" if k == 0 else ","][head[k]], _DIGITS4[high[k]], _DIGITS4[middle[k]],
                    _DIGITS4[low[k]]]
    columns += _words("]}\n")
    return _text(columns)


# -- the --events lines, as byte matrices (fixed-width columns, NUL where shorter)

def _literal(text: str, n: int) -> np.ndarray:
    return np.broadcast_to(np.frombuffer(text.encode(), dtype=np.uint8), (n, len(text)))


def _digits(values: np.ndarray, width: int, leading_zeros: bool) -> np.ndarray:
    """(N, width) ASCII digits of non-negative ints; without leading_zeros they become NUL (units digit kept)."""
    pow10 = 10 ** np.arange(width - 1, -1, -1, dtype=np.int64)
    column = np.asarray(values, dtype=np.int64)[:, None]
    out = (column // pow10 % 10 + 48).astype(np.uint8)
    if not leading_zeros:
        out[(column < pow10) & (pow10 > 1)] = 0
    return out


def _int_blocks(values: np.ndarray) -> list[np.ndarray]:
    values = np.asarray(values, dtype=np.int64)
    mag = np.abs(values)
    width = len(str(int(mag.max()))) if len(mag) else 1
    sign = np.where(values < 0, ord("-"), 0).astype(np.uint8)[:, None]
    return [sign, _digits(mag, width, False)]


def _time_blocks(t_us: np.ndarray) -> list[np.ndarray]:
    t_us = np.asarray(t_us, dtype=np.int64)
    seconds = t_us // 1_000_000
    width = len(str(int(seconds.max()))) if len(seconds) else 1
    return [_digits(seconds, width, False), _literal(".", len(t_us)), _digits(t_us % 1_000_000, 6, True)]


def _join(blocks: list[np.ndarray]) -> str:
    """Byte-matrix blocks side by side, as ASCII text with the NULs dropped."""
    return np.concatenate(blocks, axis=1).tobytes().translate(None, b"\0").decode("ascii")


def event_lines(columns: dict[str, np.ndarray], t_us: np.ndarray, device: int, decoder: PointerDecoder) -> str:
    """The ``--events`` lines for the valid rows of ``decode_packed`` columns."""
    rows = np.flatnonzero(columns["valid"])
    n = len(rows)
    if not n:
        return ""
    masks = columns["buttons"][rows]
    unique, inverse = np.unique(masks, return_inverse=True)
    texts = ["[" + ",".join(str(b) for b in buttons_from_mask(int(m))) + "]" for m in unique.tolist()]
    width = max(len(t) for t in texts)
    table = np.zeros((len(texts), width), dtype=np.uint8)
    for i, text in enumerate(texts):
        table[i, :len(text)] = np.frombuffer(text.encode(), dtype=np.uint8)
    blocks = [_literal('{"t":', n), *_time_blocks(t_us[rows]), _literal(f',"device":{device},"buttons":', n),
              table[inverse.ravel()]]
    for name in ("dx", "dy", "wheel", "hwheel", "x", "y"):
        if name in decoder.axes:
            blocks += [_literal(f',"{name}":', n), *_int_blocks(columns[name][rows])]
    dials = [name for name in decoder.axes if name.startswith("dial")]
    for i, name in enumerate(dials):
        blocks += [_literal(',"dials":[' if i == 0 else ",", n), *_int_blocks(columns[name][rows])]
    blocks.append(_literal("]}\n" if dials else "}\n", n))
    return _join(blocks)


def replay(path: Path, out: TextIO, err: TextIO, *, config_path: str | None = None, final: bool = False,
           events: bool = False, only_device: int | None = None, progress: bool = True) -> int:
    """The command's work, callable from tests and benches.  Returns the exit code."""
    try:
        recording = Recording.parse(path)
    except OSError as exc:
        raise ArcballHidError(f"{path}: cannot read: {exc.strerror or exc}") from None
    for warning in recording.warnings:
        print(f"arcball-hid: {path}: {warning}", file=err)
    packed = recording.packed
    indexes = sorted(recording.infos) if only_device is None else [only_device]
    if only_device is not None and only_device not in recording.infos:
        raise ArcballHidError(f"{path}: no device {only_device} (devices: {sorted(recording.infos)})")
    decoders: dict[int, PointerDecoder] = {}
    pipelines = {}
    for index in indexes:
        try:
            decoders[index] = PointerDecoder(recording.infos[index].report_descriptor)
        except ArcballHidError as exc:
            raise ArcballHidError(f"{path}: device {index} ({recording.infos[index].name}): {exc}") from None
    if not events:
        from arcball_hid.config import load_config
        from arcball_hid.pointer.pipeline import Pipeline

        config = load_config(config_path)
        for index in indexes:
            name, settings = device_settings(config, recording.infos[index], path)
            pipelines[index] = Pipeline(name, decoders[index].axes, settings)
    elif config_path is not None:
        from arcball_hid.config import load_config

        load_config(config_path)  # a bad config is an error even when it is not needed

    multi = len(recording.infos) > 1
    if only_device is not None:
        packed = packed.select(packed.device == only_device)
    bar = _Progress(len(packed), err, progress)
    last: dict[int, str] = {}
    for start in range(0, len(packed), CHUNK):
        chunk = PackedReports(packed.t_us[start:start + CHUNK], packed.device[start:start + CHUNK], packed.flat,
                              packed.starts[start:start + CHUNK], packed.lengths[start:start + CHUNK])
        per_device: list[tuple[np.ndarray, str]] = []
        for index in indexes:
            part = chunk.select(chunk.device == index) if multi else chunk
            if not len(part):
                continue
            columns = decoders[index].decode_packed(part.flat, part.starts, part.lengths)
            valid = columns["valid"]
            if events:
                text = event_lines(columns, part.t_us, index, decoders[index])
            else:
                q = pipelines[index].feed_batch(columns, part.t_us)
                rows = np.flatnonzero(valid)
                text = q_lines(part.t_us[rows][-1:] if final else part.t_us[rows], index, q[rows][-1:] if final else q[rows])
            if final:
                if text:
                    last[index] = text.splitlines()[-1]
                continue
            rows = np.flatnonzero(valid)
            positions = np.flatnonzero(chunk.device == index)[rows] if multi else rows
            per_device.append((positions, text))
        if not final and per_device:
            if len(per_device) == 1:
                out.write(per_device[0][1])
            else:
                order = np.argsort(np.concatenate([p for p, _ in per_device]), kind="stable")
                merged = [line for _, text in per_device for line in text.splitlines()]
                out.write("".join(merged[i] + "\n" for i in order.tolist()))
        bar.advance(len(chunk))
    bar.close()
    if final:
        for index in sorted(last):
            out.write(last[index] + "\n")
    for index, decoder in decoders.items():
        c = decoder.counters
        skipped = c["short"] + c["unknown_id"]
        if skipped:
            print(f"arcball-hid: {path}: device {index}: {skipped} report(s) skipped "
                  f"(short {c['short']}, unknown report ID {c['unknown_id']})", file=err)
    return 0


def run(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if not path.is_file():
        raise ArcballHidError(f"{path}: no such recording")
    return replay(path, sys.stdout, sys.stderr, config_path=args.config, final=args.final, events=args.events,
                  only_device=args.device, progress=not args.no_progress)
