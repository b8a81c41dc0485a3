"""Where the daemon's socket and state file live, found the same way by server and clients.

Rules (the XDG Base Directory spec, as every desktop daemon reads it):

* socket: ``$ARCBALL_HID_SOCKET`` if set and non-empty, else
  ``$XDG_RUNTIME_DIR/arcball-hid.sock``, else a per-user directory under the
  system temp dir (``/tmp/arcball-hid-$UID/arcball-hid.sock``) that the server
  creates with mode 0700, so another user cannot plant a socket there first.
* state: ``$XDG_STATE_HOME/arcball-hid/state.json``, else
  ``~/.local/state/arcball-hid/state.json``.
* user config: ``$XDG_CONFIG_HOME/arcball-hid/config.toml``, else
  ``~/.config/arcball-hid/config.toml`` (read by ``run`` when it exists and no
  ``--config`` is given).

``default_socket_path`` raises ArcballHidError (a message, not a traceback) when
it would need the temp dir and there is none usable.

Both functions take the environment as an argument (default ``os.environ``) so
tests never need to patch the process environment.  Nothing here touches the
file system but ``make_private_dirs``, ``check_not_link`` and ``ensure_private_dir``,
the helpers the server and the state file create their directories with.
``parse_hostport`` is the one reader of ``HOST:PORT`` (config, daemon, client).
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Mapping
from pathlib import Path

from arcball_hid.errors import ArcballHidError

SOCKET_ENV = "ARCBALL_HID_SOCKET"
SOCKET_NAME = "arcball-hid.sock"
STATE_DIR_NAME = "arcball-hid"
STATE_NAME = "state.json"


def _uid() -> int:
    getuid = getattr(os, "getuid", None)
    return getuid() if getuid is not None else 0


def default_socket_path(environ: Mapping[str, str] | None = None) -> Path:
    """The Unix socket path a server binds and a client connects to, by default."""
    env = os.environ if environ is None else environ
    explicit = env.get(SOCKET_ENV, "")
    if explicit:
        return Path(explicit)
    runtime = env.get("XDG_RUNTIME_DIR", "")
    if runtime:
        return Path(runtime) / SOCKET_NAME
    return _fallback_socket_dir() / SOCKET_NAME


SPNAV_SOCKET_NAME = "spnav.sock"
SPNAV_CLASSIC_SOCKET = "/var/run/spnav.sock"  # spacenavd's own, and libspnav's last resort


def default_spnav_socket_path(environ: Mapping[str, str] | None = None) -> Path:
    """Where the spacenavd-compatible socket goes by default: ``$XDG_RUNTIME_DIR/spnav.sock``.

    libspnav finds it through ``SPNAV_SOCKET`` (docs/spnav.md); without
    ``XDG_RUNTIME_DIR`` it sits beside our own socket in the private fallback directory.
    """
    env = os.environ if environ is None else environ
    runtime = env.get("XDG_RUNTIME_DIR", "")
    if runtime:
        return Path(runtime) / SPNAV_SOCKET_NAME
    return _fallback_socket_dir() / SPNAV_SOCKET_NAME


def default_state_path(environ: Mapping[str, str] | None = None) -> Path:
    """The state file holding each device's last orientation, by default."""
    env = os.environ if environ is None else environ
    state_home = env.get("XDG_STATE_HOME", "")
    base = Path(state_home) if state_home else Path(env.get("HOME") or Path.home()) / ".local" / "state"
    return base / STATE_DIR_NAME / STATE_NAME


def default_config_path(environ: Mapping[str, str] | None = None) -> Path:
    """The user's config file ``run`` reads when no ``--config`` is given (if it exists)."""
    env = os.environ if environ is None else environ
    config_home = env.get("XDG_CONFIG_HOME", "")
    base = Path(config_home) if config_home else Path(env.get("HOME") or Path.home()) / ".config"
    return base / STATE_DIR_NAME / "config.toml"


