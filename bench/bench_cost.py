"""The cost of a report: the daemon's CPU beside a plain relay's, in the same run.

For each scenario both systems get their own real pty and their own
subscriber process, and the bench plays the firmware on the master side of
each (``bench_latency.Firmware``: a HELLO on request, then framed HID reports
of a held-button drag, so every report publishes):

* **floor**: a plain relay (``select`` on the pty, ``os.read``, ``send`` the
  bytes to every client), the least any process on this machine can spend to
  pass the same bytes on to the same number of subscribers;
* **daemon**: the real ``python -m arcball_hid run --device serial:PTY``.

CPU is ``utime + stime`` from ``/proc/PID/stat`` over the bounded run, as a
percentage of one core; wake-ups are the process's voluntary context
switches (``/proc/PID/status``) per second.  The two systems run one after
the other, ABAB (``--trials``), so the machine's load and pauses fall on both
alike; the figures are the medians over the trials and the ratio of the
medians, daemon / floor.

Scenarios (the goals of issue 16, as ratios to the floor):

    1k-60     1 kHz, 1 subscriber at 60 Hz       <= 2x
    1k-8      1 kHz, 8 full-rate subscribers     <= 2x
    8k-32     8 kHz, 32 full-rate subscribers    <= 2x and < 25 % of a core, 0 dropped
    125-1     125 Hz, 1 subscriber               <= 2x
    idle      connected, no motion, 1 subscriber: wake-ups a second

    .venv/bin/python bench/bench_cost.py                   # all, ~2 min
    .venv/bin/python bench/bench_cost.py --only 1k-60 --trials 2 --seconds 3
    .venv/bin/python bench/bench_cost.py --without-stages   # + the daemon without its stages

``--without-stages`` adds two more systems to the ABAB rounds: the daemon
with its HID decode and pipeline cut out, and with its frame decode cut out
too (``bench/stubbed_daemon.py``).  The differences are what those stages cost
in place, and the last is the cost of the daemon's structure alone.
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
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_latency as bl  # noqa: E402

# name: (rate Hz, subscribers, subscribe rate (0 = full rate))
SCENARIOS = {
    "1k-60": (1000, 1, 60),
    "1k-8": (1000, 8, 0),
    "8k-32": (8000, 32, 0),
    "125-1": (125, 1, 0),
    "idle": (0, 1, 0),
}


# bench_latency's relay, but a subscriber that leaves is dropped (the trials here come and go).
RELAY = bl.RELAY.replace("""        for c in clients:
            c.sendall(data)""", """        for c in list(clients):
            try:
                c.sendall(data)
            except OSError:
                clients.remove(c); c.close()""")
assert RELAY != bl.RELAY


def start_relay(tmp: Path, link: str):
    sock_path = str(tmp / "relay.sock")
    code = "GET_DESCRIPTOR = " + repr(bl.framing.Encoder().descriptor_request()) + "\n" + RELAY
    relay = subprocess.Popen([sys.executable, "-c", code, link, sock_path], stdout=subprocess.PIPE, text=True)
    assert relay.stdout is not None
    if relay.stdout.readline().strip() != "ready":
        raise SystemExit("bench: the relay failed to start")
    return relay, sock_path


def start_daemon(tmp: Path, link: str, extra: list[str], cut: str | None = None) -> tuple[subprocess.Popen, str]:
    """bench_latency's daemon, with extra ``run`` arguments (a config file, say); with
    ``cut``, ``stubbed_daemon.py``'s daemon without those stages."""
    sock = str(tmp / "d.sock")
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp / "cfg"), PYTHONPATH=str(bl.ROOT))
    command = ["-m", "arcball_hid"] if cut is None else [str(Path(__file__).with_name("stubbed_daemon.py")), cut]
    proc = subprocess.Popen(
        [sys.executable, *command, "run", "--device", f"bench=serial:{link}", "--socket", sock,
         "--state", str(tmp / "state.json"), "--log-level", "warning", *extra],
        env=env,
    )
    bl.wait_for(lambda: os.path.exists(sock), 20, "the daemon's socket")

    def connected() -> bool:
        with bl.Client(sock) as c:
            return c.status()["devices"][0]["state"] == "connected"

    bl.wait_for(connected, 20, "the daemon to connect to the pty")
    return proc, sock


def counter_main(sock: str, n: int, rate: float, relay: bool) -> int:
    """A subscriber process: ``n`` connections, read until stdin closes, print bytes and lines each."""
    socks = []
    for _ in range(n):
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        s.connect(sock)
        if not relay:
            s.sendall(json.dumps({"cmd": "subscribe", **({"rate": rate} if rate else {})}).encode() + b"\n")
        s.setblocking(False)
        socks.append(s)
    sel = selectors.DefaultSelector()
    for i, s in enumerate(socks):
        sel.register(s, selectors.EVENT_READ, i)
    sel.register(sys.stdin, selectors.EVENT_READ, -1)
    lines = [0] * n
    print("ready", flush=True)
    while True:
        for key, _ in sel.select():
            if key.data == -1:
                print(json.dumps(lines), flush=True)
                return 0
            try:
                data = key.fileobj.recv(1 << 20)
            except BlockingIOError:
                continue
            lines[key.data] += data.count(b"\n")


