"""Daemon latency: from a report written by the "firmware" to the pty until a subscriber has it.

Two phases, in the same run, against the same pty and the same client code:

1. **floor**: a plain byte relay (a subprocess: ``select`` on the pty, ``os.read``,
   ``send`` the bytes to every connected client) - the least any daemon on this
   machine can do - with 8 clients, at 1 kHz;
2. **daemon**: the real ``python -m arcball_hid run --device serial:PTY`` with 8
   subscribers at 1 kHz (serial source -> frame decoder -> HID decoder ->
   pipeline -> Arcball -> JSON -> socket);
3. **load**: the same daemon at 8 kHz with 32 full-rate subscribers: every
   input report must arrive (the daemon's transport and device counters are
   compared with the number of frames written), and the daemon's CPU use
   (utime + stime from /proc over the phase) is reported.

The bench plays the firmware itself (``framing.Encoder`` and
``firmware_sim.models.Trackball`` for the descriptor and the report packing) on
the master side of a real pty, answering GET_DESCRIPTOR with a HELLO, so it
knows the exact instant each report is written: report i carries ``t_us`` =
i * period, and the subscriber's ``t`` maps back to the write time. Latency =
(time the subscriber's ``recv`` returned) - (time just before ``os.write``),
both ``time.monotonic_ns()`` (one clock for every process on Linux).

The 1 kHz writer sleeps to each report's deadline; the 8 kHz writer writes
the 8 reports of each millisecond together (sleeping 125 µs at a time would
need a spinning core on this shared 2-core machine).

    .venv/bin/python bench/bench_latency.py            # ~40 s
    .venv/bin/python bench/bench_latency.py --seconds 3 --load-seconds 3
"""

from __future__ import annotations

import argparse
import json
import os
import selectors
import socket
import statistics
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
    """The device side of the pty: HELLO on request, then timed input reports."""

    def __init__(self, master: int) -> None:
        self.master = master
        self.model = Trackball(cpi=800)
        self.encoder = framing.Encoder()
        self.lock = threading.Lock()
        self.hellos = 0
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._answer, daemon=True)
        self._reader.start()

    def _answer(self) -> None:
        decoder = framing.Decoder()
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

    def play(self, rate_hz: int, seconds: float, t0_us: int, batch: int = 1) -> dict[int, int]:
        """Write rate_hz*seconds reports, ``batch`` at a time.  Returns {t_us: write time ns}."""
        n = int(rate_hz * seconds)
        period_us = 1_000_000 // rate_hz
        written: dict[int, int] = {}
        start = time.monotonic_ns() + 20_000_000
        for i0 in range(0, n, batch):
            due = start + i0 * period_us * 1000
            delay = (due - time.monotonic_ns()) / 1e9
            if delay > 0:
                time.sleep(delay)
            frames = []
            for i in range(i0, min(n, i0 + batch)):
                t_us = t0_us + i * period_us
                # Button 1 held, steady motion: every report moves the ball, so every report publishes.
                report = self.model.pack((3, 1 if i % 2 else 0), 1)
                frames.append((t_us, report))
            with self.lock:
                data = b"".join(self.encoder.input_report(t & 0xFFFFFFFF, r) for t, r in frames)
                now = time.monotonic_ns()
                os.write(self.master, data)
            for t_us, _ in frames:
                written[t_us] = now
        return written

    def stop(self) -> None:
        self._stop.set()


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
        for key, _ in sel.select(0.05):
            s = key.fileobj
            try:
                data = s.recv(1 << 20)
            except BlockingIOError:
                continue
            now = time.monotonic_ns()
            if not data:
                sel.unregister(s)
                continue
            for t_us in parse(buffers[s], data):
                arrivals.append((t_us, now))
    sel.close()
    return arrivals


def parse_lines(buf: bytearray, data: bytes) -> list[int]:
    buf += data
    *lines, rest = buf.split(b"\n")
    buf[:] = rest
    out = []
    for line in lines:
        if b'"orientation"' in line:
            msg = json.loads(line)
            if msg["seq"] > 0:
                out.append(round(msg["t"] * 1e6))
    return out


def parse_frames(decoder: framing.Decoder, data: bytes) -> list[int]:
    decoder.receive_data(data)
    return [e.t_us for e in decoder.events_received() if isinstance(e, framing.InputReport)]


def summarize(arrivals: list[tuple[int, int]], written: dict[int, int]) -> dict[str, float]:
    lat = sorted((now - written[t]) / 1e6 for t, now in arrivals if t in written)
    if not lat:
        return {"n": 0}
    q = statistics.quantiles(lat, n=100)
    return {"n": len(lat), "p50": q[49], "p90": q[89], "p99": q[98], "max": lat[-1]}


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def open_pty(tmp: Path) -> tuple[int, str]:
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    link = tmp / "ttyBENCH"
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
        try:
            while s.recv(1 << 20):
                pass
        except BlockingIOError:
            pass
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


