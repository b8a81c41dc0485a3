"""The socket file deleted or replaced under the running daemon (its own process).

Documented behaviour (arcball_hid/service/daemon.py rules, docs/reliability.md):
deleted, it is bound again at the same path within ``SOCKET_CHECK_S`` (logged
once); replaced by another file, it is left alone, the clients already
connected are served on and ``status`` says so (``socket.problem``); once the
path is free again it is bound again.
"""

from __future__ import annotations

import shutil
import socket
import threading

from helpers.daemon import DaemonProcess, poll, short_dir
from arcball_hid.service.daemon import SOCKET_CHECK_S

MARGIN_S = 3.0


def test_a_deleted_socket_is_bound_again_and_a_replaced_one_is_left_alone_and_reported():
    workdir = short_dir()
    d = DaemonProcess(workdir, "--device", "sim?rate=250").start()
    try:
        keeper = d.client(timeout=10)  # connected before anything happens: must be served throughout
        got: list[int] = []
        stop = threading.Event()

        def subscriber() -> None:
            with d.client(timeout=10) as c:
                for msg in c.subscribe(rate=50):
                    got.append(msg.seq)
                    if stop.is_set():
                        return

        sub = threading.Thread(target=subscriber)
        sub.start()
        poll(lambda: len(got) > 3, what="the stream")
        # 1. Deleted: bound again, new clients connect, logged once.
        d.socket.unlink()
        poll(d.socket.exists, SOCKET_CHECK_S + MARGIN_S, what="the socket bound again")
        assert d.status()["socket"] == {"path": str(d.socket), "problem": None, "rebinds": 1}
        assert d.log_text().count("was deleted; listening there again") == 1
        # 2. Replaced by a regular file: left alone, reported once, the connected clients served on.
        # Replaced in one step (a rename over it): between an unlink and a new file the path is
        # free, and the daemon, woken by inotify at once, would rightly bind there again first.
        spare = d.socket.with_name("spare")
        spare.write_text("someone else's file\n")
        spare.replace(d.socket)
        poll(lambda: keeper.status()["socket"]["problem"], SOCKET_CHECK_S + MARGIN_S, what="the problem reported")
        assert "replaced" in keeper.status()["socket"]["problem"]
        assert d.socket.read_text() == "someone else's file\n"  # not touched
        n = len(got)
        poll(lambda: len(got) > n + 5, what="the stream going on")
        # 3. Replaced by another program's live socket: left alone as well.
        other = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        other.bind(str(spare))
        other.listen(1)
        spare.replace(d.socket)  # in one step, as above
        poll(lambda: keeper.status()["socket"]["problem"] and keeper.status()["server"]["connections"], what="a check")
        assert "replaced" in keeper.status()["socket"]["problem"]
        other.close()
        d.socket.unlink()
        # 4. The path free again: bound again, the problem cleared.
        poll(lambda: keeper.status()["socket"]["problem"] is None, SOCKET_CHECK_S + MARGIN_S, what="the rebind")
        assert keeper.status()["socket"]["rebinds"] == 2
        assert d.status()["socket"]["rebinds"] == 2  # a new client reaches it
        assert d.log_text().count("replaced by another file") == 1  # once, not at every check
        stop.set()
        sub.join(10)
        keeper.close()
        assert d.stop() == 0
        assert not d.socket.exists()  # removed at the stop: it was ours
    finally:
        d.stop()
        shutil.rmtree(workdir, ignore_errors=True)
