"""The MQTT output against a real mosquitto, with real daemons (``arcball-hid run``
subprocesses on the simulator) publishing and real MQTT clients reading."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import pytest

from helpers.daemon import ROOT, DaemonProcess, poll, short_dir
from helpers.mosquitto import Broker, Collector

STREAM = "sim?gesture=circle&rate=250"  # loops forever: a device that never stops streaming
ONCE = "sim?gesture=drag&rate=250&loop=0"  # one drag, then still


@pytest.fixture
def workdir():
    return short_dir()


@pytest.fixture
def broker(workdir):
    b = Broker(workdir / "broker").start()
    yield b
    b.stop()


def daemon(workdir, name: str, *args: str) -> DaemonProcess:
    d = workdir / name
    d.mkdir(exist_ok=True)
    return DaemonProcess(d, *args).start()


def output_status(d: DaemonProcess, index: int = 0) -> dict:
    return d.status()["outputs"][index]


def published(d: DaemonProcess) -> int:
    return d.device()["counters"]["published"]


def let_the_device_publish(d: DaemonProcess, n: int) -> None:
    """Wait until the device published ``n`` more orientations: time passing, measured by the stream."""
    start = published(d)
    poll(lambda: published(d) >= start + n, timeout=30, what=f"{n} more orientations")


def test_two_daemons_one_broker_and_the_subscribe_command_sees_both_hosts(workdir, broker):
    a = daemon(workdir, "a", "--device", STREAM, "--output", f"{broker.url}/lab?host=alpha&rate=50")
    b = daemon(workdir, "b", "--device", STREAM, "--output", f"{broker.url}/lab?host=beta&rate=50")
    try:
        poll(lambda: output_status(a)["connected"] and output_status(b)["connected"], what="both outputs connected")
        out = subprocess.run(
            [sys.executable, "-m", "arcball_hid", "subscribe", "--from", f"{broker.url}/lab",
             "--format", "json", "--count", "60", "--duration", "20"],
            capture_output=True, text=True, timeout=30, cwd=str(ROOT))
        assert out.returncode == 0, out.stderr
        msgs = [json.loads(line) for line in out.stdout.splitlines()]
        assert {m["device"] for m in msgs} == {"alpha/sim", "beta/sim"}
        assert all(m["type"] == "orientation" and len(m["q"]) == 4 for m in msgs)
        # One chosen host: plain device names, only that host.
        out = subprocess.run(
            [sys.executable, "-m", "arcball_hid", "subscribe", "--from", f"{broker.url}/lab?host=beta",
             "--format", "euler", "--count", "5", "--duration", "20"],
            capture_output=True, text=True, timeout=30, cwd=str(ROOT))
        assert out.returncode == 0, out.stderr
        lines = out.stdout.splitlines()
        assert len(lines) == 5 and all(line.split()[0] == "sim" and len(line.split()) == 6 for line in lines)
        st = output_status(a)
        assert st["counters"]["sent"] > 0 and st["counters"]["errors"] == 0
    finally:
        a.stop()
        b.stop()


def test_retained_state_reaches_a_late_consumer_and_matches_the_socket(workdir, broker):
    watch = Collector(broker.port, "lab/h1/+/state")
    d = daemon(workdir, "d", "--device", ONCE, "--output", f"{broker.url}/lab?host=h1")
    try:
        # The drag ends, the device rests: the orientation no longer changes ...
        poll(lambda: d.device()["pipeline"]["drags"] >= 1 and not d.device()["pipeline"]["dragging"],
             what="the drag to end")
        with d.client() as c:
            want = c.get()
        # ... and within about a second the retained state is that last orientation.
        poll(lambda: any(json.loads(m[1])["seq"] == want.seq for m in watch.on("/sim/state")), what="the last state")
        late = Collector(broker.port, "lab/h1/+/state", "lab/h1/status")
        try:
            state = poll(lambda: late.on("/sim/state"), what="the retained state")
            topic, payload, retained, _ = state[0]
            assert retained and topic == "lab/h1/sim/state"
            msg = json.loads(payload)
            assert msg["type"] == "orientation" and msg["seq"] == want.seq
            assert msg["q"] == pytest.approx(list(want.q), abs=1e-12)
            assert poll(lambda: late.on("/status"), what="status")[0][1:3] == (b"online", True)
        finally:
            late.close()
    finally:
        watch.close()
        d.stop()


def test_the_retained_state_goes_out_at_most_once_a_second_and_catches_up(workdir, broker):
    # In-process, against the real broker, with the output's clock in the test's hand.
    import asyncio

    from arcball_hid.outputs.mqtt import MqttOutput
    from arcball_hid.reports import Orientation

    now = [100.0]
    watch = Collector(broker.port, "lab/c/+/state")

    def o(t_us: int, dragging: bool) -> Orientation:
        return Orientation(t_us=t_us, device="ball", q=(1.0, 0.0, 0.0, 0.0), dragging=dragging)

    async def settle(out, **counters) -> None:
        for _ in range(1000):
            if all(out.counters[k] >= v for k, v in counters.items()):
                return
            await asyncio.sleep(0.01)
        raise AssertionError(f"counters never reached {counters}: {out.counters}")

    async def body():
        out = MqttOutput(f"{broker.url}/lab?host=c&rate=0", clock=lambda: now[0])  # the state's clock too
        out.start()
        for _ in range(1000):
            if out.connected:
                break
            await asyncio.sleep(0.01)
        out.offer([o(1, True)])
        await settle(out, sent=1, state=1)  # the first one at once
        for k in range(2, 11):  # nine more within the same second
            now[0] += 0.1
            out.offer([o(k, True)])
            await settle(out, sent=k)
        out.offer([o(11, False)])  # the drag ends, still inside the second
        await settle(out, sent=11)
        held = out.counters["state"]
        now[0] += 0.2  # the second is up: the state loop sends the newest, the drag's end
        await settle(out, state=2)
        await out.stop()
        return held, out.counters["state"]

    held, final = asyncio.run(body())
    try:
        assert held == 1 and final == 2
        poll(lambda: len(watch.on("/ball/state")) >= 2, what="both states at the broker")
        assert [json.loads(m[1])["t"] for m in watch.on("/ball/state")] == [1e-6, 11e-6]
    finally:
        watch.close()


def test_the_last_will_says_offline_when_the_daemon_is_killed(workdir, broker):
    watch = Collector(broker.port, "lab/+/status")
    d = daemon(workdir, "d", "--device", STREAM, "--output", f"{broker.url}/lab?host=doomed")
    try:
        poll(lambda: [m for m in watch.on("/status") if m[1] == b"online"], what="online")
        d.kill9()
        offline = poll(lambda: [m for m in watch.on("lab/doomed/status") if m[1] == b"offline"], what="the will")
        assert offline
    finally:
        watch.close()
        d.stop()
    # A clean stop says offline too (not through the will): checked on a second daemon.
    d2 = daemon(workdir, "d2", "--device", STREAM, "--output", f"{broker.url}/lab?host=clean")
    watch = Collector(broker.port, "lab/clean/status")
    try:
        poll(lambda: watch.on("/status"), what="online (retained)")
        assert d2.stop() == 0
        poll(lambda: [m for m in watch.on("/status") if m[1] == b"offline"], what="offline at a clean stop")
    finally:
        watch.close()


class SocketSubscriber(threading.Thread):
    """Reads the daemon's Unix socket at full rate, noting (seq, arrival) per message."""

    def __init__(self, d: DaemonProcess) -> None:
        super().__init__(daemon=True)
        self.client = d.client(timeout=10)
        self.seen: list[tuple[int, float]] = []
        self.done = threading.Event()

    def run(self) -> None:
        stream = self.client.subscribe()
        for msg in stream:
            self.seen.append((msg.seq, time.monotonic()))
            if self.done.is_set():
                return


