"""Daemon latency: from a report written by the "firmware" to the pty until a subscriber has it.

Two systems run side by side for the whole bench, each on its own real pty
and each with its own subscriber process (8 clients at 1 kHz):

* **floor**: a plain byte relay (a subprocess: ``select`` on the pty,
  ``os.read``, ``send`` the bytes to every client) - the least any daemon on
  this machine can do;
* **daemon**: the real ``python -m arcball_hid run --device serial:PTY``
  (serial source -> frame decoder -> HID decoder -> pipeline -> Arcball ->
  JSON -> socket).

One pause monitor per CPU runs beside them through the first two phases: a
process pinned to that CPU that only sleeps 1 ms at a time and notes every
wake-up over ``--pause-ms`` (1) late, as the span from going to sleep to
waking (so a pause is placed to within 1 ms, and a little more is left out
than the pause itself).  Virtual machines are paused by their host, often
every vCPU at once, for milliseconds to a good part of a second (a bare sleep
loop shows it with nothing else running; each phase prints what it saw), and no process
on the machine, the relay included, can deliver a report written during a pause
before the pause ends.  Each phase prints the pauses it saw, and its
percentiles once more over the deliveries whose span (write to recv) overlapped
none: what the systems themselves add.

Phases, all in one run:

1. **ABAB**: alternating trials of ``--trial-ms`` (relay, daemon, relay,
   daemon, ...), each system alone on the machine during its trial, so the
   machine's pauses (tens of ms, see above) fall on both alike.
   Pooled p50/p90/p99/p99.9/max per system and the ratio daemon/floor.
2. **paired**: every report is written to both ptys at once (the order of the
   two writes alternates), so both systems see the same machine; both systems
   and both collectors compete for the 2 cores, so the p50s are higher than in
   ABAB.  Also, per report that no delivery of either saw a pause in: the
   daemon's last delivery minus the relay's, i.e. what the daemon adds.
3. **backlog**: bursts of ``--backlog`` (150) reports in one write, what a
   150 ms pause leaves queued at 1 kHz, to each system in turn: the time until
   every client has the burst's last report.  After a pause the relay forwards
   bytes while the daemon decodes, feeds and encodes every report, so this is
   where the daemon's own tail after a pause comes from.
4. **load**: the daemon at 8 kHz with 32 full-rate subscribers: every input
   report must arrive (transport and device counters against the frames
   written), and the daemon's CPU use (utime + stime from /proc).

The bench plays the firmware itself (``framing.Encoder`` and
``firmware_sim.models.Trackball`` for the descriptor and the report packing,
button 1 held and steady motion so every report publishes) on the master side
of each pty, answering GET_DESCRIPTOR with a HELLO, so it knows the exact
instant each report is written: report i carries ``t_us`` = t0 + i * period,
and the subscriber's ``t`` maps back to the write.  Latency = (time the
subscriber's ``recv`` returned) - (time just before that pty's ``os.write``),
both ``time.monotonic_ns()`` (one clock for every process on Linux).  The
collectors stamp every ready socket before parsing any, and find ``seq`` and
``t`` with a regular expression, so their own work does not count.  The
1 kHz writer sleeps to each report's deadline; the 8 kHz writer writes the 8
reports of each millisecond together (sleeping 125 us at a time would need a
spinning core on this shared 2-core machine).

    .venv/bin/python bench/bench_latency.py            # ~45 s
    .venv/bin/python bench/bench_latency.py --trials 4 --trial-ms 500 --paired-seconds 2 --load-seconds 2
    .venv/bin/python bench/bench_latency.py --dump samples.json   # every sample and pause, for a closer look
"""

from __future__ import annotations

import argparse
import bisect
import contextlib
import json
import os
import re
import selectors
import socket
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
import tty
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from arcball_hid import framing  # noqa: E402
from arcball_hid.client import Client  # noqa: E402
from firmware_sim.models import Trackball  # noqa: E402

