"""The asyncio adapter around ``wire``: the daemon's local socket.

What it does, and the rules it keeps:

* Listens on a Unix stream socket (mode 0600 by default, optionally chowned to
  a group), on sockets passed by systemd (``adopt``), and optionally on TCP,
  which must be a loopback address unless ``allow_remote`` says otherwise.
* A stale socket file (nobody accepts on it) is replaced; a live one is never
  stolen: we bind our own socket, and on ``EADDRINUSE`` we try to connect
  first.  (asyncio's ``create_unix_server(path=...)`` would unlink any socket
  file, live or not, so we never let it see the path.)
* ``publish(orientation)`` is called by the daemon for every new orientation.
  It encodes the message once and offers the same bytes to every subscriber.
  It never awaits and never blocks: the device side must not wait for anyone.
* Per-client backlog is bounded and conflated.  A client's transport buffer
  may hold up to ``high_water`` bytes; above that asyncio calls
  ``pause_writing`` and from then on only the latest message per device is
  kept (``pending``), replacing older ones, until ``resume_writing``.  So a
  slow reader sees the latest state, never an ever-growing queue, and costs
  the others nothing.  While paused we also stop reading its commands, so a
  client that writes requests and never reads replies cannot grow our buffers.
* A subscriber may ask for a maximum rate (Hz); messages in between are
  conflated the same way, per device.
* Broadcast lines are written once per batch per client (one ``write``):
  ``publish_batch`` (the device path, once per device read) writes at once,
  ``publish`` (set, reset, ticks) on the next loop iteration.  That keeps
  syscalls down at 8 kHz input and adds no loop iteration at 1 kHz.
* The results of ``set`` and ``reset`` are published like any other update,
  so every subscriber sees the jump; the requester also gets a direct reply.

The daemon gives the server a ``Controller`` (device names, orientation get /
set / reset, status); nothing here knows about sources or pipelines.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import grp
import ipaddress
import logging
import os
import socket
import stat
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

from arcball_hid import __version__, wire
from arcball_hid.errors import ArcballHidError
from arcball_hid.paths import ensure_private_dir
from arcball_hid.reports import Orientation

log = logging.getLogger("arcball_hid.service.server")

DEFAULT_HIGH_WATER = 64 * 1024
# Lines queued for one client within one batch are written once they reach this size, so
# a batch after a long stall (hundreds of reports in one read) cannot push a slow client's
# buffer far past high_water before pause_writing starts conflating.
BATCH_WRITE_BYTES = 8 * 1024


class SocketInUse(ArcballHidError):
    """Another process is accepting connections on the socket path we were given."""


class Controller(Protocol):
    """What the server needs from the daemon.  Methods may raise ``KeyError`` for an unknown device
    and ``wire.RequestError``-free ``ValueError`` for a refused request; the server turns both into
    error replies."""

    def device_names(self) -> list[str]: ...

    def orientation(self, device: str) -> Orientation: ...

    def set_orientation(self, device: str, q: tuple[float, float, float, float]) -> Orientation: ...

    def reset(self, device: str) -> Orientation: ...

    def status(self) -> dict[str, Any]: ...

    def drag(self, device: str | None, x: float, y: float, buttons: int) -> str:
        """Pointer input for a ``web:`` device (None: the first); returns its name."""
        ...


class ClientSession(asyncio.Protocol):
    """One connected client: the asyncio Protocol that feeds a ``wire.ServerConnection``."""

    def __init__(self, server: Server) -> None:
        self.server = server
        self.conn = wire.ServerConnection(server.max_line_bytes)
        self.transport: asyncio.Transport | None = None
        self.peer = ""
        # May this peer change state (set, reset, and every later command that does)?  The
        # endpoint decides when the connection is made (``Server.control_policy``).
        self.may_control = True
        self.paused = False
        self.subscribed: frozenset[str] | None = None  # None: not subscribed; empty set never used
        self.all_devices = False
        self.min_interval_ns = 0
        self.next_ok_ns: dict[str, int] = {}
        self.pending: dict[str, Numbered] = {}  # conflated: latest update per device, waiting to be sent
        self.queue: list[bytes] = []  # lines (or runs of lines) for the next write
        self.queued_bytes = 0
        self.queued_lines = 0
        self.counters = {"sent": 0, "conflated": 0}
        self._timer: asyncio.TimerHandle | None = None

    # -- asyncio.Protocol -------------------------------------------------------
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # Duck-typed: uvloop's transports implement asyncio.Transport's methods without
        # deriving from it.
        self.transport = transport  # type: ignore[assignment]
        transport.set_write_buffer_limits(high=self.server.high_water)
        peer = transport.get_extra_info("peername")
        self.peer = str(peer) if peer else "unix"
        self.may_control = self.server.control_policy(transport)
        self.server._attach(self)
        self.conn.send(
            wire.Hello(
                version=__version__,
                devices=tuple(self.server.controller.device_names()),
                max_line_bytes=self.server.max_line_bytes,
            )
        )
        self._write_now(self.conn.data_to_send())

    def data_received(self, data: bytes) -> None:
        self.conn.receive_data(data)
        for event in self.conn.events_received():
            try:
                self._handle(event)
            except Exception as exc:
                # _handle answers every failure it foresees; anything left is a bug here. An
                # exception leaving data_received would make asyncio tear the transport down,
                # so answer it like a controller failure and keep the connection.
                log.exception("handling %r failed", event)
                self.conn.send(wire.Error(wire.INTERNAL, f"{type(exc).__name__}: {exc}", id=getattr(event, "id", None)))
        if self.transport is not None and not self.transport.is_closing():
            self._write_now(self.conn.data_to_send())

    def eof_received(self) -> bool:
        return False  # close our side too

    def connection_lost(self, exc: Exception | None) -> None:
        if self._timer is not None:
            self._timer.cancel()
        self.server._detach(self)
        self.transport = None

    def pause_writing(self) -> None:
        self.paused = True
        if self.transport is not None:
            self.transport.pause_reading()

    def resume_writing(self) -> None:
        self.paused = False
        if self.transport is not None and not self.transport.is_closing():
            self.transport.resume_reading()
        self._release()

    # -- commands ---------------------------------------------------------------
    def _handle(self, event: Any) -> None:
        server, conn = self.server, self.conn
        if isinstance(event, wire.LineTooLong):
            server.counters["line_too_long"] += 1
            conn.send(wire.Error(wire.LINE_TOO_LONG, f"line longer than {event.limit} bytes; closing"))
            self._write_now(conn.data_to_send())
            if self.transport is not None:
                self.transport.close()
            return
        if isinstance(event, wire.BadRequest):
            server.counters["bad_requests"] += 1
            conn.send(event.to_error())
            return
        try:
            if isinstance(event, wire.Subscribe):
                self._subscribe(event)
            elif isinstance(event, wire.Unsubscribe):
                self.subscribed = None
                self.pending.clear()
                conn.send(wire.Ok("unsubscribe", id=event.id))
            elif isinstance(event, wire.Get):
                name = server.resolve_device(event.device)
                o = server.controller.orientation(name)
                conn.send(wire.OrientationMessage.from_orientation(o, server.seq.get(name, 0), id=event.id))
            elif isinstance(event, wire.CONTROL_COMMANDS) and not self.may_control:
                server.counters["forbidden"] += 1
                conn.send(wire.Error(wire.FORBIDDEN, f"{event.CMD!r} changes state; this connection may only read",
                                     id=event.id))
            elif isinstance(event, wire.Set):
                name = server.resolve_device(event.device)
                o = server.controller.set_orientation(name, event.q)
                conn.send(wire.OrientationMessage.from_orientation(o, server.publish(o), id=event.id))
            elif isinstance(event, wire.Reset):
                name = server.resolve_device(event.device)
                o = server.controller.reset(name)
                conn.send(wire.OrientationMessage.from_orientation(o, server.publish(o), id=event.id))
            elif isinstance(event, wire.Drag):
                name = server.resolve_device(event.device) if event.device is not None else None
                name = server.controller.drag(name, event.x, event.y, event.button_mask)
                conn.send(wire.Ok("drag", (name,), id=event.id))
            elif isinstance(event, wire.Status):
                conn.send(wire.StatusMessage(server.status(), id=event.id))
            elif isinstance(event, wire.Ping):
                conn.send(wire.Ok("ping", id=event.id))
        except UnknownDevice as exc:
            conn.send(wire.Error(wire.UNKNOWN_DEVICE, str(exc), id=getattr(event, "id", None)))
        except ValueError as exc:
            conn.send(wire.Error(wire.BAD_REQUEST, str(exc), id=getattr(event, "id", None)))
        except Exception as exc:  # a bug behind the controller: answer, log, keep the connection
            log.exception("command %r failed", event)
            conn.send(wire.Error(wire.INTERNAL, f"{type(exc).__name__}: {exc}", id=getattr(event, "id", None)))

    def _subscribe(self, event: wire.Subscribe) -> None:
        """Apply a subscribe, or raise and leave the session as it was (every check and every
        computation that can fail comes before the first assignment)."""
        server = self.server
        names = server.controller.device_names()
        if event.devices is None:
            chosen = names
        else:
            unknown = [d for d in event.devices if d not in names]
            if unknown:
                raise UnknownDevice(f"unknown device(s) {', '.join(map(repr, unknown))} (known: {', '.join(names)})")
            chosen = list(event.devices)
        # wire.Subscribe bounds rate to MIN_RATE_HZ..MAX_RATE_HZ, so this int is sane.
        min_interval_ns = int(1e9 / event.rate) if event.rate else 0
        # The current state first, so a viewer can draw at once.
        states = [server.controller.orientation(name) for name in chosen]
        try:
            current = [wire.encode_orientation(o, server.seq.get(name, 0)) for name, o in zip(chosen, states)]
        except ValueError as exc:  # NaN/inf from behind the controller: a bug there, not a bad request
            raise RuntimeError(f"current orientation cannot be encoded: {exc}") from None
        now = server._clock_ns()
        self.all_devices = event.devices is None
        self.subscribed = frozenset(chosen)
        self.min_interval_ns = min_interval_ns
        self.next_ok_ns = {name: now + min_interval_ns for name in chosen} if min_interval_ns else {}
        self.pending.clear()
        self.conn.send(wire.Ok("subscribe", tuple(chosen), id=event.id))
        for line in current:
            self.conn.send_raw(line)

    # -- the stream -------------------------------------------------------------
    def wants(self, device: str) -> bool:
        subscribed = self.subscribed
        return subscribed is not None and (self.all_devices or device in subscribed)

    def offer(self, device: str, update: Numbered, now_ns: int) -> bool:
        """Take one broadcast update.  Returns True when it was queued for the next write.

        Held updates stay unencoded: a rate-limited or paused subscriber takes one in
        many, and only that one is encoded (``Numbered.line``)."""
        if self.min_interval_ns and now_ns < self.next_ok_ns.get(device, 0):
            self._hold(device, update)
            self._arm_timer(self.next_ok_ns[device] - now_ns)
            return False
        if self.paused:
            self._hold(device, update)
            return False
        line = update.line()
        self.queue.append(line)
        self.queued_bytes += len(line)
        self.queued_lines += 1
        if self.min_interval_ns:
            self.next_ok_ns[device] = now_ns + self.min_interval_ns
        if self.queued_bytes >= BATCH_WRITE_BYTES:
            self.flush()  # may call pause_writing: the rest of the batch is then conflated
        return True

    def offer_runs(self, runs: Sequence[tuple[bytes, int, int]], items: Sequence[tuple[str, Numbered]]) -> None:
        """``offer`` of every item, for a full-rate session that is not paused and wants every
        device in ``items``.  ``runs`` are the same lines joined into pieces of about
        BATCH_WRITE_BYTES, (bytes, first item, item after the last), built once for all such
        sessions: a read brings several reports at 8 kHz and hundreds after a stall, and one
        call per line per subscriber would make the fan-out, not the pipeline, the cost of
        a report.  If a write makes the client pause, the items after that piece are
        conflated, as ``offer`` would."""
        for run, first, after in runs:
            self.queue.append(run)
            self.queued_bytes += len(run)
            self.queued_lines += after - first
            if self.queued_bytes >= BATCH_WRITE_BYTES:
                self.flush()
                if self.paused:
                    for device, line in items[after:]:
                        self._hold(device, line)
                    return

    def _hold(self, device: str, update: Numbered) -> None:
        if device in self.pending:
            self.counters["conflated"] += 1
            self.server.counters["conflated"] += 1
        self.pending[device] = update

    def _arm_timer(self, delay_ns: int) -> None:
        if self._timer is None and self.transport is not None:
            loop = asyncio.get_running_loop()
            self._timer = loop.call_later(max(0, delay_ns) / 1e9, self._on_timer)

    def _on_timer(self) -> None:
        self._timer = None
        self._release()

    def _release(self) -> None:
        """Send what waits in ``pending`` as far as the rate limit and the buffer allow."""
        if self.transport is None or self.transport.is_closing():
            return
        now = self.server._clock_ns()
        for device in list(self.pending):
            if self.paused:
                break
            next_ok = self.next_ok_ns.get(device, 0)
            if self.min_interval_ns and now < next_ok:
                self._arm_timer(next_ok - now)
                continue
            self.queue.append(self.pending.pop(device).line())
            self.queued_lines += 1
            if self.min_interval_ns:
                self.next_ok_ns[device] = now + self.min_interval_ns
        self.flush()

    def flush(self) -> None:
        if self.queue:
            pieces = self.queue
            self.queue = []
            self.counters["sent"] += self.queued_lines
            self.queued_bytes = self.queued_lines = 0
            self._write_now(b"".join(pieces))

    def _write_now(self, data: bytes) -> None:
        if data and self.transport is not None and not self.transport.is_closing():
            self.transport.write(data)


class Numbered:
    """One published orientation and its seq, encoded on first use and then kept.

    A subscriber at 60 Hz takes one update in sixteen of a 1 kHz device, and a
    paused one only the newest: encoding every update up front would mostly be
    work for nobody.  Every subscriber that takes it gets the same bytes."""

    __slots__ = ("orientation", "seq", "_line")

    def __init__(self, orientation: Orientation, seq: int) -> None:
        self.orientation = orientation
        self.seq = seq
        self._line: bytes | None = None

    def line(self) -> bytes:
        line = self._line
        if line is None:
            line = self._line = wire.encode_orientation(self.orientation, self.seq)
        return line


def _runs(items: Sequence[tuple[str, Numbered]]) -> list[tuple[bytes, int, int]]:
    """The lines of ``items`` joined into pieces of at least BATCH_WRITE_BYTES (the last may be
    shorter): (bytes, index of its first item, index after its last)."""
    lines = [update.line() for _, update in items]
    runs = []
    first = size = 0
    for i, line in enumerate(lines):
        size += len(line)
        if size >= BATCH_WRITE_BYTES:
            runs.append((b"".join(lines[first:i + 1]), first, i + 1))
            first, size = i + 1, 0
    if first < len(lines):
        runs.append((b"".join(lines[first:]), first, len(lines)))
    return runs


class UnknownDevice(KeyError):
    """A command named a device the daemon does not have."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "unknown device"


