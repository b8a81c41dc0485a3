"""Unix socket files: bind one at a path, replacing a stale socket file but never a live one.

Shared by every listener of the daemon (the protocol socket, the spnav socket).
asyncio's ``create_unix_server(path=...)`` would unlink any socket file, live or
not, so the listeners bind here and hand asyncio the bound socket.  On
``EADDRINUSE`` we connect first: a socket something accepts on is in use
(``SocketInUse``), one nobody accepts on is stale and is replaced; anything but
a socket at the path is never touched.
"""

from __future__ import annotations

import errno
import logging
import os
import socket
import stat
from pathlib import Path

from arcball_hid.errors import ArcballHidError

log = logging.getLogger("arcball_hid.unixsock")


class SocketInUse(ArcballHidError):
    """Another process is accepting connections on the socket path we were given."""


def bind_unix(path: Path, mode: int, backlog: int = 128) -> socket.socket:
    """A listening Unix socket bound at ``path`` with ``mode``; replaces a stale file only."""
    for _attempt in range(2):
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        # Bind under a umask so the socket is never reachable with looser permissions, even briefly.
        old_umask = os.umask(0o777 & ~mode)
        try:
            sock.bind(str(path))
        except OSError as exc:
            sock.close()
            if exc.errno != errno.EADDRINUSE:
                raise ArcballHidError(f"cannot bind socket {path}: {exc}") from None
            remove_if_stale(path)
            continue
        finally:
            os.umask(old_umask)
        # The umask above gave the file exactly ``mode``; no chmod (it would follow a link
        # planted at the path in the meantime).
        sock.listen(backlog)
        sock.setblocking(False)
        return sock
    raise SocketInUse(f"socket {path} appeared again while starting; another daemon is starting?")


def remove_if_stale(path: Path) -> None:
    """Unlink ``path`` if it is a socket nobody accepts on; raise SocketInUse if one does."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    if not stat.S_ISSOCK(st.st_mode):
        raise ArcballHidError(f"{path} exists and is not a socket; refusing to replace it")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
    probe.settimeout(1.0)
    try:
        probe.connect(str(path))
    except (ConnectionRefusedError, FileNotFoundError):
        log.info("replacing stale socket %s", path)
        path.unlink(missing_ok=True)
        return
    except OSError as exc:
        raise SocketInUse(f"socket {path} exists and cannot be probed ({exc}); not replacing it") from None
    finally:
        probe.close()
    raise SocketInUse(f"another server is already listening on {path}")