RELAY = textwrap.dedent(
    """
    import os, select, socket, sys
    tty_path, sock_path = sys.argv[1], sys.argv[2]
    fd = os.open(tty_path, os.O_RDWR | os.O_NOCTTY)
    import tty; tty.setraw(fd)
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM); srv.bind(sock_path); srv.listen(64)
    os.write(fd, GET_DESCRIPTOR)
    clients = []
    print("ready", flush=True)
    while True:
        r, _, _ = select.select([fd, srv], [], [])
        if srv in r:
            c, _ = srv.accept(); clients.append(c)
        if fd in r:
            data = os.read(fd, 65536)
            if not data:
                break
            for c in clients:
                c.sendall(data)
    """
)


class Firmware:
    """The device side of one pty: HELLO on request, input reports when ``write`` is called."""

    def __init__(self, name: str, master: int) -> None:
        self.name = name
        self.master = master
        self.model = Trackball(cpi=800)
        self.encoder = framing.Encoder()
        self.lock = threading.Lock()
        self.hellos = 0
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._answer, daemon=True)
        self._reader.start()

    def _answer(self) -> None:
        decoder = framing.Decoder(track_sequence=False, direction="host_to_device")  # the host's requests
        sel = selectors.DefaultSelector()
        sel.register(self.master, selectors.EVENT_READ)
        while not self._stop.is_set():
            if not sel.select(0.1):
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            decoder.receive_data(data)
            for event in decoder.events_received():
                if isinstance(event, framing.DescriptorRequest):
                    with self.lock:
                        frame = self.encoder.hello(0, self.model.descriptor, self.model.name, 0x1234,
                                                   self.model.product_id)
                        os.write(self.master, frame)
                        self.hellos += 1

    def write(self, reports: list[tuple[int, bytes]]) -> int:
        """Write these (t_us, report) frames in one ``os.write``; returns the time just before it."""
        with self.lock:
            data = b"".join(self.encoder.input_report(t & 0xFFFFFFFF, r) for t, r in reports)
            now = time.monotonic_ns()
            os.write(self.master, data)
        return now

    def stop(self) -> None:
        self._stop.set()


def play(rate_hz: int, n: int, t0_us: int, route, batch: int = 1) -> dict[tuple[str, int], int]:
    """Write n reports at rate_hz, ``batch`` per write; report i goes to each Firmware in ``route(i)``,
    in that order.  Returns {(firmware name, t_us): write time ns}."""
    period_us = 1_000_000 // rate_hz
    model = Trackball(cpi=800)
    written: dict[tuple[str, int], int] = {}
    start = time.monotonic_ns() + 20_000_000
    for i0 in range(0, n, batch):
        due = start + i0 * period_us * 1000
        delay = (due - time.monotonic_ns()) / 1e9
        if delay > 0:
            time.sleep(delay)
        # Button 1 held, steady motion: every report moves the ball, so every report publishes.
        reports = [(t0_us + i * period_us, model.pack((3, 1 if i % 2 else 0), 1)) for i in range(i0, min(n, i0 + batch))]
        for fw in route(i0):
            now = fw.write(reports)
            for t_us, _ in reports:
                written[(fw.name, t_us)] = now
    return written


def collect(socks: list[socket.socket], parse, until_ns: int, per_line: bool) -> list[int]:
    """Read every socket until ``until_ns``; return latencies (ns) from ``parse(chunk)->[(t_us, ...)]``."""
    sel = selectors.DefaultSelector()
    buffers = {}
    for s in socks:
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ)
        buffers[s] = bytearray() if per_line else framing.Decoder()
    arrivals: list[tuple[int, int]] = []  # (t_us, recv ns)
    while time.monotonic_ns() < until_ns:
        # Every ready socket is read (and stamped) before any is parsed: parsing a backlog
        # of hundreds of lines or frames takes milliseconds, which must not count against
        # the sockets read after it.
        received = []
        for key, _ in sel.select(0.05):
            s = key.fileobj
            try:
                data = s.recv(1 << 20)
            except BlockingIOError:
                continue
            received.append((s, data, time.monotonic_ns()))
        for s, data, now in received:
            if not data:
                sel.unregister(s)
                continue
            for t_us in parse(buffers[s], data):
                arrivals.append((t_us, now))
    sel.close()
    return arrivals


# The two fields the bench needs, found without parsing the whole line: after a pause a
# backlog of hundreds of lines arrives at once, and json.loads on each would delay the
# next recv, i.e. put the collector's own cost into the daemon's tail.
ORIENTATION_SEQ_T = re.compile(rb'"type":"orientation",[^\n]*?"seq":(\d+),"t":([0-9.eE+-]+)')


