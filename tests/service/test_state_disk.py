"""The state file on a full disk and a read-only one: a real tmpfs of a few KiB (the tests run as root).

The daemon keeps serving, says so once in its log and in ``status``
(``state.error``), retries every interval, and saves again as soon as it can.
"""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import shutil
import subprocess
import uuid
from pathlib import Path

import pytest

from helpers.daemon import DaemonProcess, poll, short_dir
from arcball_hid.service.state import StateFile

pytestmark = pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root")


@contextlib.contextmanager
def small_tmpfs(kib: int = 16):
    """A private tmpfs of ``kib`` KiB under /tmp, always unmounted and removed afterwards."""
    mnt = Path("/tmp") / f"abh-tmpfs-{uuid.uuid4().hex[:10]}"
    mnt.mkdir()
    try:
        subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={kib}k,mode=0700", "tmpfs", str(mnt)], check=True)
        try:
            yield mnt
        finally:
            subprocess.run(["umount", "-l", str(mnt)], check=False)
    finally:
        with contextlib.suppress(OSError):  # a lazy unmount may leave the dir busy a moment
            mnt.rmdir()


def fill(directory: Path) -> Path:
    """Write a filler file until the file system is full; returns it (delete it to free the space)."""
    filler = directory / "filler"
    with open(filler, "wb", buffering=0) as fh:  # unbuffered: nothing left to fail at close
        try:
            while True:
                fh.write(b"\xff" * 512)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC, exc
    return filler


def remount(mnt: Path, mode: str) -> None:
    subprocess.run(["mount", "-o", f"remount,{mode}", str(mnt)], check=True)


def test_state_file_on_a_full_disk_logs_once_and_recovers(caplog):
    with small_tmpfs() as mnt:
        state = StateFile(mnt / "state.json", interval_ms=10)
        filler = fill(mnt)
        with caplog.at_level(logging.INFO, logger="arcball_hid.service.state"):
            for i in range(5):
                state.update("d", (1.0, 0.0, 0.0, float(i)))
                assert state.write(state.snapshot()) is False
            assert state.error is not None and "No space" in state.error
            assert state.status()["error"] == state.error
            warnings = [r for r in caplog.records if r.levelno >= logging.WARNING]
            assert len(warnings) == 1, [r.getMessage() for r in warnings]
            filler.unlink()
            assert state.write(state.snapshot()) is True
        assert state.error is None and state.status()["error"] is None
        assert state.counters["write_errors"] == 5 and state.counters["writes"] == 1
        assert any("writing again" in r.getMessage() for r in caplog.records)
        assert sorted(p.name for p in mnt.iterdir()) == ["state.json"]  # no temp file left by the failures


def test_the_daemon_keeps_serving_with_a_full_then_read_only_state_disk():
    workdir = short_dir()
    with small_tmpfs() as mnt:
        d = DaemonProcess(workdir, "--device", f"dev=serial:{workdir / 'absent'}", state=mnt / "state.json")
        d.start()
        try:
            with d.client() as c:
                c.set((0.0, 1.0, 0.0, 0.0))
            poll(lambda: d.status()["state"]["writes"] >= 1, what="the first save")
            for problem in ("full", "read-only"):
                filler = fill(mnt) if problem == "full" else None
                if problem == "read-only":
                    remount(mnt, "ro")
                before = d.status()["state"]["write_errors"]
                with d.client() as c:
                    for i in range(5):  # several intervals' worth of changes, each failing to save
                        c.set((1.0, 0.0, 0.0, 0.1 * (i + 1)))
                        poll(lambda b=before + i: d.status()["state"]["write_errors"] > b, what="a failed save")
                    status = c.status()
                    assert status["state"]["error"], status["state"]
                    assert c.get().q[3] > 0  # still serving
                text = d.log_text()
                assert text.count("state file") and text.count("cannot write") == 1 + (problem == "read-only"), text
                if filler is not None:
                    filler.unlink()
                else:
                    remount(mnt, "rw")
                with d.client() as c:
                    c.set((0.0, 0.0, 0.0, 1.0))
                poll(lambda: d.status()["state"]["error"] is None, what="saving to resume")
                # The first good write may carry the snapshot taken before the last set; the next one has it.
                poll(lambda: json.loads((mnt / "state.json").read_text())["devices"]["dev"]["q"] == [0.0, 0.0, 0.0, 1.0],
                     what="the newest orientation saved")
            assert d.log_text().count("writing again") == 2
        finally:
            d.stop()
            with contextlib.suppress(subprocess.CalledProcessError):
                remount(mnt, "rw")
    shutil.rmtree(workdir, ignore_errors=True)
