"""The viewer page's latency: from a report written to the device pty until the page has it,
and until the page has applied it to the object, beside a Unix-socket subscriber in the same run.

One real daemon (``arcball-hid run --device bench=serial:PTY --web 127.0.0.1:0``)
reads a pty whose master side this bench plays as the firmware
(``bench_latency.Firmware``: HELLO on request, then input reports at
``--rate`` Hz with button 1 held and steady motion, so every report publishes).
Two subscribers take every message:

* **unix**: ``bench_latency``'s collector process on the Unix socket (stamps
  every ready socket before parsing);
* **page**: the viewer page in Debian's Chromium (headless, Playwright, the
  same flags as the tests), which stamps every message on arrival
  (``onmessage``) and every message it applies to the object on an animation
  frame (``window.arcballView.received`` / ``appliedStamps``).

Clocks: the bench and the collector use ``time.monotonic_ns()``.  The page's
``performance.now()`` counts from its navigation start, which the DevTools
protocol gives in the same clock (``Performance.getMetrics`` ``NavigationStart``,
Chromium's TimeTicks: CLOCK_MONOTONIC on Linux); the page is cross-origin
isolated, so its clock has microsecond resolution.  The bench checks the
mapping: a page clock read from the host must fall between the host's stamps
around that read (``clock check``).

Rows (pause-free: deliveries whose write..arrival span overlapped none of the
pauses that ``bench_latency``'s per-CPU monitors saw, the method of
bench/bench_latency.py; and all):

* unix, page (arrival), page (applied): write -> that, p50/p99;
* ws adds: per report, page arrival minus unix arrival: what the WebSocket
  path (TCP, framing, the browser's network stack and event loop) adds;
* lag: for each message, from its arrival to the frame that applied it (or a
  newer one), in frames of the page's own frame interval; and whether each
  frame applied the newest message that had arrived.

    .venv/bin/python bench/bench_web.py                 # ~25 s
    .venv/bin/python bench/bench_web.py --seconds 3 --rate 1000
"""

from __future__ import annotations

import argparse
import bisect
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT / "tests"))

import bench_latency as bl  # noqa: E402
from arcball_hid.client import Client  # noqa: E402
from helpers.browser import launch, wait_for_js  # noqa: E402


def start_daemon(tmp: Path, link: str) -> tuple[subprocess.Popen, str, str]:
    sock = str(tmp / "d.sock")
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp / "cfg"), PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "arcball_hid", "run", "--device", f"bench=serial:{link}", "--socket", sock,
         "--state", str(tmp / "state.json"), "--log-level", "warning", "--web", "127.0.0.1:0"],
        env=env, stdout=subprocess.DEVNULL,
    )
    bl.wait_for(lambda: os.path.exists(sock), 20, "the daemon's socket")

    def connected() -> bool:
        with Client(sock) as c:
            return c.status()["devices"][0]["state"] == "connected"

    bl.wait_for(connected, 20, "the daemon to connect to the pty")
    with Client(sock) as c:
        url = c.status()["web"]["url"]
    return proc, sock, url