def parse_lines(buf: bytearray, data: bytes) -> list[int]:
    buf += data
    end = buf.rfind(b"\n") + 1
    out = [round(float(t) * 1e6) for seq, t in ORIENTATION_SEQ_T.findall(buf, 0, end) if seq != b"0"]
    del buf[:end]
    return out


def parse_frames(decoder: framing.Decoder, data: bytes) -> list[int]:
    decoder.receive_data(data)
    return [e.t_us for e in decoder.events_received() if isinstance(e, framing.InputReport)]


def latencies(arrivals, written: dict[tuple[str, int], int], name: str, t_range: range,
              pauses: Pauses | None = None) -> list[tuple[int, float]]:
    """[(t_us, latency ms)] of the deliveries of reports written to ``name`` with t_us in ``t_range``;
    with ``pauses``, only those whose write..recv span overlapped none of them."""
    out = []
    for t_us, now in arrivals:
        sent = written.get((name, t_us))
        if sent is not None and t_us in t_range:
            if pauses is None or not pauses.overlaps(sent, now):
                out.append((t_us, (now - sent) / 1e6))
    return out


BURST_GAP_S = 0.2  # backlog phase: quiet time after each burst, so bursts never queue behind each other

QUANTILES = (("p50", 0.50), ("p90", 0.90), ("p99", 0.99), ("p99.9", 0.999))


def stats(lat_ms: list[float]) -> dict[str, float]:
    if not lat_ms:
        return {"n": 0}
    lat = sorted(lat_ms)
    out: dict[str, float] = {"n": len(lat)}
    for name, q in QUANTILES:
        out[name] = lat[min(len(lat) - 1, int(q * len(lat)))]
    out["max"] = lat[-1]
    return out


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def open_pty(tmp: Path, name: str) -> tuple[int, str]:
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    link = tmp / name
    link.symlink_to(os.ttyname(slave))
    # Keep the slave open here too, so the line discipline stays raw between readers.
    return master, str(link)


def wait_for(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.02)
    raise SystemExit(f"bench: timed out waiting for {what}")


