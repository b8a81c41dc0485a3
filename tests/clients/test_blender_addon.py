"""The Blender add-on (clients/blender/) in real Blender 3.4, headless (``-m blender``; .ci/run runs it).

One Blender process (``blender -b --factory-startup --python blender_driver.py``)
installs the add-on from its zip as a user would, enables it, connects to the
real daemon (``arcball-hid run`` on a firmware_sim pty), and is driven step by
step from here; the daemon is stopped and started again under it.  The tier
takes about 15-25 s on this machine, most of it Blender's start.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import threading
import zipfile
from pathlib import Path

import pytest

from helpers.daemon import ROOT, DaemonProcess, poll, short_dir
from helpers.native import missing

pytestmark = pytest.mark.blender

ADDON = ROOT / "clients" / "blender" / "arcball_hid_blender"
DRIVER = Path(__file__).with_name("blender_driver.py")


def to_blender_world(q):
    """Our view frame (x right, y up, z toward the viewer) -> Blender's world (Z up, Front view):
    x -> X, y -> Z, z -> -Y, so the vector part (x, y, z) becomes (x, -z, y)."""
    w, x, y, z = q
    return (w, x, -z, y)


def qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def conj(q):
    return (q[0], -q[1], -q[2], -q[3])


def same_rotation(a, b, tol=1e-5) -> bool:
    return max(abs(x - y) for x, y in zip(a, b)) < tol or max(abs(x + y) for x, y in zip(a, b)) < tol


class Blender:
    def __init__(self, workdir: Path, addon_zip: Path) -> None:
        blender = shutil.which("blender")
        if blender is None:
            missing("Blender", "blender")
        env = {"PATH": "/usr/bin:/bin", "HOME": str(workdir),
               "BLENDER_USER_SCRIPTS": str(workdir / "bscripts"), "BLENDER_USER_CONFIG": str(workdir / "bconfig")}
        self.proc = subprocess.Popen([blender, "-b", "--factory-startup", "--python", str(DRIVER), "--",
                                      str(addon_zip)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, env=env)
        self.replies: list[dict] = []
        self.output: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.output.append(line)
            if line.startswith("ABH> "):
                self.replies.append(json.loads(line[5:]))

    def __call__(self, op: str, timeout: float = 60, **kw) -> dict:
        n = len(self.replies)
        self.proc.stdin.write(json.dumps({"op": op, **kw}) + "\n")
        self.proc.stdin.flush()
        poll(lambda: len(self.replies) > n or self.proc.poll() is not None, timeout, what=f"blender {op}")
        assert len(self.replies) > n, "".join(self.output[-40:])
        reply = self.replies[n]
        assert reply["ok"], (op, reply, "".join(self.output[-20:]))
        return reply

    def close(self) -> None:
        if self.proc.poll() is None:
            with_timeout = self.proc
            try:
                self("quit", timeout=20)
                with_timeout.wait(20)
            except AssertionError:
                self.proc.kill()
                self.proc.wait(10)


@pytest.fixture
def workdir():
    d = short_dir()
    yield d
    shutil.rmtree(d, ignore_errors=True)


def make_zip(workdir: Path) -> Path:
    path = workdir / "arcball_hid_blender.zip"
    with zipfile.ZipFile(path, "w") as z:
        for f in sorted(ADDON.rglob("*.py")):
            z.write(f, f.relative_to(ADDON.parent))
    return path


def play_drag(link: Path) -> None:
    fw = subprocess.run([sys.executable, "-m", "firmware_sim", "--pty", "--link", str(link), "--opt", "gesture=drag",
                         "--opt", "loop=0", "--opt", "g_dx=700", "--opt", "g_dy=300", "--opt", "g_duration_s=0.5"],
                        cwd=str(ROOT), capture_output=True, text=True, timeout=60,
                        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert fw.returncode == 0, fw.stderr


def test_the_addon_follows_the_daemon_engages_disengages_and_survives_a_restart(workdir):
    link = workdir / "tty"
    daemon = DaemonProcess(workdir, "--device", f"ball=serial:{link}").start()
    blender = Blender(workdir, make_zip(workdir))
    try:
        installed = blender("install")
        assert installed["timer"] and installed["panel"]
        assert str(workdir / "bscripts") in installed["file"]  # installed from the zip, not from the tree
        with daemon.client() as c:
            c.reset("ball")
        connected = blender("connect", socket=str(daemon.socket))
        assert connected["devices"] == ["ball"]

        # Absolute, on the active object (the default cube), engaged with the device at identity.
        engaged = blender("engage", device="ball", target="OBJECT", mode="ABSOLUTE")
        assert engaged["object"] == "Cube" and engaged["rotation_mode"] == "QUATERNION"
        play_drag(link)
        poll(lambda: daemon.device("ball")["state"] == "disconnected", what="the gesture's end")
        with daemon.client() as c:
            final = c.get("ball")
        assert math.degrees(2 * math.acos(min(1.0, abs(final.q[0])))) > 10  # it did turn
        got = blender("wait_seq", device="ball", seq=final.seq)
        assert same_rotation(got["rot"], to_blender_world(final.q)), (got["rot"], final.q)

        # The 3-D view, absolute: the view turns the other way round, so the scene turns as the device.
        view = blender("engage", device="ball", target="VIEW", mode="ABSOLUTE")
        v0, q0 = view["view"], final.q
        q1 = (math.cos(0.3), 0.0, math.sin(0.3), 0.0)  # 34 degrees about our y
        with daemon.client() as c:
            seq = c.set(q1, device="ball").seq
        got = blender("wait_seq", device="ball", seq=seq)
        assert same_rotation(got["view"], qmul(v0, conj(qmul(q1, conj(q0)))))
        assert same_rotation(got["rot"], to_blender_world(final.q))  # the object stays put

        # Disengaged: nothing follows any more.
        blender("disengage")
        with daemon.client() as c:
            seq = c.set((1.0, 0.0, 0.0, 0.0), device="ball").seq
        still = blender("wait_seq", device="ball", seq=seq)
        assert still["view"] == got["view"] and still["rot"] == got["rot"]

        # Relative on the object: the turn since engage in the cube's own axes.
        rel = blender("engage", device="ball", target="OBJECT", mode="RELATIVE")
        rot0, qe = rel["rot"], (1.0, 0.0, 0.0, 0.0)
        q2 = (math.cos(0.2), math.sin(0.2), 0.0, 0.0)
        with daemon.client() as c:
            seq = c.set(q2, device="ball").seq
        got = blender("wait_seq", device="ball", seq=seq)
        assert same_rotation(got["rot"], qmul(rot0, qmul(conj(qe), q2)))

        # The daemon restarts under it: the add-on reconnects, stays engaged and follows again.
        blender("engage", device="ball", target="OBJECT", mode="ABSOLUTE")
        before = blender("state")
        assert daemon.stop() == 0
        blender("wait_status", status="daemon gone")
        daemon = DaemonProcess(workdir, "--device", f"ball=serial:{link}", state=daemon.state,
                               socket_path=daemon.socket).start()
        back = blender("wait_status", status="connected")
        assert back["reconnects"] >= 1 and back["engaged"]
        q3 = (math.cos(0.4), 0.0, 0.0, math.sin(0.4))
        with daemon.client() as c:
            seq = c.set(q3, device="ball").seq
        got = blender("wait_seq", device="ball", seq=seq)
        expected = qmul(to_blender_world(q3), qmul(conj(to_blender_world(q2)), before["rot"]))
        assert same_rotation(got["rot"], expected)

        assert blender("disable")["timer"] is False
    finally:
        blender.close()
        daemon.stop()