def test_broker_down_and_back_the_daemon_reconnects_and_the_socket_sees_no_gap(workdir, broker):
    d = daemon(workdir, "d", "--device", STREAM, "--output", f"{broker.url}/lab?host=h&rate=100")
    sub = SocketSubscriber(d)
    sub.start()
    try:
        poll(lambda: output_status(d)["connected"], what="connected")
        broker.stop()
        down_at = time.monotonic()
        poll(lambda: not output_status(d)["connected"], what="the output to notice")
        let_the_device_publish(d, 750)  # the outage: 3 s of the device's stream at 250 Hz
        broker.start()
        up_at = time.monotonic()
        watch = Collector(broker.port, "lab/h/sim/orientation")
        try:
            poll(lambda: output_status(d)["connected"], timeout=20, what="the reconnect")
            poll(lambda: len(watch.on("/orientation")) >= 5, what="the MQTT stream to resume")
        finally:
            watch.close()
        st = output_status(d)
        sub.done.set()
        sub.join(10)
    finally:
        d.stop()
    seqs = [s for s, _ in sub.seen]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "the Unix subscriber saw a gap"
    # ... and no stall: messages kept coming through every second of the outage.
    for second in range(int(up_at - down_at)):
        t0 = down_at + second
        assert any(t0 <= t < t0 + 1 for _, t in sub.seen), f"nothing reached the socket in second {second}"
    assert st["counters"]["errors"] >= 1 and st["pending"] <= 1
    log = d.log_text()
    assert log.count("not connected") == 1, log  # one state change, however many tries failed
    assert log.count("url=mqtt://") - log.count("not connected") == 2  # connected, then connected again


