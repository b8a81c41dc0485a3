"""The web endpoint over real TCP against the real daemon (no browser): files, the Origin
check before the upgrade, read-only sessions, bad input, drags, and a tab that stops reading.

A WebSocket client that is not a browser sends no Origin (allowed: a program on the
machine can reach the Unix socket anyway); the tests send one where a browser would.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import socket
import subprocess
import sys
import urllib.error
import urllib.request

import pytest
from helpers.daemon import ROOT, DaemonProcess, poll, short_dir
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from arcball_hid.service.server import DEFAULT_HIGH_WATER


def start(*args: str, config: str = "") -> DaemonProcess:
    workdir = short_dir()
    extra: tuple[str, ...] = ()
    if config:
        (workdir / "c.toml").write_text(config)
        extra = ("--config", str(workdir / "c.toml"))
    d = DaemonProcess(workdir, *extra, *args).start()
    poll(lambda: all(x["state"] == "connected" for x in d.status()["devices"]), what="devices connected")
    return d


@pytest.fixture(scope="module")
def daemon():
    d = start("--device", "sim?rate=2000", "--web", "127.0.0.1:0")
    try:
        yield d
    finally:
        d.stop()
        shutil.rmtree(d.workdir, ignore_errors=True)


def web(d: DaemonProcess) -> dict:
    return d.status()["web"]


def own_origin(d: DaemonProcess) -> str:
    return web(d)["url"].rstrip("/")


def recv_json(ws) -> dict:
    return json.loads(ws.recv(timeout=10))


def reply(ws, ident) -> dict:
    """The reply with ``id`` (stream messages may come first)."""
    while True:
        msg = recv_json(ws)
        if msg.get("id") == ident:
            return msg


def test_the_page_files_are_served_and_nothing_else(daemon):
    url = web(daemon)["url"]
    with urllib.request.urlopen(url, timeout=10) as r:
        assert r.status == 200 and b'src="viewer.js"' in r.read()
        assert r.headers["Content-Type"].startswith("text/html")
        assert r.headers["X-Content-Type-Options"] == "nosniff"
    for name in ("viewer.js", "arcball-hid.js", "three.module.min.js", "three.LICENSE"):
        with urllib.request.urlopen(url + name, timeout=10) as r:
            assert r.status == 200 and len(r.read()) > 100
    with pytest.raises(urllib.error.HTTPError) as exc:
        urllib.request.urlopen(url + "../pyproject.toml", timeout=10)
    assert exc.value.code == 404


def _get(port: int, host: str | None, path: str = "/") -> bytes:
    """One raw HTTP request with this Host header (None: none at all); the response's status line."""
    head = f"GET {path} HTTP/1.1\r\n" + (f"Host: {host}\r\n" if host is not None else "") + "\r\n"
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(head.encode())
        return s.makefile("rb").readline()


def test_a_rebound_dns_name_is_refused_and_the_page_runs_under_a_policy(daemon):
    """DNS rebinding: another site's name pointed at 127.0.0.1 reaches the endpoint with
    that name in Host; a loopback endpoint answers only its own names."""
    port = int(web(daemon)["url"].rsplit(":", 1)[1].rstrip("/"))
    before = web(daemon)["counters"]["bad_host"]
    for host in (f"evil.example:{port}", "evil.example", f"127.0.0.1.evil.example:{port}", f"localhost:{port + 1}"):
        assert _get(port, host).startswith(b"HTTP/1.1 403 "), host
        assert _get(port, host, "/ws").startswith(b"HTTP/1.1 403 "), host
    assert web(daemon)["counters"]["bad_host"] == before + 8
    for host in (f"127.0.0.1:{port}", f"localhost:{port}", f"LOCALHOST:{port}", f"[::1]:{port}", None):
        assert _get(port, host).startswith(b"HTTP/1.1 200 "), host
    with urllib.request.urlopen(web(daemon)["url"], timeout=10) as r:
        policy = r.headers["Content-Security-Policy"]
    assert "default-src 'self'" in policy and "frame-ancestors 'none'" in policy and "unsafe-eval" not in policy


