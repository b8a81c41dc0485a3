"""The in-process daemon under faults: lost/late frames, a rejected pipeline, shutdown, SIGHUP.

In-process ``Daemon`` (real Unix socket and real state file in a short
temporary directory).  Devices are real: a ``serial:`` device on a real pty
whose master this test writes firmware_sim's framed bytes to, one frame at a
time, or the built-in ``sim`` (firmware_sim over a pty, read by the serial
source).  Nothing is faked; where a test needs a write to be *in flight* at a
chosen moment it gates the real ``StateFile.write`` (said in that test).
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import os
import pty
import shutil
import threading
import time
import tty
from dataclasses import replace
from pathlib import Path

import pytest

from helpers.daemon import short_dir
from arcball_hid.config import Config, config_from_dict, load_config
from arcball_hid.service.daemon import Daemon, Options, device_specs_to_config, resolve_config
from firmware_sim import Firmware, Trackball, gestures
from firmware_sim.faults import Faults

DEADLINE_S = 10.0  # every wait below polls and gives up after this long (a failure, never a hang)


@pytest.fixture
def workdir():
    d = short_dir()
    yield d
    shutil.rmtree(d, ignore_errors=True)


def with_paths(config: Config, workdir) -> Config:
    return replace(config, daemon=replace(config.daemon, socket=str(workdir / "d.sock"),
                                          state_file=str(workdir / "state.json"), state_interval_ms=10))


async def until(pred, what: str) -> None:
    """Yield to the loop until ``pred()`` holds (AssertionError after DEADLINE_S)."""
    deadline = time.monotonic() + DEADLINE_S
    while not pred():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.001)


def frames_of(firmware: Firmware) -> tuple[bytes, list[bytes]]:
    """A finite firmware's wire bytes -> (boot: sync byte + HELLO, [each later frame with its delimiter])."""
    pieces = [p + b"\x00" for p in firmware.stream().split(b"\x00")[:-1]]
    assert pieces[0] == b"\x00", "the firmware boots with a sync byte"
    return pieces[0] + pieces[1], pieces[2:]


# ---------------------------------------------------------------------------
# The pipeline's loss count follows the transport's, late frames included
# ---------------------------------------------------------------------------


async def _feed_frame_by_frame(workdir, firmware: Firmware, **device_keys) -> tuple[dict, dict]:
    """Run the daemon on a ``serial:`` pty and write ``firmware``'s frames one read at a time.

    Each frame is written only once the daemon has taken the previous one, so
    the two frames of a reordered pair always arrive in two separate reads:
    the daemon sees the transport's ``lost`` go up by one and then back down.
    ``device_keys`` go into the device's config table (``fill_lost=True``...).
    Returns (pipeline counters with the tracker's ``totals``, transport counters) at the end.
    """
    master, slave = pty.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    os.set_blocking(master, False)
    table = {"name": "dev", "url": f"serial:{os.ttyname(slave)}", **device_keys}
    config = with_paths(config_from_dict({"device": [table]}, path="<test>"), workdir)
    daemon = Daemon(config)
    await daemon.start()
    try:
        runner = daemon.devices["dev"]
        boot, frames = frames_of(firmware)

        def requested() -> bool:  # the source's GET_DESCRIPTOR: the port is open, so nothing is flushed
            try:
                return bool(os.read(master, 4096))
            except BlockingIOError:
                return False

        await until(requested, "the source's GET_DESCRIPTOR")
        os.write(master, boot)
        await until(lambda: runner.state == "connected", "connected")
        for frame in frames:
            before = runner.source.counters["frames_ok"]
            os.write(master, frame)
            await until(lambda: runner.source.counters["frames_ok"] > before, "the frame to be read")
        tracker = runner.pipeline.tracker
        return dict(runner.pipeline.counters, totals=(tracker.x.total, tracker.y.total)), dict(runner.source.counters)
    finally:
        await daemon.stop()
        os.close(master)
        os.close(slave)