def test_a_hung_broker_holds_up_only_its_own_output_and_nothing_grows(workdir, broker):
    d = daemon(workdir, "d", "--device", "sim?gesture=circle&rate=1000", "--output", f"{broker.url}/lab?host=h&rate=0")
    sub = SocketSubscriber(d)
    sub.start()
    try:
        poll(lambda: output_status(d)["counters"]["sent"] > 100, what="streaming to the broker")
        broker.pause()  # SIGSTOP: the TCP connection stays up, nobody reads it
        sent_before = output_status(d)["counters"]["sent"]
        try:
            rss = []
            for _ in range(8):
                let_the_device_publish(d, 500)  # half a second of the stream at 1 kHz
                st = output_status(d)
                assert st["pending"] <= 1  # one conflated orientation per device, whatever comes
                rss.append(int(next(line.split()[1] for line in open(f"/proc/{d.proc.pid}/status")
                                    if line.startswith("VmRSS:"))))
            conflated = st["counters"]["conflated"]
            sent_while_hung = st["counters"]["sent"] - sent_before
        finally:
            broker.resume()
        sub.done.set()
        sub.join(10)
    finally:
        d.stop()
    # 4 s at 1 kHz of ~300-byte messages would be >1 MB if they queued anywhere.
    assert conflated > 1000 and sent_while_hung < 2000  # of some 4000 offered: it did stall
    assert max(rss[2:]) - rss[2] < 2048, rss  # kB: flat once the socket buffers are full
    seqs = [s for s, _ in sub.seen]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))


def test_tls_with_the_tests_own_certificate(workdir):
    b = Broker(workdir / "tls", tls=True).start()
    ca = b.certs["ca"]
    client = f"cert={b.certs['client']}&key={b.certs['client_key']}"
    tls, mtls = f"mqtts://127.0.0.1:{b.tls_port}/lab", f"mqtts://127.0.0.1:{b.mtls_port}/lab"
    # One daemon, four outputs: they are independent, so each one's state is its own.
    d = daemon(workdir, "d", "--device", STREAM,
               "--output", f"{tls}?host=secure&ca={ca}&protocol=3.1.1",    # the test's CA: trusted
               "--output", f"{tls}?host=x",                                # the system's CAs: not trusted
               "--output", f"{mtls}?host=mutual&ca={ca}&{client}",         # asks for a client cert: given
               "--output", f"{mtls}?host=m&ca={ca}")                       # ... not given
    try:
        watch = Collector(b.tls_port, "lab/secure/+/orientation", ca=ca)
        try:
            msg = json.loads(poll(lambda: watch.on("/orientation"), what="a message over TLS")[0][1])
            assert msg["device"] == "sim"
        finally:
            watch.close()
        poll(lambda: output_status(d, 2)["connected"], what="connected with a client certificate")
        untrusted = poll(lambda: (lambda s: s if s["counters"]["errors"] else None)(output_status(d, 1)),
                         what="a TLS error")
        assert not untrusted["connected"] and "certificate" in untrusted["reason"].lower(), untrusted
        refused = poll(lambda: (lambda s: s if s["counters"]["errors"] else None)(output_status(d, 3)),
                       what="a refusal without a client certificate")
        assert not refused["connected"] and refused["counters"]["sent"] == 0
        assert output_status(d, 0)["connected"] and d.proc.poll() is None
    finally:
        d.stop()
        b.stop()


