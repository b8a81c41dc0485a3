"""A real ``arcball-hid run`` subprocess for the daemon tests (not collected: no test_ prefix).

Everything is real: the daemon is ``python -m arcball_hid run`` in its own
process (so ``kill -9`` is a real crash), the socket a real Unix socket in a
short temporary directory (socket paths must stay under ~100 characters, and
pytest's tmp_path can be longer), devices are firmware_sim over real ptys.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from arcball_hid.client import Client

ROOT = Path(__file__).resolve().parents[2]


def poll(pred, timeout: float = 15.0, interval: float = 0.02, what: str = "condition"):
    """Call ``pred`` until it returns a truthy value (returned) or ``timeout`` passes (AssertionError)."""
    deadline = time.monotonic() + timeout
    last_exc = None
    while time.monotonic() < deadline:
        try:
            value = pred()
        except (OSError, ConnectionError, KeyError, IndexError) as exc:
            last_exc = exc
            value = None
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out waiting for {what} (last error: {last_exc!r})")


def short_dir() -> Path:
    return Path(tempfile.mkdtemp(prefix="abh-", dir="/tmp"))


class DaemonProcess:
    """``python -m arcball_hid run`` with a private socket, state file and config home."""

    def __init__(self, workdir: Path, *args: str, state: Path | None = None, socket_path: Path | None = None) -> None:
        self.workdir = workdir
        self.socket = socket_path or workdir / "d.sock"
        self.state = state or workdir / "state.json"
        self.args = args
        self.log = workdir / f"daemon-{time.monotonic_ns()}.log"
        self.proc: subprocess.Popen | None = None

    def start(self, wait: bool = True) -> DaemonProcess:
        env = dict(os.environ)
        env.update(XDG_CONFIG_HOME=str(self.workdir / "cfg"), XDG_RUNTIME_DIR=str(self.workdir),
                   PYTHONPATH=str(ROOT))
        env.pop("ARCBALL_HID_SOCKET", None)
        env.pop("NOTIFY_SOCKET", None)
        env["PYTHONFAULTHANDLER"] = "1"
        with open(self.log, "wb") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "arcball_hid", "run", "--socket", str(self.socket),
                 "--state", str(self.state),
                 "--event-loop", os.environ.get("ARCBALL_HID_TEST_LOOP", "asyncio"), *self.args],
                stdout=log, stderr=subprocess.STDOUT, env=env, cwd=str(ROOT),
            )
        if wait:
            self.wait_ready()
        return self

    def wait_ready(self, timeout: float = 20.0) -> None:
        def up() -> bool:
            if self.proc is not None and self.proc.poll() is not None:
                raise AssertionError(f"daemon exited with {self.proc.returncode}:\n{self.log_text()}")
            with Client(self.socket, timeout=2) as c:
                return c.hello is not None

        poll(up, timeout, what="the daemon's socket")

    def client(self, timeout: float = 5.0) -> Client:
        c = Client(self.socket, timeout=timeout)
        c.connect()
        return c

    def status(self) -> dict:
        with self.client() as c:
            return c.status()

    def device(self, name: str | None = None) -> dict:
        devices = self.status()["devices"]
        return devices[0] if name is None else next(d for d in devices if d["name"] == name)

    def log_text(self) -> str:
        try:
            return self.log.read_text(errors="replace")
        except OSError:
            return ""

    def signal(self, sig: int) -> None:
        assert self.proc is not None
        self.proc.send_signal(sig)

    def kill9(self) -> None:
        assert self.proc is not None
        self.proc.kill()
        self.proc.wait(10)

    def stop(self, timeout: float = 10.0) -> int:
        if self.proc is None:
            return 0
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.proc.returncode