def test_another_origin_is_refused_before_the_upgrade(daemon):
    with pytest.raises(InvalidStatus) as exc:
        connect(web(daemon)["ws"], origin="http://evil.example", open_timeout=10)
    assert exc.value.response.status_code == 403
    # Its own page's origins, and a program that sends none, are let in.
    port = web(daemon)["url"].rsplit(":", 1)[1].rstrip("/")
    for origin in (f"http://127.0.0.1:{port}", f"http://localhost:{port}", None):
        with connect(web(daemon)["ws"], origin=origin, open_timeout=10) as ws:
            assert recv_json(ws)["type"] == "hello"


def test_the_websocket_speaks_the_socket_protocol_read_only(daemon):
    with connect(web(daemon)["ws"], origin=own_origin(daemon), open_timeout=10) as ws:
        hello = recv_json(ws)
        assert hello["type"] == "hello" and hello["protocol"] == 1 and hello["devices"] == ["sim", "web"]
        ws.send(json.dumps({"cmd": "set", "q": [0, 1, 0, 0], "id": 1}))
        assert reply(ws, 1)["error"] == "forbidden"
        ws.send(json.dumps({"cmd": "reset", "id": 2}))
        assert reply(ws, 2)["error"] == "forbidden"
        ws.send("{not json")
        assert recv_json(ws)["error"] == "bad_json"  # and the connection stays:
        ws.send(json.dumps({"cmd": "get", "id": 3}))
        got = reply(ws, 3)
        assert got["type"] == "orientation" and got["device"] == "sim"
        ws.send(json.dumps({"cmd": "subscribe", "devices": ["sim"], "id": 4}))
        assert reply(ws, 4)["type"] == "ok"
        seqs = [recv_json(ws)["seq"] for _ in range(20)]
        assert seqs == sorted(seqs)


def test_drags_move_the_web_device_and_only_it(daemon):
    with connect(web(daemon)["ws"], origin=own_origin(daemon), open_timeout=10) as ws:
        recv_json(ws)
        for i, (phase, x, y) in enumerate([("begin", 0, 0), ("move", 0.5, 0), ("end", 0.5, 0)]):
            ws.send(json.dumps({"cmd": "drag", "phase": phase, "x": x, "y": y, "id": i}))
            assert reply(ws, i) == {"type": "ok", "cmd": "drag", "devices": ["web"], "id": i}
        ws.send(json.dumps({"cmd": "drag", "phase": "move", "x": 0, "y": 0, "device": "sim", "id": 9}))
        assert reply(ws, 9)["error"] == "bad_request"
        ws.send(json.dumps({"cmd": "drag", "phase": "sideways", "x": 0, "y": 0, "id": 10}))
        assert reply(ws, 10)["error"] == "bad_request"
        ws.send('{"cmd":"drag","phase":"move","x":1e999,"y":0,"id":11}')  # beyond a double
        assert reply(ws, 11)["error"] == "bad_request"
    with daemon.client() as c:
        q = c.get("web").q
    # Centre to half a radius right: 60 degrees about +y (sin(pi/6) = 0.5), through the real pipeline.
    assert abs(q[0] - 3 ** 0.5 / 2) < 1e-9 and abs(q[2] - 0.5) < 1e-9


def test_binary_and_oversized_messages_close_only_that_connection(daemon):
    with connect(web(daemon)["ws"], origin=own_origin(daemon), open_timeout=10, max_size=None) as ws:
        recv_json(ws)
        ws.send(b"\x00\x01")
        with pytest.raises(ConnectionClosed) as exc:
            while True:
                ws.recv(timeout=10)
        assert exc.value.rcvd.code == 1003
    with connect(web(daemon)["ws"], origin=own_origin(daemon), open_timeout=10) as ws:
        recv_json(ws)
        ws.send("x" * 70000)  # over max_line_bytes (65536)
        with pytest.raises(ConnectionClosed):
            while True:
                ws.recv(timeout=10)
    assert daemon.status()["devices"][0]["state"] == "connected"


