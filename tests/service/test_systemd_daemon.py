"""systemd integration of the real daemon: READY=1/STOPPING=1 over $NOTIFY_SOCKET, and
socket activation (a listening socket passed as fd 3 with LISTEN_FDS/LISTEN_PID, the way
systemd passes it)."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys

import pytest

from helpers.daemon import ROOT, poll, short_dir
from arcball_hid.client import Client


@pytest.fixture
def workdir():
    d = short_dir()
    yield d
    shutil.rmtree(d, ignore_errors=True)


def env_for(workdir, **extra):
    env = dict(os.environ, XDG_RUNTIME_DIR=str(workdir), XDG_STATE_HOME=str(workdir / "state"),
               XDG_CONFIG_HOME=str(workdir / "cfg"), PYTHONPATH=str(ROOT), **extra)
    env.pop("ARCBALL_HID_SOCKET", None)
    return env


def test_ready_and_stopping_notifications(workdir):
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(workdir / "notify"))
    notify.settimeout(20)
    proc = subprocess.Popen(
        [sys.executable, "-m", "arcball_hid", "run", "--device", "sim?gesture=rest&rate=125"],
        env=env_for(workdir, NOTIFY_SOCKET=str(workdir / "notify")), cwd=str(ROOT),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        ready = notify.recv(4096).decode()
        assert "READY=1" in ready and "STATUS=serving 1 device" in ready
        with Client(workdir / "arcball-hid.sock") as c:  # ready means the socket accepts
            assert c.hello.devices == ("sim",)
        proc.send_signal(signal.SIGTERM)
        assert "STOPPING=1" in notify.recv(4096).decode()
        assert proc.wait(20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        notify.close()


def test_socket_activation_adopts_fd_3(workdir):
    path = workdir / "activated.sock"
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(str(path))
    listener.listen(8)
    fd = listener.fileno()
    # What systemd does between fork and exec: the socket at fd 3, LISTEN_PID = the
    # daemon's own pid (execv keeps the pid), LISTEN_FDS = 1.
    launcher = (
        "import os, sys; fd = int(sys.argv[1]); os.dup2(fd, 3); os.set_inheritable(3, True)\n"
        "if fd != 3: os.close(fd)\n"
        "os.environ.update(LISTEN_PID=str(os.getpid()), LISTEN_FDS='1', LISTEN_FDNAMES='arcball-hid.socket')\n"
        "os.execv(sys.executable, [sys.executable, '-m', 'arcball_hid', 'run', '--device', sys.argv[2]])\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", launcher, str(fd), "sim?gesture=rest&rate=125"],
        env=env_for(workdir), cwd=str(ROOT), pass_fds=(fd,),
        stdout=subprocess.DEVNULL, stderr=open(workdir / "log", "wb"),
    )
    listener.close()
    try:
        def hello():
            with Client(path, timeout=2) as c:
                return c.hello

        try:
            assert poll(hello, 20, what="the adopted socket").devices == ("sim",)
        except AssertionError:
            raise AssertionError((workdir / "log").read_text()) from None
        assert not (workdir / "arcball-hid.sock").exists()  # it did not bind its own
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 0, (workdir / "log").read_text()
        assert path.exists()  # systemd owns the socket file; the daemon leaves it
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