class Server:
    """The daemon's socket server.  Call order: construct, ``listen_*``/``adopt``, then
    ``publish`` from the daemon's loop as orientations come, ``close()`` at the end."""

    def __init__(
        self,
        controller: Controller,
        *,
        max_line_bytes: int = wire.DEFAULT_MAX_LINE_BYTES,
        high_water: int = DEFAULT_HIGH_WATER,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.controller = controller
        self.max_line_bytes = max_line_bytes
        self.high_water = high_water
        self._clock_ns = clock_ns
        self.started_ns = clock_ns()
        self.sessions: set[ClientSession] = set()
        self.seq: dict[str, int] = {}
        self.counters = {
            "connections": 0,
            "published": 0,
            "conflated": 0,
            "bad_requests": 0,
            "line_too_long": 0,
            "forbidden": 0,
        }
        # transport -> may its peer change state?  Everyone by default; the daemon sets
        # its access policy here (SO_PEERCRED on Unix sockets, read-only TCP, ...).
        self.control_policy: Callable[[asyncio.BaseTransport], bool] = lambda _transport: True
        self._servers: list[asyncio.AbstractServer] = []
        self._unix_paths: list[tuple[Path, int, int]] = []  # (path, st_dev, st_ino) we bound
        self._dirty: set[ClientSession] = set()
        self._flush_scheduled = False
        self.addresses: list[str] = []

    # -- listening --------------------------------------------------------------
    async def listen_unix(self, path: Path | str, *, mode: int = 0o600, group: str = "") -> None:
        """Bind ``path`` (replacing a stale socket file; raises SocketInUse for a live one)."""
        path = Path(path)
        ensure_private_dir(path)
        sock = _bind_unix(path, mode)
        try:
            if group:
                try:
                    gid = grp.getgrnam(group).gr_gid
                except KeyError:
                    raise ArcballHidError(f"socket group {group!r} does not exist") from None
                os.chown(path, -1, gid)
            st = os.stat(path)
            server = await asyncio.get_running_loop().create_unix_server(lambda: ClientSession(self), sock=sock)
        except BaseException:
            sock.close()
            raise
        self._unix_paths.append((path, st.st_dev, st.st_ino))
        self._servers.append(server)
        self.addresses.append(f"unix:{path}")
        log.info("listening socket=%s mode=%o", path, mode)

    async def listen_tcp(self, host: str, port: int, *, allow_remote: bool = False) -> int:
        """Listen on TCP; refuses a non-loopback host unless ``allow_remote``.  Returns the port."""
        if not allow_remote and not _is_loopback(host):
            raise ArcballHidError(f"tcp {host}:{port}: not a loopback address (set tcp_allow_remote to allow it)")
        server = await asyncio.get_running_loop().create_server(lambda: ClientSession(self), host=host, port=port)
        bound = server.sockets[0].getsockname()[1]
        self._servers.append(server)
        self.addresses.append(f"tcp:{host}:{bound}")
        log.info("listening tcp=%s:%d", host, bound)
        return int(bound)

    async def adopt(self, sock: socket.socket) -> None:
        """Serve on a listening socket handed over by systemd (socket activation)."""
        loop = asyncio.get_running_loop()
        sock.setblocking(False)
        if sock.family == socket.AF_UNIX:
            server = await loop.create_unix_server(lambda: ClientSession(self), sock=sock)
        else:
            server = await loop.create_server(lambda: ClientSession(self), sock=sock)
        self._servers.append(server)
        self.addresses.append(f"fd:{sock.fileno()}")
        log.info("listening fd=%d (systemd)", sock.fileno())

    async def close(self) -> None:
        """Stop listening, close every client, remove the socket files we created."""
        for server in self._servers:
            server.close()
        for session in list(self.sessions):
            if session.transport is not None:
                session.flush()
                session.transport.close()
        for server in self._servers:
            await server.wait_closed()
        self._servers.clear()
        for path, dev, ino in self._unix_paths:
            # Gone already, or its directory with it: there is nothing left to clean up, and
            # shutdown must go on for the other paths.
            with contextlib.suppress(OSError):
                st = os.stat(path)
                if (st.st_dev, st.st_ino) == (dev, ino):  # still ours: do not remove a successor's
                    path.unlink()
        self._unix_paths.clear()

    # -- used by sessions -------------------------------------------------------
    def _attach(self, session: ClientSession) -> None:
        self.sessions.add(session)
        self.counters["connections"] += 1

    def _detach(self, session: ClientSession) -> None:
        self.sessions.discard(session)
        self._dirty.discard(session)

    def resolve_device(self, name: str | None) -> str:
        names = self.controller.device_names()
        if name is None:
            if not names:
                raise UnknownDevice("the daemon has no devices")
            return names[0]
        if name not in names:
            raise UnknownDevice(f"unknown device {name!r} (known: {', '.join(names)})")
        return name

    # -- the stream -------------------------------------------------------------
    def publish(self, orientation: Orientation) -> int:
        """Broadcast one orientation to its subscribers.  Returns its seq.  Never blocks.

        The lines are written on the next loop iteration, together with whatever
        else is published in this one (``set``/``reset`` replies go out first).
        """
        seq = self._offer(orientation)
        if self._dirty and not self._flush_scheduled:
            self._flush_scheduled = True
            asyncio.get_running_loop().call_soon(self._flush_soon)
        return seq

    def publish_batch(self, orientations: Sequence[Orientation]) -> None:
        """Broadcast ``orientations`` in order and write them now: one write per subscriber.

        The device path calls it once per read of the device (one report at
        1 kHz, several at 8 kHz, hundreds after a stall), so a report reaches the
        sockets in the same loop callback that read it.  Never blocks:
        ``transport.write`` sends at once when the client's buffer is empty and
        buffers (bounded, see ``pause_writing``) otherwise.
        """
        if len(orientations) == 1:  # the usual read at 1 kHz: the plain path is the cheaper one
            self._offer(orientations[0])
        elif orientations:
            items = [(o.device, self._number(o)) for o in orientations]  # encoded on first use
            now = self._clock_ns()
            devices = {device for device, _ in items}
            runs: list[tuple[bytes, int, int]] | None = None
            dirty = self._dirty
            for session in self.sessions:
                subscribed = session.subscribed
                if subscribed is None:
                    continue
                if not session.min_interval_ns and not session.paused and (
                        session.all_devices or devices <= subscribed):
                    if runs is None:
                        runs = _runs(items)
                    session.offer_runs(runs, items)
                    dirty.add(session)
                    continue
                for device, line in items:  # rate-limited, paused or choosy: line by line
                    if session.wants(device) and session.offer(device, line, now):
                        dirty.add(session)
        self._flush_all()

    def _number(self, orientation: Orientation) -> Numbered:
        """Number one orientation (per device); it is encoded once, when a subscriber first takes it."""
        device = orientation.device
        seq = self.seq.get(device, 0) + 1
        self.seq[device] = seq
        self.counters["published"] += 1
        return Numbered(orientation, seq)

    def _offer(self, orientation: Orientation) -> int:
        """Number one orientation and offer it to each subscriber."""
        update = self._number(orientation)
        device = orientation.device
        now = self._clock_ns()
        dirty = self._dirty
        for session in self.sessions:
            if session.wants(device) and session.offer(device, update, now):
                dirty.add(session)
        return self.seq[device]

    def _flush_soon(self) -> None:
        self._flush_scheduled = False
        self._flush_all()

    def _flush_all(self) -> None:
        if self._dirty:
            dirty, self._dirty = self._dirty, set()
            for session in dirty:
                session.flush()

    def max_backlog(self) -> int:
        """The largest number of bytes any client has waiting (transport buffer + conflated lines)."""
        worst = 0
        for s in self.sessions:
            size = s.transport.get_write_buffer_size() if s.transport is not None else 0
            worst = max(worst, size + sum(len(update.line()) for update in s.pending.values()))
        return worst

    def status(self) -> dict[str, Any]:
        body: dict[str, Any] = {
            "protocol": wire.SOCKET_PROTOCOL_VERSION,
            "version": __version__,
            "uptime": round((self._clock_ns() - self.started_ns) / 1e9, 3),
            "clients": len(self.sessions),
            "subscribers": sum(1 for s in self.sessions if s.subscribed is not None),
            "server": {**self.counters, "max_client_backlog": self.max_backlog()},
            "listening": list(self.addresses),
        }
        body.update(self.controller.status())
        return body


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _bind_unix(path: Path, mode: int) -> socket.socket:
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
            _remove_if_stale(path)
            continue
        finally:
            os.umask(old_umask)
        os.chmod(path, mode)
        sock.listen(128)
        sock.setblocking(False)
        return sock
    raise SocketInUse(f"socket {path} appeared again while starting; another daemon is starting?")


def _remove_if_stale(path: Path) -> None:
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
    raise SocketInUse(f"another arcball-hid is already listening on {path}")
