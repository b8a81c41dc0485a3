"""Serial frame decoding speed: arcball_hid.framing.Decoder against a C-backed peer, same run.

The stream is what a trackball at 8 kHz sends: 5-byte HID reports in
INPUT_REPORT frames (21 bytes on the wire each), optionally with 5% of the
frames damaged by firmware_sim.  Measured (best of --repeat, time.perf_counter):

    decoder      our full Decoder: split, COBS, CRC, parse, sequence and time tracking, events
    peer         the floor in C: bytes.split on 0x00 + cobs.cobs.decode (C extension) + zlib.crc32,
                 no parsing or tracking (what any Python reader must at least do)
    cobs_python  our pure-Python cobs_decode alone over the same frames
    cobs_c       the cobs package's C decode alone

Prints frames/s, ratios to the peer, and the headroom over an 8 kHz device.

    .venv/bin/python bench/bench_framing.py [--frames 200000] [--repeat 5] [--damage 0.05]
"""

from __future__ import annotations

import argparse
import sys
import time
import zlib
from pathlib import Path

# The venv's editable install predates firmware_sim/__init__.py (it maps it as a namespace
# package); running from a checkout, put the checkout first so the real package is found.
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from cobs import cobs  # noqa: E402

from arcball_hid.errors import FrameError  # noqa: E402
from arcball_hid.framing import Decoder, cobs_decode  # noqa: E402
from firmware_sim import Faults, Firmware, Trackball, gestures  # noqa: E402


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--damage", type=float, default=0.0, help="rate of each of corrupt/truncate/garbage")
    args = parser.parse_args()
    seconds = args.frames / 8000
    faults = Faults(seed=1, corrupt=args.damage, truncate=args.damage, garbage=args.damage)
    fw = Firmware(Trackball(), gestures.make("random_walk", 8000, seed=1, duration_s=seconds), faults)
    wire = fw.stream()
    chunks = [wire[i:i + 4096] for i in range(0, len(wire), 4096)]  # as os.read hands them over
    frames = [c for c in wire.split(b"\x00") if c]

    def ours() -> None:
        decoder = Decoder()
        for chunk in chunks:
            decoder.receive_data(chunk)
            decoder.events_received()

    def peer() -> None:
        for chunk in wire.split(b"\x00"):
            if chunk:
                try:
                    payload = cobs.decode(chunk)
                except cobs.DecodeError:
                    continue
                zlib.crc32(payload[:-4]) == int.from_bytes(payload[-4:], "little")

    def cobs_py() -> int:
        bad = 0
        for chunk in frames:
            try:
                cobs_decode(chunk)
            except FrameError:
                bad += 1
        return bad

    def cobs_c() -> int:
        bad = 0
        for chunk in frames:
            try:
                cobs.decode(chunk)
            except cobs.DecodeError:
                bad += 1
        return bad

    n = len(frames)
    results = {name: best(fn, args.repeat) for name, fn in
               (("decoder", ours), ("peer", peer), ("cobs_python", cobs_py), ("cobs_c", cobs_c))}
    print(f"{n} frames, {len(wire)} bytes, damage {args.damage:g} per fault, best of {args.repeat}")
    for name, t in results.items():
        print(f"  {name:12s} {n / t:12,.0f} frames/s   {t / results['peer']:5.2f}x peer time")
    print(f"  decoder headroom over an 8 kHz device: {n / results['decoder'] / 8000:.0f}x"
          f" (one core: {8000 * results['decoder'] / n * 100:.1f}% busy at 8 kHz)")
    print(f"  pure-Python COBS vs C COBS: {results['cobs_python'] / results['cobs_c']:.1f}x slower")


if __name__ == "__main__":
    main()