def _firmware(**faults) -> Firmware:
    gesture = gestures.make("drag", 250, seed=1, duration_s=1.2)
    return Firmware(Trackball(), gesture, Faults(seed=5, **faults), loop=False, record=True)


def test_reordered_frames_give_their_losses_back(workdir):
    """Reorder only: every 'lost' frame arrives late, so at the end nothing is lost, anywhere."""
    firmware = _firmware(reorder=0.1)
    pipeline, transport = asyncio.run(_feed_frame_by_frame(workdir, firmware))
    assert firmware.injected["reordered"] >= 5  # the faults did strike
    assert transport["reordered"] == firmware.injected["reordered"]
    assert transport["lost"] == 0
    assert pipeline["lost"] == 0


def test_reordered_frames_with_fill_lost_count_their_motion_once(workdir):
    """fill_lost on a reordering link: the frame after each swapped pair's gap gets an
    estimate, the late frame then replaces it with its real motion, so the counts end
    exactly where the device's are and nothing stays estimated (before the late flag
    reached the pipeline, each late frame's motion counted twice)."""
    firmware = _firmware(reorder=0.1)
    pipeline, transport = asyncio.run(_feed_frame_by_frame(workdir, firmware, fill_lost=True))
    assert firmware.injected["reordered"] >= 5 and transport["reordered"] == firmware.injected["reordered"]
    assert pipeline["totals"] == tuple(firmware.truth.reported[-1][:2])
    assert pipeline["filled"] == 0 and pipeline["lost"] == 0


def test_drops_and_reorders_with_fill_lost_keep_one_estimate_per_real_loss(workdir):
    firmware = _firmware(reorder=0.1, drop=0.05)
    pipeline, transport = asyncio.run(_feed_frame_by_frame(workdir, firmware, fill_lost=True))
    assert firmware.injected["reordered"] >= 5 and firmware.injected["dropped"] >= 3
    assert pipeline["filled"] == pipeline["lost"] == transport["lost"] == firmware.injected["dropped"]


def test_drops_and_reorders_give_the_transport_loss_count(workdir):
    firmware = _firmware(reorder=0.1, drop=0.05)
    pipeline, transport = asyncio.run(_feed_frame_by_frame(workdir, firmware))
    assert firmware.injected["reordered"] >= 5 and firmware.injected["dropped"] >= 3
    assert transport["lost"] == firmware.expected["lost"] == firmware.injected["dropped"]
    assert pipeline["lost"] == transport["lost"]


# ---------------------------------------------------------------------------
# At shutdown the state loop's write in flight lands before the final flush
# ---------------------------------------------------------------------------


def test_stop_lets_the_state_write_in_flight_finish_before_the_final_flush(workdir):
    """The real ``StateFile.write`` behind a gate: the state loop's worker-thread write of an
    older snapshot is held until ``stop()`` has begun.  The file must end with the newest
    orientation: the old write may land, but before the final flush, never after it."""
    config = with_paths(device_specs_to_config([f"dev=serial:{workdir / 'absent'}"], load_config(None)), workdir)
    older, newer = (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0)
    gate, entered, finished = threading.Event(), threading.Event(), threading.Event()
    held: list[bytes] = []

    async def main() -> None:
        daemon = Daemon(config)
        real_write = daemon.state.write

        def gated(data: bytes) -> bool:
            if entered.is_set():
                return real_write(data)
            held.append(data)
            entered.set()
            gate.wait(DEADLINE_S)
            try:
                return real_write(data)
            finally:
                finished.set()

        daemon.state.write = gated
        await daemon.start()
        daemon.set_orientation("dev", older)
        await until(entered.is_set, "the state loop's write")
        daemon.set_orientation("dev", newer)
        stopping = asyncio.get_running_loop().create_task(daemon.stop())
        # Long enough for a stop that does not wait for the write to finish without it
        # (then the held write lands last); a correct stop is still waiting here.
        await asyncio.wait([stopping], timeout=0.3)
        gate.set()
        await stopping
        await until(finished.is_set, "the held write")

    asyncio.run(main())
    assert json.loads(held[0])["devices"]["dev"]["q"] == list(older)  # the write in flight was the older one
    assert json.loads((workdir / "state.json").read_text())["devices"]["dev"]["q"] == list(newer)
    assert sorted(p.name for p in workdir.iterdir() if p.name.startswith(".")) == []  # no temp file left


