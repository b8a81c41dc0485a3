"""spnav latency: from a report written to the device pty until a libspnav client's ``spnav_poll_event`` returns it.

One real daemon (``python -m arcball_hid run`` with ``[spnav] enabled`` and the
device ``serial:PTY``, profile ``mouse``, no filter)
and, on the same reports in the same run, two receivers in their own
processes:

* **socket**: a subscriber on the daemon's Unix socket (bench_latency.py's
  collector: it stamps every ready socket at ``recv``, then parses);
* **spnav**: a C program linked with the real libspnav (``-lspnav -lm``),
  connected with ``spnav_open()`` through ``SPNAV_SOCKET``, that waits with
  ``select`` on ``spnav_fd()`` and stamps each event as ``spnav_poll_event``
  returns it (``clock_gettime(CLOCK_MONOTONIC)``, the clock of Python's
  ``time.monotonic_ns()``).

The bench plays the firmware itself (bench_latency.Firmware: a HELLO on
request, then reports with button 1 held and steady motion, so every report
publishes) at ``--rate`` (1 kHz), for ``--seconds``.  A motion event carries
no device time, only ``period`` (device milliseconds since the client's last
motion event), so the probe's events are placed by adding up the periods
from the device's first published orientation (a connection starts a new
time base there; the socket subscriber says which report that was): the sum
so far is each event's device millisecond; at 1 kHz one millisecond is one
report.  An event that merged several reports (a client
behind) counts for the newest.  Latency = (stamp) - (time just before that
report's ``os.write``).

Pauses: one monitor per CPU (bench_latency's) notes every wake-up over 1 ms
late; the "no pause" rows leave out deliveries whose span overlapped a
machine pause.  **added** is per report that both receivers got with no
pause: spnav minus socket, i.e. what the spnav path costs beyond a socket
subscriber (the goal: under 1 ms at p99).

    .venv/bin/python bench/bench_spnav.py                 # about 20 s
    .venv/bin/python bench/bench_spnav.py --seconds 5
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

_spec = importlib.util.spec_from_file_location("bench_latency", Path(__file__).with_name("bench_latency.py"))
lat = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(lat)

PROBE_C = r"""
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <sys/select.h>
#include <spnav.h>
/* probe SECONDS: print "ready", then every event as "ns type period rx" once SECONDS are over. */
int main(int argc, char **argv)
{
    double seconds = argc > 1 ? atof(argv[1]) : 10.0;
    size_t cap = 1 << 21, n = 0;
    long long *ns = malloc(cap * sizeof *ns);
    int *kind = malloc(cap * sizeof *kind), *period = malloc(cap * sizeof *period), *rx = malloc(cap * sizeof *rx);
    struct timespec ts;
    long long end;
    spnav_event ev;
    if (!ns || !kind || !period || !rx || spnav_open() == -1) return 1;
    printf("ready %d\n", spnav_protocol());
    fflush(stdout);
    clock_gettime(CLOCK_MONOTONIC, &ts);
    end = ts.tv_sec * 1000000000LL + ts.tv_nsec + (long long)(seconds * 1e9);
    for (;;) {
        fd_set rd;
        struct timeval tv = {0, 50000};
        int fd = spnav_fd();
        FD_ZERO(&rd);
        FD_SET(fd, &rd);
        select(fd + 1, &rd, NULL, NULL, &tv);
        while (spnav_poll_event(&ev)) {
            clock_gettime(CLOCK_MONOTONIC, &ts);
            if (n < cap) {
                ns[n] = ts.tv_sec * 1000000000LL + ts.tv_nsec;
                kind[n] = ev.type;
                period[n] = ev.type == SPNAV_EVENT_MOTION ? (int)ev.motion.period : 0;
                rx[n] = ev.type == SPNAV_EVENT_MOTION ? ev.motion.rx | ev.motion.ry | ev.motion.rz : 0;
                n++;
            }
        }
        clock_gettime(CLOCK_MONOTONIC, &ts);
        if (ts.tv_sec * 1000000000LL + ts.tv_nsec > end) break;
    }
    for (size_t i = 0; i < n; i++) printf("%lld %d %d %d\n", ns[i], kind[i], period[i], rx[i]);
    return 0;
}
"""


def build_probe(tmp: Path) -> Path:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None or not Path("/usr/include/spnav.h").exists():
        raise SystemExit("bench: needs a C compiler and libspnav-dev (scripts/install-test-deps.sh)")
    src, exe = tmp / "probe.c", tmp / "probe"
    src.write_text(PROBE_C)
    subprocess.run([cc, "-O2", "-std=c99", str(src), "-o", str(exe), "-lspnav", "-lm"], check=True)
    return exe


def start_daemon(tmp: Path, link: str) -> tuple[subprocess.Popen, str, str]:
    sock, spnav = str(tmp / "d.sock"), str(tmp / "spnav.sock")
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp / "cfg"), XDG_RUNTIME_DIR=str(tmp), PYTHONPATH=str(ROOT))
    # The mouse profile (drag while button 1 is held) without the 1-euro filter and dead band:
    # no rest timeout and no filter settling falls due between reports, so no orientation is
    # stamped with the runner's estimate of the device's time (which a machine pause makes run
    # ahead of the queued reports), and the periods add up to the device time exactly, as the
    # placement below needs.  Both receivers see the same orientations.
    config = tmp / "bench.toml"
    config.write_text(f'[spnav]\nenabled = true\n\n[[device]]\nname = "bench"\nurl = "serial:{link}"\n'
                      f'profile = "mouse"\n[device.filter]\nenabled = false\ndead_band = 0\n')
    proc = subprocess.Popen(
        [sys.executable, "-m", "arcball_hid", "run", "--config", str(config),
         "--socket", sock, "--state", str(tmp / "state.json"), "--log-level", "warning"], env=env)
    lat.wait_for(lambda: os.path.exists(sock) and os.path.exists(spnav), 20, "the daemon's sockets")

    def connected() -> bool:
        with lat.Client(sock) as c:
            return c.status()["devices"][0]["state"] == "connected"

    lat.wait_for(connected, 20, "the daemon to connect to the pty")
    return proc, sock, spnav


def spnav_arrivals(lines: list[str], anchor_ms: int) -> list[tuple[int, int]]:
    """[(t_us, stamp ns)] of the probe's moving motion events.  A device's first orientation after
    it connects starts a new time base (no event spans the time before it), so each event's
    device millisecond is that orientation's (``anchor_ms``) plus the periods so far."""
    out = []
    ms = anchor_ms
    for line in lines:
        stamp, kind, period, moved = (int(v) for v in line.split())
        if kind != 1:  # SPNAV_EVENT_MOTION
            continue
        ms += period
        if moved:
            out.append((ms * 1000, stamp))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of the run (default 10)")
    ap.add_argument("--rate", type=int, default=1000, help="reports per second (default 1000)")
    ap.add_argument("--pause-ms", type=int, default=1, help="a monitor wake-up this late is a machine pause")
    args = ap.parse_args()
    if 1_000_000 % args.rate or args.rate > 1000:
        raise SystemExit("bench: --rate must divide 1000000 and be at most 1000 (one report per ms or fewer)")
    period_us = 1_000_000 // args.rate
    n = int(args.rate * args.seconds)
    t0 = 10_000_000
    with tempfile.TemporaryDirectory(prefix="abh-spnav-") as d:
        tmp = Path(d)
        probe_exe = build_probe(tmp)
        master, link = lat.open_pty(tmp, "ttyDAEMON")
        fw = lat.Firmware("daemon", master)
        proc = None
        try:
            proc, sock, spnav_sock = start_daemon(tmp, link)
            listen_s = args.seconds + 3.0
            col = lat.run_collector("daemon", sock, 1, listen_s)
            probe = subprocess.Popen([str(probe_exe), str(listen_s)], stdout=subprocess.PIPE, text=True,
                                     env={"SPNAV_SOCKET": spnav_sock})
            ready = probe.stdout.readline().split()
            if ready[:1] != ["ready"]:
                raise SystemExit("bench: the libspnav probe failed to start")
            monitors = lat.run_monitors(listen_s + 1.0, 1000, args.pause_ms * 1000)
            t_start = time.monotonic_ns()
            written = lat.play(args.rate, n, t0, lambda i: (fw,))
            t_end = time.monotonic_ns()
            socket_arrivals = lat.finish_collector(col)
            out, _ = probe.communicate(timeout=60)
            pauses = lat.Pauses([span for m in monitors for span in json.loads(m.communicate(timeout=60)[0])])
            status = lat.daemon_status(sock)
        finally:
            fw.stop()
            if proc is not None:
                proc.terminate()
                proc.wait(10)
    last_t = t0 + (n - 1) * period_us
    # The first orientation the device published, as the socket subscriber saw it: the anchor.
    first_t = min(t for t, _ in socket_arrivals)
    spnav = spnav_arrivals(out.splitlines(), first_t // 1000)
    t_range = range(t0, last_t + 1)
    rows = {}
    for name, arrivals in (("socket", socket_arrivals), ("spnav", spnav)):
        all_ = lat.latencies(arrivals, written, "daemon", t_range)
        clear = lat.latencies(arrivals, written, "daemon", t_range, pauses)
        rows[name] = (all_, clear)
    sock_clear = {t: ms for t, ms in rows["socket"][1]}
    added = [ms - sock_clear[t] for t, ms in rows["spnav"][1] if t in sock_clear]
    p = pauses.summary(t_start, t_end)
    print(f"bench_spnav: {n} reports at {args.rate} Hz over {args.seconds:g} s; protocol {ready[1]}; "
          f"machine pauses: {p['count']} (longest {p['longest']:.1f} ms, {100 * p['share']:.1f} % of the time)")
    print(f"daemon counters: reports {status['counters']['reports']}, published {status['counters']['published']}")
    print("| receiver | deliveries | p50 ms | p90 ms | p99 ms | p99.9 ms | max ms |")
    print("|---|---|---|---|---|---|---|")

    def row(label, samples):
        s = lat.stats(samples)
        if not s["n"]:
            print(f"| {label} | 0 | | | | | |")
            return
        print(f"| {label} | {s['n']} | {s['p50']:.3f} | {s['p90']:.3f} | {s['p99']:.3f} | {s['p99.9']:.3f} | "
              f"{s['max']:.3f} |")

    for name in ("socket", "spnav"):
        row(f"{name}, all", [ms for _, ms in rows[name][0]])
        row(f"{name}, no pause", [ms for _, ms in rows[name][1]])
    row("added (spnav - socket, per report, no pause)", added)
    s = lat.stats(added)
    if s["n"]:
        verdict = "met" if s["p99"] < 1.0 else "NOT met"
        print(f"goal: under 1 ms added at p99 -> {verdict} ({s['p99']:.3f} ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