def test_a_wrong_password_is_a_clear_error_in_status_not_a_crash_loop(workdir):
    b = Broker(workdir / "auth", password=("lab", "right-horse")).start()
    try:
        d = daemon(workdir, "d", "--device", STREAM, "--output", f"mqtt://lab:wrong@127.0.0.1:{b.port}/lab?host=h")
        try:
            st = poll(lambda: (lambda s: s if s["counters"]["errors"] else None)(output_status(d)), what="a refusal")
            assert not st["connected"] and "refused the login" in st["reason"], st
            assert "wrong" not in json.dumps(d.status())  # the password is never shown
            let_the_device_publish(d, 500)  # 2 s: refused credentials are retried slowly, not hammered
            assert output_status(d)["counters"]["errors"] == 1
            assert d.proc.poll() is None and d.device()["counters"]["published"] > 0
            assert d.log_text().count("not connected") == 1
        finally:
            d.stop()
        pw = workdir / "pw"
        pw.write_text("right-horse\n")
        d = daemon(workdir, "d2", "--device", STREAM,
                   "--output", f"mqtt://lab@127.0.0.1:{b.port}/lab?host=h&password_file={pw}")
        try:
            poll(lambda: output_status(d)["connected"], what="the right password from password_file")
        finally:
            d.stop()
    finally:
        b.stop()


def test_the_set_topic_is_off_by_default_and_checked_through_wire_when_on(workdir, broker):
    import paho.mqtt.client as mqtt

    off = daemon(workdir, "off", "--device", "sim?gesture=rest&rate=125", "--output", f"{broker.url}/lab?host=off")
    on = daemon(workdir, "on", "--device", "sim?gesture=rest&rate=125",
                "--output", f"{broker.url}/lab?host=on&control=1")
    pub = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
    pub.connect("127.0.0.1", broker.port)
    pub.loop_start()
    try:
        poll(lambda: output_status(on)["connected"] and output_status(off)["connected"], what="connected")
        def subscribed() -> bool:  # .../set is subscribed right after the connect: wait for it
            pub.publish("lab/on/sim/set", b'{"cmd":"reset"}').wait_for_publish(5)
            return output_status(on)["counters"]["commands"] > 0

        poll(subscribed, interval=0.1, what="the set topic subscribed")
        # One publisher's messages arrive in order: once the 4 bad ones are counted, so is
        # every reset above, and the count of applied commands is settled.
        for payload in (b'{"cmd":"set","q":[1e999,0,0,0]}', b'{"cmd":"get"}', b"not json",
                        b'{"cmd":"set","q":[0,0,0,0]}'):
            pub.publish("lab/on/sim/set", payload).wait_for_publish(5)
        poll(lambda: output_status(on)["counters"]["rejected"] == 4, what="the bad commands counted")
        applied = output_status(on)["counters"]["commands"]
        pub.publish("lab/on/sim/set", b'{"cmd":"set","q":[0,2,0,0]}').wait_for_publish(5)
        pub.publish("lab/off/sim/set", b'{"cmd":"set","q":[0,2,0,0]}').wait_for_publish(5)
        poll(lambda: output_status(on)["counters"]["commands"] == applied + 1, what="the set applied")
        with on.client() as c:
            assert c.get().q == pytest.approx((0.0, 1.0, 0.0, 0.0))
        assert output_status(on)["counters"]["rejected"] == 4
        pub.publish("lab/on/sim/set", b'{"cmd":"reset"}').wait_for_publish(5)
        poll(lambda: output_status(on)["counters"]["commands"] == applied + 2, what="the reset applied")
        with on.client() as c:
            assert c.get().q == pytest.approx((1.0, 0.0, 0.0, 0.0))
        with off.client() as c:
            assert c.get().q == pytest.approx((1.0, 0.0, 0.0, 0.0))  # off by default: not even read
        assert "commands" in output_status(off)["counters"] and output_status(off)["counters"]["commands"] == 0
    finally:
        pub.loop_stop()
        on.stop()
        off.stop()
