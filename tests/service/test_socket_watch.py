"""The socket watch without a timer (inotify), and the polling it falls back to.

In-process ``Daemon`` with no device, its real Unix socket in a short
temporary directory.  With ``SOCKET_CHECK_S`` set to an hour, a deletion or a
replacement can only be noticed through inotify: the idle daemon sets no timer
for its socket.  Without inotify (``SocketWatch.open`` gives None, as on a
system without it) the daemon looks every ``SOCKET_CHECK_S`` instead.
"""

from __future__ import annotations

import asyncio
import os
import shutil
import socket
from dataclasses import replace

import pytest

from helpers.daemon import short_dir
from arcball_hid.config import load_config
from arcball_hid.service import daemon as daemon_module
from arcball_hid.service.daemon import Daemon
from arcball_hid.service.socket_watch import SocketWatch

WAIT_S = 10.0  # how long a change may take to be noticed before the test fails


def _config(workdir):
    base = load_config(None)
    return replace(base, devices=(), daemon=replace(base.daemon, socket=str(workdir / "d.sock"),
                                                  state_file=str(workdir / "state.json")))


async def _until(predicate, what: str) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + WAIT_S
    while not predicate():
        if loop.time() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.01)


def _connects(path) -> bool:
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        try:
            s.connect(str(path))
        except OSError:
            return False
        return True


@pytest.fixture
def workdir():
    d = short_dir()
    yield d
    shutil.rmtree(d, ignore_errors=True)


def test_the_watch_wakes_for_the_socket_name_only(workdir):
    async def main() -> None:
        path = str(workdir / "d.sock")
        watch = SocketWatch.open(path)
        assert watch is not None, "inotify is Linux's and inotify_simple a dependency there"
        try:
            assert await watch.wait(0.05) is False  # nothing happened: the timeout
            (workdir / "state.json.tmp").write_text("{}")  # another name in the directory
            os.rename(workdir / "state.json.tmp", workdir / "state.json")
            assert await watch.wait(0.2) is False
            (workdir / "d.sock").write_text("x")
            assert await watch.wait(WAIT_S) is True
            assert watch.alive
        finally:
            watch.close()

    asyncio.run(main())


def test_the_directory_removed_makes_the_watch_stale(workdir):
    async def main() -> None:
        sub = workdir / "run"
        sub.mkdir()
        watch = SocketWatch.open(str(sub / "d.sock"))
        assert watch is not None
        try:
            sub.rmdir()
            assert await watch.wait(WAIT_S) is True
            assert not watch.alive  # the daemon opens a new one (or polls while it cannot)
        finally:
            watch.close()
        assert SocketWatch.open(str(sub / "d.sock")) is None  # no directory to watch: poll

    asyncio.run(main())


async def _ping(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> bytes:
    writer.write(b'{"cmd":"ping","id":1}\n')
    await writer.drain()
    while True:
        line = await asyncio.wait_for(reader.readline(), WAIT_S)
        if not line or b'"hello"' not in line:  # past the greeting
            return line


def test_an_idle_daemon_notices_its_socket_deleted_and_replaced_with_no_timer(workdir, monkeypatch):
    monkeypatch.setattr(daemon_module, "SOCKET_CHECK_S", 3600.0)  # polling would never come

    async def main() -> None:
        daemon = Daemon(_config(workdir))
        await daemon.start()
        sock = workdir / "d.sock"
        try:
            status = daemon.socket_status
            reader, writer = await asyncio.open_unix_connection(str(sock))  # before the deletion
            await asyncio.sleep(0.05)  # the watch is set
            sock.unlink()
            await _until(lambda: status["rebinds"] == 1, "the rebind after the deletion")
            assert _connects(sock) and status["problem"] is None
            # One listener at the path, not the unreachable old one beside it; the client that
            # connected to the old one is served on.
            assert daemon.server.addresses == [f"unix:{sock}"]
            assert b'"ok"' in await _ping(reader, writer)
            writer.close()
            sock.unlink()
            sock.write_text("someone else's file\n")
            await _until(lambda: status["problem"] is not None, "the replacement reported")
            assert "replaced" in status["problem"]
            sock.unlink()  # free again
            await _until(lambda: status["rebinds"] == 2, "the rebind once the path was free")
            assert _connects(sock) and status["problem"] is None
        finally:
            await daemon.stop()

    asyncio.run(main())


def test_without_inotify_the_daemon_polls(workdir, monkeypatch):
    monkeypatch.setattr(daemon_module, "SOCKET_CHECK_S", 0.05)
    monkeypatch.setattr(SocketWatch, "open", classmethod(lambda cls, path: None))

    async def main() -> None:
        daemon = Daemon(_config(workdir))
        await daemon.start()
        sock = workdir / "d.sock"
        try:
            sock.unlink()
            await _until(lambda: daemon.socket_status["rebinds"] == 1, "the rebind found by polling")
            assert _connects(sock)
        finally:
            await daemon.stop()

    asyncio.run(main())
