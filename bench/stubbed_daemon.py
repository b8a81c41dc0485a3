"""The daemon with some of its hot-path stages cut out: an experiment of bench_cost, not a mode.

    python bench/stubbed_daemon.py LEVEL run --device NAME=serial:PTY ...

``LEVEL`` says what is cut; the rest is ``arcball-hid``'s command line:

* ``pipeline``: the runner publishes one fixed orientation per report instead of
  decoding the HID report and feeding the pipeline (no ``PointerDecoder``, no
  ``Pipeline``, no tick timer);
* ``framing``: that, and the serial source hands on one report per frame
  delimiter in each read instead of decoding the frames (no COBS, no CRC, no
  sequence tracking).

What is left is the daemon's structure: the event loop's turn per read, the
source's read, the runner's publish, the server's offer and write, the state
file and the outputs.  ``bench_cost --without-stages`` runs these beside the
real daemon, so the difference is what the cut stages cost in place (in the
real process, caches as cold as they are there), not in a warm loop.
The orientations it publishes are wrong on purpose; nothing but the bench runs it.
"""

from __future__ import annotations

import os
import sys

from arcball_hid.reports import make_orientation, make_raw_report
from arcball_hid.service import runner
from arcball_hid.sources import serial

LEVELS = ("pipeline", "framing")
FIXED_Q = (1.0, 0.0, 0.0, 0.0)


def _publish_fixed(self: runner.DeviceRunner, raws: list) -> None:
    """DeviceRunner._on_reports without the decoder and the pipeline: a fixed orientation per report."""
    self.counters["reports"] += len(raws)
    self._last_t_us = raws[-1].t_us
    self._flush([make_orientation(t_us=raw.t_us, device=self.name, q=FIXED_Q, dragging=True,
                                  arc=None, axis=None, axes=None, hover=None) for raw in raws])


_on_readable = serial.SerialSource._on_readable


def _read_unframed(self: serial.SerialSource) -> None:
    """SerialSource._on_readable without the frame decoder, once the device is connected:
    one report per frame delimiter read (the real path connects it: HELLO, descriptor)."""
    if self._hello is None or self._sink is None:
        _on_readable(self)
        return
    try:
        data = os.read(self._fd, 65536)
    except BlockingIOError:
        return
    n = data.count(0)
    if n:
        self._sink([make_raw_report(t_us=0, data=data, lost_before=0, late=False) for _ in range(n)])


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in LEVELS:
        print(f"usage: stubbed_daemon.py {{{'|'.join(LEVELS)}}} run ...", file=sys.stderr)
        return 2
    runner.DeviceRunner._on_reports = _publish_fixed  # type: ignore[method-assign]
    if argv[0] == "framing":
        serial.SerialSource._on_readable = _read_unframed  # type: ignore[method-assign]
    from arcball_hid.cli import main as cli_main
    return cli_main(argv[1:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
