"""Replay speed: a million-report hid-recorder file through the whole pipeline, end to end.

    .venv/bin/python bench/bench_replay.py [--reports 1000000] [--descriptor elecom-huge-trackball]

Generates the recording in a temporary directory (a seeded trackball session:
drags with the button held, rests, wheel turns; not committed), then times, in
the same run:

* peers: a plain read of the file (read + split into lines), and hid-tools
  reading the same file (its line parser and ``HidField.get_values`` on a
  sample of the reports, extrapolated);
* the scalar path: ``PointerDecoder.decode`` + ``Pipeline.feed`` per report
  (what the daemon does) on a sample, also checking that ``feed_batch`` gives
  the same orientations bit for bit;
* ours: ``arcball-hid replay`` end to end (parse, decode, pipeline, JSON to
  /dev/null), with ``--final`` and ``--events``, and each stage on its own
  (the pipeline and the JSON in replay's chunks; the share of
  ``Arcball.drag_batch`` inside ``feed_batch``).

Prints reports/s and the ratio to each peer.  Goal: > 500,000 reports/s
end to end.
"""

from __future__ import annotations

import argparse
import io
import os
import random
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench._timing import best_of  # noqa: E402

from arcball_hid.arcball import Arcball  # noqa: E402
from arcball_hid.commands.jsonlines import q_lines  # noqa: E402
from arcball_hid.commands.replay import CHUNK, device_settings, replay  # noqa: E402
from arcball_hid.config import load_config  # noqa: E402
from arcball_hid.hidspec.decode import PointerDecoder  # noqa: E402
from arcball_hid.hidspec.recording import Recording, RecordingWriter  # noqa: E402
from arcball_hid.pointer.pipeline import Pipeline  # noqa: E402
from arcball_hid.reports import DeviceInfo  # noqa: E402


def load_hex(path: Path) -> bytes:
    return bytes.fromhex(" ".join(l for l in path.read_text().splitlines() if not l.startswith("#")))