# ---------------------------------------------------------------------------
# A SIGHUP during a reload is not dropped
# ---------------------------------------------------------------------------


def test_two_hups_during_a_reload_give_one_more_reload_with_the_newest_config(workdir, caplog):
    """The config changes twice while a reload runs: the daemon must end on the newest one.

    The two HUPs (``request_reload``, what the SIGHUP handler calls) are sent from
    inside the first reload, at the moment it awaits the stop of the device it
    replaces: the stop of that runner is wrapped to send them, then stops for real.
    """
    path = workdir / "config.toml"

    def write_config(name: str) -> None:
        path.write_text(f'[[device]]\nname = "{name}"\nurl = "serial:{workdir / name}"\n')

    write_config("one")
    options = Options(config_path=str(path), socket=str(workdir / "d.sock"), state_file=str(workdir / "state.json"))

    async def main() -> list[str]:
        daemon = Daemon(resolve_config(options), options)
        await daemon.start()
        try:
            runner = daemon.devices["one"]
            real_stop = runner.stop

            async def stop_with_hups() -> None:
                write_config("three")
                daemon.request_reload()
                daemon.request_reload()
                await real_stop()

            runner.stop = stop_with_hups
            write_config("two")
            with caplog.at_level("INFO", logger="arcball_hid.service.daemon"):
                daemon.request_reload()
                await until(lambda: list(daemon.devices) == ["three"], "the newest config")
                await until(lambda: daemon._reload_task.done(), "the reloads to end")
            return list(daemon.devices)
        finally:
            await daemon.stop()

    assert asyncio.run(main()) == ["three"]
    reloads = [r.getMessage() for r in caplog.records if r.getMessage().startswith("reloaded")]
    assert reloads == ["reloaded devices=two", "reloaded devices=three"]  # the two HUPs: one more reload


# ---------------------------------------------------------------------------
# A device the pipeline cannot use ends "unusable", not in a restart loop
# ---------------------------------------------------------------------------


def test_a_device_the_pipeline_rejects_is_unusable_not_restarted(workdir, caplog):
    """The built-in sim (firmware_sim over a real pty) with settings whose counts per
    radius overflow to infinity.  A config file cannot say that any more (cpi and
    radius_mm have upper bounds), but a Config built in code can: ``Pipeline`` refuses
    it with a ValueError, and the device must end in the logged "unusable" state, never
    restart."""
    table = {"name": "ball", "url": "sim?gesture=rest&rate=125", "profile": "trackball"}
    config = config_from_dict({"device": [table]}, path="test")
    device = config.devices[0]
    huge = dataclasses.replace(device.pointer, radius_mm=1e308)  # past the file's bounds, on purpose
    config = dataclasses.replace(config, devices=(dataclasses.replace(device, pointer=huge),))
    config = with_paths(config, workdir)

    async def main() -> dict:
        daemon = Daemon(config)
        await daemon.start()
        try:
            runner = daemon.devices["ball"]
            await until(lambda: runner.state == "unusable" or runner.counters["errors"], "the device to settle")
            return daemon.status()["devices"][0]
        finally:
            await daemon.stop()

    with caplog.at_level("INFO", logger="arcball_hid.service.daemon"):
        status = asyncio.run(main())
    assert status["counters"]["errors"] == 0
    assert status["state"] == "unusable" and "counts_per_radius" in status["reason"]
    assert "pipeline" not in status
    messages = [r.getMessage() for r in caplog.records]
    assert any("unusable" in m and "counts_per_radius" in m for m in messages)
    assert not any("restarting" in m for m in messages)


# ---------------------------------------------------------------------------
# No handler that drops an error without saying why
# ---------------------------------------------------------------------------