def parse_hostport(text: str, *, default_host: str = "") -> tuple[str, int]:
    """``"HOST:PORT"`` -> ``(host, port)``; the one parser for the config, the daemon and the client.

    The port is the part after the last colon, so an IPv6 host works with or
    without brackets (``[::1]:7878``, ``::1:7878``); brackets are removed from
    the host.  An empty host is ``default_host``, and refused when that is
    empty too.  Raises ValueError saying what was expected.
    """
    host, sep, port = text.rpartition(":")
    host = host.strip("[]") or default_host
    # isdigit also accepts "²" and other non-ASCII digits that int() refuses.
    if not sep or not host or not (port.isascii() and port.isdigit()) or not 0 < int(port) < 65536:
        raise ValueError(f"expected HOST:PORT with a port 1..65535 (e.g. 127.0.0.1:7878), got {text!r}")
    return host, int(port)


def _fallback_dir_name() -> str:
    return f"arcball-hid-{_uid()}"


def _fallback_socket_dir() -> Path:
    """The per-user directory under the temp dir.  Raises ArcballHidError when there is no
    usable temp dir (a read-only /tmp and no TMPDIR), so only call it when it is needed."""
    try:
        tmp = tempfile.gettempdir()
    except FileNotFoundError as exc:
        raise ArcballHidError(
            f"no socket path: neither {SOCKET_ENV} nor XDG_RUNTIME_DIR is set, and the fallback under "
            f"the temp dir is not usable ({exc}); set one of them or pass --socket PATH"
        ) from None
    return Path(tmp) / _fallback_dir_name()


def make_private_dirs(directory: Path) -> None:
    """Create ``directory`` and any missing parent, each with mode 0700 whatever the umask
    (``Path.mkdir(parents=True)`` gives the parents 0777 & ~umask).  Raises OSError."""
    missing = []
    d = directory
    while not os.path.lexists(d):
        missing.append(d)
        if d.parent == d:
            break
        d = d.parent
    for d in reversed(missing):
        try:
            os.mkdir(d, 0o700)
        except FileExistsError:
            continue  # made meanwhile (another daemon starting): it is checked like any existing one


def check_not_link(directory: Path) -> None:
    """Refuse a directory that is a symbolic link (planted there, it would send our files
    elsewhere) or that anyone may write without the sticky bit (anyone could then replace
    them).  Raises PermissionError naming it."""
    st = os.lstat(directory)
    if stat.S_ISLNK(st.st_mode):
        raise PermissionError(f"{directory} is a symbolic link; refusing to create files through it")
    if not stat.S_ISDIR(st.st_mode):
        raise PermissionError(f"{directory} is not a directory")
    if st.st_mode & stat.S_IWOTH and not st.st_mode & stat.S_ISVTX:
        raise PermissionError(f"{directory} is writable by anyone and not sticky; refusing to put files there")


def ensure_private_dir(path: Path) -> None:
    """Create ``path``'s parent if missing (mode 0700, its missing parents too), and refuse
    a parent that is a symbolic link or world-writable without the sticky bit.  Raises
    OSError (PermissionError for a refused directory) if it cannot.

    The fallback directory under the shared temp dir must also be ours: another
    user could have made ``/tmp/arcball-hid-$UID`` first and would then see (or
    replace) our socket, so an existing one that is a link, someone else's, or
    open to group or others is refused (PermissionError).
    """
    parent = path.parent
    make_private_dirs(parent)
    check_not_link(parent)
    # The name first: the fallback itself is computed only for a directory that may be it
    # (with --socket given and a read-only /tmp, computing it would fail for nothing).
    if parent.name == _fallback_dir_name() and hasattr(os, "getuid") and parent == _fallback_socket_dir():
        st = os.lstat(parent)
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid() or st.st_mode & 0o077:
            raise PermissionError(
                f"{parent} is not a private directory of this user (expected owner uid {os.getuid()}, "
                f"mode 0700; found uid {st.st_uid}, mode {stat.S_IMODE(st.st_mode):04o}): remove it "
                f"or set XDG_RUNTIME_DIR or {SOCKET_ENV}"
            )