def generate(path: Path, descriptor: bytes, n: int, seed: int = 1) -> None:
    """A trackball-like session: 8-byte ELECOM report 1 (buttons, int16 X/Y, wheel, pan)."""
    rng = np.random.default_rng(seed)
    # motion in bursts: a slow random walk of velocity, rests in between
    moving = (np.sin(np.arange(n) / 3000.0) > -0.3)
    dx = np.where(moving, rng.integers(-12, 13, n), rng.integers(-1, 2, n)).astype(np.int16)
    dy = np.where(moving, rng.integers(-12, 13, n), rng.integers(-1, 2, n)).astype(np.int16)
    buttons = ((np.arange(n) // 5000) % 3 == 1).astype(np.uint8)  # button 1 held a third of the time
    wheel = np.where(rng.random(n) < 0.01, rng.choice([-1, 1], n), 0).astype(np.int8)
    rows = np.zeros((n, 8), dtype=np.uint8)
    rows[:, 0] = 1
    rows[:, 1] = buttons
    rows[:, 2:4] = dx.view(np.uint8).reshape(n, 2)
    rows[:, 4:6] = dy.view(np.uint8).reshape(n, 2)
    rows[:, 6] = wheel.view(np.uint8)
    t = np.cumsum(rng.choice([1000, 1000, 1001, 999], n))
    t -= t[0]  # the first event is at 000000.000000, as the recorders write it
    info = DeviceInfo(name="ELECOM HUGE TrackBall", report_descriptor=descriptor, vendor_id=0x056E, product_id=0x010C)
    with path.open("w") as f:
        RecordingWriter(f, [info])
        blob = rows.tobytes()
        lines = [f"E: {ti // 1_000_000:06d}.{ti % 1_000_000:06d} 8 {blob[i * 8:i * 8 + 8].hex(' ')}\n"
                 for i, ti in enumerate(t.tolist())]
        f.writelines(lines)


def hid_tools_rate(path: Path, sample: int) -> float:
    """hid-tools: its replay-style line parsing plus get_values on every field, per report."""
    import hidtools.hid

    lines = []
    rdesc = None
    with path.open() as f:
        for line in f:
            if line.startswith("R: "):
                rdesc = hidtools.hid.ReportDescriptor.from_string(line[3:])
            elif line.startswith("E: "):
                lines.append(line)
                if len(lines) >= sample:
                    break

    def run():
        for line in lines:
            _, _, length, *hexes = line.split()
            data = [int(h, 16) for h in hexes]
            report = rdesc.get(data[0], len(data))
            for field in report.fields:
                field.get_values(data)

    return len(lines) / best_of(run, 1)


def scalar_rate(rec: Recording, decoder_descriptor: bytes, name: str, settings, columns: dict, t_us: np.ndarray,
                sample: int) -> tuple[float, bool]:
    """The scalar path on the first ``sample`` reports: ``PointerDecoder.decode`` + ``Pipeline.feed``
    per report (what the daemon does), and whether feed_batch gives the same orientations bit for bit."""
    raws = [r for r in rec.packed.reports()][:sample]
    decoder = PointerDecoder(decoder_descriptor)
    pipe = Pipeline(name, decoder.axes, settings)
    want = np.empty((len(raws), 4))

    def run():
        for i, raw in enumerate(raws):
            report = decoder.decode(raw)
            if report is not None:
                pipe.feed(report)
            want[i] = pipe.orientation.q

    seconds = best_of(run, 1)
    got = Pipeline(name, decoder.axes, settings).feed_batch({k: v[:sample] for k, v in columns.items()}, t_us[:sample])
    return len(raws) / seconds, bool(np.array_equal(got, want))


def chunked(fn, n: int) -> None:
    for start in range(0, n, CHUNK):
        fn(start, min(n, start + CHUNK))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reports", type=int, default=1_000_000)
    parser.add_argument("--hid-tools-sample", type=int, default=20_000)
    parser.add_argument("--scalar-sample", type=int, default=50_000, help="reports for the feed-per-report peer")
    args = parser.parse_args()
    n = args.reports
    descriptor = load_hex(ROOT / "tests" / "data" / "hid" / "descriptors" / "elecom-huge-trackball.hex")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big.hid"
        t0 = time.perf_counter()
        generate(path, descriptor, n)
        size_mb = path.stat().st_size / 1e6
        print(f"generated {n} reports ({size_mb:.1f} MB) in {time.perf_counter() - t0:.1f} s: {path.name}")

        plain = best_of(lambda: len(path.read_bytes().splitlines()), 3)
        ht = hid_tools_rate(path, min(args.hid_tools_sample, n))

        devnull = open(os.devnull, "w")
        err = io.StringIO()
        full = best_of(lambda: replay(path, devnull, err, progress=False), 3)
        final = best_of(lambda: replay(path, devnull, err, final=True, progress=False), 2)
        events = best_of(lambda: replay(path, devnull, err, events=True, progress=False), 2)

        rec = Recording.parse(path)
        parse = best_of(lambda: Recording.parse(path), 2)
        packed = rec.packed
        decoder = PointerDecoder(descriptor)
        decode = best_of(lambda: decoder.decode_packed(packed.flat, packed.starts, packed.lengths), 2)
        columns = decoder.decode_packed(packed.flat, packed.starts, packed.lengths)
        config = load_config(None)
        name, settings = device_settings(config, rec.infos[0], path)
        t_us = packed.t_us
        qs: list[np.ndarray] = []

        # The stages as replay runs them: chunks of CHUNK rows (one million rows in one call
        # are slower: the loop's lists outgrow the caches).
        def feed_all():
            pipe = Pipeline(name, decoder.axes, settings)
            qs.clear()
            chunked(lambda a, b: qs.append(pipe.feed_batch({k: v[a:b] for k, v in columns.items()}, t_us[a:b])), n)

        drag_seconds = [0.0]
        real_drag_batch = Arcball.drag_batch

        def timed_drag_batch(self, xy):
            t = time.perf_counter()
            try:
                return real_drag_batch(self, xy)
            finally:
                drag_seconds[0] += time.perf_counter() - t

        pipe = best_of(feed_all, 2)
        Arcball.drag_batch = timed_drag_batch
        try:
            feed_all()
        finally:
            Arcball.drag_batch = real_drag_batch
        q = np.concatenate(qs)
        text = best_of(lambda: chunked(lambda a, b: q_lines(t_us[a:b], 0, q[a:b]), n), 2)
        scalar, same = scalar_rate(rec, descriptor, name, settings, columns, t_us, min(args.scalar_sample, n))

    rate = lambda s: n / s  # noqa: E731
    print(f"\npeers (same run, same file)")
    print(f"  plain read + split lines      {rate(plain):>12,.0f} lines/s")
    print(f"  hid-tools parse + get_values  {ht:>12,.0f} reports/s  (sample of {min(args.hid_tools_sample, n)})")
    print(f"  decode + Pipeline.feed        {scalar:>12,.0f} reports/s  (per report, as the daemon; sample of "
          f"{min(args.scalar_sample, n)}; feed_batch gives the same q bit for bit: {'yes' if same else 'NO'})")
    print(f"\narcball-hid replay, end to end (parse, decode, pipeline, JSON)")
    for label, s in (("q per report", full), ("--final", final), ("--events", events)):
        print(f"  {label:<28}  {rate(s):>12,.0f} reports/s  {s:6.2f} s   x{rate(s) / ht:6.1f} hid-tools   "
              f"{rate(s) / rate(plain):5.2f} of plain read")
    print(f"\nstages (chunks of {CHUNK} rows, as replay runs them)")
    for label, s in (("Recording.parse", parse), ("decode_packed", decode), ("Pipeline.feed_batch", pipe),
                     ("  of which Arcball.drag_batch", drag_seconds[0]), ("q_lines (JSON text)", text)):
        print(f"  {label:<28}  {rate(s):>12,.0f} reports/s  {s:6.2f} s  {s / n * 1e6:6.3f} us/report")
    print(f"  feed_batch vs feed per report  x{rate(pipe) / scalar:.1f}")
    goal = rate(full) > 500_000
    print(f"\ngoal > 500,000 reports/s end to end (q per report): {'met' if goal else 'NOT met'}")


if __name__ == "__main__":
    main()
