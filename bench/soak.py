"""Soak: the real daemon on the simulator for a bounded time, sampled, plotted and judged.

    .venv/bin/python bench/soak.py                    # 1 minute (what -m soak runs)
    .venv/bin/python bench/soak.py --minutes 240      # the long one: 4 hours
    .venv/bin/python bench/soak.py --minutes 5 --plot docs/soak.png --csv bench/out/soak.csv

Three processes: ``python -m firmware_sim --pty`` (a trackball at ``--rate``
Hz, 1 kHz by default, looping a circle: button held, so every report moves
the orientation), the daemon (``python -m arcball_hid run --device
serial:PTY``) and this one, with ``--subscribers`` clients (one at full rate,
the others at 60 Hz) and a sampler.  Every ``--every`` seconds the sampler
notes the daemon's RSS and open descriptors (/proc/PID), its CPU use
(utime + stime over the interval), the round trip of a ``get`` on a
persistent connection, the full-rate subscriber's latency and messages, and
the device's transport counters.

Latency: firmware_sim writes report i at its device time (real-time pacing on
the same monotonic clock), so ``recv time - message t`` is the latency plus a
constant; the constant is taken as the smallest value seen in the first 10 s,
and the figure is the latency above that best case (its p99 per interval).

Verdict (printed, and the exit status: 1 on any failure).  The rules judge
growth, not absolute speed: this project's machines are shared (2 cores, load
averages of 10-20 from other work are common), so absolute figures measure
the machine as much as the daemon.  Warm-up is the first 20 % of the run (at
least 10 s); "start" is the median of the first five samples after it, "end"
the median of the last five; "first" and "last" are the first and last
quarters of the samples after warm-up:

1. RSS:  end - start <= 4 MiB + 1 % of start, and no sample over start + 16 MiB.
2. fds:  the fewest open descriptors in "last" <= the fewest in "first" (a
   leak raises the floor), and the most in "last" <= the most in "first" +
   ``WRITE_FDS`` (a state write holds its directory and its temp file open
   for a moment, so whether a sample catches one is chance).
3. CPU:  the mean of "last" <= 1.5 x the mean of "first" + 5 points.
4. latency: the median of the intervals' p99 in "last" <= 2 x that in "first"
   + 5 ms, and the ``get`` round trip's median likewise.  The stream latency is
   measured against the simulator's device time, so it includes the
   simulator's own lateness: when the simulator could not keep its rate (it
   delivered under 90 % of ``--rate`` after warm-up, i.e. the machine is
   overloaded) the run says so and rule 4 judges the ``get`` round trip only.
5. stream: no 5 samples in a row without a message to the full-rate
   subscriber, nor without a new frame from the device; the device lost no
   frame (``lost`` and ``corrupt`` stay 0 on this clean link).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from arcball_hid.client import Client  # noqa: E402

# What a state write holds open while it runs (arcball_hid/service/state.py write_atomic: the
# directory and the temp file).
WRITE_FDS = 2

FIELDS = ("t_s", "rss_mib", "fds", "cpu_pct", "get_ms", "lat_p50_ms", "lat_p99_ms", "messages", "frames_ok",
          "lost", "corrupt")


@dataclass
class Stream:
    """What the full-rate subscriber saw since the last sample (the sampler swaps it out)."""

    lat_ms: list[float] = field(default_factory=list)
    messages: int = 0


def _proc_cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        parts = fh.read().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")


def _rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS:")) / 1024


def _p(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    values = sorted(values)
    return values[min(len(values) - 1, int(q * len(values)))]


class Soak:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.dir = Path(tempfile.mkdtemp(prefix="abh-soak-", dir="/tmp"))
        self.link = self.dir / "ttyACM0"
        self.socket = self.dir / "d.sock"
        self.samples: list[dict[str, float]] = []
        self.stream = Stream()
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.offset: float | None = None
        self.offset_until = 0.0
        self.errors: list[str] = []
        self.procs: list[subprocess.Popen] = []

    # -- processes ------------------------------------------------------------
    def start(self) -> int:
        env = dict(os.environ, PYTHONPATH=str(ROOT), XDG_RUNTIME_DIR=str(self.dir),
                   XDG_CONFIG_HOME=str(self.dir / "cfg"), XDG_STATE_HOME=str(self.dir / "state"))
        env.pop("NOTIFY_SOCKET", None)
        sim = subprocess.Popen([sys.executable, "-m", "firmware_sim", "--pty", "--link", str(self.link),
                                "--opt", "gesture=circle", "--opt", f"rate={self.args.rate}", "--opt", "loop=1"],
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=ROOT, env=env)
        self.procs.append(sim)
        sim.stdout.readline()
        log = open(self.dir / "daemon.log", "wb")  # noqa: SIM115 - closed with the directory
        daemon = subprocess.Popen([sys.executable, "-m", "arcball_hid", "run", "--device", f"dev=serial:{self.link}",
                                   "--socket", str(self.socket), "--state", str(self.dir / "state.json")],
                                  stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=env)
        self.procs.append(daemon)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with contextlib.suppress(OSError, KeyError, IndexError):  # not up yet: wait until the deadline
                with Client(self.socket, timeout=2) as c:
                    if c.status()["devices"][0]["state"] == "connected":
                        return daemon.pid
            if daemon.poll() is not None:
                raise SystemExit(f"the daemon exited: {(self.dir / 'daemon.log').read_text()}")
            time.sleep(0.2)
        raise SystemExit("the daemon did not connect to the simulator within 60 s")

    def close(self) -> None:
        self.stop.set()
        for proc in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(5)
        shutil.rmtree(self.dir, ignore_errors=True)

    # -- clients --------------------------------------------------------------
    def full_rate(self) -> None:
        try:
            with Client(self.socket, timeout=10) as c:
                for msg in c.subscribe():
                    now = time.monotonic()
                    raw = now - msg.t
                    if self.offset is None or (now < self.offset_until and raw < self.offset):
                        self.offset = raw
                    with self.lock:
                        self.stream.messages += 1
                        self.stream.lat_ms.append((raw - self.offset) * 1000)
                    if self.stop.is_set():
                        return
        except OSError as exc:
            if not self.stop.is_set():
                self.errors.append(f"full-rate subscriber: {exc!r}")

    def slow(self) -> None:
        try:
            with Client(self.socket, timeout=10) as c:
                for _ in c.subscribe(rate=60):
                    if self.stop.is_set():
                        return
        except OSError as exc:
            if not self.stop.is_set():
                self.errors.append(f"60 Hz subscriber: {exc!r}")

    # -- the run --------------------------------------------------------------
    def run(self) -> list[dict[str, float]]:
        pid = self.start()
        t0 = time.monotonic()
        self.offset_until = t0 + 10
        threads = [threading.Thread(target=self.full_rate, daemon=True)]
        threads += [threading.Thread(target=self.slow, daemon=True) for _ in range(self.args.subscribers - 1)]
        for t in threads:
            t.start()
        end = t0 + self.args.minutes * 60
        probe = Client(self.socket, timeout=10)
        probe.connect()
        cpu_last, wall_last = _proc_cpu_s(pid), time.monotonic()
        next_at = t0 + self.args.every
        try:
            while time.monotonic() < end:
                time.sleep(max(0.0, next_at - time.monotonic()))
                next_at += self.args.every
                rtts = []
                for _ in range(3):
                    a = time.monotonic()
                    probe.get("dev")
                    rtts.append((time.monotonic() - a) * 1000)
                transport = probe.status()["devices"][0]["transport"]
                cpu, wall = _proc_cpu_s(pid), time.monotonic()
                with self.lock:
                    stream, self.stream = self.stream, Stream()
                sample = {"t_s": wall - t0, "rss_mib": _rss_mib(pid), "fds": len(os.listdir(f"/proc/{pid}/fd")),
                          "cpu_pct": 100 * (cpu - cpu_last) / (wall - wall_last), "get_ms": statistics.median(rtts),
                          "lat_p50_ms": _p(stream.lat_ms, 0.5), "lat_p99_ms": _p(stream.lat_ms, 0.99),
                          "messages": stream.messages, "frames_ok": transport["frames_ok"],
                          "lost": transport["lost"], "corrupt": transport["corrupt"]}
                cpu_last, wall_last = cpu, wall
                self.samples.append(sample)
                if self.args.verbose:
                    print("  ".join(f"{k}={v:.2f}" if isinstance(v, float) else f"{k}={v}" for k, v in sample.items()),
                          flush=True)
        finally:
            probe.close()
            self.close()
        return self.samples


def verdict(samples: list[dict[str, float]], rate: float, errors: list[str]) -> list[str]:
    """The rules of the module docstring; returns the failures (empty: passed)."""
    fails = list(errors)
    total = samples[-1]["t_s"] if samples else 0.0
    warm = max(10.0, 0.2 * total)
    after = [s for s in samples if s["t_s"] > warm]
    if len(after) < 8:
        return fails + [f"only {len(after)} samples after the {warm:.0f} s warm-up: run longer"]
    start = statistics.median(s["rss_mib"] for s in after[:5])
    end = statistics.median(s["rss_mib"] for s in after[-5:])
    peak = max(s["rss_mib"] for s in after)
    if end - start > 4 + 0.01 * start:
        fails.append(f"RSS grew {end - start:.1f} MiB after warm-up ({start:.1f} -> {end:.1f})")
    if peak > start + 16:
        fails.append(f"RSS peaked at {peak:.1f} MiB, over {start:.1f} + 16")
    q = max(2, len(after) // 4)
    first, last = after[:q], after[-q:]
    floor_first, floor_last = min(s["fds"] for s in first), min(s["fds"] for s in last)
    if floor_last > floor_first:
        fails.append(f"open descriptors grew after warm-up: at least {floor_first} early, {floor_last} late")
    fd_first, fd_last = max(s["fds"] for s in first), max(s["fds"] for s in last)
    if fd_last > fd_first + WRITE_FDS:
        fails.append(f"open descriptors grew after warm-up: at most {fd_first} early, {fd_last} late")
    cpu_first, cpu_last = statistics.mean(s["cpu_pct"] for s in first), statistics.mean(s["cpu_pct"] for s in last)
    if cpu_last > 1.5 * cpu_first + 5:
        fails.append(f"CPU grew from {cpu_first:.1f} % to {cpu_last:.1f} %")
    rates = [(b["frames_ok"] - a["frames_ok"]) / (b["t_s"] - a["t_s"]) for a, b in zip(after, after[1:])]
    keys = [("lat_p99_ms", "latency p99"), ("get_ms", "get round trip")]
    if statistics.median(rates) < 0.9 * rate:
        print(f"  WARNING: the simulator delivered {statistics.median(rates):.0f} of {rate} frames/s (machine "
              f"overloaded, load {os.getloadavg()[0]:.1f}): the stream latency includes its lateness and is not judged")
        keys = keys[1:]
    for key, what in keys:
        a, b = _median([s[key] for s in first]), _median([s[key] for s in last])
        if b > 2 * a + 5:
            fails.append(f"{what} grew from {a:.2f} ms to {b:.2f} ms (medians of the first and last quarter)")
    for i in range(len(samples) - 4):
        window = samples[i:i + 5]
        if all(s["messages"] == 0 for s in window):
            fails.append(f"no message to the full-rate subscriber for 5 samples from {window[0]['t_s']:.0f} s")
            break
        if i and window[-1]["frames_ok"] <= samples[i - 1]["frames_ok"]:
            fails.append(f"no frame from the device for 5 samples from {window[0]['t_s']:.0f} s")
            break
    if samples[-1]["lost"] or samples[-1]["corrupt"]:
        fails.append(f"the clean link lost {samples[-1]['lost']} and corrupted {samples[-1]['corrupt']} frames")
    return fails


def _median(values: list[float]) -> float:
    values = [v for v in values if v == v]  # intervals without a message have no latency (NaN)
    return statistics.median(values) if values else 0.0


def plot(samples: list[dict[str, float]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = [s["t_s"] / 60 for s in samples]
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    panels = [(("rss_mib",), "RSS (MiB)"), (("fds",), "open fds"), (("cpu_pct",), "CPU (% of a core)"),
              (("lat_p50_ms", "lat_p99_ms", "get_ms"), "latency (ms)")]
    for ax, (keys, label) in zip(axes, panels, strict=True):
        for key in keys:
            ax.plot(t, [s[key] for s in samples], label=key, linewidth=1)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if len(keys) > 1:
            ax.legend(loc="upper right", fontsize=8)
    axes[0].set_ylim(bottom=0)
    axes[1].set_ylim(bottom=0)
    axes[-1].set_xlabel("minutes")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=1.0)
    parser.add_argument("--every", type=float, default=1.0, help="seconds between samples")
    parser.add_argument("--rate", type=int, default=1000, help="simulated device reports per second")
    parser.add_argument("--subscribers", type=int, default=4)
    parser.add_argument("--plot", metavar="PNG", help="write the figure (e.g. docs/soak.png)")
    parser.add_argument("--csv", metavar="FILE", help="write every sample")
    parser.add_argument("--verbose", action="store_true")
    args = parser.parse_args(argv)
    soak = Soak(args)
    samples = soak.run()
    if args.csv:
        Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
        with open(args.csv, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=FIELDS)
            writer.writeheader()
            writer.writerows(samples)
    fails = verdict(samples, args.rate, soak.errors)
    after = [s for s in samples if s["t_s"] > max(10.0, 0.2 * samples[-1]["t_s"])] or samples
    print(f"soak: {args.minutes:g} min, {len(samples)} samples, device {args.rate} Hz, {args.subscribers} subscribers; "
          f"load average at the end {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(f"  RSS {after[0]['rss_mib']:.1f} -> {after[-1]['rss_mib']:.1f} MiB (max {max(s['rss_mib'] for s in after):.1f}); "
          f"fds {sorted({s['fds'] for s in after})}; CPU mean {statistics.mean(s['cpu_pct'] for s in after):.1f} %")
    print(f"  latency above best: median of intervals' p50 {_median([s['lat_p50_ms'] for s in after]):.2f} ms, "
          f"of their p99 {_median([s['lat_p99_ms'] for s in after]):.2f} ms; "
          f"get round trip median {_median([s['get_ms'] for s in after]):.2f} ms; "
          f"frames {samples[-1]['frames_ok']}, lost {samples[-1]['lost']}")
    if args.plot:
        title = (f"bench/soak.py --minutes {args.minutes:g}: daemon on firmware_sim at {args.rate} Hz, "
                 f"{args.subscribers} subscribers")
        plot(samples, Path(args.plot), title)
        print(f"  figure: {args.plot}")
    for fail in fails:
        print(f"  FAIL: {fail}")
    print("verdict: " + ("PASS" if not fails else "FAIL"))
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