def floor_phase(tmp: Path, link: str, fw: Firmware, rate: int, seconds: float, subs: int) -> dict:
    sock_path = str(tmp / "relay.sock")
    code = "GET_DESCRIPTOR = " + repr(framing.Encoder().descriptor_request()) + "\n" + RELAY
    relay = subprocess.Popen([sys.executable, "-c", code, link, sock_path], stdout=subprocess.PIPE, text=True)
    try:
        assert relay.stdout is not None and relay.stdout.readline().strip() == "ready"
        col = run_collector("relay", sock_path, subs, seconds + 1.0)
        written = fw.play(rate, seconds, 10_000_000)
        return summarize([tuple(a) for a in finish_collector(col)], written)
    finally:
        relay.kill()
        relay.wait()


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


def daemon_phase(sock: str, fw: Firmware, rate: int, seconds: float, subs: int, t0: int) -> dict:
    col = run_collector("daemon", sock, subs, seconds + 1.0)
    written = fw.play(rate, seconds, t0)
    return summarize([tuple(a) for a in finish_collector(col)], written)


def load_phase(sock: str, pid: int, fw: Firmware, rate: int, seconds: float, subs: int, t0: int) -> dict:
    col = run_collector("count", sock, subs, seconds + 1.5)
    before = daemon_status(sock)
    cpu0, wall0 = cpu_seconds(pid), time.monotonic()
    written = fw.play(rate, seconds, t0, batch=max(1, rate // 1000))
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="length of each 1 kHz phase (default 5)")
    ap.add_argument("--load-seconds", type=float, default=5.0, help="length of the 8 kHz phase (default 5)")
    ap.add_argument("--subscribers", type=int, default=8)
    ap.add_argument("--load-subscribers", type=int, default=32)
    ap.add_argument("--rate", type=int, default=1000)
    ap.add_argument("--load-rate", type=int, default=8000)
    args = ap.parse_args()

    with tempfile.TemporaryDirectory(prefix="abh-bench-") as d:
        tmp = Path(d)
        master, link = open_pty(tmp)
        fw = Firmware(master)
        try:
            floor = floor_phase(tmp, link, fw, args.rate, args.seconds, args.subscribers)
            proc, sock = start_daemon(tmp, link)
            try:
                daemon = daemon_phase(sock, fw, args.rate, args.seconds, args.subscribers, t0=100_000_000)
                load = load_phase(sock, proc.pid, fw, args.load_rate, args.load_seconds, args.load_subscribers,
                                  t0=200_000_000)
            finally:
                proc.terminate()
                proc.wait(10)
        finally:
            fw.stop()

    def row(name: str, s: dict) -> str:
        if not s.get("n"):
            return f"{name:<28} no samples"
        return (f"{name:<22} n={s['n']:<6d} p50={s['p50']:.3f} ms  p90={s['p90']:.3f} ms  "
                f"p99={s['p99']:.3f} ms  max={s['max']:.3f} ms")

    expected = int(args.rate * args.seconds) * args.subscribers
    print(f"latency, firmware write -> subscriber recv, {args.rate} Hz, {args.subscribers} clients, "
          f"{args.seconds:g} s ({expected} deliveries expected per row)")
    print(row("floor: byte relay", floor))
    print(row("arcball-hid daemon", daemon))
    if floor.get("n") and daemon.get("n"):
        print(f"ratio daemon/floor: p50 x{daemon['p50'] / floor['p50']:.2f}  p99 x{daemon['p99'] / floor['p99']:.2f}")
        print(f"daemon overhead over floor: p50 +{daemon['p50'] - floor['p50']:.3f} ms  "
              f"p99 +{daemon['p99'] - floor['p99']:.3f} ms")
    print(f"load: {args.load_rate} Hz input, {args.load_subscribers} full-rate subscribers, "
          f"{args.load_seconds:g} s")
    dropped = load["written"] - load["reports"]
    print(f"  reports written {load['written']}, frames_ok {load['frames_ok']}, device reports {load['reports']}, "
          f"lost {load['lost']}, corrupt {load['corrupt']} -> dropped {dropped}")
    print(f"  published {load['published']}; lines per subscriber {load['lines_min']}..{load['lines_max']}")
    print(f"  daemon CPU {load['cpu_percent']:.1f}% of one core")
    return 0 if dropped == 0 else 1


if __name__ == "__main__":
    if len(sys.argv) == 6 and sys.argv[1] == "--collect":
        sys.exit(collector_main(sys.argv[2], sys.argv[3], int(sys.argv[4]), float(sys.argv[5])))
    sys.exit(main())