def start_counter(sock: str, n: int, rate: float, relay: bool) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, __file__, "--count", sock, str(n), str(rate), str(int(relay))],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    if proc.stdout.readline().strip() != "ready":
        raise SystemExit("bench: the subscriber process failed to start")
    return proc


def stop_counter(proc: subprocess.Popen) -> list[int]:
    out, _ = proc.communicate("", timeout=30)
    return json.loads(out.strip().splitlines()[-1])


def wakeups(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("voluntary_ctxt_switches:"):
            return int(line.split()[1])
    return 0


class System:
    """One system under test (floor, daemon, or a daemon without some stages: ``cut-pipeline``,
    ``cut-framing``) on its own pty, kept running for the whole bench."""

    def __init__(self, kind: str, tmp: Path, extra: list[str] = ()) -> None:
        self.kind = kind
        self.master, link = bl.open_pty(tmp, f"{kind}.pty")
        self.fw = bl.Firmware(kind, self.master)
        d = tmp / kind
        d.mkdir()
        if kind == "floor":
            self.proc, self.sock = start_relay(d, link)
        else:
            cut = kind.removeprefix("cut-") if kind.startswith("cut-") else None
            self.proc, self.sock = start_daemon(d, link, list(extra), cut)

    def trial(self, rate: int, subs: int, sub_rate: float, seconds: float, t0: int) -> dict:
        counter = start_counter(self.sock, subs, sub_rate, relay=self.kind == "floor")
        time.sleep(0.2)  # the subscriptions and the initial states are through
        cpu0, wake0, wall0 = bl.cpu_seconds(self.proc.pid), wakeups(self.proc.pid), time.monotonic()
        if rate:
            written = len(bl.play(rate, int(rate * seconds), t0, lambda i: (self.fw,), batch=max(1, rate // 1000)))
        else:
            written = 0
            time.sleep(seconds)
        time.sleep(0.2)  # what is in flight arrives
        cpu1, wake1, wall1 = bl.cpu_seconds(self.proc.pid), wakeups(self.proc.pid), time.monotonic()
        lines = stop_counter(counter)
        wall = wall1 - wall0
        return {"cpu": 100.0 * (cpu1 - cpu0) / wall, "wakeups": (wake1 - wake0) / wall,
                "written": written, "lines_min": min(lines), "lines_max": max(lines)}

    def stop(self) -> None:
        self.fw.stop()
        self.proc.terminate()
        self.proc.wait(10)
        os.close(self.master)


def stage_costs(n: int = 20000, repeat: int = 3) -> dict[str, float]:
    """Microseconds per report of each stage of the daemon's hot path, in this process,
    warm (a tight loop over ``n`` reports of the bench's drag, best of ``repeat``).

    The daemon runs the same code once per read, after the other processes ran: its
    caches are cold there, so in place each stage costs more than this; the sum is a
    lower bound of what the daemon spends on a report beside the relay's loop.
    """
    from _timing import best_of

    from arcball_hid import framing, wire
    from arcball_hid.config import DeviceConfig, load_config
    from arcball_hid.hidspec.decode import PointerDecoder
    from arcball_hid.pointer.pipeline import Pipeline
    from arcball_hid.reports import DeviceInfo, RawReport

    model = bl.Trackball(cpi=800)
    enc = framing.Encoder()
    wire_frames = [enc.input_report(1000 * i, model.pack((3, 1 if i % 2 else 0), 1)) for i in range(n)]
    probe = framing.Decoder()
    for f in wire_frames:
        probe.receive_data(f)
    events = probe.events_received()
    raws = [RawReport(t_us=e.t_us, data=e.data) for e in events]
    info = DeviceInfo(name=model.name, report_descriptor=model.descriptor, bus=0x06, vendor_id=0x1234, product_id=0x5678)
    config = load_config(None)
    device = DeviceConfig(name="bench", url="serial:/dev/null") if not config.devices else config.devices[0]
    settings = device.settings_for(info)
    decoder = PointerDecoder(model.descriptor)
    reports = [decoder.decode(r) for r in raws]

    def framing_stage() -> None:
        d = framing.Decoder()
        for f in wire_frames:
            d.receive_data(f)
            d.events_received()

    def decode_stage() -> None:
        for r in raws:
            decoder.decode(r)

    def pipeline_stage() -> None:
        pipe = Pipeline("bench", decoder.axes, settings)
        for rep in reports:
            pipe.feed(rep)

    pipe = Pipeline("bench", decoder.axes, settings)
    orientations = [o for o in (pipe.feed(rep) for rep in reports) if o is not None]

    def encode_stage() -> None:
        for i, o in enumerate(orientations):
            wire.encode_orientation(o, i)

    out = {}
    for name, fn, count in (("frame decode", framing_stage, n), ("HID decode", decode_stage, n),
                            ("pipeline feed", pipeline_stage, n), ("JSON line", encode_stage, len(orientations))):
        out[name] = 1e6 * best_of(fn, repeat) / count
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=3, help="ABAB trials per scenario and system (default 3)")
    ap.add_argument("--seconds", type=float, default=4.0, help="length of one trial (default 4)")
    ap.add_argument("--only", action="append", choices=sorted(SCENARIOS), help="run only these scenarios")
    ap.add_argument("--daemon-arg", action="append", default=[], metavar="ARG",
                    help="pass ARG to the daemon's run command (repeat; e.g. --daemon-arg=--config=FILE)")
    ap.add_argument("--stages", action="store_true",
                    help="also time each hot-path stage in this process (warm, us per report)")
    ap.add_argument("--without-stages", action="store_true",
                    help="also run the daemon without its HID decode and pipeline, and without its frame "
                         "decode too (bench/stubbed_daemon.py): what the stages cost in place")
    args = ap.parse_args()
    chosen = args.only or list(SCENARIOS)
    per_report: dict[str, tuple[float, float]] = {}
    cut_kinds = ["cut-pipeline", "cut-framing"] if args.without_stages else []
    per_report_cut: dict[str, dict[str, float]] = {}
    failed = False
    with tempfile.TemporaryDirectory(prefix="abc-") as tmpdir:
        tmp = Path(tmpdir)
        systems = [System("floor", tmp), System("daemon", tmp, args.daemon_arg),
                   *(System(kind, tmp, args.daemon_arg) for kind in cut_kinds)]
        try:
            t0 = 1_000_000
            print(f"{'scenario':<8} {'floor %':>8} {'daemon %':>9} {'ratio':>6} {'wake/s floor':>13} "
                  f"{'wake/s daemon':>14}  delivered")
            for name in chosen:
                rate, subs, sub_rate = SCENARIOS[name]
                results: dict[str, list[dict]] = {system.kind: [] for system in systems}
                for _ in range(args.trials):
                    for system in systems:
                        results[system.kind].append(system.trial(rate, subs, sub_rate, args.seconds, t0))
                        t0 += int(args.seconds * 1e6) + 1_000_000
                f = statistics.median(r["cpu"] for r in results["floor"])
                d = statistics.median(r["cpu"] for r in results["daemon"])
                fw = statistics.median(r["wakeups"] for r in results["floor"])
                dw = statistics.median(r["wakeups"] for r in results["daemon"])
                written = sum(r["written"] for r in results["daemon"])
                got_min = sum(r["lines_min"] for r in results["daemon"])
                dropped = ""
                if rate and not sub_rate:
                    dropped = f"{got_min}/{written} to every subscriber"
                    failed |= got_min < written
                elif rate:
                    dropped = f"{got_min} lines at {sub_rate:g} Hz"
                print(f"{name:<8} {f:8.2f} {d:9.2f} {d / f if f else float('inf'):6.2f} {fw:13.1f} {dw:14.1f}  {dropped}",
                      flush=True)
                if rate:
                    per_report[name] = (1e4 * f / rate, 1e4 * d / rate)  # % of a core -> us per report
                    per_report_cut[name] = {kind: 1e4 * statistics.median(r["cpu"] for r in results[kind]) / rate
                                            for kind in cut_kinds}
                    for kind in cut_kinds:  # a cut daemon that delivers less would look cheaper than it is
                        short = [r for r in results[kind] if not sub_rate and r["lines_min"] < r["written"]]
                        if short:
                            print(f"  warning: {kind} delivered {short[0]['lines_min']}/{short[0]['written']}")
        finally:
            for system in systems:
                system.stop()
    if per_report:
        print("\nCPU per report (us): relay, daemon, daemon - relay, and the most the daemon may spend for 2x (= relay)")
        for name, (f, d) in per_report.items():
            print(f"  {name:<8} {f:7.1f} {d:8.1f} {d - f:8.1f} {f:8.1f}")
    if cut_kinds and per_report:
        print("\nThe daemon without stages (us per report; ratio to the relay): what is left is the daemon's structure")
        print(f"  {'scenario':<8} {'daemon':>14} {'no decode+pipeline':>20} {'no frame decode either':>24}"
              f" {'decode+pipeline':>16} {'frame decode':>13}")
        for name, (f, d) in per_report.items():
            p, fr = per_report_cut[name]["cut-pipeline"], per_report_cut[name]["cut-framing"]
            print(f"  {name:<8} {d:7.1f} ({d / f:4.2f}x) {p:11.1f} ({p / f:4.2f}x) {fr:15.1f} ({fr / f:4.2f}x)"
                  f" {d - p:16.1f} {p - fr:13.1f}")
    if args.stages:
        costs = stage_costs()
        print("\nhot-path stages in this process, warm (us per report; a lower bound of their cost in the daemon):")
        for name, us in costs.items():
            print(f"  {name:<14} {us:6.2f}")
        print(f"  {'sum':<14} {sum(costs.values()):6.2f}")
    return 1 if failed else 0


if __name__ == "__main__":
    if len(sys.argv) == 6 and sys.argv[1] == "--count":
        sys.exit(counter_main(sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), sys.argv[5] == "1"))
    sys.exit(main())