def run_collector(mode: str, sock: str, n: int, seconds: float) -> subprocess.Popen:
    """Start the receiving side in its own process (so the writer never waits for its GIL)."""
    proc = subprocess.Popen([sys.executable, __file__, "--collect", mode, sock, str(n), str(seconds)],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline().strip()
    if line != "ready":
        raise SystemExit(f"bench: collector failed to start ({line!r})")
    return proc


def finish_collector(proc: subprocess.Popen) -> object:
    out, _ = proc.communicate(timeout=60)
    return json.loads(out)


def collector_main(mode: str, sock: str, n: int, seconds: float) -> int:
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.connect(sock)
        if mode != "relay":
            s.sendall(b'{"cmd":"subscribe"}\n')
        socks.append(s)
    time.sleep(0.3)
    for s in socks:  # drop the hello, the ok and the initial state
        s.setblocking(False)
        with contextlib.suppress(BlockingIOError):  # raised once the socket is drained: the goal
            while s.recv(1 << 20):
                continue
    print("ready", flush=True)
    until = time.monotonic_ns() + int(seconds * 1e9)
    if mode == "count":
        lines = [0] * n
        sel = selectors.DefaultSelector()
        for i, s in enumerate(socks):
            sel.register(s, selectors.EVENT_READ, i)
        while time.monotonic_ns() < until:
            for key, _ in sel.select(0.05):
                try:
                    data = key.fileobj.recv(1 << 20)
                except BlockingIOError:
                    continue
                lines[key.data] += data.count(b"\n")
        print(json.dumps(lines))
        return 0
    arrivals = collect(socks, parse_frames if mode == "relay" else parse_lines, until, per_line=mode != "relay")
    print(json.dumps(arrivals))
    return 0


def monitor_main(cpu: int, seconds: float, step_us: int, threshold_us: int) -> int:
    """On CPU ``cpu`` alone, sleep ``step_us`` at a time for ``seconds``; print every wake-up late by
    over ``threshold_us`` as [start ns, end ns].  This process does nothing else, so a late wake-up
    is that CPU not running it: on the VMs seen here the host pauses the vCPUs, mostly both at once,
    for 1-130 ms at a time, most often at multiples of 100 ms."""
    with contextlib.suppress(OSError):  # a CPU set smaller than os.cpu_count(): watch where we are
        os.sched_setaffinity(0, {cpu})
    print("ready", flush=True)
    pauses = []
    step, limit = step_us / 1e6, (step_us + threshold_us) * 1000
    until = time.monotonic_ns() + int(seconds * 1e9)
    now = time.monotonic_ns()
    while now < until:
        before = now
        time.sleep(step)
        now = time.monotonic_ns()
        if now - before > limit:
            pauses.append((before, now))
    print(json.dumps(pauses))
    return 0


def run_monitors(seconds: float, step_us: int, threshold_us: int) -> list[subprocess.Popen]:
    """One pause monitor per CPU (a pause of one vCPU alone stalls whatever runs there)."""
    procs = []
    for cpu in sorted(os.sched_getaffinity(0)):
        proc = subprocess.Popen([sys.executable, __file__, "--monitor", str(cpu), str(seconds), str(step_us),
                                 str(threshold_us)], stdout=subprocess.PIPE, text=True)
        assert proc.stdout is not None
        if proc.stdout.readline().strip() != "ready":
            raise SystemExit("bench: a pause monitor failed to start")
        procs.append(proc)
    return procs


class Pauses:
    """The machine's pauses seen by the monitor, to ask whether a delivery overlapped one."""

    def __init__(self, spans: list[tuple[int, int]]) -> None:
        merged: list[list[int]] = []  # the union: the monitors' pauses overlap when both CPUs stop
        for a, b in sorted((int(a), int(b)) for a, b in spans):
            if merged and a <= merged[-1][1]:
                merged[-1][1] = max(merged[-1][1], b)
            else:
                merged.append([a, b])
        self.spans = [(a, b) for a, b in merged]
        self.starts = [a for a, _ in self.spans]

    def overlaps(self, start_ns: int, end_ns: int) -> bool:
        i = bisect.bisect_right(self.starts, end_ns) - 1  # the last pause that began by end_ns
        while i >= 0:
            a, b = self.spans[i]
            if b >= start_ns:
                return True
            if b < start_ns - 1_000_000_000:  # pauses are short: nothing further back can reach
                return False
            i -= 1
        return False

    def summary(self, t0_ns: int, t1_ns: int) -> dict[str, float]:
        """Pauses within [t0_ns, t1_ns]: how many, the longest (ms), the share of the time paused."""
        inside = [(b - a) / 1e6 for a, b in self.spans if a >= t0_ns and b <= t1_ns]
        return {"count": len(inside), "seconds": (t1_ns - t0_ns) / 1e9, "longest": max(inside, default=0.0),
                "share": sum(inside) / ((t1_ns - t0_ns) / 1e6) if t1_ns > t0_ns else 0.0}


def start_relay(tmp: Path, link: str) -> tuple[subprocess.Popen, str]:
    sock_path = str(tmp / "relay.sock")
    code = "GET_DESCRIPTOR = " + repr(framing.Encoder().descriptor_request()) + "\n" + RELAY
    relay = subprocess.Popen([sys.executable, "-c", code, link, sock_path], stdout=subprocess.PIPE, text=True)
    assert relay.stdout is not None
    if relay.stdout.readline().strip() != "ready":
        raise SystemExit("bench: the relay failed to start")
    return relay, sock_path


def start_daemon(tmp: Path, link: str) -> tuple[subprocess.Popen, str]:
    sock = str(tmp / "d.sock")
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp / "cfg"), PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "arcball_hid", "run", "--device", f"bench=serial:{link}", "--socket", sock,
         "--state", str(tmp / "state.json"), "--log-level", "warning"],
        env=env,
    )
    wait_for(lambda: os.path.exists(sock), 20, "the daemon's socket")

    def connected() -> bool:
        with Client(sock) as c:
            return c.status()["devices"][0]["state"] == "connected"

    wait_for(connected, 20, "the daemon to connect to the pty")
    return proc, sock


def daemon_status(sock: str) -> dict:
    with Client(sock) as c:
        return c.status()["devices"][0]


