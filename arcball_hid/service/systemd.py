"""The two pieces of systemd's protocol a service needs, with the stdlib only.

* ``notify("READY=1")`` sends one datagram to ``$NOTIFY_SOCKET`` (sd_notify(3)):
  a path, or an abstract socket when it starts with ``@``.  Without the
  variable (not started by systemd, or ``Type=simple``) it does nothing and
  returns False; it never raises, because a failed notification must not take
  the daemon down.
* ``listen_fds()`` returns the sockets systemd passed (sd_listen_fds(3)):
  ``$LISTEN_PID`` must be our pid, ``$LISTEN_FDS`` says how many, starting at
  fd 3 (``SD_LISTEN_FDS_START``); ``$LISTEN_FDNAMES`` names them.  The variables
  are removed afterwards, so a child process does not adopt them as well.

``parse_listen_fds`` is the pure part, with the environment and pid as arguments.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping, MutableMapping

SD_LISTEN_FDS_START = 3


def notify(state: str, environ: Mapping[str, str] | None = None) -> bool:
    """Send ``state`` (e.g. ``"READY=1"``, ``"STOPPING=1"``, ``"STATUS=..."``) to systemd.

    Several assignments may be joined with newlines.  Returns True when sent.
    """
    env = os.environ if environ is None else environ
    address = env.get("NOTIFY_SOCKET", "")
    if not address:
        return False
    if address.startswith("@"):
        address = "\0" + address[1:]
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC) as sock:
            sock.connect(address)
            sock.sendall(state.encode("utf-8"))
    except OSError:
        return False
    return True


def parse_listen_fds(environ: Mapping[str, str], pid: int) -> list[tuple[int, str]]:
    """``[(fd, name), ...]`` systemd passed to process ``pid``; empty when none or not for us."""
    try:
        if int(environ.get("LISTEN_PID", "")) != pid:
            return []
        count = int(environ.get("LISTEN_FDS", ""))
    except ValueError:
        return []
    if count <= 0:
        return []
    names = environ.get("LISTEN_FDNAMES", "").split(":") if environ.get("LISTEN_FDNAMES") else []
    result = []
    for i in range(count):
        name = names[i] if i < len(names) else "unknown"
        result.append((SD_LISTEN_FDS_START + i, name))
    return result


def listen_fds(environ: MutableMapping[str, str] | None = None, *, unset: bool = True) -> list[socket.socket]:
    """Adopt the listening sockets systemd passed us (socket activation), as socket objects."""
    env = os.environ if environ is None else environ
    fds = parse_listen_fds(env, os.getpid())
    if unset:
        for key in ("LISTEN_PID", "LISTEN_FDS", "LISTEN_FDNAMES"):
            env.pop(key, None)
    sockets = []
    for fd, _name in fds:
        os.set_inheritable(fd, False)
        sockets.append(socket.socket(fileno=fd))
    return sockets
