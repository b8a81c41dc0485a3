"""Socket and state path resolution (XDG rules), with the environment as an argument."""

from pathlib import Path

import pytest

from arcball_hid.paths import (
    default_config_path,
    default_socket_path,
    default_state_path,
    ensure_private_dir,
    parse_hostport,
)


def test_socket_env_wins():
    env = {"ARCBALL_HID_SOCKET": "/x/y.sock", "XDG_RUNTIME_DIR": "/run/user/1000"}
    assert default_socket_path(env) == Path("/x/y.sock")


def test_socket_runtime_dir():
    assert default_socket_path({"XDG_RUNTIME_DIR": "/run/user/7"}) == Path("/run/user/7/arcball-hid.sock")
    assert default_socket_path({"ARCBALL_HID_SOCKET": "", "XDG_RUNTIME_DIR": "/r"}) == Path("/r/arcball-hid.sock")


def test_socket_fallback_is_per_user():
    import os

    path = default_socket_path({})
    assert path.name == "arcball-hid.sock"
    assert path.parent.name == f"arcball-hid-{os.getuid()}"


def test_state_paths():
    assert default_state_path({"XDG_STATE_HOME": "/s"}) == Path("/s/arcball-hid/state.json")
    assert default_state_path({"HOME": "/home/u"}) == Path("/home/u/.local/state/arcball-hid/state.json")


def test_ensure_private_dir(tmp_path):
    target = tmp_path / "a" / "b" / "s.sock"
    ensure_private_dir(target)
    assert target.parent.is_dir()
    assert (target.parent.stat().st_mode & 0o777) == 0o700


def test_config_path():
    assert default_config_path({"XDG_CONFIG_HOME": "/c"}) == Path("/c/arcball-hid/config.toml")
    assert default_config_path({"HOME": "/h"}) == Path("/h/.config/arcball-hid/config.toml")


def test_a_fallback_socket_dir_open_to_others_is_refused(tmp_path, monkeypatch):
    """``tempfile.tempdir`` is tempfile's documented override of the temp dir."""
    import os
    import tempfile

    import pytest

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    sock = default_socket_path({})
    assert sock.parent == tmp_path / f"arcball-hid-{os.getuid()}"
    ensure_private_dir(sock)  # made by us: 0700, ours
    assert (sock.parent.stat().st_mode & 0o777) == 0o700
    sock.parent.chmod(0o755)  # as if another process had made it first
    with pytest.raises(PermissionError, match="not a private directory"):
        ensure_private_dir(sock)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("127.0.0.1:7878", ("127.0.0.1", 7878)),
        ("localhost:1", ("localhost", 1)),
        ("[::1]:65535", ("::1", 65535)),
        ("::1:7878", ("::1", 7878)),
    ],
)
def test_parse_hostport(text, expected):
    assert parse_hostport(text) == expected


@pytest.mark.parametrize("text", ["nohost", "127.0.0.1:", "127.0.0.1:0", "127.0.0.1:65536", "h:port", ":7878", "h:٣", ""])
def test_parse_hostport_refuses_with_the_expected_form(text):
    with pytest.raises(ValueError, match="expected HOST:PORT"):
        parse_hostport(text)


def test_parse_hostport_default_host():
    assert parse_hostport(":7878", default_host="127.0.0.1") == ("127.0.0.1", 7878)
    with pytest.raises(ValueError):
        parse_hostport("nohost", default_host="127.0.0.1")


def _no_usable_temp_dir():
    # What tempfile.gettempdir raises when no candidate is writable (a read-only /tmp, no TMPDIR).
    raise FileNotFoundError(2, "No usable temporary directory found in ['/tmp', '/var/tmp', '/usr/tmp', '/']")


def test_an_explicit_socket_needs_no_temp_dir(tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "gettempdir", _no_usable_temp_dir)
    ensure_private_dir(tmp_path / "run" / "ab.sock")  # used to compute the fallback anyway, and fail
    assert (tmp_path / "run").is_dir()


def test_no_temp_dir_and_no_socket_is_a_message(monkeypatch):
    import tempfile

    from arcball_hid.errors import ArcballHidError

    monkeypatch.setattr(tempfile, "gettempdir", _no_usable_temp_dir)
    with pytest.raises(ArcballHidError, match="XDG_RUNTIME_DIR.*--socket PATH"):
        default_socket_path({})


def test_run_with_socket_starts_without_temp_dir_and_without_one_says_why(tmp_path, monkeypatch, capsys):
    import tempfile

    from arcball_hid.cli import main

    monkeypatch.setattr(tempfile, "gettempdir", _no_usable_temp_dir)
    for key in ("ARCBALL_HID_SOCKET", "XDG_RUNTIME_DIR"):
        monkeypatch.delenv(key, raising=False)
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    state = str(tmp_path / "state.json")
    assert main(["run", "--socket", str(tmp_path / "ab.sock"), "--state", state, "--duration", "0.3"]) == 0
    assert main(["run", "--state", state, "--duration", "0.3"]) == 1
    err = capsys.readouterr().err
    assert "arcball-hid: no socket path" in err and "Traceback" not in err