def load_phase(sock: str, pid: int, fw: Firmware, rate: int, seconds: float, subs: int, t0: int) -> dict:
    col = run_collector("count", sock, subs, seconds + 1.5)
    before = daemon_status(sock)
    cpu0, wall0 = cpu_seconds(pid), time.monotonic()
    written = play(rate, int(rate * seconds), t0, lambda i: (fw,), batch=max(1, rate // 1000))
    time.sleep(0.5)
    cpu1, wall1 = cpu_seconds(pid), time.monotonic()
    after = daemon_status(sock)
    lines = finish_collector(col)
    tb, ta = before["transport"], after["transport"]
    return {
        "written": len(written),
        "frames_ok": ta.get("frames_ok", 0) - tb.get("frames_ok", 0),
        "lost": ta.get("lost", 0) - tb.get("lost", 0),
        "corrupt": ta.get("corrupt", 0) - tb.get("corrupt", 0),
        "reports": after["counters"]["reports"] - before["counters"]["reports"],
        "published": after["counters"]["published"] - before["counters"]["published"],
        "cpu_percent": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
        "lines_min": min(lines),
        "lines_max": max(lines),
    }


def added_per_report(floor, daemon, floor_clear, daemon_clear) -> list[float]:
    """Per report of the paired phase that no delivery of either system saw a pause in:
    the daemon's last delivery minus the relay's (ms), i.e. what the daemon adds."""
    def worst(samples):
        out: dict[int, float] = {}
        for t, lat in samples:
            out[t] = max(lat, out.get(t, 0.0))
        return out

    def count(samples):
        out: dict[int, int] = {}
        for t, _ in samples:
            out[t] = out.get(t, 0) + 1
        return out

    wf, wd = worst(floor), worst(daemon)
    nf, nd, cf, cd = count(floor), count(daemon), count(floor_clear), count(daemon_clear)
    return [wd[t] - wf[t] for t in wd if t in wf and cf.get(t) == nf[t] and cd.get(t) == nd[t]]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=10, help="ABAB trials per system (default 10)")
    ap.add_argument("--trial-ms", type=int, default=1000, help="length of one trial (default 1000)")
    ap.add_argument("--paired-seconds", type=float, default=5.0, help="length of the paired phase (default 5)")
    ap.add_argument("--load-seconds", type=float, default=5.0, help="length of the 8 kHz phase (default 5)")
    ap.add_argument("--subscribers", type=int, default=8)
    ap.add_argument("--load-subscribers", type=int, default=32)
    ap.add_argument("--rate", type=int, default=1000)
    ap.add_argument("--load-rate", type=int, default=8000)
    ap.add_argument("--pause-ms", type=int, default=1,
                    help="a wake-up of the pause monitor this much later than asked is a machine pause; "
                         "deliveries overlapping one are left out of the 'no pause' rows (default 1)")
    ap.add_argument("--backlog", type=int, default=150,
                    help="backlog phase: reports per burst, written in one write (default 150)")
    ap.add_argument("--backlog-bursts", type=int, default=10, help="backlog phase: bursts per system (default 10)")
    ap.add_argument("--monitor-step-us", type=int, default=1000,
                    help="the pause monitors' sleep: a pause is placed to within this (default 1000; 0: no "
                         "monitors).  Shorter costs the systems measured: the monitors' wake-ups take "
                         "CPU from the daemon and show in its percentiles")
    ap.add_argument("--dump", type=Path, metavar="FILE", help="also write every sample and pause to FILE (JSON)")
    args = ap.parse_args()
    period_us = 1_000_000 // args.rate
    trial_n = args.rate * args.trial_ms // 1000
    trial_span = trial_n * period_us + 100_000  # device time of one trial plus a gap
    t_abab = 10_000_000
    t_paired = t_abab + 2 * args.trials * trial_span + 1_000_000
    paired_n = int(args.rate * args.paired_seconds)
    t_backlog = t_paired + paired_n * period_us + 1_000_000
    burst_span = args.backlog * period_us + 100_000
    t_load = t_backlog + 2 * args.backlog_bursts * burst_span + 1_000_000
    listen_s = (2 * args.trials * (args.trial_ms / 1000 + 0.05) + args.paired_seconds
                + 2 * args.backlog_bursts * (BURST_GAP_S + 0.03) + 2.0)

    with tempfile.TemporaryDirectory(prefix="abh-bench-") as d:
        tmp = Path(d)
        (master_a, link_a), (master_b, link_b) = open_pty(tmp, "ttyRELAY"), open_pty(tmp, "ttyDAEMON")
        fw_relay, fw_daemon = Firmware("floor", master_a), Firmware("daemon", master_b)
        relay = proc = None
        try:
            relay, relay_sock = start_relay(tmp, link_a)
            proc, sock = start_daemon(tmp, link_b)
            col_relay = run_collector("relay", relay_sock, args.subscribers, listen_s)
            col_daemon = run_collector("daemon", sock, args.subscribers, listen_s)
            monitors = run_monitors(listen_s, args.monitor_step_us, args.pause_ms * 1000) if args.monitor_step_us else []
            written: dict[tuple[str, int], int] = {}
            abab_ns = [time.monotonic_ns()]
            for k in range(2 * args.trials):  # ABAB: floor, daemon, floor, daemon, ...
                fw = fw_relay if k % 2 == 0 else fw_daemon
                written.update(play(args.rate, trial_n, t_abab + k * trial_span, lambda i, fw=fw: (fw,)))
            abab_ns.append(time.monotonic_ns())
            pair = ((fw_relay, fw_daemon), (fw_daemon, fw_relay))
            paired_ns = [time.monotonic_ns()]
            written.update(play(args.rate, paired_n, t_paired, lambda i: pair[i % 2]))
            paired_ns.append(time.monotonic_ns())
            for k in range(2 * args.backlog_bursts):  # backlog: floor, daemon, floor, ...
                fw = fw_relay if k % 2 == 0 else fw_daemon
                written.update(play(args.rate, args.backlog, t_backlog + k * burst_span, lambda i, fw=fw: (fw,),
                                    batch=args.backlog))
                time.sleep(BURST_GAP_S)
            relay_arrivals = [tuple(a) for a in finish_collector(col_relay)]
            daemon_arrivals = [tuple(a) for a in finish_collector(col_daemon)]
            pauses = Pauses([span for m in monitors for span in finish_collector(m)])
            relay.kill()
            relay.wait()
            relay = None
            load = load_phase(sock, proc.pid, fw_daemon, args.load_rate, args.load_seconds,
                              args.load_subscribers, t0=t_load)
        finally:
            for p in (relay, proc):
                if p is not None:
                    p.terminate()
                    p.wait(10)
            fw_relay.stop()
            fw_daemon.stop()

    if args.dump:  # every sample, for a closer look at a tail: [t_us, recv ns], [name, t_us, write ns]
        args.dump.write_text(json.dumps({"relay": relay_arrivals, "daemon": daemon_arrivals, "pauses": pauses.spans,
                                         "written": [[k[0], k[1], v] for k, v in written.items()]}))
    abab = range(t_abab, t_paired)
    paired = range(t_paired, t_backlog)
    backlog_done = {"floor": [], "daemon": []}  # per burst: write -> every client has its last report, ms
    for name, arrivals in (("floor", relay_arrivals), ("daemon", daemon_arrivals)):
        last_t = {t_backlog + k * burst_span + (args.backlog - 1) * period_us for k in range(2 * args.backlog_bursts)}
        done: dict[int, int] = {}
        for t_us, now in arrivals:
            if t_us in last_t and (name, t_us) in written:
                done[t_us] = max(now, done.get(t_us, 0))
        backlog_done[name] = sorted((now - written[(name, t)]) / 1e6 for t, now in done.items())

    def row(name: str, s: dict, floor: dict | None = None) -> str:
        if not s.get("n"):
            return f"  {name:<20} no samples"
        cells = "  ".join(f"{q}={s[q]:.3f}" for q, _ in QUANTILES)
        text = f"  {name:<20} n={s['n']:<6d} {cells}  max={s['max']:.2f} ms"
        if floor and floor.get("n"):
            text += "\n  " + " " * 20 + " ratio to floor: " + "  ".join(
                f"{q} x{s[q] / floor[q]:.2f}" for q, _ in QUANTILES)
        return text

    def phase(name: str, span: list[int], t_range: range) -> tuple[list, list, list, list]:
        """Print one phase's rows, over every delivery and clear of the machine's pauses;
        returns (floor, daemon, floor clear, daemon clear) samples."""
        floor = latencies(relay_arrivals, written, "floor", t_range)
        daemon = latencies(daemon_arrivals, written, "daemon", t_range)
        floor_clear = latencies(relay_arrivals, written, "floor", t_range, pauses)
        daemon_clear = latencies(daemon_arrivals, written, "daemon", t_range, pauses)
        f, d = stats([lat for _, lat in floor]), stats([lat for _, lat in daemon])
        print(row("floor: byte relay", f))
        print(row("arcball-hid daemon", d, f))
        m = pauses.summary(*span)
        print(f"  machine: {m['count']} pauses over {args.pause_ms} ms in {m['seconds']:.1f} s "
              f"(longest {m['longest']:.1f} ms, {100 * m['share']:.1f}% of the time); deliveries overlapping "
              f"one: floor {100 * (1 - len(floor_clear) / max(1, len(floor))):.1f}%, "
              f"daemon {100 * (1 - len(daemon_clear) / max(1, len(daemon))):.1f}%")
        f, d = stats([lat for _, lat in floor_clear]), stats([lat for _, lat in daemon_clear])
        print(row("floor, no pause", f))
        print(row("daemon, no pause", d, f))
        over = sum(1 for _, lat in daemon_clear if lat > 1.0)
        print(f"  {name}: daemon deliveries over 1 ms clear of any pause: {over} of {len(daemon_clear)} "
              f"({100 * over / max(1, len(daemon_clear)):.2f}%)")
        return floor, daemon, floor_clear, daemon_clear

    print(f"latency, firmware write -> subscriber recv, {args.rate} Hz, {args.subscribers} clients each, ms")
    print(f"ABAB: {args.trials} trials of {args.trial_ms} ms per system, alternating "
          f"({args.trials * trial_n * args.subscribers} deliveries expected per row)")
    phase("ABAB", abab_ns, abab)
    print(f"paired: {args.paired_seconds:g} s, every report to both ptys at once "
          f"({paired_n * args.subscribers} deliveries expected per row)")
    added = stats(added_per_report(*phase("paired", paired_ns, paired)))
    if added.get("n"):
        print(f"  added by the daemon, per report clear of pauses (its last subscriber minus the relay's), "
              f"n={added['n']}: " + "  ".join(f"{q}={added[q]:.3f}" for q, _ in QUANTILES) + " ms")
    fb, db = backlog_done["floor"], backlog_done["daemon"]
    if fb and db:
        fmed, dmed = fb[len(fb) // 2], db[len(db) // 2]
        print(f"backlog: {args.backlog_bursts} bursts per system of {args.backlog} reports in one write "
              f"(what a {args.backlog * period_us / 1000:g} ms pause leaves queued), until every client has the last")
        print(f"  floor  median {fmed:.2f} ms  min {fb[0]:.2f}  max {fb[-1]:.2f}  ({len(fb)} bursts)")
        print(f"  daemon median {dmed:.2f} ms  min {db[0]:.2f}  max {db[-1]:.2f}  ({len(db)} bursts)  "
              f"median x{dmed / fmed:.1f} the floor; {1000 * dmed / args.backlog:.1f} us per report")
    print(f"load: {args.load_rate} Hz input, {args.load_subscribers} full-rate subscribers, "
          f"{args.load_seconds:g} s")
    dropped = load["written"] - load["reports"]
    print(f"  reports written {load['written']}, frames_ok {load['frames_ok']}, device reports {load['reports']}, "
          f"lost {load['lost']}, corrupt {load['corrupt']} -> dropped {dropped}")
    print(f"  published {load['published']}; lines per subscriber {load['lines_min']}..{load['lines_max']}")
    print(f"  daemon CPU {load['cpu_percent']:.1f}% of one core")
    return 0 if dropped == 0 else 1


if __name__ == "__main__":
    if len(sys.argv) == 6 and sys.argv[1] == "--monitor":
        sys.exit(monitor_main(int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])))
    if len(sys.argv) == 6 and sys.argv[1] == "--collect":
        sys.exit(collector_main(sys.argv[2], sys.argv[3], int(sys.argv[4]), float(sys.argv[5])))
    sys.exit(main())
