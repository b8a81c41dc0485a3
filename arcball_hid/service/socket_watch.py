"""Waiting for a change at the socket file's path, without a timer (inotify).

The daemon must notice its socket file deleted or replaced (see the daemon's
rules).  Looking every second would be the one periodic wake-up of an idle
daemon; the kernel can say instead when a name in the socket's directory is
created, deleted or moved, and when the directory itself goes.  This module
is that wait and nothing else: what a change means is the daemon's
``check_socket``, which it runs after every wake-up (and so an event that
turns out to change nothing costs one ``lstat``).

inotify is Linux's, through ``inotify_simple`` (a thin ctypes wrapper, well
kept).  Where it is missing or refuses (another system, the per-user watch
limit), ``SocketWatch.open`` returns None and the daemon looks every
``SOCKET_CHECK_S`` instead.  A watch on a network file system sees only this
machine's changes; the daemon still polls while a problem is pending.
"""

from __future__ import annotations

import asyncio
import logging
import os

log = logging.getLogger(__name__)

try:
    from inotify_simple import INotify, flags
except ImportError:  # not Linux, or not installed: the daemon polls
    INotify = None  # type: ignore[assignment,misc]

# A name in the directory appeared, went or moved; or the directory itself went.
_MASK = 0
# The watch is gone with these (the directory deleted, moved, unmounted) or may have missed
# something (the queue overflowed): the daemon checks and opens a new watch.
_STALE = 0
if INotify is not None:
    _MASK = (flags.CREATE | flags.DELETE | flags.MOVED_FROM | flags.MOVED_TO | flags.DELETE_SELF
             | flags.MOVE_SELF | flags.ONLYDIR)
    _STALE = flags.DELETE_SELF | flags.MOVE_SELF | flags.UNMOUNT | flags.IGNORED | flags.Q_OVERFLOW


class SocketWatch:
    """One inotify watch on the directory of ``path``.  ``await wait(timeout)``, ``close()``."""

    def __init__(self, path: str, inotify: INotify) -> None:
        self.path = path
        self._name = os.path.basename(path)
        self._inotify = inotify
        #: False once the directory's watch is gone or may have missed events: open a new one
        self.alive = True

    @classmethod
    def open(cls, path: str) -> SocketWatch | None:
        """A watch on ``path``'s directory, or None where inotify is not to be had (then poll)."""
        if INotify is None:
            return None
        try:
            inotify = INotify(nonblocking=True)
        except OSError as exc:  # the per-user instance limit
            log.debug("socket %s: no inotify (%s); checking it every SOCKET_CHECK_S", path, exc)
            return None
        try:
            inotify.add_watch(os.path.dirname(os.path.abspath(path)), _MASK)
        except OSError as exc:  # the directory gone, the watch limit reached, a file system without it
            inotify.close()
            log.debug("socket %s: no inotify watch (%s); checking it every SOCKET_CHECK_S", path, exc)
            return None
        return cls(path, inotify)

    async def wait(self, timeout: float | None = None) -> bool:
        """Until the socket's name or its directory changed (True), or ``timeout`` seconds passed
        (False).  Events about other names in the directory (the state file's writes) are read
        and dropped without returning."""
        loop = asyncio.get_running_loop()
        deadline = None if timeout is None else loop.time() + timeout
        while True:
            if self._changed():
                return True
            ready = loop.create_future()
            fd = self._inotify.fileno()
            loop.add_reader(fd, lambda: ready.done() or ready.set_result(None))
            try:
                if deadline is None:
                    await ready
                else:
                    await asyncio.wait_for(ready, max(0.0, deadline - loop.time()))
            except TimeoutError:
                return False
            finally:
                loop.remove_reader(fd)

    def _changed(self) -> bool:
        """Read what is queued: did any of it concern the socket's name or the directory?"""
        changed = False
        for event in self._inotify.read(timeout=0):
            if event.mask & _STALE:
                self.alive = False
                changed = True
            elif event.name == self._name:
                changed = True
        return changed

    def close(self) -> None:
        self._inotify.close()
