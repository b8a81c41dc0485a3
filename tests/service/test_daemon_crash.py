"""``kill -9`` at random moments under load: the state file is always valid and at most the documented age.

The daemon runs in its own process with two devices: ``sim``, firmware_sim at
250 Hz on a pty in a process of its own (motion, subscribers: the load), and
``dev`` (an absent serial port) whose orientation a client keeps setting, each
value unique and known, so the test knows when the daemon had each one (its
reply).  At a random moment the daemon is killed with
SIGKILL; the state file must then decode, and the next start restores exactly
what it holds.  Two kills in the default tier, a hundred under ``-m soak``.

The bound (docs/reliability.md, "The state file after a crash"): writes start
``state_interval_ms`` apart while something changes, or as soon as the previous
one ended if it took longer, and each holds every change the daemon had when it
started.  So at a kill the file misses at most the changes of the last
``interval + 2 x write`` (the write before and the one in flight), and its mtime
is at most that old.  A write's time (being woken, then write, fsync, rename,
fsync of the directory) is the machine's, not the daemon's: ``WriteProbe``
measures it beside the daemon, in another process doing the same writes the
same way at the same interval in the same directory, and the bound of each kill
uses the slowest probe write of that cycle.
"""

from __future__ import annotations

import contextlib
import math
import os
import random
import shutil
import subprocess
import sys
import threading
import time

import pytest

from helpers.daemon import ROOT, DaemonProcess, short_dir
from arcball_hid.service.state import decode_state

INTERVAL_S = 0.1  # the default state_interval_ms

# The probe: what the daemon's state loop does for one write, the same way (an asyncio timer
# on the event loop the test daemon runs on, ARCBALL_HID_TEST_LOOP as in helpers.daemon; then
# write_atomic in a worker thread), timed from when the write was due to when the loop had it
# back; one line per write, on the monotonic clock the test reads too.
PROBE = """
import asyncio, os, sys
from pathlib import Path
from arcball_hid.service.loop import run
from arcball_hid.service.state import encode_state, write_atomic
path, interval = Path(sys.argv[1]), float(sys.argv[2])
data = encode_state({"dev": (1.0, 0.0, 0.0, 0.0), "sim": (1.0, 0.0, 0.0, 0.0)})

async def main():
    loop = asyncio.get_running_loop()
    due = loop.time()
    while True:
        await asyncio.sleep(max(0.0, due - loop.time()))
        await asyncio.to_thread(write_atomic, path, data)
        done = loop.time()
        print(due, done, flush=True)
        due = max(due + interval, done)

run(main(), os.environ.get("ARCBALL_HID_TEST_LOOP", "asyncio"))
"""


