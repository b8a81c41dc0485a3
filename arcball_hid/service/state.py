"""The state file: each device's last orientation, kept across restarts and crashes.

Rules:

* The file is small JSON: ``{"version": 1, "devices": {"NAME": {"q": [w, x, y, z]}}}``.
* It is written atomically: a temp file in the same directory, ``fsync``,
  ``os.replace``, then ``fsync`` of the directory.  The file is 0600 and the
  directories made for it 0700 whatever the umask; a symbolic link planted at
  the directory is refused and one at the file is replaced, never followed (nor
  read through at start).  A crash at any point
  (even ``kill -9`` in the middle of a write) leaves either the old or the new
  file, never a torn one.
* The daemon writes at most every ``interval_ms`` (default 100 ms) and only when
  something changed (``StateFile.due(now_ns)``), so an idle daemon never touches
  the disk, and a crash loses at most the changes of the last ``interval_ms`` plus
  two writes' time (the write before and the one the crash interrupted;
  docs/reliability.md, "The state file after a crash").
* Reading never raises: a missing file is the first start; a corrupt file,
  or a bad entry in it, is logged and ignored (the devices start at identity).
  ``load`` also removes the temp files of writes a crash interrupted
  (``.NAME.*.tmp`` beside the file, the names ``write_atomic`` uses), so
  repeated crashes do not pile them up.
* Writing never raises either.  A write that fails (disk full, read-only file
  system, directory gone) leaves the old file in place, is logged once when
  saving starts failing (a warning; not again per retry, at most a changed
  reason is logged again), shows in ``status()["error"]`` while it lasts, and
  is retried at every interval; the first write that succeeds again logs it
  and clears the error.

Time is an argument (``now_ns``); this module does not read the clock.  It does
file I/O and nothing else, so the daemon may call ``write`` from a worker thread
with bytes it took from ``snapshot()`` in the event loop.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import secrets
from pathlib import Path
from typing import Any

from arcball_hid.paths import check_not_link, make_private_dirs
from arcball_hid.wire import reject_constant, validate_quaternion

log = logging.getLogger("arcball_hid.service.state")

STATE_VERSION = 1
Quat = tuple[float, float, float, float]


def encode_state(orientations: dict[str, Quat]) -> bytes:
    """Orientations by device name -> the file's bytes (inverse: ``decode_state``)."""
    body = {"version": STATE_VERSION, "devices": {name: {"q": list(q)} for name, q in sorted(orientations.items())}}
    return (json.dumps(body, indent=1, allow_nan=False) + "\n").encode("utf-8")


def decode_state(data: bytes, *, origin: str = "state") -> dict[str, Quat]:
    """The file's bytes -> orientations.  Raises ValueError for a file that is not a state file;
    skips (and logs) single bad entries, normalizing every quaternion kept."""
    try:
        body: Any = json.loads(data.decode("utf-8"), parse_constant=reject_constant)
    except (UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"not JSON ({exc})") from None
    if not isinstance(body, dict) or body.get("version") != STATE_VERSION or not isinstance(body.get("devices"), dict):
        raise ValueError(f'expected {{"version": {STATE_VERSION}, "devices": {{...}}}}')
    result: dict[str, Quat] = {}
    for name, entry in body["devices"].items():
        try:
            if not isinstance(entry, dict):
                raise ValueError("entry is not an object")
            result[name] = validate_quaternion(entry.get("q"))
        except ValueError as exc:
            log.warning("state file %s: device %r ignored: %s", origin, name, exc)
    return result


_TEMP_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC


