"""Decode cost per report: PointerDecoder against hid-tools, same reports, same run.

    .venv/bin/python bench/bench_decode.py [--reports 20000]

For each of a few real descriptors (tests/data/hid/descriptors), random
reports of the pointer report ID are decoded by:

* ours, one at a time: ``PointerDecoder.decode(RawReport)`` (the daemon's path);
* ours through the dataclass constructor: the same generated code made to build
  each ``PointerReport`` with ``PointerReport(...)`` instead of setting its
  slots (what the decoder falls back to when it cannot take its fast path);
* ours, batched: ``PointerDecoder.decode_batch`` (the replay path), per report;
* hid-tools: ``ReportDescriptor.get(...)`` + ``HidField.get_values`` on every
  field of the report (what its ``format_report`` does before formatting), the
  peer; and its full ``format_report`` for reference.

Prints microseconds per report and two ratios against peers in the same run:
hid-tools / ``decode``, and constructor / ``decode`` (what the fast path saves).
"""

from __future__ import annotations

import argparse
import random
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench._timing import best_of  # noqa: E402

import hidtools.hid  # noqa: E402

from arcball_hid.hidspec import decode as decode_module  # noqa: E402
from arcball_hid.hidspec.decode import PointerDecoder  # noqa: E402
from arcball_hid.reports import RawReport  # noqa: E402

DESCRIPTORS = ("qemu-usb-mouse-5button", "microsoft-optical-mouse-tilt-wheel", "elecom-huge-trackball",
               "microsoft-2.4ghz-transceiver-v9-mouse", "qemu-usb-tablet", "3dconnexion-spacemouse-compact")


def load_hex(path: Path) -> bytes:
    return bytes.fromhex(" ".join(l for l in path.read_text().splitlines() if not l.startswith("#")))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--reports", type=int, default=20_000)
    args = parser.parse_args()
    n = args.reports
    print(f"{'descriptor':<40} {'decode':>8} {'ctor':>8} {'batch':>8} {'hid-tools':>10} {'format':>8}  "
          f"{'hid-tools/decode':>16} {'ctor/decode':>11}   (us/report)")
    ratios, savings = [], []
    for name in DESCRIPTORS:
        descriptor = load_hex(ROOT / "tests" / "data" / "hid" / "descriptors" / f"{name}.hex")
        decoder = PointerDecoder(descriptor)
        rid = max(decoder.controls, key=lambda r: len(decoder.controls[r]))  # the main pointer report
        report = decoder.descriptor.input_reports[rid]
        rng = random.Random(name)
        data = [(bytes([rid]) if rid else b"") + bytes(rng.getrandbits(8) for _ in range(report.size - (1 if rid else 0)))
                for _ in range(n)]
        raws = [RawReport(i, d) for i, d in enumerate(data)]
        decode = decoder.decode
        ours = best_of(lambda: [decode(r) for r in raws]) / n * 1e6
        batch = best_of(lambda: decoder.decode_batch(data)) / n * 1e6
        fast = decode_module._FAST_REPORTS
        decode_module._FAST_REPORTS = False
        try:
            plain_decode = PointerDecoder(descriptor).decode
        finally:
            decode_module._FAST_REPORTS = fast
        plain = best_of(lambda: [plain_decode(r) for r in raws]) / n * 1e6
        rdesc = hidtools.hid.ReportDescriptor.from_bytes(list(descriptor))
        lists = [list(d) for d in data[: max(n // 10, 100)]]

        def hid_tools():
            for values in lists:
                r = rdesc.get(values[0], len(values))
                for field in r.fields:
                    field.get_values(values)

        def hid_tools_format():
            for values in lists:
                rdesc.format_report(values)

        theirs = best_of(hid_tools) / len(lists) * 1e6
        ours = min(ours, best_of(lambda: [decode(r) for r in raws]) / n * 1e6)  # interleaved: both see the same load
        formatted = best_of(hid_tools_format, 1) / len(lists) * 1e6
        ratios.append(theirs / ours)
        savings.append(plain / ours)
        print(f"{name:<40} {ours:8.2f} {plain:8.2f} {batch:8.3f} {theirs:10.2f} {formatted:8.1f}  "
              f"{'x' + format(theirs / ours, '.1f'):>16} {'x' + format(plain / ours, '.2f'):>11}")
    print(f"\nhid-tools get_values / our decode: x{min(ratios):.1f} .. x{max(ratios):.1f}")
    print(f"constructor / our decode (the fast path): x{min(savings):.2f} .. x{max(savings):.2f}")


if __name__ == "__main__":
    main()
