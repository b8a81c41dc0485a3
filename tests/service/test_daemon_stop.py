"""Stopping the daemon while a device is still connecting: one cancellation ends it.

In-process ``Daemon`` (real Unix socket in a short temporary directory, real
state file) with one ``serial:`` device on a real pty.  A thread writes
input-report frames to the pty master without ever answering with HELLO, so
the device task sits in the serial source's HELLO wait and is woken over and
over: the situation in which Python 3.11's ``wait_for`` dropped the stop's
cancellation (about 1 stop in 6 hung before the daemon worked around it).
The daemon now cancels once; the device task must end *cancelled*, every time.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import pty
import shutil
import threading
import time
import tty
from dataclasses import replace

from helpers.daemon import short_dir
from arcball_hid.config import load_config
from arcball_hid.service.daemon import Daemon, device_specs_to_config
from arcball_hid.framing import Encoder
from firmware_sim import Trackball

STOPS = 12


def _chatter(master: int, stop: threading.Event) -> None:
    """Input reports, never a HELLO, as fast as the pty takes them (with a breath between bursts)."""
    encoder, report = Encoder(), Trackball().pack((1, 0), 0)
    t_us = 0
    while not stop.is_set():
        t_us += 125
        try:
            with contextlib.suppress(BlockingIOError):  # the pty is full: this report is lost, as on a busy link
                os.write(master, encoder.input_report(t_us, report))
            with contextlib.suppress(BlockingIOError):  # no request waiting
                os.read(master, 4096)  # the source's GET_DESCRIPTOR requests: drain them
        except OSError:  # the test closed the pty: done
            return
        time.sleep(0.0002)


def test_stop_while_connecting_cancels_the_device_task_every_time():
    workdir = short_dir()
    master, slave = pty.openpty()
    tty.setraw(slave)
    tty.setraw(master)
    os.set_blocking(master, False)
    stop = threading.Event()
    writer = threading.Thread(target=_chatter, args=(master, stop), daemon=True)
    writer.start()
    base = load_config(None)
    config = device_specs_to_config([f"dev=serial:{os.ttyname(slave)}?hello_timeout=30"], base)
    config = replace(config, daemon=replace(config.daemon, socket=str(workdir / "d.sock"),
                                            state_file=str(workdir / "state.json")))

    async def once() -> tuple[bool, str]:
        daemon = Daemon(config)
        await daemon.start()
        runner = daemon.devices["dev"]
        while runner.source is None or getattr(runner.source, "_wakeup", None) is None:
            await asyncio.sleep(0.001)  # until the source is open and waiting for HELLO
        await asyncio.sleep(0.003 + 0.001 * (len(outcomes) % 5))  # land the stop at varied points
        task = runner._task
        await daemon.stop()
        return task.cancelled(), runner.state

    outcomes: list[tuple[bool, str]] = []

    async def main() -> None:
        for _ in range(STOPS):
            outcomes.append(await once())

    try:
        asyncio.run(main())
    finally:
        stop.set()
        writer.join(5)
        os.close(master)
        os.close(slave)
        shutil.rmtree(workdir, ignore_errors=True)
    assert outcomes == [(True, "starting")] * STOPS
