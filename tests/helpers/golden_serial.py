"""Golden serial replays, in the manner of gpsd's gpsfake regression suite.

Each recipe below is a simulator run.  Its byte stream is committed as
``tests/data/serial/NAME.bin`` (a capture: exactly the bytes on the wire) and
the reader's decoded output as ``NAME.expected``.  The test
(``tests/serial/test_serial_golden.py``) replays each capture through the real
serial: source over a real pty, decodes every report with the HID decoder,
and compares the text with the committed file line by line.

Regenerate after an *intended* change (then review ``git diff tests/data/serial``)::

    .venv/bin/python -m tests.helpers.golden_serial --regen

``--check`` compares without writing (exit 1 on a difference), as the test does.
"""

from __future__ import annotations

import argparse
import asyncio
import difflib
import sys
import tempfile
from pathlib import Path

try:  # under pytest the tests/ directory is on sys.path; as "python -m tests.helpers.golden_serial" it is not
    from helpers.serial_pty import FAST_RECONNECT_S, collect
except ImportError:
    from tests.helpers.serial_pty import FAST_RECONNECT_S, collect

from arcball_hid.framing import COUNTER_NAMES
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.reports import RawReport
from arcball_hid.sources.base import Connected, Disconnected
from arcball_hid.sources.serial import SerialSource
from firmware_sim.capture import CaptureReplay, read_capture
from firmware_sim.firmware import Firmware
from firmware_sim.pty import PtyRunner
from firmware_sim.spec import make_firmware

DATA = Path(__file__).resolve().parents[1] / "data" / "serial"

RECIPES: dict[str, dict[str, str]] = {
    "trackball_circle_clean": {"device": "trackball", "gesture": "circle", "rate": "250", "g_hz": "2",
                               "g_radius": "300"},
    "trackball_wheel_reportid_wrap": {"device": "trackball", "wheel": "1", "report_id": "2",
                                      "gesture": "drag", "rate": "500", "g_duration_s": "0.2",
                                      "first_seq": "4294967200", "start_t_us": "4294900000"},
    "encoders3_abs_drop10": {"device": "encoders", "encoders": "3", "absolute": "1", "gesture": "lissajous",
                             "rate": "250", "g_hz": "1", "g_radius": "20000", "drop": "0.1", "fault_seed": "1"},
    "tablet_loop_damaged": {"device": "tablet", "gesture": "loop", "rate": "125", "g_side": "8000",
                            "corrupt": "0.05", "truncate": "0.05", "garbage": "0.05", "insert": "0.05",
                            "fault_seed": "2"},
    "trackball_everything": {"device": "trackball", "gesture": "random_walk", "rate": "1000",
                             "g_duration_s": "0.3", "seed": "5", "drop": "0.04", "duplicate": "0.04",
                             "reorder": "0.04", "corrupt": "0.04", "insert": "0.04", "truncate": "0.04",
                             "garbage": "0.04", "jitter": "0.05", "timestamp_jitter": "0.05",
                             "fault_seed": "3"},
}


def recipe_firmware(name: str) -> Firmware:
    return make_firmware(RECIPES[name])


def _fmt_report(decoder: PointerDecoder, raw: RawReport) -> str:
    line = f"report t_us={raw.t_us} data={raw.data.hex()}"
    report = decoder.decode(raw)
    if report is None:
        return line + " decoded=none"
    fields = [f"buttons={','.join(map(str, report.buttons)) or '-'}"]
    for key in ("dx", "dy", "wheel", "hwheel", "x", "y"):
        value = getattr(report, key)
        if value is not None:
            fields.append(f"{key}={value}")
    if report.dials:
        fields.append(f"dials={','.join(map(str, report.dials))}")
    return line + " " + " ".join(fields)


def replay(capture: bytes, tmp_dir: str | Path) -> list[str]:
    """Replay ``capture`` over a real pty through SerialSource; the decoded output, one line per event."""
    replayer = CaptureReplay(capture)
    runner = PtyRunner(replayer, link=str(Path(tmp_dir) / "ttyACM0"), realtime=False)
    runner.start()
    try:
        source = SerialSource(f"serial:{runner.path}")
        source.RECONNECT_DELAY_S = FAST_RECONNECT_S
        # Done when every byte is written and drained; the 50 ms grace in collect() takes the rest.
        run = asyncio.run(collect(source, lambda run: runner.done.is_set(), timeout=15, runner=runner))
    finally:
        runner.stop()
    lines: list[str] = []
    decoder = None
    for event in run.events:
        if isinstance(event, Connected):
            info = event.info
            decoder = PointerDecoder(info.report_descriptor)
            lines.append(f"connected name={info.name!r} vendor_id=0x{info.vendor_id:04x} "
                         f"product_id=0x{info.product_id:04x} descriptor={info.report_descriptor.hex()}")
        elif isinstance(event, RawReport):
            assert decoder is not None, "a report before Connected"
            lines.append(_fmt_report(decoder, event))
        elif isinstance(event, Disconnected) and event.reason != "closed":
            lines.append(f"disconnected {event.reason}")
    counters = " ".join(f"{k}={run.counters[k]}" for k in COUNTER_NAMES)
    lines.append(f"counters {counters}")
    return lines


def expected_text(name: str, lines: list[str]) -> str:
    recipe = " ".join(f"{k}={v}" for k, v in RECIPES[name].items())
    header = [f"# golden serial replay {name}: regenerate with .venv/bin/python -m tests.helpers.golden_serial --regen",
              f"# recipe: {recipe}"]
    return "\n".join(header + lines) + "\n"


def regenerate(names: list[str]) -> None:
    DATA.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            capture = recipe_firmware(name).stream()
            (DATA / f"{name}.bin").write_bytes(capture)
            text = expected_text(name, replay(capture, tmp))
            (DATA / f"{name}.expected").write_text(text)
            print(f"{name}: {len(capture)} bytes, {text.count(chr(10)) - 3} events")


def check(names: list[str]) -> bool:
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            got = expected_text(name, replay(read_capture(DATA / f"{name}.bin"), tmp))
            want = (DATA / f"{name}.expected").read_text()
            if got != want:
                ok = False
                sys.stdout.writelines(difflib.unified_diff(want.splitlines(True), got.splitlines(True),
                                                           f"{name}.expected", "replay"))
    return ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.helpers.golden_serial", description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--regen", action="store_true", help="rewrite captures and expected outputs")
    mode.add_argument("--check", action="store_true", help="replay and compare, write nothing")
    parser.add_argument("names", nargs="*", help=f"recipes (default all: {', '.join(RECIPES)})")
    args = parser.parse_args(argv)
    names = args.names or list(RECIPES)
    unknown = [n for n in names if n not in RECIPES]
    if unknown:
        parser.error(f"unknown recipe {unknown[0]!r}")
    if args.regen:
        regenerate(names)
        return 0
    return 0 if check(names) else 1


if __name__ == "__main__":
    sys.exit(main())
