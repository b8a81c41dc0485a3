"""The real daemon on the built-in simulator (``sim``: firmware_sim on a real pty, read by the serial source)."""

from __future__ import annotations

import asyncio
import os
import shutil
import subprocess
import sys

import pytest

from helpers.daemon import ROOT, DaemonProcess, poll, short_dir
from arcball_hid.client import AsyncClient


@pytest.fixture
def workdir():
    d = short_dir()
    yield d
    shutil.rmtree(d, ignore_errors=True)


def test_no_device_means_sim_and_show_prints_the_stream(workdir):
    env = dict(os.environ, XDG_RUNTIME_DIR=str(workdir), XDG_STATE_HOME=str(workdir / "state"),
               XDG_CONFIG_HOME=str(workdir / "cfg"), PYTHONPATH=str(ROOT))
    env.pop("ARCBALL_HID_SOCKET", None)
    proc = subprocess.run(
        [sys.executable, "-m", "arcball_hid", "run", "--show", "--show-rate", "50", "--duration", "1.5"],
        capture_output=True, text=True, timeout=60, env=env, cwd=str(ROOT),
    )
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stdout.splitlines() if line.startswith("sim ")]
    assert len(lines) >= 10, proc.stdout + proc.stderr
    assert any("dragging" in line for line in lines)  # the demo gesture drags
    assert "q=[" in lines[-1]
    assert (workdir / "state" / "arcball-hid" / "state.json").exists()
    assert not (workdir / "arcball-hid.sock").exists()  # removed at the end


def test_two_devices_each_with_its_own_arcball_and_name(workdir):
    d = DaemonProcess(workdir, "--device", "left=sim?gesture=circle&rate=250",
                      "--device", "right=sim?gesture=rest&rate=125").start()
    try:
        poll(lambda: all(x["state"] == "connected" for x in d.status()["devices"]), what="both connected")
        with d.client() as c:
            assert c.hello.devices == ("left", "right")
            c.set((0.0, 1.0, 0.0, 0.0), device="right")
            stream = c.subscribe(devices=["left"])
            msgs = [next(stream) for _ in range(30)]
            assert {m.device for m in msgs} == {"left"}
        with d.client() as c:
            assert c.get("right").q == (0.0, 1.0, 0.0, 0.0)  # resting device keeps what it was set to
            assert c.get("left").q != (0.0, 1.0, 0.0, 0.0)
        async def with_async_client() -> list:
            async with AsyncClient(d.socket) as ac:
                stream = ac.subscribe(devices=["left"], rate=100)
                got = [await anext(stream) for _ in range(5)]
                await stream.aclose()
                got.append(await ac.reset("right"))
                return got

        got = asyncio.run(asyncio.wait_for(with_async_client(), 20))
        assert {m.device for m in got[:5]} == {"left"} and got[5].q == (1.0, 0.0, 0.0, 0.0)
        devices = d.status()["devices"]
        assert [x["name"] for x in devices] == ["left", "right"]
        assert devices[0]["counters"]["published"] > devices[1]["counters"]["published"]
    finally:
        assert d.stop() == 0


def test_sigint_stops_cleanly(workdir):
    d = DaemonProcess(workdir, "--device", "sim?gesture=rest&rate=125").start()
    d.signal(__import__("signal").SIGINT)
    assert d.proc.wait(20) == 0
    assert "stopping reason=SIGINT" in d.log_text()