def _stalled_subscriber(d: DaemonProcess) -> socket.socket:
    """A WebSocket client that subscribes and then never reads (a tab in the background).
    A small receive buffer, so the kernel's buffers do not hide the daemon's for minutes."""
    host, port = "127.0.0.1", int(web(d)["url"].rsplit(":", 1)[1].rstrip("/"))
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect((host, port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET /ws HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
               f"Origin: http://{host}:{port}\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        head += s.recv(1)
    assert head.startswith(b"HTTP/1.1 101"), head
    payload = b'{"cmd":"subscribe"}'
    mask = os.urandom(4)
    s.sendall(bytes([0x81, 0x80 | len(payload)]) + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))
    return s


def test_a_tab_that_stops_reading_never_grows_the_daemons_memory(daemon):
    stalled = _stalled_subscriber(daemon)
    try:
        start = daemon.status()["server"]["conflated"]
        # 2000 reports a second keep arriving; once its buffer is full the daemon keeps one
        # line per device for it.  Watch two long stretches of conflation.
        for more in (1000, 3000):
            st = poll(lambda m=more: (s := daemon.status())["server"]["conflated"] > start + m and s, timeout=60,
                      what=f"{more} messages conflated")
            # The transport buffer stops at the high-water mark (plus the last write), the
            # pending lines are one per device.
            assert st["server"]["max_client_backlog"] <= DEFAULT_HIGH_WATER + 16 * 1024, st["server"]
        with daemon.client() as c:  # everyone else is served as before
            stream = c.subscribe(devices=["sim"])
            assert next(stream).device == "sim"
    finally:
        stalled.close()


def test_control_from_the_web_when_the_config_allows_it():
    d = start("--device", "sim?gesture=rest", config='[web]\nlisten = "127.0.0.1:0"\nallow_control = true\n')
    try:
        with connect(web(d)["ws"], origin=own_origin(d), open_timeout=10) as ws:
            recv_json(ws)
            ws.send(json.dumps({"cmd": "set", "q": [0, 1, 0, 0], "device": "sim", "id": 1}))
            assert reply(ws, 1)["q"] == [0.0, 1.0, 0.0, 0.0]
    finally:
        d.stop()
        shutil.rmtree(d.workdir, ignore_errors=True)


def test_a_bad_web_section_exits_2_naming_the_file_and_key(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text('[web]\nlisten = "127.0.0.1:http"\n')
    out = subprocess.run([sys.executable, "-m", "arcball_hid", "run", "--config", str(cfg), "--duration", "1"],
                         capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    assert out.returncode == 2
    assert str(cfg) in out.stderr and "web.listen" in out.stderr and "[HOST:]PORT" in out.stderr
    out = subprocess.run([sys.executable, "-m", "arcball_hid", "run", "--web", "nope", "--duration", "1"],
                         capture_output=True, text=True, timeout=60, cwd=str(ROOT))
    assert out.returncode == 2 and "--web" in out.stderr


def test_the_endpoint_stops_with_the_daemon():
    d = start("--device", "sim?gesture=rest", "--web", "127.0.0.1:0")
    try:
        url = web(d)["ws"]
        with connect(url, origin=own_origin(d), open_timeout=10) as ws:
            recv_json(ws)
            d.stop()
            with pytest.raises(ConnectionClosed) as exc:
                while True:
                    ws.recv(timeout=10)
            assert exc.value.rcvd is not None and exc.value.rcvd.code == 1001  # going away
        with pytest.raises(OSError):
            connect(url, open_timeout=5)
    finally:
        d.stop()
        shutil.rmtree(d.workdir, ignore_errors=True)