class WriteProbe:
    """``PROBE`` in its own process: ``slowest(t0, t1)`` is the longest write (due -> on disk)
    of those that overlapped ``[t0, t1]``, waiting for the one in flight at ``t1`` to end."""

    def __init__(self, directory) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", PROBE, str(directory / "probe.json"), str(INTERVAL_S)],
                                     stdout=subprocess.PIPE, text=True, cwd=str(ROOT),
                                     env=dict(os.environ, PYTHONPATH=str(ROOT)))
        self.writes: list[tuple[float, float]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            due, done = map(float, line.split())
            self.writes.append((due, done))

    def slowest(self, t0: float, t1: float) -> float:
        deadline = time.monotonic() + 30
        while not (self.writes and self.writes[-1][1] >= t1):
            assert time.monotonic() < deadline and self.proc.poll() is None, "the write probe stopped"
            time.sleep(0.01)
        return max(done - due for due, done in self.writes if done >= t0 and due <= t1)

    def stop(self) -> None:
        self.proc.kill()
        self.proc.wait(10)


def _quat(k: int) -> tuple[float, float, float, float]:
    a = k * 1e-3
    return (math.cos(a), math.sin(a), 0.0, 0.0)


def _same(a, b) -> bool:
    return max(abs(x - y) for x, y in zip(a, b)) < 1e-9


def _crash_cycles(kills: int, seed: int) -> list[dict]:
    rng = random.Random(seed)
    workdir = short_dir()
    state = workdir / "state.json"
    probe = WriteProbe(workdir)
    # The load device plays in its own process (issue 11: the built-in ``sim`` runs in a thread
    # of the daemon, whose turns for the GIL delayed the state loop by milliseconds), on one pty
    # that every daemon of the run opens again, as a device stays plugged in across restarts.
    link = workdir / "ttyACM0"
    firmware = subprocess.Popen(
        [sys.executable, "-m", "firmware_sim", "--pty", "--link", str(link), "--opt", "rate=250", "--opt", "loop=1"],
        stdout=subprocess.PIPE, cwd=str(ROOT), env=dict(os.environ, PYTHONPATH=str(ROOT)))
    results: list[dict] = []
    k = 0
    expected_restore = None
    d = None
    try:
        assert firmware.stdout.readline().strip() == str(link).encode()
        for cycle in range(kills):
            d = DaemonProcess(workdir, "--device", f"sim=serial:{link}", "--device", f"dev=serial:{workdir / 'absent'}",
                              state=state)
            d.start()
            started = time.monotonic()
            deadline = started + 20
            while d.device("sim")["state"] != "connected":  # its reports are the load
                assert time.monotonic() < deadline, "the firmware never connected"
                time.sleep(0.01)
            if expected_restore is not None:
                with d.client() as c:
                    restored = c.get("dev").q
                assert _same(restored, expected_restore), (cycle, restored)
                assert "state restored" in d.log_text()
            acked: dict[int, float] = {}  # k -> when the daemon's reply said it had it (monotonic)
            stop, killing = threading.Event(), threading.Event()
            errors: list[BaseException] = []

            def setter() -> None:
                nonlocal k
                try:
                    with d.client() as c:
                        while not stop.is_set():
                            k += 1
                            c.set(_quat(k), device="dev")
                            acked[k] = time.monotonic()
                except OSError as exc:
                    if not killing.is_set():  # before the kill: a failure
                        errors.append(exc)
                except BaseException as exc:  # anything else is a failure, asserted below
                    errors.append(exc)

            def subscriber() -> None:
                with contextlib.suppress(OSError), d.client() as c:  # cut by the kill, as above
                    for _ in c.subscribe():
                        if stop.is_set():
                            return

            threads = [threading.Thread(target=setter)] + [threading.Thread(target=subscriber) for _ in range(2)]
            for t in threads:
                t.start()
            time.sleep(rng.uniform(0.3, 1.5))
            killing.set()
            t_kill, t_kill_wall = time.monotonic(), time.time()
            d.kill9()
            stop.set()
            for t in threads:
                t.join(10)
            assert not errors, errors
            leftovers = [p.name for p in workdir.iterdir() if p.name.startswith(".state.json.")]
            assert len(leftovers) <= 1, leftovers  # at most the one write the kill interrupted
            write_s = probe.slowest(started, t_kill)
            bound = INTERVAL_S + 2 * write_s
            if not state.exists():
                # Killed before its first write: only before anything was ever saved.
                assert expected_restore is None, f"kill {cycle}: the state file vanished"
                saved, file_age = {}, None
            else:
                saved = decode_state(state.read_bytes())  # valid: decodes, every entry good
                assert "sim" in saved or expected_restore is None
                # Its age counts from the first change this daemon had at the latest (a file older
                # than that is the last run's, and the daemon had nothing to write before it).
                first_change = min(acked.values(), default=None)
                file_age = None if first_change is None else \
                    t_kill_wall - max(state.stat().st_mtime, t_kill_wall - (t_kill - first_change))
            q = saved.get("dev")
            if q is None or (expected_restore is not None and _same(q, expected_restore)):
                held = 0  # nothing this daemon was sent
            elif matches := [j for j in acked if _same(_quat(j), q)]:
                held = matches[-1]
            else:
                # Accepted by the daemon, its reply cut by the kill before the client read it.
                assert _same(_quat(k), q), (cycle, q)
                held = k
            newer = [j for j in acked if j > held]
            # What the daemon had longest and the file does not hold: the first value after the file's.
            missed = t_kill - acked[newer[0]] if newer else 0.0
            assert missed <= bound, (f"kill {cycle}: the file misses a value the daemon had {missed * 1000:.0f} ms "
                                     f"before the kill (bound {bound * 1000:.0f} ms: the interval and two "
                                     f"writes of {write_s * 1000:.0f} ms)")
            if file_age is not None:
                assert file_age <= bound, f"kill {cycle}: the state file was {file_age * 1000:.0f} ms old " \
                                          f"(bound {bound * 1000:.0f} ms)"
            results.append({"missed": missed, "file_age": file_age, "write": write_s, "bound": bound,
                            "margin": bound - max(missed, file_age or 0.0)})
            expected_restore = q
        return results
    finally:
        if d is not None:  # a failed cycle's daemon, not killed yet
            d.stop()
        probe.stop()
        firmware.kill()
        firmware.wait(10)
        shutil.rmtree(workdir, ignore_errors=True)


def test_kill_9_under_load_leaves_a_valid_recent_state_file():
    results = _crash_cycles(2, seed=1)
    assert len(results) == 2


@pytest.mark.soak
def test_soak_kill_9_at_a_hundred_random_moments():
    results = _crash_cycles(100, seed=2)
    ages = [r["file_age"] for r in results if r["file_age"] is not None]
    print(f"kill -9 x {len(results)}: missed at most {max(r['missed'] for r in results) * 1000:.0f} ms "
          f"(mean {sum(r['missed'] for r in results) / len(results) * 1000:.0f}), state file at most "
          f"{max(ages) * 1000:.0f} ms old (mean {sum(ages) / len(ages) * 1000:.0f}); bound at most "
          f"{max(r['bound'] for r in results) * 1000:.0f} ms (the least {min(r['bound'] for r in results) * 1000:.0f}), "
          f"slowest probe write {max(r['write'] for r in results) * 1000:.0f} ms, "
          f"least margin {min(r['margin'] for r in results) * 1000:.0f} ms")