def quantiles(values: list[float]) -> str:
    if not values:
        return "n=0"
    s = sorted(values)
    q = lambda p: s[min(len(s) - 1, int(p * len(s)))]  # noqa: E731
    return f"n={len(s)} p50={q(0.5):.3f} p90={q(0.9):.3f} p99={q(0.99):.3f} max={s[-1]:.3f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rate", type=int, default=1000, help="reports per second (default 1000)")
    ap.add_argument("--seconds", type=float, default=6.0, help="length of the measured stream (default 6)")
    ap.add_argument("--pause-ms", type=int, default=1, help="monitor wake-ups this late are machine pauses")
    args = ap.parse_args()
    n = int(args.rate * args.seconds)
    period_us = 1_000_000 // args.rate
    t0_us = 10_000_000

    with tempfile.TemporaryDirectory(prefix="abh-bench-web-") as d:
        tmp = Path(d)
        master, link = bl.open_pty(tmp, "ttyWEB")
        fw = bl.Firmware("daemon", master)
        proc = None
        pw = browser = None
        try:
            proc, sock, url = start_daemon(tmp, link)
            pw, browser = launch()
            page = browser.new_page(viewport={"width": 480, "height": 360})
            page.goto(url + "?device=bench")
            wait_for_js(page, "window.arcballView && arcballView.connected && arcballView.status")
            cdp = page.context.new_cdp_session(page)
            cdp.send("Performance.enable", {"timeDomain": "timeTicks"})
            metrics = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}
            nav_ns = int(metrics["NavigationStart"] * 1e9)
            inside = 0
            for _ in range(20):
                a = time.monotonic_ns()
                p = nav_ns + int(page.evaluate("performance.now()") * 1e6)
                b = time.monotonic_ns()
                inside += a <= p <= b
            isolated = page.evaluate("crossOriginIsolated")
            listen_s = args.seconds + 3.0
            monitors = bl.run_monitors(listen_s + 2, 1000, args.pause_ms * 1000)
            collector = bl.run_collector("daemon", sock, 1, listen_s)
            t_start = time.monotonic_ns()
            written = bl.play(args.rate, n, t0_us, lambda i: [fw])
            time.sleep(0.5)
            t_end = time.monotonic_ns()
            page_rx = page.evaluate("arcballView.received")
            page_applied = page.evaluate("arcballView.appliedStamps")
            unix = bl.finish_collector(collector)
            pauses = bl.Pauses([span for m in monitors for span in bl.finish_collector(m)])
        finally:
            fw.stop()
            if browser is not None:
                browser.close()
            if pw is not None:
                pw.stop()
            if proc is not None:
                proc.terminate()
                proc.wait(10)

    def page_ns(ms: float) -> int:
        return nav_ns + int(ms * 1e6)

    sent = {t_us: ns for (_, t_us), ns in written.items()}
    unix_at = {t_us: now for t_us, now in unix if t_us in sent}
    rx = {}  # t_us -> (seq, page arrival ns)
    seq_of = {}
    for seq, t, recv_ms, device in page_rx:
        t_us = round(t * 1e6)
        if device == "bench" and t_us in sent:
            rx[t_us] = (seq, page_ns(recv_ms))
            seq_of[seq] = t_us
    applied = [(seq, page_ns(recv), page_ns(frame), page_ns(at)) for seq, recv, frame, at in page_applied
               if seq in seq_of]
    applied.sort(key=lambda a: a[3])
    applied_seqs = [a[0] for a in applied]

    rows: dict[str, dict[str, list[float]]] = {k: {"all": [], "clear": []} for k in
                                               ("unix", "page", "applied", "added", "lag")}
    arrivals_sorted = sorted((ns, seq) for seq, ns in rx.values())
    frame_gaps = [b[2] - a[2] for a, b in zip(applied, applied[1:]) if b[2] > a[2]]
    frame_ns = statistics.median(frame_gaps) if frame_gaps else 0
    for t_us, w in sent.items():
        u = unix_at.get(t_us)
        r = rx.get(t_us)
        if u is not None:
            for key in ("all",) + (("clear",) if not pauses.overlaps(w, u) else ()):
                rows["unix"][key].append((u - w) / 1e6)
        if r is None:
            continue
        seq, r_ns = r
        i = bisect.bisect_left(applied_seqs, seq)  # applied seqs rise: the first frame with it or newer
        a = applied[i] if i < len(applied) else None
        end = a[3] if a is not None else r_ns
        clear = not pauses.overlaps(w, end) and (u is None or not pauses.overlaps(w, u))
        for key in ("all",) + (("clear",) if clear else ()):
            rows["page"][key].append((r_ns - w) / 1e6)
            if u is not None:
                rows["added"][key].append((r_ns - u) / 1e6)
            if a is not None:
                rows["applied"][key].append((a[3] - w) / 1e6)
                if frame_ns:
                    rows["lag"][key].append((a[3] - r_ns) / frame_ns)
    # Did each frame apply the newest message that had arrived before it?
    stale = 0
    for seq, _recv, _frame, at in applied:
        j = bisect.bisect_right(arrivals_sorted, (at, 1 << 62)) - 1
        if j >= 0 and arrivals_sorted[j][1] > seq:
            stale += 1
    summary = pauses.summary(t_start, t_end)

    print(f"bench_web: {args.rate} Hz for {args.seconds:g} s ({n} reports); page cross-origin isolated: {isolated}; "
          f"clock check: page clock between the host's stamps in {inside}/20 reads")
    print(f"pauses: {summary['count']} (longest {summary['longest']:.1f} ms, {100 * summary['share']:.1f} % of "
          f"the time); messages at the page {len(rx)}/{n}, at the unix subscriber {len(unix_at)}/{n}; "
          f"frames {len(applied)} (interval {frame_ns / 1e6:.2f} ms)")
    names = {"unix": "unix subscriber, write -> recv (ms)", "page": "page, write -> onmessage (ms)",
             "applied": "page, write -> applied on a frame (ms)", "added": "ws adds: page onmessage - unix recv (ms)",
             "lag": "page lag: onmessage -> applied (frames)"}
    for key, title in names.items():
        print(f"  {title}")
        print(f"    no pause: {quantiles(rows[key]['clear'])}")
        print(f"    all:      {quantiles(rows[key]['all'])}")
    print(f"  frames that drew an older message than the newest arrived: {stale} of {len(applied)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
