"""One QEMU guest for the kernel tier: boot it, talk to its agent, run daemons in it, stop it.

    g = Guest(image, run_dir, devices=[("usb-mouse", "mouse0")]); g.start()
    g.qmp.move("mouse0", 10, 0)                   # QMP (tests/kernel/qmp.py)
    g.run(["arcball-hid", "devices", "--json"])   # a command in the guest (rc, out, err)
    d = g.start_daemon(["--device", "m=hidraw:/dev/hidraw0"]); c = g.client()
    g.stop()

Layout of ``run_dir``: QEMU's sockets (qmp.sock, agent.sock, ab.sock: the host
ends of QEMU's QMP and virtio-serial ports), console.log (the guest's ttyS0),
qemu.log, and share/, the guest's writable 9p share, mounted in the guest at
the same path: stage2.sh, configs the tests write, every guest process's log.

One daemon at a time listens on the guest's /run/ab/ab.sock, which the bridge
joins to ``run_dir/ab.sock``; ``client()`` connects to it with the project's
own ``Client``.  The bridge serves one host connection at a time, so the open
client is closed before a daemon is replaced.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from arcball_hid.client import Client

from image import Image
from qmp import Qmp

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
VENV_BIN = Path(sys.executable).parent  # the venv running pytest: the guest sees it at the same path
# In a world-writable (sticky) dir, so a daemon run as an unprivileged user can bind there too.
GUEST_RUN = "/run/ab"
GUEST_SOCKET = f"{GUEST_RUN}/ab.sock"
BOOT_TIMEOUT_S = 180.0  # ~10 s alone on the machine; generous for a loaded 2-core host
DAEMON_TIMEOUT_S = 120.0
# Kernel options that save seconds under TCG (from the recipe): no crypto self-tests, no
# mitigations, trust the TSC; panic=-1 with -no-reboot makes a panic end QEMU.
FAST = "cryptomgr.notests rodata=off mitigations=off tsc=reliable no_timer_check noreplace-smp panic=-1"

STAGE2 = """#!/bin/sh
# Stage 2, in the chroot of the host's root: the agent (PID 1 from here on) and the bridge.
export PATH={venv}:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
export HOME=/run TMPDIR=/run LANG=C.UTF-8
# The agent imports numpy before it forks commands: no BLAS threads in a process that forks.
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
cd /run
mkdir -p -m 1777 {run}
echo "stage2: uptime $(cut -d' ' -f1 /proc/uptime)"
{python} {here}/guest_bridge.py {socket} > {share}/bridge.log 2>&1 &
exec {python} {here}/guest_agent.py > {share}/agent.log 2>&1
"""


class GuestError(RuntimeError):
    """The guest, its agent or a daemon in it did not do what was asked (the message says what)."""


class Daemon:
    """A daemon started in the guest: its pid there and its log on the host."""

    def __init__(self, pid: int, log: Path) -> None:
        self.pid, self.log = pid, log
        self.args: tuple = ()

    def log_text(self) -> str:
        return self.log.read_text(errors="replace") if self.log.exists() else ""


class Guest:
    def __init__(self, image: Image, run_dir: Path, devices: list[tuple[str, str]]) -> None:
        self.image, self.run_dir, self.devices = image, Path(run_dir), list(devices)
        self.share = self.run_dir / "share"
        self.proc: subprocess.Popen | None = None
        self.qmp: Qmp | None = None
        self._agent: socket.socket | None = None
        self._abuf = b""
        self._ids = 0
        self._client: Client | None = None
        self.daemon: Daemon | None = None
        self._daemons = 0
        self._logs = 0
        self.boot_s = 0.0
        self.qmp_display: dict[str, str] = {}  # pointer's QOM id -> the display its console is

    # -- lifecycle --------------------------------------------------------------
    def command_line(self) -> list[str]:
        r, s = self.run_dir, self.share
        usb = [a for driver, qid in self.devices
               for a in ("-device", f"{driver},id={qid},bus=xhci.0" + self._display_prop(driver, qid))]
        # Display devices only for their QemuConsoles: input-send-event sends to one console;
        # the tablet is bound to display1 (usb-tablet's display=), the mouse takes display0's,
        # so a button press goes to the device the test means and not to whichever pointer
        # QEMU activated last.  (One usb-mouse and one usb-tablet at a time.)
        displays = ["-device", "VGA,id=display0", "-device", "secondary-vga,id=display1"]
        return [
            "qemu-system-x86_64", "-accel", "tcg", "-cpu", "max", "-m", "384", "-smp", "1",
            "-nodefaults", "-no-user-config", "-no-reboot", "-display", "none",
            *displays,
            "-machine", "pc,i8042=off,vmport=off,hpet=off,smbus=off",
            "-kernel", str(self.image.kernel), "-initrd", str(self.image.initrd),
            "-append", f"console=ttyS0 quiet loglevel=3 {FAST} share={s}",
            "-chardev", f"file,id=con,path={r}/console.log", "-serial", "chardev:con",
            "-device", "qemu-xhci,id=xhci", *usb,
            "-fsdev", "local,id=hostroot,path=/,security_model=none,readonly=on,multidevs=remap",
            "-device", "virtio-9p-pci,fsdev=hostroot,mount_tag=hostroot",
            "-fsdev", f"local,id=share,path={s},security_model=none",
            "-device", "virtio-9p-pci,fsdev=share,mount_tag=share",
            "-device", "virtio-serial-pci",
            "-chardev", f"socket,id=ab,path={r}/ab.sock,server=on,wait=off",
            "-device", "virtserialport,chardev=ab,name=arcball",
            "-chardev", f"socket,id=ag,path={r}/agent.sock,server=on,wait=off",
            "-device", "virtserialport,chardev=ag,name=agent",
            "-qmp", f"unix:{r}/qmp.sock,server=on,wait=off",
        ]

    def _display_prop(self, driver: str, qom_id: str) -> str:
        if driver == "usb-mouse":
            # usb-mouse has no display= property: it stays unbound, and QEMU gives the
            # events of display0 (which no device is bound to) to the unbound pointer.
            self.qmp_display[qom_id] = "display0"
            return ""
        if driver == "usb-tablet":
            self.qmp_display[qom_id] = "display1"
            return ",display=display1"
        return ""

    def device_add(self, driver: str, qom_id: str) -> None:
        """Plug a USB HID device in (a tablet bound to its console, as at boot)."""
        prop = self._display_prop(driver, qom_id)
        self.qmp.display.update(self.qmp_display)
        self.qmp.device_add(driver, qom_id, **({"display": "display1"} if prop else {}))

    def start(self) -> Guest:
        self.share.mkdir(parents=True, exist_ok=True)
        py = VENV_BIN / "python"
        (self.share / "stage2.sh").write_text(STAGE2.format(
            venv=VENV_BIN, python=py, here=HERE, socket=GUEST_SOCKET, share=self.share, run=GUEST_RUN))
        for name in ("qmp.sock", "agent.sock", "ab.sock"):
            (self.run_dir / name).unlink(missing_ok=True)
        t0 = time.monotonic()
        with open(self.run_dir / "qemu.log", "wb") as log:
            self.proc = subprocess.Popen(self.command_line(), stdin=subprocess.DEVNULL, stdout=log,
                                         stderr=subprocess.STDOUT)
        try:
            self.qmp = Qmp(str(self.run_dir / "qmp.sock"))
            self.qmp.display.update(self.qmp_display)
            self._agent = self._connect(self.run_dir / "agent.sock")
            deadline = t0 + BOOT_TIMEOUT_S
            while True:  # the first ping waits in QEMU until the guest opens the port
                try:
                    self.agent("ping", timeout=min(10.0, max(0.1, deadline - time.monotonic())))
                    break
                except TimeoutError:
                    if time.monotonic() > deadline or self.proc.poll() is not None:
                        raise GuestError(f"the guest's agent did not answer in {BOOT_TIMEOUT_S:.0f} s "
                                         f"(QEMU rc={self.proc.poll()})") from None
        except BaseException:
            self.stop()
            raise
        self.boot_s = time.monotonic() - t0
        return self

    def _connect(self, path: Path) -> socket.socket:
        deadline = time.monotonic() + 30
        while True:
            s = socket.socket(socket.AF_UNIX)
            try:
                s.connect(str(path))
                return s
            except (FileNotFoundError, ConnectionRefusedError):
                s.close()
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    raise GuestError(f"QEMU did not create {path} (rc={self.proc.poll()})") from None
                time.sleep(0.05)

    def stop(self) -> None:
        self.close_client()
        if self.qmp is not None:
            with contextlib.suppress(OSError, ConnectionError, TimeoutError):  # QEMU gone already: wait() reaps it
                self.qmp.command("quit")
            self.qmp.close()
            self.qmp = None
        if self._agent is not None:
            self._agent.close()
            self._agent = None
        if self.proc is not None:
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
            self.proc = None

    # -- the agent --------------------------------------------------------------
    def agent(self, op: str, timeout: float = 120.0, **args) -> dict:
        """One request to the guest agent; raises GuestError with the guest's error."""
        self._ids += 1
        ident = self._ids
        self._agent.sendall(json.dumps({"id": ident, "op": op, **args}).encode() + b"\n")
        deadline = time.monotonic() + timeout
        while True:
            while b"\n" in self._abuf:
                line, self._abuf = self._abuf.split(b"\n", 1)
                reply = json.loads(line)
                if reply.get("id") == ident:
                    if "error" in reply and op != "wait":
                        raise GuestError(f"agent {op}: {reply['error']}")
                    return reply
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"agent {op}: no reply in {timeout:.0f} s")
            self._agent.settimeout(left)
            try:
                chunk = self._agent.recv(65536)
            except TimeoutError:
                continue
            if not chunk:
                raise GuestError("the agent's port closed (QEMU gone?)")
            self._abuf += chunk

    def run(self, argv: list[str], timeout: float = 120.0, **kw) -> tuple[int | None, str, str]:
        r = self.agent("run", timeout=timeout + 10, argv=argv, limit=timeout, **kw)
        return r["rc"], r["out"], r["err"]

    def read(self, path: str) -> str:
        return self.agent("read", path=path)["text"]

    def cli(self, argv: list[str], timeout: float = 120.0, **kw) -> tuple[int, str]:
        """``arcball-hid ARGV`` in the guest (forked by the agent): (rc, stdout and stderr)."""
        log = self.share / f"cli-{self._next_log()}.log"
        r = self.agent("cli", timeout=timeout, argv=argv, log=str(log), wait=True, **kw)
        return r["rc"], r["out"]

    def cli_spawn(self, argv: list[str], log: Path, **kw) -> int:
        """``arcball-hid ARGV`` in the background (forked by the agent); its output to ``log``."""
        return self.agent("cli", argv=argv, log=str(log), **kw)["pid"]

    def _next_log(self) -> int:
        self._logs += 1
        return self._logs

    def kill(self, pid: int, sig: int = signal.SIGTERM, timeout: float = 60.0) -> int | None:
        self.agent("signal", pid=pid, sig=int(sig))
        return self.agent("wait", timeout=timeout + 10, pid=pid, limit=timeout)["rc"]

    def fds(self, pid: int) -> dict[str, str]:
        return self.agent("fds", pid=pid)["fds"]

    # -- the daemon -------------------------------------------------------------
    def start_daemon(self, args: list[str], *, user: int | None = None) -> Daemon:
        """Stop the running daemon (if any), start ``arcball-hid run ARGS --socket S --state F``.

        TMPDIR is unset and the guest's /tmp is the host's, read-only: a daemon given its
        socket must not need a temp dir.  ``user``: run as that uid and gid (setpriv).
        """
        self.stop_daemon()
        self._daemons += 1
        n = self._daemons
        log = self.share / f"daemon-{n}.log"
        argv = ["run", *args, "--socket", GUEST_SOCKET, "--state", f"{GUEST_RUN}/state-{n}.json"]
        self.daemon = Daemon(self.cli_spawn(argv, log, unset=["TMPDIR"], user=user), log)
        self.daemon.args = (tuple(args), user)
        return self.daemon

    def ensure_daemon(self, args: list[str], *, user: int | None = None) -> Client:
        """A client of a daemon run with ``args``: the running one if it has them, else a new one."""
        if self.daemon is None or self.daemon.args != (tuple(args), user) or self._client is None:
            self.start_daemon(args, user=user)
            return self.client()
        return self._client

    def stop_daemon(self) -> None:
        self.close_client()
        if self.daemon is not None:
            self.kill(self.daemon.pid)
            self.daemon = None

    def client(self, timeout: float = DAEMON_TIMEOUT_S) -> Client:
        """The project's Client on the daemon in the guest (waits for its hello; fails at
        once, with its log, if the daemon exits instead)."""
        self.close_client()
        deadline = time.monotonic() + timeout
        while True:
            c = Client(str(self.run_dir / "ab.sock"), timeout=5.0)
            try:
                c.connect()
                break
            except TimeoutError:
                c.close()  # the bridge starts over when the host end goes
            if self.daemon is not None:
                rc = self.agent("wait", pid=self.daemon.pid, limit=0)["rc"]
                if rc is not None:
                    log = self.daemon.log_text()
                    self.daemon = None
                    raise GuestError(f"the daemon exited with {rc} before serving:\n{log}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"no daemon hello through the bridge in {timeout:.0f} s")
        c.timeout = 30.0
        self._client = c
        return c

    def close_client(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    # -- logs for failure reports -------------------------------------------------
    def logs(self) -> dict[str, str]:
        out = {}
        for path in [self.run_dir / "console.log", self.run_dir / "qemu.log", *sorted(self.share.glob("*.log"))]:
            if path.exists():
                text = path.read_text(errors="replace")
                out[path.name] = text[-6000:]
        return out
