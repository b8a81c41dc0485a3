"""``python -m firmware_sim --pty``: a separate process serving a pty, opened by the serial source."""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
from pathlib import Path

from helpers.serial_pty import collect

from arcball_hid.sources.serial import SerialSource
from firmware_sim import Encoders

ROOT = Path(__file__).resolve().parents[2]


def test_pty_mode_prints_the_link_and_serves_the_device(tmp_path):
    link = tmp_path / "ttyACM0"
    proc = subprocess.Popen(
        [sys.executable, "-m", "firmware_sim", "--pty", "--link", str(link),
         "--opt", "device=encoders", "--opt", "encoders=3", "--opt", "gesture=circle", "--opt", "rate=500"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first_line = proc.stdout.readline().strip()
        assert first_line == str(link)
        assert os.path.islink(link) and os.readlink(link).startswith("/dev/pts/")
        source = SerialSource(f"serial:{link}")
        run = asyncio.run(collect(source, lambda run: len(run.reports) >= 100, timeout=10))
        assert run.connected[0].info.report_descriptor == Encoders(3).descriptor
        assert len(run.reports) >= 100 and run.counters["corrupt"] == 0
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    assert proc.returncode == 0, proc.stderr.read()
    assert not os.path.lexists(link), "the link must go when the simulator stops"


def test_bad_option_exits_2_with_a_message():
    result = subprocess.run([sys.executable, "-m", "firmware_sim", "--pty", "--opt", "gesture=wiggle"],
                            cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert result.returncode == 2 and "unknown gesture" in result.stderr
