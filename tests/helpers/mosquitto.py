"""A real mosquitto for the MQTT tests (not collected: no test_ prefix).

Debian's ``/usr/sbin/mosquitto`` (``scripts/install-test-deps.sh`` installs it),
started on a free loopback port with its own config file in the test's tmp
directory: anonymous or with a password file (made by ``mosquitto_passwd`` when
present, else written in its hashed format), optionally with a TLS listener
whose CA and server certificate the test makes with the openssl CLI.  Missing
mosquitto fails the test in CI (``$CI`` set) naming the package, and skips it,
saying so, elsewhere.
"""

from __future__ import annotations

import base64
import contextlib
import getpass
import hashlib
import os
import secrets
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

MOSQUITTO = "/usr/sbin/mosquitto"


def require(program: str, package: str) -> str:
    path = program if os.path.isabs(program) and os.access(program, os.X_OK) else shutil.which(program)
    if path:
        return path
    why = f"{program} is missing: install the Debian package {package} (scripts/install-test-deps.sh)"
    if os.environ.get("CI"):
        pytest.fail(why)
    pytest.skip(why + " [skipped outside CI only; in CI this test fails]")
    raise AssertionError("unreachable")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_password_file(path: Path, user: str, password: str) -> None:
    """``user:password`` in mosquitto's own format: mosquitto_passwd if present, else
    its ``$7$`` format (PBKDF2-SHA512, 101 iterations, 12-byte salt) written here."""
    tool = shutil.which("mosquitto_passwd")
    if tool:
        subprocess.run([tool, "-b", "-c", str(path), user, password], check=True, capture_output=True)
    else:
        salt = secrets.token_bytes(12)
        digest = hashlib.pbkdf2_hmac("sha512", password.encode(), salt, 101)
        line = f"{user}:$7$101${base64.b64encode(salt).decode()}${base64.b64encode(digest).decode()}\n"
        path.write_text(line)
    path.chmod(0o600)


EC_KEY = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1")  # quick to make, unlike RSA


def make_certificates(directory: Path) -> dict[str, Path]:
    """A CA, a server certificate for 127.0.0.1/localhost and a client certificate, both signed by it (openssl CLI)."""
    openssl = require("openssl", "openssl")
    d = directory
    files = {k: d / f"{k}.pem" for k in ("ca", "ca_key", "server", "server_key", "client", "client_key")}
    run = lambda *args: subprocess.run([openssl, *args], check=True, capture_output=True)  # noqa: E731
    run("req", "-x509", *EC_KEY, "-nodes", "-days", "2", "-subj", "/CN=arcball-hid test CA",
        "-keyout", str(files["ca_key"]), "-out", str(files["ca"]))
    csr = d / "server.csr"
    run("req", *EC_KEY, "-nodes", "-subj", "/CN=localhost",
        "-keyout", str(files["server_key"]), "-out", str(csr))
    ext = d / "san.ext"
    ext.write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    run("x509", "-req", "-in", str(csr), "-CA", str(files["ca"]), "-CAkey", str(files["ca_key"]),
        "-CAcreateserial", "-days", "2", "-extfile", str(ext), "-out", str(files["server"]))
    csr = d / "client.csr"
    run("req", *EC_KEY, "-nodes", "-subj", "/CN=arcball-hid test client",
        "-keyout", str(files["client_key"]), "-out", str(csr))
    run("x509", "-req", "-in", str(csr), "-CA", str(files["ca"]), "-CAkey", str(files["ca_key"]),
        "-CAcreateserial", "-days", "2", "-out", str(files["client"]))
    return files


class Broker:
    """One mosquitto process.  ``start()``/``stop()`` may repeat: it comes back on the same ports."""

    def __init__(self, directory: Path, *, password: tuple[str, str] | None = None, tls: bool = False) -> None:
        self.exe = require(MOSQUITTO, "mosquitto")
        self.dir = directory
        self.dir.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        self.tls_port = free_port() if tls else None
        self.mtls_port = free_port() if tls else None  # TLS that also asks for a client certificate
        self.certs = make_certificates(self.dir) if tls else {}
        # Started as root, mosquitto drops to the "mosquitto" user, which cannot read the
        # test's private tmp directory: stay the user we are.
        lines = [f"user {getpass.getuser()}", "persistence false", "log_dest stdout", "log_type error", "log_type warning",
                 "log_type notice", "log_type information", "per_listener_settings false",
                 f"listener {self.port} 127.0.0.1"]
        if password:
            pw = self.dir / "passwd"
            write_password_file(pw, *password)
            lines += ["allow_anonymous false", f"password_file {pw}"]
        else:
            lines.append("allow_anonymous true")
        if tls:
            lines += [f"listener {self.tls_port} 127.0.0.1", f"cafile {self.certs['ca']}",
                      f"certfile {self.certs['server']}", f"keyfile {self.certs['server_key']}",
                      f"listener {self.mtls_port} 127.0.0.1", f"cafile {self.certs['ca']}",
                      f"certfile {self.certs['server']}", f"keyfile {self.certs['server_key']}",
                      "require_certificate true"]
        self.conf = self.dir / "mosquitto.conf"
        self.conf.write_text("\n".join(lines) + "\n")
        self.log = self.dir / "mosquitto.log"
        self.proc: subprocess.Popen | None = None

    @property
    def url(self) -> str:
        return f"mqtt://127.0.0.1:{self.port}"

    def start(self) -> Broker:
        with open(self.log, "ab") as log:
            self.proc = subprocess.Popen([self.exe, "-c", str(self.conf)], stdout=log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 10
        while True:
            if self.proc.poll() is not None:
                raise AssertionError(f"mosquitto exited {self.proc.returncode}:\n{self.log.read_text()}")
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", self.port), timeout=1):
                return self
            if time.monotonic() > deadline:
                raise AssertionError(f"mosquitto did not listen:\n{self.log.read_text()}")
            time.sleep(0.02)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self.proc = None

    def pause(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGSTOP)

    def resume(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGCONT)


class Collector:
    """A paho-mqtt subscriber in its own thread, keeping every message it gets (topic, payload, retain, time)."""

    def __init__(self, port: int, *topics: str, ca: Path | None = None,
                 auth: tuple[str, str] | None = None) -> None:
        import threading

        import paho.mqtt.client as mqtt

        self.messages: list[tuple[str, bytes, bool, float]] = []
        self.lock = threading.Lock()
        self.subscribed = threading.Event()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
        if ca is not None:
            self.client.tls_set(ca_certs=str(ca))
        if auth is not None:
            self.client.username_pw_set(*auth)
        topics_ = list(topics)

        def on_connect(client, userdata, flags, rc, properties=None):
            for t in topics_:
                client.subscribe(t)
            self.subscribed.set()

        def on_message(client, userdata, msg):
            with self.lock:
                self.messages.append((msg.topic, bytes(msg.payload), bool(msg.retain), time.monotonic()))

        self.client.on_connect = on_connect
        self.client.on_message = on_message
        self.client.connect("127.0.0.1", port)
        self.client.loop_start()
        if not self.subscribed.wait(10):
            raise AssertionError("the collector did not connect to the broker")

    def snapshot(self) -> list[tuple[str, bytes, bool, float]]:
        with self.lock:
            return list(self.messages)

    def on(self, suffix: str) -> list[tuple[str, bytes, bool, float]]:
        return [m for m in self.snapshot() if m[0].endswith(suffix)]

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()
