"""The real daemon (its own process) with a serial device that vanishes, stalls and floods.

Each fault has a bounded default-tier version and a long one under ``-m soak``.
The device is a real pty behind a symlink (``helpers.pty_device``) written by
this test, or ``python -m firmware_sim --pty`` in its own process where load
matters (the flood).  Documented bound (docs/serial-protocol.md 1.6 and
docs/reliability.md): a port that comes back is connected again within
``RECONNECT_S``.  What the test checks against it is the time from the replug
to the daemon reporting the device connected, less the device's own time to
answer GET_DESCRIPTOR (this test plays the device) and less the time the
daemon's event loop was runnable but waiting for a CPU (``/proc/PID/task/PID/
schedstat``): that is the machine's, not the daemon's.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import sys
import threading
import time

import pytest

from helpers.daemon import ROOT, DaemonProcess, poll, short_dir
from helpers.pty_device import PtyDevice

RECONNECT_S = 1.0  # documented: the port is retried every 0.5 s, then one HELLO round trip
REPORTS_PER_CYCLE = 20


def cpu_wait_s(task: str) -> float:
    """How long a thread (``/proc/PID/task/TID``) has been runnable and waiting for a CPU, in all
    (the second field of its schedstat)."""
    with open(f"{task}/schedstat") as fh:
        return int(fh.read().split()[1]) / 1e9


def open_fds(pid: int) -> int:
    return len(os.listdir(f"/proc/{pid}/fd"))


def settled_fds(pid: int) -> int:
    """The fewest open descriptors over a few samples: a state write or a client that just closed
    holds one for a moment, a leak holds it for good."""
    counts = []
    for _ in range(5):
        counts.append(open_fds(pid))
        time.sleep(0.02)
    return min(counts)


def rss_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS:"))


def transport(d: DaemonProcess) -> dict:
    return d.device("dev")["transport"]


def _vanish_cycles(cycles: int) -> None:
    """Plug, HELLO, reports, then the cable pulled in the middle of a frame; ``cycles`` times in a row."""
    workdir = short_dir()
    device = PtyDevice(str(workdir / "ttyACM0"))
    device.plug()
    d = DaemonProcess(workdir, "--device", f"dev=serial:{device.link}")
    d.start()
    try:
        pid = d.proc.pid
        q_before = None
        fds_first = None
        loop_task = f"/proc/{pid}/task/{pid}"  # the daemon's event loop: its main thread
        reconnect_s: list[float] = []  # replug -> connected, as this test saw it
        own_s: list[float] = []  # the same without the device's answer and the loop's waits for a CPU
        t_us = 0
        for cycle in range(cycles):
            if cycle:
                device.plug()
            plugged_at, waited = time.monotonic(), cpu_wait_s(loop_task)
            poll(device.requested, interval=0.002, what=f"GET_DESCRIPTOR (cycle {cycle})")
            asked_at = time.monotonic()
            device.boot(t_us)
            booted_at = time.monotonic()
            poll(lambda: d.device("dev")["state"] == "connected", interval=0.01, what=f"connected (cycle {cycle})")
            connected_at, waited = time.monotonic(), cpu_wait_s(loop_task) - waited
            reconnect_s.append(connected_at - plugged_at)
            own_s.append(connected_at - plugged_at - (booted_at - asked_at) - waited)
            with d.client() as c:
                q_now = c.get("dev").q
            if q_before is not None:
                assert q_now == q_before, f"cycle {cycle}: the orientation changed across the replug"
            if fds_first is None:
                fds_first = settled_fds(pid)
            else:
                poll(lambda: open_fds(pid) <= fds_first, what=f"cycle {cycle}: {open_fds(pid)} open descriptors, "
                     f"{fds_first} at the first connection (a leak)")
            device.reports(REPORTS_PER_CYCLE, t_us + 1000)
            t_us += (REPORTS_PER_CYCLE + 10) * 1000
            frames = (cycle + 1) * (1 + REPORTS_PER_CYCLE)
            poll(lambda f=frames: transport(d)["frames_ok"] == f, what=f"frames of cycle {cycle}")
            # ... and through the pipeline: the orientation read below must include every report.
            reports = (cycle + 1) * REPORTS_PER_CYCLE
            poll(lambda r=reports: d.device("dev")["counters"]["reports"] == r, what=f"pipeline of cycle {cycle}")
            # The cable is pulled mid-frame: half a frame is on the wire when the pty goes.
            half = device.report_frame(t_us)
            device.write(half[: len(half) // 2])
            poll(lambda: transport(d)["bytes"] == device.written, what="the partial frame to be read")
            with d.client() as c:
                q_before = c.get("dev").q
            device.unplug()
            poll(lambda: d.device("dev")["state"] != "connected", what=f"the disconnect (cycle {cycle})")
        assert q_before != (1.0, 0.0, 0.0, 0.0), "the reports must have moved the orientation"
        t = transport(d)
        assert (t["connects"], t["disconnects"]) == (cycles, cycles)
        assert (t["frames_ok"], t["hellos"], t["reports"]) == (
            cycles * (1 + REPORTS_PER_CYCLE), cycles, cycles * REPORTS_PER_CYCLE)
        # A frame cut short by the pull never ended: in ``bytes`` only, neither corrupt nor lost.
        assert (t["lost"], t["corrupt"], t["duplicated"], t["resyncs"], t["unsupported"]) == (0, 0, 0, 0, 0)
        assert t["bytes"] == device.written
        assert t["bytes_skipped"] == cycles  # each boot's sync byte
        assert t["dropped_queue"] == 0
        assert max(own_s) <= RECONNECT_S, own_s
        print(f"vanish: {cycles} reconnects, from replug to connected max {max(reconnect_s):.3f} s, mean "
              f"{sum(reconnect_s) / len(reconnect_s):.3f} s; without the waits for a CPU max {max(own_s):.3f} s, "
              f"mean {sum(own_s) / len(own_s):.3f} s")
        assert d.stop() == 0
    finally:
        d.stop()
        if device.plugged:
            device.unplug()
        shutil.rmtree(workdir, ignore_errors=True)


def test_device_vanishing_and_returning_mid_frame():
    _vanish_cycles(4)


@pytest.mark.soak
def test_soak_device_vanishing_and_returning_a_hundred_times():
    _vanish_cycles(100)


@contextlib.contextmanager
def _connected_device(boot_t_us: int = 0):
    """(device, daemon): a PtyDevice plugged in, booted at ``boot_t_us`` and connected to the
    real daemon as ``dev``; everything stopped, unplugged and removed afterwards."""
    workdir = short_dir()
    device = PtyDevice(str(workdir / "ttyACM0"))
    device.plug()
    d = DaemonProcess(workdir, "--device", f"dev=serial:{device.link}")
    d.start()
    try:
        poll(device.requested, interval=0.002, what="GET_DESCRIPTOR")
        device.boot(boot_t_us)
        poll(lambda: d.device("dev")["state"] == "connected", what="connected")
        yield device, d
    finally:
        d.stop()
        if device.plugged:
            device.unplug()
        shutil.rmtree(workdir, ignore_errors=True)


def _stall(stall_s: float) -> None:
    """The port goes silent for ``stall_s`` while connected: no disconnect, the daemon answers throughout,
    and the reports after the stall are all counted, none lost."""
    with _connected_device() as (device, d):
        device.reports(50, 1000)
        poll(lambda: transport(d)["frames_ok"] == 51, what="the reports before the stall")
        answered = 0
        end = time.monotonic() + stall_s
        while time.monotonic() < end:  # the stall: nothing written; the daemon must keep answering
            assert d.device("dev")["state"] == "connected"
            answered += 1
            time.sleep(0.05)
        assert answered >= 2
        device.reports(50, 1000 + 50_000 + int(stall_s * 1e6))
        poll(lambda: transport(d)["frames_ok"] == 101, what="the reports after the stall")
        t = transport(d)
        assert (t["lost"], t["disconnects"], t["connects"]) == (0, 0, 1)
        assert d.stop() == 0


def test_device_restarting_with_the_port_open_turns_on_at_once():
    """A firmware reset behind a USB-serial bridge: the port stays open, the device boots
    again with a new counter and a new clock (a restarting HELLO, docs/serial-protocol.md
    1.5.5 and 1.6).  Its drag turns the ball at once, and ``t`` does not go back: before
    the fix its times were placed back by the ten minutes it had run, and the 1-euro
    filter held the pointer still until they caught up."""
    from arcball_hid.framing import Encoder

    ran_us = 600_000_000
    with _connected_device(ran_us) as (device, d):
        device.reports(REPORTS_PER_CYCLE, ran_us + 1000, dx=20, dy=0)
        poll(lambda: d.device("dev")["counters"]["reports"] == REPORTS_PER_CYCLE, what="the first drag")
        with d.client() as c:
            before = c.get("dev")
        device.encoder = Encoder()  # the reset: the counter starts again at 0, the clock at 0
        device.write(device.encoder.hello(0, device.model.descriptor, device.model.name))
        device.reports(REPORTS_PER_CYCLE, 1000, dx=20, dy=0)
        poll(lambda: d.device("dev")["counters"]["reports"] == 2 * REPORTS_PER_CYCLE, what="the drag after it")
        with d.client() as c:
            after = c.get("dev")
        t = transport(d)
        assert (t["hellos"], t["connects"], t["lost"], t["resyncs"]) == (2, 1, 0, 0)  # no reconnect, nothing lost
        assert d.device("dev")["state"] == "connected"
        w0, w1 = abs(before.q[0]), abs(after.q[0])
        assert w1 < w0 - 0.01, (before.q, after.q)  # it went on turning the same way
        assert after.t >= before.t
        assert d.stop() == 0


def test_port_stalling():
    _stall(1.5)


@pytest.mark.soak
def test_soak_port_stalling_for_seconds():
    _stall(8.0)


def _flood(seconds: float, declared_hz: int = 125, factor: int = 10) -> None:
    """firmware_sim in its own process sends at ``factor`` times the rate it declares (its gesture's
    rate, played ``factor`` times faster): every frame counted, memory bounded, the daemon responsive."""
    workdir = short_dir()
    link = workdir / "ttyACM0"
    sim = subprocess.Popen(
        [sys.executable, "-m", "firmware_sim", "--pty", "--link", str(link), "--opt", "gesture=circle",
         "--opt", f"rate={declared_hz}", "--opt", "loop=1", "--speed", str(factor)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=str(ROOT), env=dict(os.environ, PYTHONPATH=str(ROOT)))
    d = DaemonProcess(workdir, "--device", f"dev=serial:{link}")
    try:
        assert sim.stdout.readline().strip() == str(link).encode()
        d.start()
        poll(lambda: d.device("dev")["state"] == "connected", what="connected")
        pid = d.proc.pid
        stop = threading.Event()
        got: list[int] = []

        def subscriber() -> None:
            with d.client(timeout=10) as c:
                for msg in c.subscribe(rate=60):
                    got.append(msg.seq)
                    if stop.is_set():
                        return

        sub = threading.Thread(target=subscriber, daemon=True)
        sub.start()
        poll(lambda: transport(d)["frames_ok"] > 2000, what="the flood to begin")
        t0, f0 = time.monotonic(), transport(d)["frames_ok"]
        rss0 = rss_kib(pid)
        rss_max, answered = rss0, 0
        while time.monotonic() - t0 < seconds:
            status = d.status()  # responsive: every status is answered (poll would fail otherwise)
            answered += 1
            rss_max = max(rss_max, rss_kib(pid))
            assert status["devices"][0]["state"] == "connected"
            time.sleep(0.1)
        t1, f1 = time.monotonic(), transport(d)["frames_ok"]
        stop.set()
        sub.join(15)
        rate = (f1 - f0) / (t1 - t0)
        t = transport(d)
        # The flood is real: well above the declared rate (on a loaded machine the simulator itself
        # cannot always reach 10x; 3x is the least that still makes it a flood).
        assert rate > 3 * declared_hz, f"only {rate:.0f} frames/s"
        print(f"flood: {rate:.0f} frames/s against a declared {declared_hz}/s, RSS +{rss_max - rss0} KiB, "
              f"{answered} status replies")
        # Counted: every valid report reached the pipeline or was counted dropped; none lost on a clean link.
        assert t["lost"] == t["corrupt"] == 0
        assert t["frames_ok"] - t["hellos"] - t["reports"] - t["dropped_queue"] in range(0, 64)
        counters = d.device("dev")["counters"]
        assert counters["reports"] >= f1 - 64
        assert rss_max - rss0 < 32 * 1024, f"RSS grew {rss_max - rss0} KiB under the flood"
        assert answered >= 10 and len(got) > 10  # every status answered (d.status() fails otherwise)
        assert d.stop() == 0
    finally:
        d.stop()
        sim.terminate()
        sim.wait(10)
        shutil.rmtree(workdir, ignore_errors=True)


def test_device_flooding_at_ten_times_its_rate():
    _flood(2.0)


@pytest.mark.soak
def test_soak_device_flooding_at_ten_times_its_rate():
    _flood(30.0)
