"""``arcball-hid record``: its failure modes are messages, not tracebacks or floods."""

from __future__ import annotations

import asyncio
import io

from arcball_hid.cli import main
from arcball_hid.commands.record import record
from arcball_hid.sources.base import Source


def test_an_unwritable_output_file_is_a_message_and_exit_1(tmp_path, capsys):
    rc = main(["record", "sim", "-o", str(tmp_path / "no-such-dir" / "x.hid"), "--count", "1"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "cannot write" in err and "No such file or directory" in err and "Traceback" not in err


def test_a_device_that_is_not_there_is_reported_once_while_waiting(tmp_path, monkeypatch):
    """A serial port path that does not exist: the source retries every few ms, and
    ``record`` says why it waits once, not once per retry; nothing is written."""
    monkeypatch.setattr(Source, "RECONNECT_DELAY_S", 0.01)
    out, err = io.StringIO(), io.StringIO()
    written = asyncio.run(record(f"serial:{tmp_path / 'ttyACM9'}", out, err, duration=0.5))
    assert written == 0 and out.getvalue() == ""
    lines = [line for line in err.getvalue().splitlines() if "waiting for the device" in line]
    assert len(lines) == 1, err.getvalue()
