"""sd_notify over a real datagram socket, and LISTEN_FDS parsing/adoption."""

import os
import socket

from arcball_hid.service import systemd


def test_notify_without_socket_is_a_no_op():
    assert systemd.notify("READY=1", environ={}) is False


def test_notify_sends_datagram(tmp_path):
    path = str(tmp_path / "notify")
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as listener:
        listener.bind(path)
        listener.settimeout(5)
        assert systemd.notify("READY=1\nSTATUS=running", environ={"NOTIFY_SOCKET": path}) is True
        assert listener.recv(1024) == b"READY=1\nSTATUS=running"


def test_notify_abstract_socket():
    name = f"arcball-hid-test-{os.getpid()}"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as listener:
        listener.bind("\0" + name)
        listener.settimeout(5)
        assert systemd.notify("STOPPING=1", environ={"NOTIFY_SOCKET": "@" + name})
        assert listener.recv(64) == b"STOPPING=1"


def test_notify_to_missing_socket_does_not_raise(tmp_path):
    assert systemd.notify("READY=1", environ={"NOTIFY_SOCKET": str(tmp_path / "none")}) is False


def test_parse_listen_fds():
    pid = 4242
    assert systemd.parse_listen_fds({}, pid) == []
    assert systemd.parse_listen_fds({"LISTEN_PID": "1", "LISTEN_FDS": "1"}, pid) == []
    assert systemd.parse_listen_fds({"LISTEN_PID": "4242", "LISTEN_FDS": "x"}, pid) == []
    assert systemd.parse_listen_fds({"LISTEN_PID": "4242", "LISTEN_FDS": "2", "LISTEN_FDNAMES": "a:b"}, pid) == [
        (3, "a"),
        (4, "b"),
    ]
    assert systemd.parse_listen_fds({"LISTEN_PID": "4242", "LISTEN_FDS": "1"}, pid) == [(3, "unknown")]


def test_listen_fds_unsets_environment_when_not_for_us():
    env = {"LISTEN_PID": "1", "LISTEN_FDS": "1", "LISTEN_FDNAMES": "x"}
    assert systemd.listen_fds(env) == []
    assert env == {}
