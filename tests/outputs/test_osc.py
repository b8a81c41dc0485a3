"""The OSC output: one recorded datagram of a known message, then the real daemon
sending to python-osc's own server on loopback, and to a closed port."""

from __future__ import annotations

import math
import socket
import threading

import pytest
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_server import ThreadingOSCUDPServer

from arcball_hid.errors import OutputError
from arcball_hid.outputs import open_output
from arcball_hid.outputs.osc import bundle_for
from arcball_hid.quaternion import euler_xyz
from arcball_hid.reports import Orientation
from helpers.daemon import DaemonProcess, poll, short_dir

# 90 degrees about y, device time 1.5 s, dragging: the bundle, field by field (OSC 1.0).
RECORDED = bytes.fromhex(
    "2362756e646c6500"                      # "#bundle\0"
    "83aa7e8180000000"                      # time tag: 2208988801 s (NTP epoch: 1970 + 1 s) + 0.5
    "0000002c"                              # element size 44
    "2f61726362616c6c2f62616c6c2f71756174"  # "/arcball/ball/quat"
    "0000"                                  #   padded to 4
    "2c666666660000003f3504f3000000003f3504f300000000"  # ",ffff" w=0.7071 x=0 y=0.7071 z=0
    "00000028"                              # element size 40
    "2f61726362616c6c2f62616c6c2f65756c657200"  # "/arcball/ball/euler\0"
    "2c666666000000008000000042b4000000000000"  # ",fff" x=-0.0 y=90.0 z=0.0 (degrees)
    "0000001c"                              # element size 28
    "2f61726362616c6c2f62616c6c2f6472616700002c69000000000001"  # "/arcball/ball/drag" ",i" 1
)


def test_one_recorded_datagram():
    o = Orientation(t_us=1_500_000, device="ball", q=(math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0), dragging=True)
    assert bundle_for(o, "/arcball") == RECORDED


def test_url_checks():
    assert open_output("osc://127.0.0.1:9000").prefix == "/arcball"
    assert open_output("osc://127.0.0.1:9000/td/ball/").prefix == "/td/ball"
    for url, why in [("osc://127.0.0.1", "needs a host and a port"), ("osc://h:1/a b", "prefix"),
                     ("osc://h:1/x?rate=abc", "rate"), ("osc://h:1?foo=1", "unknown option 'foo'")]:
        with pytest.raises(OutputError, match=why):
            open_output(url)


class Receiver:
    """python-osc's own UDP server on a free loopback port, keeping what it dispatches."""

    def __init__(self) -> None:
        self.got: list[tuple[str, tuple]] = []
        self.lock = threading.Lock()
        dispatcher = Dispatcher()
        dispatcher.set_default_handler(self._handle)
        self.server = ThreadingOSCUDPServer(("127.0.0.1", 0), dispatcher)
        self.port = self.server.server_address[1]
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def _handle(self, address: str, *args) -> None:
        with self.lock:
            self.got.append((address, args))

    def by(self, suffix: str) -> list[tuple]:
        with self.lock:
            return [args for address, args in self.got if address.endswith(suffix)]

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def test_the_daemon_sends_bundles_python_osc_receives():
    rx = Receiver()
    w = short_dir()
    d = DaemonProcess(w, "--device", "ball=sim?gesture=circle&rate=250",
                      "--output", f"osc://127.0.0.1:{rx.port}/td?rate=100").start()
    try:
        quats = poll(lambda: len(rx.by("/td/ball/quat")) >= 10 and rx.by("/td/ball/quat"), what="OSC messages")
        st = d.status()["outputs"][0]
        assert st["connected"] and st["counters"]["sent"] > 0
    finally:
        d.stop()
        rx.close()
    assert {a for a, _ in rx.got} == {"/td/ball/quat", "/td/ball/euler", "/td/ball/drag"}
    for q in quats:
        assert len(q) == 4 and math.isclose(math.fsum(c * c for c in q), 1.0, rel_tol=1e-5)
    # euler is the quaternion's static x-y-z angles in degrees (the same bundle, float32).
    with rx.lock:
        pairs = list(zip(rx.got[0::3], rx.got[1::3]))
    for (qa, q), (ea, e) in pairs[:20]:
        assert qa.endswith("quat") and ea.endswith("euler")
        assert e == pytest.approx([math.degrees(a) for a in euler_xyz(q)], abs=1e-3)
    assert set(x for (x,) in rx.by("/drag")) <= {0, 1}


def test_a_closed_port_is_counted_and_logged_once_per_change_of_state():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # Nothing listens on port now: every other send comes back ECONNREFUSED.
    w = short_dir()
    d = DaemonProcess(w, "--device", "sim?gesture=circle&rate=250", "--output", f"osc://127.0.0.1:{port}?rate=200").start()
    try:
        st = poll(lambda: (lambda s: s if s["counters"]["errors"] >= 20 else None)(d.status()["outputs"][0]),
                  what="refused sends counted")
        assert not st["connected"] and "refused" in st["reason"]
        assert d.log_text().count("not connected") == 1
        # Someone starts listening: connected again, logged once.
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", port))
            s.settimeout(10)
            assert s.recv(2048).startswith(b"#bundle\0")
            poll(lambda: d.status()["outputs"][0]["connected"], what="connected again")
            errors = d.status()["outputs"][0]["counters"]["errors"]
            for _ in range(20):
                s.recv(2048)
            assert d.status()["outputs"][0]["counters"]["errors"] == errors
    finally:
        d.stop()
    log = d.log_text()
    assert log.count("not connected") == 1 and log.count(" connected\n") + log.count(' connected"') == 1, log
