"""Daemon under load: churning subscribers, clients that never read, a command flood.

One real daemon (``python -m arcball_hid run --device serial:PTY``) for the whole
run, fed by a device in its own process (this file's ``--device`` role: the
latency bench's ``Firmware`` on a pty, HELLO on request, button held and steady
motion so that every report publishes; it records the instant before each
``os.write``).  Every other party is a process of its own too:

* **good**: 4 full-rate subscribers (the latency bench's collector: every
  socket stamped at ``recv`` before any is parsed);
* **churn**: a thousand subscribers connecting, subscribing, reading a few
  messages and leaving, at most ``--churn-concurrency`` at once, spread over
  the phase;
* **stuck**: a hundred clients that connect and never read: half subscribe,
  half write 200 KiB of ``status`` lines (the replies they never take are the
  daemon's to bound);
* **flood**: one client pipelining ``get`` and ``status`` as fast as it can,
  reading the replies;
* one pause monitor per CPU (the latency bench's): deliveries whose span
  overlapped a machine pause are left out of the "no pause" rows.

The churn, stuck and flood clients run at nice 19 (``--nice``): their own
speed is not measured, and on a shared 2-core machine their CPU use would
otherwise starve the good subscribers' reader rather than load the daemon.

Per input rate (1 kHz, then 8 kHz) there are three phases in the same daemon:
**quiet** (the good subscribers alone), **load** (everything above) and
**after** (the good subscribers alone again, the misbehaving ones gone).  Per
phase: the good subscribers' latency (write -> recv, pause-free and not),
reports written against the daemon's transport and device counters (a missed
report is a failure: exit 1), the daemon's CPU, and its RSS sampled from
``/proc/PID/status`` every 50 ms, plotted per rate into ``--plot``.

    .venv/bin/python bench/bench_load.py                     # ~1.5 min: 8 s phases, 1000 churners
    .venv/bin/python bench/bench_load.py --seconds 300 --churn 30000   # the long version (~25 min)
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(BENCH))

import bench_latency as lat  # noqa: E402  (the latency bench's firmware, collector, monitors, stats)
from arcball_hid.client import Client  # noqa: E402

GOOD = 4
P99_LIMIT_MS = 2.0
P99_LIMIT_RATE = 1000  # issue 11's bound is for 1 kHz input; at 8 kHz the figures are reported, not judged


# ---------------------------------------------------------------- the roles (each its own process)


def device_main(link: str) -> int:
    """The device: a pty at ``link`` for the whole run; each stdin line ``RATE SECONDS T0_US OUT``
    plays one phase (``rate`` reports/s) and writes {t_us: write ns} to OUT; EOF ends it."""
    master, slave = os.openpty()
    import tty

    tty.setraw(master)
    tty.setraw(slave)
    os.symlink(os.ttyname(slave), link)
    fw = lat.Firmware("dev", master)
    print("ready", flush=True)
    for line in sys.stdin:
        rate, seconds, t0_us, out = line.split()
        rate_hz = int(rate)
        written = lat.play(rate_hz, int(rate_hz * float(seconds)), int(t0_us), lambda i: (fw,),
                           batch=max(1, rate_hz // 1000))
        Path(out).write_text(json.dumps([[t, ns] for (_, t), ns in written.items()]))
        print(json.dumps({"written": len(written)}), flush=True)
    fw.stop()
    return 0


async def _churn(sock: str, total: int, concurrency: int, seconds: float) -> dict:
    sem = asyncio.Semaphore(concurrency)
    result = {"done": 0, "errors": 0, "refused": 0}
    loop = asyncio.get_running_loop()
    start = loop.time()

    async def one() -> None:
        async with sem:
            try:
                reader, writer = await asyncio.open_unix_connection(sock)
                hello = json.loads(await asyncio.wait_for(reader.readline(), 10))
                if hello.get("type") != "hello":
                    result["refused"] += 1
                    writer.close()
                    return
                writer.write(b'{"cmd":"subscribe"}\n')
                for _ in range(2):  # ok, the current state
                    if not await asyncio.wait_for(reader.readline(), 10):
                        raise ConnectionError("closed")
                # Then the stream for a moment (a few messages at 1 kHz), and leave.
                with contextlib.suppress(asyncio.TimeoutError):  # the moment is over: leave
                    await asyncio.wait_for(reader.read(1 << 16), 0.02)
                writer.close()
                result["done"] += 1
            except (OSError, asyncio.TimeoutError, ValueError) as exc:
                result["errors"] += 1
                kind = type(exc).__name__
                result.setdefault("by_error", {})[kind] = result.get("by_error", {}).get(kind, 0) + 1

    tasks = []
    for i in range(total):
        due = start + seconds * i / total
        await asyncio.sleep(max(0.0, due - loop.time()))
        tasks.append(asyncio.ensure_future(one()))
    await asyncio.gather(*tasks)
    return result


def churn_main(sock: str, total: int, concurrency: int, seconds: float) -> int:
    print("ready", flush=True)
    sys.stdin.readline()
    print(json.dumps(asyncio.run(_churn(sock, total, concurrency, seconds))), flush=True)
    return 0


def stuck_main(sock: str, n: int, seconds: float) -> int:
    """``n`` clients that never read: even ones subscribe, odd ones write 200 KiB of status lines."""
    print("ready", flush=True)
    sys.stdin.readline()
    socks, sent = [], 0
    flood = b'{"cmd":"status"}\n' * (200 * 1024 // 17)
    for i in range(n):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(sock)
        s.setblocking(False)
        data = b'{"cmd":"subscribe"}\n' if i % 2 == 0 else flood
        try:
            sent += s.send(data)
        except BlockingIOError:
            sent += 0  # the socket is full already: exactly the client this role plays
        socks.append(s)
    time.sleep(seconds)
    for s in socks:
        s.close()
    print(json.dumps({"clients": n, "bytes_sent": sent}), flush=True)
    return 0


def flood_main(sock: str, seconds: float) -> int:
    """One client pipelining get and status, reading the replies."""
    print("ready", flush=True)
    sys.stdin.readline()
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(sock)
    stop = threading.Event()
    sent = [0]

    def send() -> None:
        chunk = b'{"cmd":"get"}\n{"cmd":"status"}\n' * 256
        while not stop.is_set():
            try:
                s.sendall(chunk)
            except OSError:
                return
            sent[0] += 512

    t = threading.Thread(target=send, daemon=True)
    t.start()
    s.settimeout(0.2)
    lines = 0
    until = time.monotonic() + seconds
    while time.monotonic() < until:
        try:
            data = s.recv(1 << 20)
        except TimeoutError:
            continue
        if not data:
            break
        lines += data.count(b"\n")
    stop.set()
    s.close()
    print(json.dumps({"sent": sent[0], "replies": max(0, lines - 1)}), flush=True)
    return 0


# ---------------------------------------------------------------- the conductor


def spawn(*args: str, nice: int = 0) -> subprocess.Popen:
    """Start a role; ``nice`` > 0 for the misbehaving clients, whose own speed is not measured:
    on a shared 2-core machine they would otherwise take the daemon's CPU rather than its
    attention, and the bench is about the latter."""
    proc = subprocess.Popen([sys.executable, __file__, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, preexec_fn=(lambda: os.nice(nice)) if nice else None)
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    if line != "ready":
        raise SystemExit(f"bench: role {args[0]} failed to start ({line!r})")
    return proc


def go(proc: subprocess.Popen) -> None:
    assert proc.stdin is not None
    proc.stdin.write("go\n")
    proc.stdin.flush()


def result_of(proc: subprocess.Popen, timeout: float = 120) -> dict:
    assert proc.stdout is not None
    line = proc.stdout.readline()
    return json.loads(line) if line.strip() else {}


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def start_daemon(tmp: Path, link: str) -> tuple[subprocess.Popen, str]:
    sock = str(tmp / "d.sock")
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp / "cfg"), PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "arcball_hid", "run", "--device", f"bench=serial:{link}", "--socket", sock,
         "--state", str(tmp / "state.json"), "--log-level", "warning"], env=env)
    lat.wait_for(lambda: os.path.exists(sock), 20, "the daemon's socket")

    def connected() -> bool:
        with Client(sock) as c:
            return c.status()["devices"][0]["state"] == "connected"

    lat.wait_for(connected, 20, "the daemon to connect to the pty")
    return proc, sock


def plot(results: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rates = sorted({r["rate"] for r in results})
    top = max(kib / 1024 for r in results for _, kib in r["rss"])
    fig, axes = plt.subplots(1, len(rates), figsize=(6 * len(rates), 4), squeeze=False)
    for ax, rate in zip(axes[0], rates):
        offset = 0.0
        for r in (x for x in results if x["rate"] == rate):
            xs = [offset + t for t, _ in r["rss"]]
            ax.plot(xs, [kib / 1024 for _, kib in r["rss"]], label=r["name"])
            offset = xs[-1] + 0.5
        ax.set_title(f"daemon RSS, {rate} Hz input")
        ax.set_xlabel("s (phases back to back)")
        ax.set_ylabel("MiB")
        ax.set_ylim(0, top * 1.15)  # one scale for every rate, with room above the highest line
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="length of each phase (default 8)")
    ap.add_argument("--rates", default="1000,8000", help="input rates, Hz (default 1000,8000)")
    ap.add_argument("--churn", type=int, default=1000, help="churning subscribers per load phase (default 1000)")
    ap.add_argument("--churn-concurrency", type=int, default=20, help="churners connected at once (default 20)")
    ap.add_argument("--stuck", type=int, default=100, help="clients that never read (default 100)")
    ap.add_argument("--nice", type=int, default=19,
                    help="niceness of the misbehaving clients (default 19: on a shared machine their own CPU "
                         "use must not starve the daemon and the good subscribers, whose figures these are)")
    ap.add_argument("--pause-ms", type=int, default=1, help="a monitor wake-up this late is a machine pause")
    ap.add_argument("--plot", type=Path, default=ROOT / "docs" / "load-rss.png", help="RSS plot (PNG)")
    ap.add_argument("--json", type=Path, help="also write every figure to this file")
    args = ap.parse_args()
    rates = [int(r) for r in args.rates.split(",")]
    results = []
    with tempfile.TemporaryDirectory(prefix="abh-load-") as d:
        tmp = Path(d)
        link = str(tmp / "tty")
        dev = spawn("--device", link)
        daemon, sock = start_daemon(tmp, link)
        t0, n = 10_000_000, 0
        try:
            for rate in rates:
                for name, load in (("quiet", False), ("load", True), ("after", False)):
                    seconds = args.seconds if name != "after" else max(2.0, args.seconds / 4)
                    n += 1
                    results.append(phase(name, tmp, daemon, sock, dev, n, rate, seconds, t0, args, load))
                    report(results[-1])
                    t0 += int(seconds * 1e6) + 2_000_000
        finally:
            daemon.terminate()
            daemon.wait(10)
            assert dev.stdin is not None
            dev.stdin.close()
            dev.wait(10)
    plot(results, args.plot)
    print(f"RSS plot: {args.plot}")
    if args.json:
        args.json.write_text(json.dumps(results))
    failed = [f"{r['rate']} Hz {r['name']}" for r in results if r["reports"] != r["written"] or r["lost"]
              or (r["rate"] <= P99_LIMIT_RATE and r["clear"].get("p99", 0) > P99_LIMIT_MS)]
    print("verdict: " + ("every report delivered; good subscribers' pause-free p99 under "
                         f"{P99_LIMIT_MS} ms in every phase at {P99_LIMIT_RATE} Hz" if not failed else f"FAILED in {failed}"))
    return 1 if failed else 0


def phase(name: str, tmp: Path, daemon: subprocess.Popen, sock: str, dev: subprocess.Popen, n: int, rate: int,
          seconds: float, t0_us: int, args: argparse.Namespace, load: bool) -> dict:
    """One phase: the device plays ``seconds`` at ``rate``; with ``load``, the misbehaving clients run."""
    out = str(tmp / f"written{n}.json")
    with Client(sock) as c:
        before = c.status()
    monitors = lat.run_monitors(seconds + 2.5, 1000, args.pause_ms * 1000)
    good = lat.run_collector("daemon", sock, GOOD, seconds + 1.5)
    helpers = []
    if load:
        helpers = [spawn("--churn", sock, str(args.churn), str(args.churn_concurrency), str(seconds), nice=args.nice),
                   spawn("--stuck", sock, str(args.stuck), str(seconds), nice=args.nice),
                   spawn("--flood", sock, str(seconds), nice=args.nice)]
    rss: list[tuple[float, int]] = []
    cpu0, wall0 = lat.cpu_seconds(daemon.pid), time.monotonic()
    for h in helpers:
        go(h)
    assert dev.stdin is not None
    dev.stdin.write(f"{rate} {seconds} {t0_us} {out}\n")
    dev.stdin.flush()
    until = time.monotonic() + seconds + 0.5
    while time.monotonic() < until:
        rss.append((time.monotonic() - wall0, rss_kib(daemon.pid)))
        time.sleep(0.05)
    dev_result = result_of(dev)
    helper_results = [result_of(h) for h in helpers]
    for h in helpers:
        h.wait(30)
    time.sleep(0.3)
    cpu1, wall1 = lat.cpu_seconds(daemon.pid), time.monotonic()
    rss.append((wall1 - wall0, rss_kib(daemon.pid)))
    arrivals = [tuple(a) for a in lat.finish_collector(good)]
    pauses = lat.Pauses([span for m in monitors for span in lat.finish_collector(m)])
    with Client(sock) as c:
        after = c.status()
    written = {("dev", t): ns for t, ns in json.loads(Path(out).read_text())}
    t_range = range(t0_us, t0_us + int(seconds * 1e6) + 1)
    every = lat.latencies(arrivals, written, "dev", t_range)
    clear = lat.latencies(arrivals, written, "dev", t_range, pauses)
    dev_b = next(d for d in before["devices"] if d["name"] == "bench")
    dev_a = next(d for d in after["devices"] if d["name"] == "bench")
    tb, ta = dev_b["transport"], dev_a["transport"]
    srv_b, srv_a = before["server"], after["server"]
    span = (int(wall0 * 1e9), int(wall1 * 1e9))
    return {
        "name": name, "rate": rate, "seconds": seconds, "written": dev_result.get("written", 0),
        "frames_ok": ta.get("frames_ok", 0) - tb.get("frames_ok", 0),
        "lost": ta.get("lost", 0) - tb.get("lost", 0), "corrupt": ta.get("corrupt", 0) - tb.get("corrupt", 0),
        "reports": dev_a["counters"]["reports"] - dev_b["counters"]["reports"],
        "deliveries": len(every), "expected": dev_result.get("written", 0) * GOOD,
        "deliveries_clear": len(clear),
        "all": lat.stats([x for _, x in every]), "clear": lat.stats([x for _, x in clear]),
        "pauses": pauses.summary(*span),
        "cpu_percent": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
        "rss": rss, "helpers": helper_results,
        "server": {k: v - srv_b.get(k, 0) for k, v in srv_a.items() if isinstance(v, int)
                   and k != "max_client_backlog"},
        "clients_after": after["clients"],
        "loadavg": os.getloadavg()[0],
    }


def report(r: dict) -> None:
    def row(s: dict) -> str:
        if not s.get("n"):
            return "no samples"
        return (f"n={s['n']:<7d} p50={s['p50']:.3f} p99={s['p99']:.3f} p99.9={s['p99.9']:.3f} "
                f"max={s['max']:.2f} ms")

    rss = [kib for _, kib in r["rss"]]
    print(f"{r['rate']} Hz, {r['name']} ({r['seconds']:g} s):")
    print(f"  reports written {r['written']}, frames_ok {r['frames_ok']}, device reports {r['reports']}, "
          f"lost {r['lost']}, corrupt {r['corrupt']} -> missed {r['written'] - r['reports']}")
    print(f"  good subscribers ({GOOD}): deliveries {r['deliveries']} of {r['expected']}")
    print(f"    every delivery:  {row(r['all'])}")
    p = r["pauses"]
    print(f"    no pause:        {row(r['clear'])}   (machine: {p['count']} pauses, longest "
          f"{p['longest']:.1f} ms, {100 * p['share']:.1f}% of the time)")
    print(f"  daemon RSS {rss[0] / 1024:.1f} -> max {max(rss) / 1024:.1f} -> end {rss[-1] / 1024:.1f} MiB; "
          f"CPU {r['cpu_percent']:.0f}% of one core; clients left {r['clients_after']}; "
          f"machine load average {r['loadavg']:.1f}")
    if r["helpers"]:
        churn, stuck, flood = r["helpers"]
        s = r["server"]
        print(f"  churn {churn}; stuck {stuck}; flood {flood}")
        print(f"  server: connections +{s.get('connections', 0)}, commands +{s.get('commands', 0)}, "
              f"throttled +{s.get('throttled', 0)}, over_budget +{s.get('over_budget', 0)}, "
              f"too_many_clients +{s.get('too_many_clients', 0)}, conflated +{s.get('conflated', 0)}")


if __name__ == "__main__":
    roles = {"--device": lambda a: device_main(a[0]),
             "--churn": lambda a: churn_main(a[0], int(a[1]), int(a[2]), float(a[3])),
             "--stuck": lambda a: stuck_main(a[0], int(a[1]), float(a[2])),
             "--flood": lambda a: flood_main(a[0], float(a[1]))}
    if len(sys.argv) > 1 and sys.argv[1] in roles:
        sys.exit(roles[sys.argv[1]](sys.argv[2:]))
    sys.exit(main())
