"""``python -m firmware_sim``: run the simulated firmware on a pty, or write a capture file.

    python -m firmware_sim --pty [--link /tmp/ttyACM0] [--opt gesture=circle --opt drop=0.05 ...]
    python -m firmware_sim --capture out.bin --opt gesture=drag --opt rate=500
    python -m firmware_sim --pty --opt rate=500 --speed 10   # a flood: 10x the rate it declares

``--pty`` prints the path to open on its first line (the link if given), then
runs (looping the gesture unless ``--opt loop=0``) until interrupted.  Options
are those of ``firmware_sim.spec``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from firmware_sim.capture import write_capture
from firmware_sim.pty import PtyRunner
from firmware_sim.spec import OPTION_NAMES, make_firmware


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m firmware_sim", description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group(required=True)
    mode.add_argument("--pty", action="store_true", help="serve on a pseudo-terminal; print its path")
    mode.add_argument("--capture", metavar="FILE", help="write the byte stream of a finite run to FILE")
    parser.add_argument("--link", metavar="PATH", help="keep a symlink to the pty at PATH (e.g. /tmp/ttyACM0)")
    parser.add_argument("--opt", action="append", default=[], metavar="KEY=VALUE",
                        help=f"firmware option ({', '.join(OPTION_NAMES)}, g_<gesture param>)")
    parser.add_argument("--no-wait", action="store_true", help="start streaming without waiting for the host")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="play device time this many times faster (10: a flood at 10x the rate)")
    args = parser.parse_args(argv)
    try:
        options = dict(item.split("=", 1) for item in args.opt)
        firmware = make_firmware(options, record=False, loop_default=bool(args.pty))
    except ValueError as exc:
        print(f"firmware_sim: {exc}", file=sys.stderr)
        return 2
    if args.capture:
        if firmware.loop:
            print("firmware_sim: --capture needs a finite run (loop=0)", file=sys.stderr)
            return 2
        size = write_capture(args.capture, firmware)
        print(f"{args.capture}: {size} bytes, {firmware.injected['reports']} reports")
        return 0
    if not args.speed > 0:
        print("firmware_sim: --speed must be > 0", file=sys.stderr)
        return 2
    runner = PtyRunner(firmware, link=args.link, wait_for_host=not args.no_wait, speed=args.speed)
    print(runner.start(), flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        while not stop.wait(0.2):
            if runner.error is not None:
                print(f"firmware_sim: {runner.error}", file=sys.stderr)
                return 1
            if runner.done.is_set() and not firmware.loop:
                break
    except KeyboardInterrupt:
        print("firmware_sim: interrupted", file=sys.stderr)
    finally:
        runner.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
