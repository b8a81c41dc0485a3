"""The spnav output against the real libspnav (Debian's libspnav-dev 1.0) and the real daemon.

Nothing is faked: ``arcball-hid run --spnav`` in its own process reads a
firmware_sim on a real pty through the serial source; the clients are a C
program linked with ``-lspnav -lm`` (connecting with ``spnav_open()``
through ``SPNAV_SOCKET``, as any libspnav program does), a second copy of it
that never reads, and a protocol-0 client speaking the old protocol on a
raw socket (only a float sensitivity, as libspnav before 0.3 did).

The gesture starts only once the clients are connected and have made their
requests: libspnav reads the next 32 bytes after a request as the reply, so
(as with spacenavd) a request made while motion streams may take an event
for its answer.

Tolerance of the integrated rotation: the output carries each axis's
rounding to the next event, so on every axis the sum of value x period is
within half a unit-millisecond of the true one after each event with a
period (a zero event keeps the carry); one unit-millisecond is
(full_scale_dps / full_scale) / 1000 degrees = 5.1e-4 deg at the defaults,
so the rounding bound is under 1e-3 deg over the three axes.  A reader that
falls behind gets several steps merged into one event, their rotation
vectors added, which differs from composing them by second-order terms
(about 1e-3 deg for this straight drag).  The test allows 0.01 deg
(1.7e-4 rad), where an off-by-one in a period or a sign would be off by
degrees.
"""

from __future__ import annotations

import math
import shutil
import socket
import struct
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from helpers.daemon import ROOT, DaemonProcess, poll, short_dir
from helpers.native import compile_c, require_libspnav
from arcball_hid.quaternion import quat_conjugate, quat_mul, quat_normalize

PROGRAM = Path(__file__).resolve().parents[1] / "data" / "spnav" / "spnav_events.c"
FULL_SCALE, FULL_SCALE_DPS = 350.0, 180.0
RAD_PER_UNIT_MS = math.radians(FULL_SCALE_DPS) / FULL_SCALE / 1000.0
TOLERANCE_RAD = math.radians(0.01)


@pytest.fixture(scope="module")
def spnav_events(tmp_path_factory):
    require_libspnav()
    out = tmp_path_factory.mktemp("spnavc") / "spnav_events"
    return compile_c(PROGRAM, out, "-std=c99", "-Wall", "-Wextra", "-Werror", libs=("-lspnav", "-lm"))


@pytest.fixture
def workdir():
    d = short_dir()
    yield d
    shutil.rmtree(d, ignore_errors=True)


