"""The files the daemon creates: the socket directory and socket, the state file.

Right modes even under a permissive umask (``os.umask(0)``), and a symbolic link
planted at any of their paths is not followed.  Real files, a real server, the
real daemon.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import stat

import pytest

from helpers.daemon import DaemonProcess, short_dir
from helpers.sockets import LineClient, TableController, run
from arcball_hid.errors import ArcballHidError
from arcball_hid.service.server import Server
from arcball_hid.service.state import StateFile


@contextlib.contextmanager
def umask(mask: int):
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.lstat(path).st_mode)


def test_socket_and_its_new_directories_are_private_under_umask_0():
    base = short_dir()

    async def body():
        path = base / "new" / "deeper" / "s.sock"
        with umask(0):
            server = Server(TableController())
            await server.listen_unix(path)
        assert mode(base / "new") == 0o700 and mode(base / "new" / "deeper") == 0o700
        assert mode(path) == 0o600
        c = await LineClient.open(path)
        assert (await c.recv())["type"] == "hello"
        await c.close()
        await server.close()

    run(body())


def test_state_file_and_its_new_directories_are_private_under_umask_0():
    base = short_dir()
    path = base / "state" / "arcball-hid" / "state.json"
    sf = StateFile(path)
    sf.update("sim", (0.0, 1.0, 0.0, 0.0))
    with umask(0):
        assert sf.write(sf.snapshot())
    assert mode(base / "state") == 0o700 and mode(base / "state" / "arcball-hid") == 0o700
    assert mode(path) == 0o600
    assert [p.name for p in path.parent.iterdir()] == ["state.json"]  # no temp file left


@pytest.mark.parametrize("target_kind", ["file", "live socket", "dangling"])
def test_a_link_planted_at_the_socket_path_is_refused_and_its_target_untouched(target_kind):
    base = short_dir()

    async def body():
        target = base / "target"
        keep = None
        if target_kind == "file":
            target.write_text("precious")
        elif target_kind == "live socket":
            keep = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            keep.bind(str(target))
            keep.listen(1)
        path = base / "s.sock"
        path.symlink_to(target)
        with pytest.raises(ArcballHidError):
            await Server(TableController()).listen_unix(path)
        assert path.is_symlink() and os.readlink(path) == str(target)
        if target_kind == "file":
            assert target.read_text() == "precious"
        elif target_kind == "live socket":
            assert stat.S_ISSOCK(os.lstat(target).st_mode)
            keep.close()
        else:
            assert not target.exists()

    run(body())


def test_a_link_planted_at_the_socket_directory_is_refused():
    base = short_dir()
    elsewhere = base / "elsewhere"
    elsewhere.mkdir()
    (base / "run").symlink_to(elsewhere)

    async def body():
        with pytest.raises(PermissionError, match="symbolic link"):
            await Server(TableController()).listen_unix(base / "run" / "s.sock")
        assert list(elsewhere.iterdir()) == []

    run(body())


def test_a_world_writable_socket_directory_without_sticky_bit_is_refused():
    base = short_dir()
    (base / "open").mkdir()
    os.chmod(base / "open", 0o777)

    async def body():
        with pytest.raises(PermissionError, match="writable by anyone"):
            await Server(TableController()).listen_unix(base / "open" / "s.sock")

    run(body())


def test_a_link_planted_at_the_state_file_is_replaced_not_written_through_nor_read():
    base = short_dir()
    target = base / "victim"
    target.write_text('{"version": 1, "devices": {"sim": {"q": [0, 0, 0, 1]}}}')
    path = base / "state.json"
    path.symlink_to(target)
    sf = StateFile(path)
    assert sf.load() == {}  # the link is not read through
    sf.update("sim", (1.0, 0.0, 0.0, 0.0))
    assert sf.write(sf.snapshot())
    assert not path.is_symlink() and mode(path) == 0o600
    assert json.loads(path.read_text())["devices"]["sim"]["q"] == [1.0, 0.0, 0.0, 0.0]
    assert "[0, 0, 0, 1]" in target.read_text()  # untouched


def test_a_link_planted_at_the_state_directory_is_refused_counted_and_nothing_written_there():
    base = short_dir()
    elsewhere = base / "elsewhere"
    elsewhere.mkdir()
    (base / "arcball-hid").symlink_to(elsewhere)
    sf = StateFile(base / "arcball-hid" / "state.json")
    sf.update("sim", (1.0, 0.0, 0.0, 0.0))
    assert not sf.write(sf.snapshot())
    assert sf.counters["write_errors"] == 1 and sf.dirty  # tried again next interval
    assert list(elsewhere.iterdir()) == []


def test_the_real_daemon_under_umask_0_creates_private_files():
    base = short_dir()
    run_dir = base / "xdg-run"
    state = base / "st" / "arcball-hid" / "state.json"
    with umask(0):
        daemon = DaemonProcess(base, "--device", "sim?gesture=rest", socket_path=run_dir / "d.sock",
                               state=state).start()
    try:
        assert mode(daemon.socket) == 0o600
        with daemon.client() as c:
            c.set((0.0, 1.0, 0.0, 0.0))
    finally:
        assert daemon.stop() == 0
    assert mode(run_dir) == 0o700
    assert mode(base / "st") == 0o700 and mode(state.parent) == 0o700 and mode(state) == 0o600
    assert json.loads(state.read_text())["devices"]["sim"]["q"] == [0.0, 1.0, 0.0, 0.0]
