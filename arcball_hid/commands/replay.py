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
and formatted per chunk of rows (``jsonlines``), so a million reports take seconds.  A
progress bar goes to stderr when stderr is a terminal.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TextIO

import numpy as np

from arcball_hid.commands.jsonlines import event_lines, q_lines
from arcball_hid.errors import ArcballHidError, SourceError
from arcball_hid.hidspec.decode import PointerDecoder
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
    from arcball_hid.sources._node import parse_ids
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
            if scheme not in ("hid", "usb"):
                continue
            try:
                ids = parse_ids(rest, dev.url, f"{scheme}:VID:PID")[:2]
            except SourceError:  # the loader checked the URL; a malformed one matches nothing
                continue
            if ids == (info.vendor_id, info.product_id):
                chosen = dev
                break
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