class Lines:
    """A subprocess's stdout, line by line, collected by a thread (so the test can wait on it)."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def events(self, kind: str) -> list[list[int]]:
        return [[int(v) for v in line.split()[1:]] for line in list(self.lines) if line.split()[:1] == [kind]]


def start_client(binary: Path, sock: Path, *args: str) -> Lines:
    """A libspnav client in protocol 1.  libspnav waits 300 ms for the handshake's answer and the
    daemon does not answer later than 200 ms after the accept (docs/spnav.md); on a machine so
    loaded that it missed that, the client is in protocol 0: that case is tested on its own
    (Proto0Client), here the client connects again (at most 5 times)."""
    env = {"SPNAV_SOCKET": str(sock), "PATH": "/usr/bin:/bin"}
    for _attempt in range(5):
        proc = subprocess.Popen([str(binary), *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                text=True, env=env)
        lines = Lines(proc)
        poll(lambda: "ready" in lines.lines or proc.poll() is not None, what="the libspnav client ready")
        assert "ready" in lines.lines, lines.lines
        if "proto 1" in lines.lines:
            return lines
        proc.kill()
        proc.wait(5)
    raise AssertionError(f"libspnav never got protocol 1: {lines.lines}")


class Proto0Client:
    """An old (protocol 0) client: sends its sensitivity as one float, then reads 32-byte events."""

    def __init__(self, path: Path, sensitivity: float) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.connect(str(path))
        self.sock.sendall(struct.pack("=f", sensitivity))
        self.events: list[tuple[int, ...]] = []
        self._buf = b""
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while True:
            try:
                data = self.sock.recv(4096)
            except OSError:
                return
            if not data:
                return
            self._buf += data
            while len(self._buf) >= 32:
                self.events.append(struct.unpack("=8i", self._buf[:32]))
                self._buf = self._buf[32:]

    def close(self) -> None:
        self.sock.close()


def integrate(motions: list[list[int]], gain: float = 1.0) -> tuple[float, float, float, float]:
    """Compose the rotations of spnav motion events (x y z rx ry rz period) in our view frame."""
    q = (1.0, 0.0, 0.0, 0.0)
    for m in motions:
        rx, ry, rz, period = m[3], m[4], m[5], m[6]
        # spacenavd's z points into the screen: its rz is our -z (docs/spnav.md).
        v = [c * period * RAD_PER_UNIT_MS / gain for c in (rx, ry, -rz)]
        angle = math.sqrt(sum(c * c for c in v))
        if angle == 0.0:
            continue
        s = math.sin(angle / 2) / angle
        q = quat_normalize(quat_mul((math.cos(angle / 2), v[0] * s, v[1] * s, v[2] * s), q))
    return q


def angle_between(a, b) -> float:
    d = quat_mul(a, quat_conjugate(b))
    return 2.0 * math.atan2(math.sqrt(d[1] ** 2 + d[2] ** 2 + d[3] ** 2), abs(d[0]))


def play(workdir: Path, link: Path, gesture: str, *opts: str) -> subprocess.Popen:
    args = [sys.executable, "-m", "firmware_sim", "--pty", "--link", str(link), "--opt", f"gesture={gesture}",
            "--opt", "loop=0"]
    for opt in opts:
        args += ["--opt", opt]
    return subprocess.Popen(args, cwd=str(ROOT), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})


def test_libspnav_clients_see_the_daemons_rotation_buttons_in_order_and_a_stalled_one_stalls_nobody(
        workdir, spnav_events):
    link = workdir / "tty"
    daemon = DaemonProcess(workdir, "--spnav", "--device", f"ball=serial:{link}").start()
    clients = []
    try:
        spnav_sock = workdir / "spnav.sock"
        poll(lambda: spnav_sock.exists(), what="the spnav socket")
        reader = start_client(spnav_events, spnav_sock)
        clients.append(reader)
        assert "proto 1" in reader.lines
        (name_line,) = [line for line in reader.lines if line.startswith("name ")]
        assert name_line.split(" ", 2)[2].startswith("ball")  # spnav_dev_name names the configured device
        stalled = start_client(spnav_events, spnav_sock, "--no-read")
        clients.append(stalled)
        old = Proto0Client(spnav_sock, 2.0)
        q_before = daemon.client().get("ball").q

        # A drag with button 1 held, twice over (the firmware restarts: a second connection).
        for _ in range(2):
            fw = play(workdir, link, "drag", "g_dx=900", "g_dy=-400", "g_duration_s=0.6")
            assert fw.wait(30) == 0, fw.stderr.read()
        # Done when the daemon has seen the device go and the reader has had the zero event.
        poll(lambda: daemon.device("ball")["state"] == "disconnected", what="the device gone")
        poll(lambda: reader.events("m") and reader.events("m")[-1][:6] == [0] * 6, what="the zero event")
        q_after = daemon.client().get("ball").q

        motions = reader.events("m")
        moved = [m for m in motions if any(m[:6])]
        assert len(moved) > 10  # (fewer than the reports when the reader falls behind: merged)
        # No event claims a rate far beyond what the gesture's speed gives (a few times full scale).
        assert max(abs(v) for m in moved for v in m[3:6]) < 20 * FULL_SCALE
        assert all(m[0] == m[1] == m[2] == 0 for m in motions)  # no wheel mapped: no translation
        truth = quat_mul(q_after, quat_conjugate(q_before))
        assert angle_between(truth, (1, 0, 0, 0)) > math.radians(20)  # the gesture did turn it
        error = angle_between(integrate(motions), truth)
        assert error < TOLERANCE_RAD, f"{math.degrees(error):.5f} degrees"
        # Buttons: press and release of button 1 (spacenavd's 0), in order, once per drag.
        assert reader.events("b") == [[1, 0], [0, 0], [1, 0], [0, 0]]

        # The protocol-0 client got the same stream with its sensitivity 2 applied.
        poll(lambda: old.events and old.events[-1][1:7] == (0,) * 6 and len(old.events) >= len(moved),
             what="the protocol-0 client's events")
        old_motions = [list(e[1:]) for e in old.events if e[0] == 0]
        assert [e[:3] for e in old.events if e[0] in (1, 2)] == [(1, 0, 1), (2, 0, 0), (1, 0, 1), (2, 0, 0)]
        assert angle_between(integrate(old_motions, gain=2.0), truth) < TOLERANCE_RAD

        # The client that never read held everyone up by nothing: its motion was merged.
        status = daemon.status()
        (spnav,) = [o for o in status["outputs"] if o["name"] == "spnav"]
        by_pending = sorted(spnav["clients"], key=lambda c: c["motion_conflated"])
        assert by_pending[-1]["motion_conflated"] > 0
        assert len(spnav["clients"]) == 3
        old.close()
    finally:
        for c in clients:
            c.proc.kill()
            c.proc.wait(5)
        daemon.stop()


def test_a_socket_spacenavd_holds_is_not_taken_over_and_a_stale_one_is_replaced(workdir, spnav_events):
    held = workdir / "held.sock"
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(str(held))
    listener.listen(1)
    stale = workdir / "spnav.sock"
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    dead.bind(str(stale))
    dead.close()  # the file stays, nobody listens: what a crashed daemon leaves
    config = workdir / "c.toml"
    config.write_text(f'[spnav]\nenabled = true\nsocket = "{held}"\n')
    daemon = DaemonProcess(workdir, "--config", str(config), "--device", "sim?gesture=rest").start()
    try:
        poll(lambda: "not taking it over" in daemon.log_text(), what="the refusal in the log")
        (spnav,) = daemon.status()["outputs"]
        assert not spnav["connected"] and "spacenavd" in spnav["reason"]
        assert held.exists()
    finally:
        daemon.stop()
        listener.close()
    daemon = DaemonProcess(workdir, "--spnav", "--device", "sim?gesture=rest").start()
    try:
        poll(lambda: daemon.status()["outputs"][0]["connected"], what="the spnav socket bound")
        client = start_client(spnav_events, stale)
        assert "proto 1" in client.lines
        client.proc.kill()
        client.proc.wait(5)
    finally:
        daemon.stop()
    assert not stale.exists()  # removed at the stop


class WheelFirmware:
    """A trackball with a wheel on a real pty, played from here (firmware_sim's gestures move no
    wheel): a HELLO when the host asks, then the reports the test writes."""

    def __init__(self, link: Path) -> None:
        import os
        import tty

        from arcball_hid import framing
        from firmware_sim.models import Trackball

        self.os, self.framing = os, framing
        self.model = Trackball(cpi=800, wheel=True)
        self.encoder = framing.Encoder()
        self.master, slave = os.openpty()
        tty.setraw(self.master)
        tty.setraw(slave)
        self.slave = slave  # kept open so the line discipline stays raw
        link.symlink_to(os.ttyname(slave))
        self.lock = threading.Lock()
        self.hellos = 0
        threading.Thread(target=self._answer, daemon=True).start()

    def _answer(self) -> None:
        decoder = self.framing.Decoder(track_sequence=False, direction="host_to_device")  # reads the host's requests
        while True:
            try:
                data = self.os.read(self.master, 4096)
            except OSError:
                return
            decoder.receive_data(data)
            for event in decoder.events_received():
                if isinstance(event, self.framing.DescriptorRequest):
                    with self.lock:
                        self.os.write(self.master, self.encoder.hello(0, self.model.descriptor, self.model.name,
                                                                      0x1209, self.model.product_id))
                        self.hellos += 1

    def report(self, t_us: int, dx: int, dy: int, wheel: int, buttons: int) -> None:
        with self.lock:
            self.os.write(self.master, self.encoder.input_report(t_us, self.model.pack((dx, dy, wheel), buttons)))

    def close(self) -> None:
        self.os.close(self.master)
        self.os.close(self.slave)


def test_the_wheel_drives_the_configured_translation_axis(workdir, spnav_events):
    link = workdir / "tty"
    fw = WheelFirmware(link)
    config = workdir / "c.toml"
    config.write_text(f'[spnav]\nenabled = true\nwheel = "z"\ntranslate_gain = 40.0\n\n'
                      f'[[device]]\nname = "ball"\nurl = "serial:{link}"\nprofile = "mouse"\n')
    daemon = DaemonProcess(workdir, "--config", str(config)).start()
    reader = None
    try:
        poll(lambda: daemon.device("ball")["state"] == "connected", what="the wheel trackball")
        reader = start_client(spnav_events, workdir / "spnav.sock")
        for i in range(50):  # one wheel count toward the viewer every millisecond, nothing else
            fw.report(10_000 + i * 1000, 0, 0, 1, 0)
        fw.report(10_000 + 50 * 1000, 0, 0, 0, 0b010)  # then button 2 down and up
        fw.report(10_000 + 51 * 1000, 0, 0, 0, 0)
        poll(lambda: reader.events("b") == [[1, 1], [0, 1]], what="button 2 (spnav's 1) pressed, released")
        motions = reader.events("m")
        assert all(m[0] == m[1] == m[3] == m[4] == m[5] == 0 for m in motions)  # only z moved
        # Our +z (toward the viewer) is spacenavd's -z; each count is 40 unit-milliseconds, and
        # the carried rounding keeps the sum within half a unit-millisecond.
        assert abs(sum(m[2] * m[6] for m in motions) - (-50 * 40.0)) <= 0.5
    finally:
        if reader is not None:
            reader.proc.kill()
            reader.proc.wait(5)
        daemon.stop()
        fw.close()
