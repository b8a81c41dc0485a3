"""Capture files: the exact byte stream a firmware writes to its port.

A capture is raw bytes, nothing else, so any tool (``xxd``, ``cat > /dev/pts/N``)
can inspect or replay it.  What produced it is recorded by whoever stores it
(``tests/golden_serial.py`` keeps the recipe next to each capture).
"""

from __future__ import annotations

from pathlib import Path

from firmware_sim.firmware import Firmware


def write_capture(path: str | Path, firmware: Firmware) -> int:
    """Run a finite firmware to completion into ``path``; returns the byte count."""
    data = firmware.stream()
    Path(path).write_bytes(data)
    return len(data)


def read_capture(path: str | Path) -> bytes:
    return Path(path).read_bytes()
