"""Soak: the real daemon on the simulator at 1 kHz with chaotic clients (run with ``-m soak``).

Clients subscribe at random rates, send garbage, random (also invalid) quaternions,
over-long lines, and vanish mid-line; throughout, a well-behaved subscriber must keep
receiving a gap-free, NaN-free stream and the daemon must keep answering.
``ARCBALL_HID_SOAK_S`` sets the length (default 20 s).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import shutil
import socket
import threading
import time

import pytest

from helpers.daemon import DaemonProcess, short_dir


@pytest.mark.soak
def test_chaotic_clients_do_not_disturb_a_good_subscriber():
    seconds = float(os.environ.get("ARCBALL_HID_SOAK_S", "20"))
    workdir = short_dir()
    d = DaemonProcess(workdir, "--device", "sim?rate=1000").start()
    stop = threading.Event()
    errors: list[str] = []

    def chaos(seed: int) -> None:
        rng = random.Random(seed)
        while not stop.is_set():
            # A chaos client's connection may be closed under it (over-long line) or time out
            # while it does not read: expected, it starts a new one.  The good subscriber is
            # what the test checks.
            with contextlib.suppress(OSError), socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
                s.settimeout(2)
                s.connect(str(d.socket))
                for _ in range(rng.randint(1, 20)):
                    choice = rng.random()
                    if choice < 0.2:
                        s.sendall(json.dumps({"cmd": "subscribe", "rate": rng.choice([None, 1, 30, 500])}).encode()
                                  + b"\n")
                    elif choice < 0.4:
                        q = [rng.choice([0.0, 1e308, -1.0, rng.gauss(0, 1)]) for _ in range(4)]
                        s.sendall(json.dumps({"cmd": "set", "q": q, "id": seed}).encode() + b"\n")
                    elif choice < 0.6:
                        s.sendall(bytes(rng.randrange(256) for _ in range(rng.randint(1, 200))))
                    elif choice < 0.65:
                        s.sendall(b"x" * 70000 + b"\n")
                    elif choice < 0.8:
                        s.sendall(b'{"cmd":"status"}\n{"cmd":"get"}\n{"cmd":"reset"}\n')
                    else:
                        time.sleep(rng.random() * 0.05)  # a slow reader: read nothing for a while

    def good() -> None:
        try:
            with d.client(timeout=10) as c:
                last = None
                for msg in c.subscribe():
                    if not all(math.isfinite(v) for v in msg.q):
                        errors.append(f"non-finite q {msg.q}")
                    if abs(sum(v * v for v in msg.q) - 1) > 1e-9:
                        errors.append(f"non-unit q {msg.q}")
                    if last is not None and msg.seq != last + 1:
                        errors.append(f"gap {last} -> {msg.seq}")
                    last = msg.seq
                    if stop.is_set():
                        return
        except Exception as exc:  # recorded, then asserted below
            errors.append(repr(exc))

    threads = [threading.Thread(target=chaos, args=(i,)) for i in range(6)] + [threading.Thread(target=good)]
    try:
        for t in threads:
            t.start()
        time.sleep(seconds)
        stop.set()
        for t in threads:
            t.join(20)
        st = d.status()
        assert st["devices"][0]["state"] == "connected"
        assert st["server"]["bad_requests"] > 0 and st["server"]["line_too_long"] > 0
        assert errors == []
    finally:
        assert d.stop() == 0
        shutil.rmtree(workdir, ignore_errors=True)