def write_atomic(path: Path, data: bytes) -> None:
    """Replace ``path`` by ``data`` atomically and durably, mode 0600.  Raises OSError.

    Missing directories are created 0700 whatever the umask.  Nothing is followed
    through a symbolic link: the directory is opened with ``O_NOFOLLOW`` (a link
    planted there is refused, PermissionError) and every step is relative to that
    descriptor; a link planted at the file's own name is replaced, not written through.
    """
    make_private_dirs(path.parent)
    check_not_link(path.parent)
    dir_fd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC)
    try:
        # A fresh temp name per write: two writes in flight at once (a worker thread's
        # and the shutdown flush) must never share, truncate or rename each other's file.
        tmp = f".{path.name}.{secrets.token_hex(8)}.tmp"
        fd = os.open(tmp, _TEMP_FLAGS, 0o600, dir_fd=dir_fd)
        try:
            try:
                view = memoryview(data)
                while view:
                    view = view[os.write(fd, view):]
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(tmp, path.name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
        except BaseException:
            # A failed write leaves no temp file behind (gone already if the rename ran).
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp, dir_fd=dir_fd)
            raise
        # The rename is durable only once the directory entry is on disk.
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def read_nofollow(path: Path) -> bytes:
    """The file's bytes; a symbolic link at ``path`` is refused (OSError ELOOP), never followed."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    with os.fdopen(fd, "rb") as fh:
        return fh.read()


class StateFile:
    """Orientation per device, mirrored to ``path``.

    Call order: ``load()`` once at start; ``update(name, q)`` on every change;
    when ``due(now_ns)``, take ``snapshot()`` and ``write(data)`` (from a worker
    thread if you like) then ``written(now_ns)``; ``flush(now_ns)`` at shutdown.
    """

    def __init__(self, path: Path | str, interval_ms: int = 100) -> None:
        self.path = Path(path)
        self.interval_ns = max(0, int(interval_ms)) * 1_000_000
        self.orientations: dict[str, Quat] = {}
        self.dirty = False
        self.counters = {"writes": 0, "write_errors": 0}
        self.error: str | None = None  # why saving fails now (None: it works)
        self._last_write_ns: int | None = None

    def load(self) -> dict[str, Quat]:
        """Read the file; never raises.  Returns (and keeps) the orientations found."""
        self._remove_stale_temps()
        try:
            data = read_nofollow(self.path)
        except FileNotFoundError:
            log.info("state file %s: none yet, starting at identity", self.path)
            return {}
        except OSError as exc:
            log.warning("state file %s: cannot read (%s); ignored", self.path, exc)
            return {}
        try:
            found = decode_state(data, origin=str(self.path))
        except ValueError as exc:
            log.warning("state file %s: corrupt (%s); ignored", self.path, exc)
            return {}
        self.orientations.update(found)
        return dict(found)

    def _remove_stale_temps(self) -> None:
        """Temp files of writes a crash (kill -9, power loss) interrupted: never complete, never read."""
        try:
            stale = list(self.path.parent.glob(f".{self.path.name}.*.tmp"))
        except OSError as exc:
            log.debug("state file %s: cannot look for stale temp files (%s)", self.path, exc)
            return
        for tmp in stale:
            try:
                tmp.unlink()
            except OSError as exc:
                log.warning("state file %s: cannot remove the stale temp file %s (%s)", self.path, tmp.name, exc)
            else:
                log.info("state file %s: removed %s, left by an interrupted write", self.path, tmp.name)

    def update(self, device: str, q: Quat) -> None:
        if self.orientations.get(device) != q:
            self.orientations[device] = tuple(q)  # type: ignore[assignment]
            self.dirty = True

    def due(self, now_ns: int) -> bool:
        """True when there is a change and the last write is at least interval_ms old."""
        if not self.dirty:
            return False
        return self._last_write_ns is None or now_ns - self._last_write_ns >= self.interval_ns

    def ns_until_due(self, now_ns: int) -> int:
        """How long until the interval since the last write is over (0: now)."""
        if self._last_write_ns is None:
            return 0
        return max(0, self.interval_ns - (now_ns - self._last_write_ns))

    def snapshot(self) -> bytes:
        """The bytes to write now; clears ``dirty`` (a later update sets it again)."""
        self.dirty = False
        return encode_state(self.orientations)

    def write(self, data: bytes) -> bool:
        """Write ``data`` atomically.  Never raises: an OSError is counted, and logged once (rules above)."""
        try:
            write_atomic(self.path, data)
        except OSError as exc:
            self.counters["write_errors"] += 1
            reason = exc.strerror or str(exc)
            if self.error is None:
                log.warning("state file %s: cannot write (%s); serving on, retrying every %d ms",
                            self.path, reason, self.interval_ns // 1_000_000)
            elif reason != self.error:
                log.warning("state file %s: cannot write (%s) now", self.path, reason)
            else:
                log.debug("state file %s: still cannot write (%s)", self.path, reason)
            self.error = reason
            self.dirty = True  # try again at the next interval
            return False
        self.counters["writes"] += 1
        if self.error is not None:
            log.info("state file %s: writing again (after %d failed writes)", self.path, self.counters["write_errors"])
            self.error = None
        return True

    def status(self) -> dict[str, Any]:
        """For the daemon's ``status``: the counters and ``error`` (why saving fails now, or None)."""
        return {**self.counters, "error": self.error}

    def written(self, now_ns: int) -> None:
        self._last_write_ns = now_ns

    def flush(self, now_ns: int) -> bool:
        """Write now if anything changed (shutdown).  Returns True when written or nothing to do."""
        if not self.dirty:
            return True
        ok = self.write(self.snapshot())
        self.written(now_ns)
        return ok
