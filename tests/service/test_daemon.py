"""The real daemon (`python -m arcball_hid run` subprocess), real Unix socket, real ptys.

Devices are firmware_sim firmwares on real pseudo-terminals read through the
real serial source (``serial:LINK``, the link being firmware_sim's symlink
that can vanish and come back like a USB device) or the built-in ``sim``.
Nothing is faked: no HID hardware is involved in these tests.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys

import pytest

from helpers.daemon import ROOT, DaemonProcess, poll, short_dir
from arcball_hid.client import RequestFailed
from firmware_sim import Firmware, Trackball, gestures
from firmware_sim.pty import PtyRunner


@pytest.fixture
def workdir():
    d = short_dir()
    yield d
    shutil.rmtree(d, ignore_errors=True)


def firmware(rate: int = 250, seed: int = 1) -> Firmware:
    # A circle with button 1 held, forever: every report moves the ball.
    return Firmware(Trackball(), gestures.make("circle", rate, seed=seed, hz=0.5), loop=True, record=False)


@pytest.fixture
def pty_device(workdir):
    runners = []

    def plug(rate: int = 250) -> PtyRunner:
        runner = PtyRunner(firmware(rate), link=str(workdir / "ttyACM0"), realtime=True)
        runner.start()
        runners.append(runner)
        return runner

    yield plug
    for r in runners:
        r.stop()


def unit(q) -> bool:
    return math.isclose(sum(c * c for c in q), 1.0, rel_tol=1e-9) and all(math.isfinite(c) for c in q)


def test_serial_device_stream_commands_status_and_clean_stop(workdir, pty_device):
    pty_device()
    d = DaemonProcess(workdir, "--device", f"ball=serial:{workdir / 'ttyACM0'}").start()
    try:
        poll(lambda: d.device("ball")["state"] == "connected", what="ball connected")
        with d.client() as c:
            assert c.hello.protocol == 1 and c.hello.devices == ("ball",)
            stream = c.subscribe()
            first = next(stream)
            assert first.device == "ball"
            msgs = [next(stream) for _ in range(20)]
            seqs = [m.seq for m in msgs]
            assert seqs == sorted(seqs) and len(set(seqs)) == 20
            assert all(unit(m.q) for m in msgs)
            assert msgs[-1].t > msgs[0].t  # device time runs
            assert any(m.dragging for m in msgs)  # button 1 held: Arcball drags
            assert any(m.arc is not None for m in msgs)

        with d.client() as c:
            moved = c.set((0.0, 0.0, 1.0, 0.0))
            assert moved.q == (0.0, 0.0, 1.0, 0.0) and moved.device == "ball"
            assert unit(c.get().q)
            assert c.reset().q == (1.0, 0.0, 0.0, 0.0)
            with pytest.raises(RequestFailed) as info:
                c.get("nope")
            assert info.value.code == "unknown_device"

        # The clients above closed their sockets; the daemon counts them gone once it has read the EOF.
        st = poll(lambda: (st := d.status())["clients"] == 1 and st, what="the closed clients to be gone")
        dev = st["devices"][0]
        assert dev["connected"] and dev["transport"]["frames_ok"] > 20 and dev["transport"]["corrupt"] == 0
        assert dev["counters"]["reports"] > 20 and dev["counters"]["published"] > 0
        assert st["uptime"] > 0 and st["clients"] == 1 and st["subscribers"] == 0
    finally:
        code = d.stop()
    assert code == 0, d.log_text()
    assert not d.socket.exists()  # removed on a clean stop
    saved = json.loads(d.state.read_text())
    assert set(saved["devices"]) == {"ball"}
    assert "level=info" in d.log_text() and "msg=" in d.log_text()  # logfmt on stderr


def test_malformed_and_oversized_lines_against_the_daemon(workdir, pty_device):
    pty_device()
    d = DaemonProcess(workdir, "--device", f"serial:{workdir / 'ttyACM0'}").start()
    try:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(5)
        s.connect(str(d.socket))
        f = s.makefile("rwb")
        assert json.loads(f.readline())["type"] == "hello"
        for bad in (b"{oops\n", b'{"cmd":"fly","id":1}\n', b'{"cmd":"set","q":[0,0,0,0],"id":2}\n',
                    b'{"cmd":"set","q":[NaN,0,0,1]}\n', b"[]\n"):
            f.write(bad)
            f.flush()
            reply = json.loads(f.readline())
            assert reply["type"] == "error", reply
        f.write(b'{"cmd":"get","id":"still"}\n')
        f.flush()
        got = json.loads(f.readline())
        assert got["id"] == "still" and unit(got["q"])  # no bad set got through
        f.write(b'{"cmd":"get","x":"' + b"a" * 70000 + b'"}\n')
        f.flush()
        assert json.loads(f.readline())["error"] == "line_too_long"
        assert f.readline() == b""  # closed
        s.close()
        assert d.status()["server"]["line_too_long"] == 1  # and the daemon is fine
    finally:
        assert d.stop() == 0


def test_state_restored_after_kill_9_and_stale_socket_replaced(workdir, pty_device):
    """kill -9 leaves the socket file behind (stale) and the state file as last written."""
    d = DaemonProcess(workdir, "--device", f"ball=serial:{workdir / 'nothing-here'}").start()
    target = (0.5, 0.5, -0.5, 0.5)
    with d.client() as c:
        c.set(target, device="ball")
    poll(lambda: d.state.exists() and json.loads(d.state.read_text())["devices"]["ball"]["q"] == list(target),
         what="the state file to hold the new orientation")
    d.kill9()
    assert d.socket.exists()  # stale: nobody accepts on it

    again = DaemonProcess(workdir, "--device", f"ball=serial:{workdir / 'nothing-here'}", state=d.state).start()
    try:
        with again.client() as c:
            assert c.get("ball").q == pytest.approx(target)
        assert "replacing stale socket" in again.log_text()
    finally:
        assert again.stop() == 0


def test_live_socket_is_never_stolen(workdir):
    d = DaemonProcess(workdir, "--device", f"serial:{workdir / 'none'}").start()
    try:
        second = DaemonProcess(workdir, "--device", f"serial:{workdir / 'none'}", state=workdir / "other.json")
        second.start(wait=False)
        assert second.proc.wait(20) == 1
        assert "already listening" in second.log_text()
        with d.client() as c:  # the first one still serves
            assert c.hello.protocol == 1
    finally:
        assert d.stop() == 0


def test_device_unplugged_and_plugged_back_while_subscribed(workdir, pty_device):
    runner = pty_device()
    d = DaemonProcess(workdir, "--device", f"ball=serial:{workdir / 'ttyACM0'}").start()
    try:
        poll(lambda: d.device()["state"] == "connected", what="connected")
        sub = d.client(timeout=10)
        stream = sub.subscribe()
        before = [next(stream) for _ in range(5)][-1]

        runner.stop()  # unplug: the pty closes and the symlink disappears
        poll(lambda: d.device()["state"] == "disconnected", what="disconnected")
        assert not (workdir / "ttyACM0").exists()

        pty_device()  # plug back in: a new pty behind the same link
        poll(lambda: d.device()["state"] == "connected" and d.device()["transport"]["connects"] >= 2,
             what="reconnected")
        after = next(m for m in stream if m.seq > before.seq + 5)  # same subscription, still streaming
        assert after.device == "ball" and unit(after.q)
        dev = d.device()
        assert dev["transport"]["disconnects"] >= 1
        sub.close()
    finally:
        assert d.stop() == 0


def test_slow_subscriber_does_not_stall_others_nor_grow(workdir, pty_device):
    pty_device(rate=1000)
    d = DaemonProcess(workdir, "--device", f"ball=serial:{workdir / 'ttyACM0'}").start()
    try:
        poll(lambda: d.device()["state"] == "connected", what="connected")
        slow = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        slow.connect(str(d.socket))
        slow.sendall(b'{"cmd":"subscribe"}\n')  # and never read again
        fast = d.client(timeout=10)
        stream = fast.subscribe()
        next(stream)  # the current state
        seqs: list[int] = []
        backlogs = []
        for _ in range(60):  # at most 60 x 250 reports (15 s at 1 kHz); usually 2-3 rounds
            seqs += [next(stream).seq for _ in range(250)]
            st = d.status()["server"]
            backlogs.append(st["max_client_backlog"])
            if st["conflated"] > 500:
                break
        assert st["conflated"] > 500, "the slow subscriber was never conflated"
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # the fast one misses nothing
        # The slow one's backlog stays bounded: the high-water mark plus a batch, however long it runs.
        assert max(backlogs) <= 64 * 1024 + 16 * 1024
        assert d.status()["subscribers"] == 2
        slow.close()
        fast.close()
    finally:
        assert d.stop() == 0


def test_sighup_reloads_devices(workdir, pty_device):
    pty_device()
    config = workdir / "config.toml"
    config.write_text(f'[[device]]\nname = "one"\nurl = "serial:{workdir / "ttyACM0"}"\n')
    d = DaemonProcess(workdir, "--config", str(config)).start()
    try:
        assert [x["name"] for x in d.status()["devices"]] == ["one"]
        config.write_text(
            f'[[device]]\nname = "one"\nurl = "serial:{workdir / "ttyACM0"}"\n'
            f'[[device]]\nname = "two"\nurl = "serial:{workdir / "absent"}"\n'
        )
        d.signal(signal.SIGHUP)
        poll(lambda: [x["name"] for x in d.status()["devices"]] == ["one", "two"], what="reload")
        config.write_text("[[device]]\nname = 'broken'\nurl = 5\n")
        d.signal(signal.SIGHUP)
        poll(lambda: "reload failed" in d.log_text(), what="the reload error in the log")
        assert [x["name"] for x in d.status()["devices"]] == ["one", "two"]  # kept the running config
    finally:
        assert d.stop() == 0


def test_bad_config_exits_2_naming_file_and_key(workdir):
    config = workdir / "bad.toml"
    config.write_text("[daemon]\nstate_interval_ms = 'fast'\n")
    proc = subprocess.run([sys.executable, "-m", "arcball_hid", "run", "--config", str(config)],
                          capture_output=True, text=True, timeout=30, cwd=str(ROOT),
                          env=dict(os.environ, XDG_CONFIG_HOME=str(workdir)))
    assert proc.returncode == 2
    assert "bad.toml" in proc.stderr and "state_interval_ms" in proc.stderr


def test_ctl_and_subscribe_commands(workdir, pty_device, monkeypatch, capsys):
    """The real CLI entry point (cli.main, in this process) against the real daemon."""
    from arcball_hid.cli import main

    pty_device()
    d = DaemonProcess(workdir, "--device", f"ball=serial:{workdir / 'ttyACM0'}").start()
    monkeypatch.setenv("ARCBALL_HID_SOCKET", str(d.socket))

    def cli(*args: str) -> tuple[int, str, str]:
        code = main(list(args))
        out = capsys.readouterr()
        return code, out.out, out.err

    try:
        code, out, err = cli("ctl", "set", "0", "1", "0", "0")
        assert code == 0, err
        assert json.loads(out)["q"] == [0.0, 1.0, 0.0, 0.0]
        code, out, _ = cli("ctl", "status")
        assert code == 0 and json.loads(out)["devices"][0]["name"] == "ball"
        assert cli("ctl", "get", "--device", "ghost")[0] == 1
        assert cli("ctl", "set", "0", "0", "0", "0")[0] == 2
        code, out, err = cli("subscribe", "--count", "5", "--format", "euler")
        assert code == 0, err
        lines = out.splitlines()
        assert len(lines) == 5 and all(line.split()[0] == "ball" and len(line.split()) == 6 for line in lines)
        code, out, _ = cli("ctl", "reset")
        assert json.loads(out)["q"] == [1.0, 0.0, 0.0, 0.0]
        code, out, _ = cli("ctl", "--socket", str(d.socket), "get")
        assert code == 0 and json.loads(out)["device"] == "ball"
    finally:
        assert d.stop() == 0
    code, _, err = cli("ctl", "status")
    assert code == 1 and "cannot reach" in err
