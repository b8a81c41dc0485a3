"""The outputs under load: the daemon with an MQTT, an OSC and an OpenTrack output beside
the same daemon without them, in one run.

Two real daemons (``python -m arcball_hid run --device serial:PTY``), each on its own
pty fed by ``bench_latency``'s firmware player, one with ``--output mqtt://...``
(a real mosquitto on a loopback port), ``--output osc://...`` and ``--output
opentrack://...`` (UDP sinks in their own process), the other with none.

Phases:

1. **load**: 8 kHz input and 32 full-rate Unix subscribers, plain and outputs
   in turn (ABAB, ``--rounds`` each), every input report must arrive (the same
   counters ``bench_latency``'s load phase checks) and each daemon's CPU use is
   shown side by side (utime + stime from /proc): the difference is what the
   outputs cost.  The broker's own CPU is shown too.
0. **per send**: in this process, the CPU time of one send of each output
   (encode + socket send; MQTT: one awaited QoS-0 publish to the broker,
   paho and the event loop included), best of 5 runs of ``--sends``, beside
   ``wire.encode_orientation`` (what the socket server does once per
   orientation for all its subscribers): a figure the machine's pauses do not
   blur, since CPU time (``time.process_time``) stops when the process does.
   Times the send rate, it is what an output costs.
2. **broker down**: 1 kHz, every report written to both ptys at once (the order
   alternating), 8 subscribers on each daemon; the broker is stopped a third of
   the way in and stays down (the MQTT output retries with backoff).  The
   Unix subscribers' latency percentiles of both daemons, before and after the
   stop, over all deliveries and over those clear of the machine's pauses (the
   pause monitors of ``bench_latency``), side by side.

    .venv/bin/python bench/bench_outputs.py                  # ~60 s
    .venv/bin/python bench/bench_outputs.py --full-rate      # the outputs at every read (rate=0)
    .venv/bin/python bench/bench_outputs.py --load-seconds 2 --rounds 1 --down-seconds 3
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))

import bench_latency as bl  # noqa: E402
from helpers.mosquitto import Broker  # noqa: E402

from arcball_hid.client import Client  # noqa: E402

SINK = textwrap.dedent(
    """
    import json, select, socket, sys, time
    socks = []
    for _ in range(2):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        socks.append(s)
    print(json.dumps([s.getsockname()[1] for s in socks]), flush=True)
    while True:  # until the bench ends it: a sink that left would turn into a closed port
        r, _, _ = select.select(socks, [], [], 0.1)
        for s in r:
            s.recv(65536)
    """
)


def start_daemon(tmp: Path, name: str, link: str, outputs: list[str]) -> tuple[subprocess.Popen, str]:
    sock = str(tmp / f"{name}.sock")
    env = dict(os.environ, XDG_CONFIG_HOME=str(tmp / "cfg"), PYTHONPATH=str(bl.ROOT))
    args = [sys.executable, "-m", "arcball_hid", "run", "--device", f"bench=serial:{link}", "--socket", sock,
            "--state", str(tmp / f"{name}.json"), "--log-level", "warning"]
    for url in outputs:
        args += ["--output", url]
    proc = subprocess.Popen(args, env=env, stderr=open(tmp / f"{name}.log", "wb"))
    bl.wait_for(lambda: os.path.exists(sock), 30, f"the {name} daemon's socket")

    def connected() -> bool:
        with Client(sock) as c:
            return c.status()["devices"][0]["state"] == "connected"

    bl.wait_for(connected, 30, f"the {name} daemon to connect to its pty")
    return proc, sock


def outputs_status(sock: str) -> list[dict]:
    with Client(sock) as c:
        return c.status()["outputs"]


def per_send(broker_port: int, osc_port: int, ot_port: int, n: int) -> dict[str, float]:
    """CPU microseconds per send, best of 5 (see phase 0)."""
    import asyncio
    import math

    from arcball_hid import wire
    from arcball_hid.outputs import open_output
    from arcball_hid.outputs.opentrack import datagram_for
    from arcball_hid.outputs.osc import bundle_for
    from arcball_hid.reports import Orientation

    o = Orientation(t_us=123_456_789, device="bench", q=(math.cos(0.3), math.sin(0.3), 0.0, 0.0), dragging=True,
                    arc=((0.0, 0.0, 1.0), (0.0, 0.2, 0.98)))

    def best(fn) -> float:
        runs = []
        for _ in range(5):
            t = time.process_time()
            fn()
            runs.append((time.process_time() - t) / n * 1e6)
        return min(runs)

    out: dict[str, float] = {"socket line (peer)": best(lambda: [wire.encode_orientation(o, k) for k in range(n)])}

    async def udp(url: str, encode) -> float:
        output = open_output(url)
        await output._open()
        sock = output._sock
        try:
            return best(lambda: [sock.send(encode(o)) for _ in range(n)])
        finally:
            await output._close()

    async def mqtt() -> float:
        output = open_output(f"mqtt://127.0.0.1:{broker_port}/bench?host=persend")
        await output._open()
        try:
            runs = []
            for _ in range(5):
                t = time.process_time()
                await output._send([o] * n)
                runs.append((time.process_time() - t) / n * 1e6)
            return min(runs)
        finally:
            await output._close()

    out["osc bundle"] = asyncio.run(udp(f"osc://127.0.0.1:{osc_port}/bench", lambda x: bundle_for(x, "/bench")))
    out["opentrack datagram"] = asyncio.run(udp(f"opentrack://127.0.0.1:{ot_port}", datagram_for))
    out["mqtt publish"] = asyncio.run(mqtt())
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--load-seconds", type=float, default=4.0, help="one load trial (default 4)")
    ap.add_argument("--rounds", type=int, default=2, help="load trials per daemon, alternating (default 2)")
    ap.add_argument("--load-rate", type=int, default=8000)
    ap.add_argument("--load-subscribers", type=int, default=32)
    ap.add_argument("--rate", type=int, default=1000, help="broker-down phase input rate (default 1000)")
    ap.add_argument("--subscribers", type=int, default=8, help="broker-down phase subscribers per daemon")
    ap.add_argument("--up-seconds", type=float, default=3.0, help="broker-down phase: time before the stop")
    ap.add_argument("--down-seconds", type=float, default=6.0, help="broker-down phase: time after the stop")
    ap.add_argument("--full-rate", action="store_true", help="outputs at every read (rate=0) instead of their defaults")
    ap.add_argument("--sends", type=int, default=2000, help="per-send phase: sends per run (default 2000)")
    ap.add_argument("--pause-ms", type=int, default=1)
    ap.add_argument("--monitor-step-us", type=int, default=1000)
    args = ap.parse_args()
    rate_q = "?rate=0" if args.full_rate else ""
    amp = "&rate=0" if args.full_rate else ""

    with tempfile.TemporaryDirectory(prefix="abh-bench-out-") as d:
        tmp = Path(d)
        broker = Broker(tmp / "broker").start()
        sink = subprocess.Popen([sys.executable, "-c", SINK], stdout=subprocess.PIPE, text=True)
        assert sink.stdout is not None
        osc_port, ot_port = json.loads(sink.stdout.readline())
        outputs = [f"{broker.url}/bench?host=bench{amp}", f"osc://127.0.0.1:{osc_port}/bench{rate_q}",
                   f"opentrack://127.0.0.1:{ot_port}{rate_q}"]
        sends = per_send(broker.port, osc_port, ot_port, args.sends)
        (m_plain, l_plain), (m_out, l_out) = bl.open_pty(tmp, "ttyPLAIN"), bl.open_pty(tmp, "ttyOUT")
        fw_plain, fw_out = bl.Firmware("plain", m_plain), bl.Firmware("outputs", m_out)
        procs = []
        try:
            p_plain, s_plain = start_daemon(tmp, "plain", l_plain, [])
            p_out, s_out = start_daemon(tmp, "outputs", l_out, outputs)
            procs = [p_plain, p_out]
            bl.wait_for(lambda: outputs_status(s_out)[0]["connected"], 30, "the MQTT output to connect")
            # 1. load, ABAB
            t0 = 10_000_000
            span = int(args.load_seconds * 1e6) + 2_000_000
            load: dict[str, list[dict]] = {"plain": [], "outputs": []}
            for k in range(2 * args.rounds):
                name = ("plain", "outputs")[k % 2]
                sock, proc, fw = (s_plain, p_plain, fw_plain) if name == "plain" else (s_out, p_out, fw_out)
                b0 = bl.cpu_seconds(broker.proc.pid)
                w0 = time.monotonic()
                r = bl.load_phase(sock, proc.pid, fw, args.load_rate, args.load_seconds, args.load_subscribers,
                                  t0=t0 + (k // 2) * span)
                r["broker_cpu_percent"] = 100.0 * (bl.cpu_seconds(broker.proc.pid) - b0) / (time.monotonic() - w0)
                load[name].append(r)
            sent_after_load = outputs_status(s_out)
            # 2. broker down, paired at 1 kHz
            t_down = t0 + args.rounds * span + 2_000_000
            # Slack for the collectors: on a machine paused by its host they may start late.
            listen = args.up_seconds + args.down_seconds + 10
            col_plain = bl.run_collector("daemon", s_plain, args.subscribers, listen)
            col_out = bl.run_collector("daemon", s_out, args.subscribers, listen)
            monitors = (bl.run_monitors(listen, args.monitor_step_us, args.pause_ms * 1000)
                        if args.monitor_step_us else [])
            stop_ns: list[int] = []

            def stop_broker() -> None:
                stop_ns.append(time.monotonic_ns())
                broker.stop()

            timer = threading.Timer(args.up_seconds, stop_broker)
            pair = ((fw_plain, fw_out), (fw_out, fw_plain))
            n = int(args.rate * (args.up_seconds + args.down_seconds))
            begin_ns = time.monotonic_ns()
            timer.start()
            written = bl.play(args.rate, n, t_down, lambda i: pair[i % 2])
            end_ns = time.monotonic_ns()
            timer.join()
            arrivals = {"plain": [tuple(a) for a in bl.finish_collector(col_plain)],
                        "outputs": [tuple(a) for a in bl.finish_collector(col_out)]}
            pauses = bl.Pauses([s for m in monitors for s in bl.finish_collector(m)])
            after_down = outputs_status(s_out)
        finally:
            for p in procs:
                p.terminate()
                p.wait(10)
            fw_plain.stop()
            fw_out.stop()
            broker.stop()
            sink.terminate()
            sink.wait(5)
        errors_log = (tmp / "outputs.log").read_text(errors="replace")

    print(f"machine: {os.cpu_count()} CPUs, load average {' '.join(f'{x:.1f}' for x in os.getloadavg())} at the end")
    peer = sends["socket line (peer)"]
    print(f"per send, CPU us (best of 5 x {args.sends}; x = ratio to the socket's one line per orientation):")
    for name, us in sends.items():
        print(f"  {name:<20} {us:7.2f} us  x{us / peer:.1f}")
    print(f"load: {args.load_rate} Hz input, {args.load_subscribers} full-rate subscribers, "
          f"{args.load_seconds:g} s per trial, {args.rounds} trials per daemon alternating; outputs: "
          f"{', '.join(o.split('?')[0] for o in outputs)} ({'rate=0' if args.full_rate else 'default rates'})")
    ok = True
    for name in ("plain", "outputs"):
        for r in load[name]:
            dropped = r["written"] - r["reports"]
            ok &= dropped == 0
            print(f"  {name:<8} written {r['written']} frames_ok {r['frames_ok']} reports {r['reports']} "
                  f"lost {r['lost']} dropped {dropped}; published {r['published']}, lines per subscriber "
                  f"{r['lines_min']}..{r['lines_max']}; daemon CPU {r['cpu_percent']:.1f}%  "
                  f"(broker {r['broker_cpu_percent']:.1f}%)")
    cpu = {k: sum(r["cpu_percent"] for r in v) / len(v) for k, v in load.items()}
    print(f"  mean daemon CPU: plain {cpu['plain']:.1f}%, with outputs {cpu['outputs']:.1f}% of one core "
          f"-> the outputs cost {cpu['outputs'] - cpu['plain']:+.1f} points (x{cpu['outputs'] / cpu['plain']:.2f})")
    for o in sent_after_load:
        print(f"    {o['url'].split('?')[0]:<34} sent {o['counters']['sent']:>7} conflated "
              f"{o['counters']['conflated']:>7} errors {o['counters']['errors']}")

    period_us = 1_000_000 // args.rate
    cut = t_down + int(args.up_seconds * args.rate) * period_us
    stop_at = stop_ns[0] if stop_ns else end_ns
    print(f"broker down: {args.rate} Hz to both daemons at once, {args.subscribers} subscribers each; the broker "
          f"stopped {(stop_at - begin_ns) / 1e9:.1f} s in, down for the last {(end_ns - stop_at) / 1e9:.1f} s")
    m = pauses.summary(begin_ns, end_ns)
    print(f"  machine: {m['count']} pauses over {args.pause_ms} ms in {m['seconds']:.1f} s "
          f"(longest {m['longest']:.1f} ms, {100 * m['share']:.1f}% of the time)")
    for label, t_range in (("broker up", range(t_down, cut)), ("broker down", range(cut, t_down + n * period_us))):
        for clear in (False, True):
            rows = {}
            for name in ("plain", "outputs"):
                lat = bl.latencies(arrivals[name], written, name, t_range, pauses if clear else None)
                rows[name] = bl.stats([x for _, x in lat])
            p, o = rows["plain"], rows["outputs"]
            if not p.get("n") or not o.get("n"):
                print(f"  {label}: no samples")
                continue
            tag = f"{label}{', no pause' if clear else ''}"
            for name, s in rows.items():
                cells = "  ".join(f"{q}={s[q]:.3f}" for q, _ in bl.QUANTILES)
                print(f"  {tag:<22} {name:<8} n={s['n']:<6d} {cells}  max={s['max']:.2f} ms")
            print(f"  {'':<22} outputs/plain: " + "  ".join(f"{q} x{o[q] / p[q]:.2f}" for q, _ in bl.QUANTILES))
    mq = after_down[0]
    print(f"  MQTT output after the stop: connected={mq['connected']} errors={mq['counters']['errors']} "
          f"reason={mq['reason']!r}; 'not connected' lines in its log: {errors_log.count('not connected')}")
    for line in errors_log.splitlines():
        if "not connected" in line:
            print("    " + line.split("msg=", 1)[-1][:200])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
