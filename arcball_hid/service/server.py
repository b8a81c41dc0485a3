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
* Commands are served in bounded slices, fairly: at most
  ``Limits.commands_per_turn`` commands of one client per loop iteration, and
  ``serve_us_per_turn`` of serving for all clients together (fewer
  once its replies reach ``BATCH_WRITE_BYTES``); if more are waiting, the
  client's reading is paused and the rest is served from ``call_soon``, so the
  device readers and the other clients run between two slices of a client that
  pipelines thousands of commands.  ``wire`` parses a line only when the slice
  takes it, so the parsing is sliced too.
* Replies obey the same backpressure as the stream: while a client's transport
  buffer is over ``high_water`` (``pause_writing``) none of its commands are
  served and none read.  A client whose pending output still exceeds
  ``Limits.client_budget_bytes`` is aborted (counted as ``over_budget``,
  logged once per client).
* Every command takes a token from the client's bucket
  (``Limits.command_rate`` per second, ``command_burst`` at most): a client
  out of tokens is not read until they come back, so a flood is slowed to the
  rate and costs the others nothing.  ``subscribe`` has its own, smaller
  bucket (``subscribe_rate``), answered with ``rate_limited`` when empty:
  each subscribe sends the current state of every device it names.
* Access is per endpoint (``Endpoint``): each listening socket has its own
  ``may_control(transport)`` policy, deciding at connect time whether the peer
  may send ``wire.CONTROL_COMMANDS``, and its own ``max_clients``.  Unix
  sockets use the peer's ``SO_PEERCRED`` (``unix_control_policy``); TCP has
  no credentials and is read-only unless ``control=True``.  A connection
  beyond ``max_clients`` gets one ``too_many_clients`` error and is closed.

What ``ClientSession`` needs from its transport (an endpoint that is not a
socket, e.g. a WebSocket shim, provides exactly these): ``write``,
``is_closing``, ``close``, ``abort``, ``pause_reading``/``resume_reading``,
``get_write_buffer_size``, ``set_write_buffer_limits`` and ``get_extra_info``
(``"peername"``, and ``"socket"`` for the Unix policies), and it must call
``pause_writing``/``resume_writing`` on the session as asyncio transports do.

The daemon gives the server a ``Controller`` (device names, orientation get /
set / reset, status); nothing here knows about sources or pipelines.
"""

from __future__ import annotations

import asyncio
import contextlib
import grp
import ipaddress
import logging
import os
import socket
import stat
import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from arcball_hid import __version__, wire
from arcball_hid.errors import ArcballHidError
from arcball_hid.paths import ensure_private_dir
from arcball_hid.reports import Orientation
from arcball_hid.unixsock import SocketInUse, bind_unix  # noqa: F401 - SocketInUse: raised through this API

log = logging.getLogger("arcball_hid.service.server")

DEFAULT_HIGH_WATER = 64 * 1024
# Lines queued for one client within one batch are written once they reach this size, so
# a batch after a long stall (hundreds of reports in one read) cannot push a slow client's
# buffer far past high_water before pause_writing starts conflating.
BATCH_WRITE_BYTES = 8 * 1024
# status's max_client_backlog looks at every client: at most this often.
BACKLOG_SAMPLE_NS = 100_000_000
# A client slowed to its command rate is looked at again after at least this long.
THROTTLE_MIN_NS = 1_000_000


CONTROL_MODES = ("owner", "group", "anyone")


@dataclass(frozen=True, slots=True)
class Limits:
    """Per-client and per-endpoint limits (``[daemon]`` keys of the same names, docs/config.md)."""

    max_clients: int = 256  # connections at once, per endpoint
    commands_per_turn: int = 32  # commands of one client served per loop iteration
    serve_us_per_turn: int = 500  # time serving commands per loop iteration, all clients together
    command_rate: float = 2000.0  # commands per second per client, sustained
    command_burst: int = 500  # commands a client may send at once before the rate applies
    subscribe_rate: float = 10.0  # subscribes per second per client, sustained
    subscribe_burst: int = 20  # subscribes at once
    client_budget_bytes: int = 1 << 20  # output waiting for one client before it is aborted


class TokenBucket:
    """``rate`` tokens a second, at most ``burst`` saved.  Pure: time is an argument (ns)."""

    __slots__ = ("rate", "burst", "tokens", "stamp_ns")

    def __init__(self, rate: float, burst: int, now_ns: int) -> None:
        self.rate = float(rate)
        self.burst = float(max(1, burst))
        self.tokens = self.burst
        self.stamp_ns = now_ns

    def _refill(self, now_ns: int) -> None:
        elapsed = now_ns - self.stamp_ns
        if elapsed > 0:
            self.tokens = min(self.burst, self.tokens + elapsed * self.rate / 1e9)
            self.stamp_ns = now_ns

    def take(self, now_ns: int) -> bool:
        """Take one token if there is one."""
        self._refill(now_ns)
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False

    def wait_ns(self, now_ns: int, n: int = 1) -> int:
        """How long until there are ``n`` tokens (at most the burst; 0 if there are now)."""
        self._refill(now_ns)
        want = min(float(n), self.burst)
        if self.tokens >= want:
            return 0
        return int((want - self.tokens) * 1e9 / self.rate) + 1


def peer_credentials(transport: Any) -> tuple[int, int, int] | None:
    """``(pid, uid, gid)`` of a Unix-socket peer (``SO_PEERCRED``), or None (TCP, no socket)."""
    sock = transport.get_extra_info("socket")
    if sock is None or getattr(sock, "family", None) != socket.AF_UNIX or not hasattr(socket, "SO_PEERCRED"):
        return None
    try:
        data = sock.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    except OSError:
        return None
    pid, uid, gid = struct.unpack("3i", data)
    return pid, uid, gid


def _peer_groups(pid: int) -> set[int]:
    """The supplementary groups of process ``pid`` (``/proc/PID/status``), empty if unknown."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Groups:"):
                    return {int(g) for g in line.split()[1:] if g.isdigit()}
    except OSError:
        return set()
    return set()


def unix_control_policy(control: str, *, owner_uid: int, group_gid: int | None) -> Callable[[Any], bool]:
    """The ``may_control`` of a Unix socket: ``"owner"`` = the daemon's uid and root,
    ``"group"`` = those and members of ``group_gid`` (primary or supplementary),
    ``"anyone"`` = every peer the socket's mode lets connect.  A peer whose credentials
    cannot be read may only read."""
    if control not in CONTROL_MODES:
        raise ValueError(f"control must be one of {', '.join(CONTROL_MODES)}, not {control!r}")

    def may_control(transport: Any) -> bool:
        if control == "anyone":
            return True
        cred = peer_credentials(transport)
        if cred is None:
            return False
        pid, uid, gid = cred
        if uid in (0, owner_uid):
            return True
        if control == "group" and group_gid is not None:
            return gid == group_gid or group_gid in _peer_groups(pid)
        return False

    return may_control


class Endpoint:
    """One way in (a listening socket, or another adapter reusing ``ClientSession``):
    its name, who may change state through it, and how many clients it takes at once."""

    def __init__(self, name: str, may_control: Callable[[Any], bool], max_clients: int) -> None:
        self.name = name
        self.may_control = may_control
        self.max_clients = max_clients
        self.clients = 0
        self.refused = 0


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
    """One connected client: the asyncio Protocol that feeds a ``wire.ServerConnection``.

    ``endpoint`` is the way it came in (default: the server's ``default_endpoint``,
    whose policy is ``Server.control_policy``)."""

    def __init__(self, server: Server, endpoint: Endpoint | None = None) -> None:
        self.server = server
        self.endpoint = endpoint if endpoint is not None else server.default_endpoint
        self.conn = wire.ServerConnection(server.max_line_bytes)
        self.transport: asyncio.Transport | None = None
        self.peer = ""
        # May this peer change state (set, reset, and every later command that does)?  The
        # endpoint decides when the connection is made (``Endpoint.may_control``).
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
        self.counters = {"sent": 0, "conflated": 0, "commands": 0, "slices": 0, "throttled": 0}
        self._timer: asyncio.TimerHandle | None = None
        limits, now = server.limits, server._clock_ns()
        self.commands = TokenBucket(limits.command_rate, limits.command_burst, now)
        self.subscribes = TokenBucket(limits.subscribe_rate, limits.subscribe_burst, now)
        self.attached = False
        self._backlog = False  # commands may be waiting in conn: do not read more until they are served
        self._reading_paused = False
        self._serve_handle: asyncio.Handle | None = None  # a continuation scheduled (call_soon/call_later)

    # -- asyncio.Protocol -------------------------------------------------------
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # Duck-typed: uvloop's transports implement asyncio.Transport's methods without
        # deriving from it.
        self.transport = transport  # type: ignore[assignment]
        transport.set_write_buffer_limits(high=self.server.high_water)
        peer = transport.get_extra_info("peername")
        self.peer = str(peer) if peer else "unix"
        endpoint = self.endpoint
        if endpoint.clients >= endpoint.max_clients:
            endpoint.refused += 1
            self.server.counters["too_many_clients"] += 1
            self.conn.send(wire.Error(wire.TOO_MANY_CLIENTS,
                                      f"{endpoint.name} serves at most {endpoint.max_clients} clients at once; closing"))
            self._write_now(self.conn.data_to_send())
            transport.close()
            return
        self.may_control = endpoint.may_control(transport)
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
        if not self.attached:
            return  # refused (too many clients): closing
        self.conn.receive_data(data)
        # Serve from the ready queue, never from the read callback itself: then each client
        # has at most one slice per loop iteration on either loop (uvloop runs the ready
        # queue in the same iteration as the reads, asyncio in the next), and the turn's
        # budget reset, queued before, comes first.  If a slice is due already it takes these.
        self._schedule_serve(0)

    def eof_received(self) -> bool:
        return False  # close our side too

    def connection_lost(self, exc: Exception | None) -> None:
        if self._timer is not None:
            self._timer.cancel()
        if self._serve_handle is not None:
            self._serve_handle.cancel()
            self._serve_handle = None
        if self.attached:
            self.server._detach(self)
        self.transport = None

    def pause_writing(self) -> None:
        self.paused = True
        self._update_reading()

    def resume_writing(self) -> None:
        self.paused = False
        self._release()
        if self._backlog:
            self._schedule_serve(0)
        self._update_reading()

    # -- serving commands in slices -----------------------------------------------
    def _serve(self) -> None:
        """Answer one slice of the commands received: at most ``commands_per_turn``, and
        none while the client's replies are not drained (paused) or its tokens are out.
        If commands may be left, reading stays paused and a continuation is scheduled."""
        self._serve_handle = None
        transport = self.transport
        if transport is None or transport.is_closing():
            return
        server, conn = self.server, self.conn
        limit = server.limits.commands_per_turn
        turn_ns = server.limits.serve_us_per_turn * 1000
        served = 0
        stopped = None  # why the slice ended early: "paused", "tokens" or "budget"
        start = now = server._clock_ns()
        while True:
            if self.paused:
                stopped = "paused"
                break
            if served >= limit or server._turn_spent_ns + (now - start) >= turn_ns:
                stopped = "budget"
                break
            if self.commands.wait_ns(now):
                stopped = "tokens"
                break
            event = conn.next_event()
            if event is None:
                break
            self.commands.take(now)
            served += 1
            try:
                self._handle(event)
            except Exception as exc:
                # _handle answers every failure it foresees; anything left is a bug here. An
                # exception leaving a protocol callback would make asyncio tear the transport
                # down, so answer it like a controller failure and keep the connection.
                log.exception("handling %r failed", event)
                conn.send(wire.Error(wire.INTERNAL, f"{type(exc).__name__}: {exc}", id=getattr(event, "id", None)))
            if transport.is_closing():
                return
            if conn.bytes_to_send >= BATCH_WRITE_BYTES:
                self._write_now(conn.data_to_send())  # may pause_writing: the loop then stops
            now = server._clock_ns()
        server._spend(now - start)
        if served:
            self.counters["commands"] += served
            self.counters["slices"] += 1
            server.counters["commands"] += served
        self._write_now(conn.data_to_send())
        if self._over_budget():
            return
        self._backlog = stopped is not None
        if stopped == "budget":
            self._schedule_serve(0)
        elif stopped == "tokens":
            self.counters["throttled"] += 1
            server.counters["throttled"] += 1
            # Wait for a whole slice's worth of tokens, and never less than THROTTLE_MIN_NS:
            # waking for every single token would be thousands of wake-ups a second (and a
            # spin on a loop whose timers round sub-millisecond delays down to zero).
            wait = self.commands.wait_ns(server._clock_ns(), limit)
            self._schedule_serve(max(THROTTLE_MIN_NS, wait))
        # "paused": resume_writing schedules the next slice.
        self._update_reading()

    def _schedule_serve(self, delay_ns: int) -> None:
        if self._serve_handle is not None or self.transport is None:
            return
        loop = asyncio.get_running_loop()
        if delay_ns <= 0:
            self._serve_handle = loop.call_soon(self._serve)
        else:
            self._serve_handle = loop.call_later(delay_ns / 1e9, self._serve)

    def _update_reading(self) -> None:
        """Read from the client only when nothing of its own waits: replies drained, commands served."""
        transport = self.transport
        if transport is None or transport.is_closing():
            return
        want_paused = self.paused or self._backlog
        if want_paused != self._reading_paused:
            self._reading_paused = want_paused
            if want_paused:
                transport.pause_reading()
            else:
                transport.resume_reading()

    def backlog_bytes(self) -> int:
        """Bytes waiting for this client: its transport buffer and its conflated lines."""
        size = self.transport.get_write_buffer_size() if self.transport is not None else 0
        return size + sum(len(update.line()) for update in self.pending.values()) + self.queued_bytes

    def _over_budget(self) -> bool:
        """Abort a client whose waiting output is beyond ``client_budget_bytes``."""
        budget = self.server.limits.client_budget_bytes
        if self.transport is None or self.backlog_bytes() <= budget:
            return False
        self.server.counters["over_budget"] += 1
        log.warning("client %s aborted: %d bytes waiting for it, over the budget of %d",
                    self.peer, self.backlog_bytes(), budget)
        # abort, not close: close would wait for a buffer this client does not read.
        self.transport.abort()
        return True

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
                if not self.subscribes.take(server._clock_ns()):
                    server.counters["rate_limited"] += 1
                    conn.send(wire.Error(
                        wire.RATE_LIMITED,
                        f"more than {server.limits.subscribe_rate:g} subscribes per second; the subscription "
                        "is unchanged", id=event.id))
                    return
                self._subscribe(event)
            elif isinstance(event, wire.Unsubscribe):
                if self.subscribed is not None:
                    server.subscribers -= 1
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
        if self.subscribed is None:
            server.subscribers += 1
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
        limits: Limits | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.controller = controller
        self.max_line_bytes = max_line_bytes
        self.high_water = high_water
        self.limits = limits if limits is not None else Limits()
        self._clock_ns = clock_ns
        self.started_ns = clock_ns()
        self.sessions: set[ClientSession] = set()
        self.subscribers = 0  # sessions with a subscription, kept as they change
        self._backlog_sample: tuple[int, int] | None = None  # (when, max_backlog then)
        # The command-serving time of the current loop iteration, over every client: once
        # it reaches limits.serve_us_per_turn the other clients' slices wait for the next.
        self._turn_spent_ns = 0
        self._turn_reset_scheduled = False
        self.seq: dict[str, int] = {}
        self.counters = {
            "connections": 0,
            "published": 0,
            "conflated": 0,
            "bad_requests": 0,
            "line_too_long": 0,
            "forbidden": 0,
            "commands": 0,
            "throttled": 0,
            "rate_limited": 0,
            "too_many_clients": 0,
            "over_budget": 0,
        }
        # transport -> may its peer change state?  The policy of the endpoints that bring
        # none of their own (``control=None``, and ``ClientSession(server)`` without an
        # endpoint): everyone.  The daemon gives every endpoint its own.
        self.control_policy: Callable[[asyncio.BaseTransport], bool] = lambda _transport: True
        self.default_endpoint = Endpoint("default", lambda t: self.control_policy(t), self.limits.max_clients)
        self.endpoints: list[Endpoint] = []
        self._servers: list[asyncio.AbstractServer] = []
        self._unix_paths: list[tuple[Path, int, int]] = []  # (path, st_dev, st_ino) we bound
        self._unix_servers: dict[Path, asyncio.AbstractServer] = {}  # the listener at each path
        self._dirty: set[ClientSession] = set()
        self._flush_scheduled = False
        self.addresses: list[str] = []

    # -- listening --------------------------------------------------------------
    def endpoint(self, name: str, may_control: Callable[[Any], bool], max_clients: int | None = None) -> Endpoint:
        """A new endpoint of this server (each listener makes one; other adapters may too)."""
        ep = Endpoint(name, may_control, self.limits.max_clients if max_clients is None else max_clients)
        self.endpoints.append(ep)
        return ep

    def _unix_policy(self, control: str | None, gid: int | None) -> Callable[[Any], bool]:
        if control is None:
            return lambda t: self.control_policy(t)
        return unix_control_policy(control, owner_uid=os.getuid(), group_gid=gid)

    async def listen_unix(self, path: Path | str, *, mode: int = 0o600, group: str = "",
                          control: str | None = None, max_clients: int | None = None) -> None:
        """Bind ``path`` (replacing a stale socket file; raises SocketInUse for a live one).

        ``control`` (``"owner"``, ``"group"``, ``"anyone"``; None = ``control_policy``)
        says which peers may change state; ``"group"`` means the socket's group."""
        path = Path(path)
        if control is not None and control not in CONTROL_MODES:
            raise ArcballHidError(f"control must be one of {', '.join(CONTROL_MODES)}, not {control!r}")
        ensure_private_dir(path)
        sock = bind_unix(path, mode)
        try:
            if group:
                try:
                    gid = grp.getgrnam(group).gr_gid
                except KeyError:
                    raise ArcballHidError(f"socket group {group!r} does not exist") from None
                # Never through a link: the path is the socket we just bound or nothing.
                os.chown(path, -1, gid, follow_symlinks=False)
            st = os.lstat(path)
            if not stat.S_ISSOCK(st.st_mode):
                raise ArcballHidError(f"{path} was replaced while binding; refusing to serve on it")
            ep = self.endpoint(f"unix:{path}", self._unix_policy(control, st.st_gid), max_clients)
            server = await asyncio.get_running_loop().create_unix_server(lambda: ClientSession(self, ep), sock=sock)
        except BaseException:
            sock.close()
            raise
        self._forget_unix(path)  # bound again (the file was deleted): the old listener is unreachable
        self._unix_paths.append((path, st.st_dev, st.st_ino))
        self._unix_servers[path] = server
        self._servers.append(server)
        self.addresses.append(f"unix:{path}")
        log.info("listening socket=%s mode=%o control=%s", path, mode, control or "policy")

    def _forget_unix(self, path: Path) -> None:
        """Stop listening on the socket bound at ``path`` before, if any: its file is gone, so no
        one can connect to it.  Its clients stay connected (``Server.close`` closes only the
        listening socket)."""
        old = self._unix_servers.pop(path, None)
        if old is None:
            return
        old.close()
        self._servers.remove(old)
        self._unix_paths = [entry for entry in self._unix_paths if entry[0] != path]
        self.addresses.remove(f"unix:{path}")

    async def listen_tcp(self, host: str, port: int, *, allow_remote: bool = False, control: bool = False,
                         max_clients: int | None = None) -> int:
        """Listen on TCP; refuses a non-loopback host unless ``allow_remote``.  Returns the port.

        TCP peers have no credentials: they may only read unless ``control``."""
        if not allow_remote and not _is_loopback(host):
            raise ArcballHidError(f"tcp {host}:{port}: not a loopback address (set tcp_allow_remote to allow it)")
        ep = self.endpoint(f"tcp:{host}:{port}", (lambda _t: True) if control else (lambda _t: False), max_clients)
        server = await asyncio.get_running_loop().create_server(lambda: ClientSession(self, ep), host=host, port=port)
        bound = server.sockets[0].getsockname()[1]
        ep.name = f"tcp:{host}:{bound}"
        self._servers.append(server)
        self.addresses.append(f"tcp:{host}:{bound}")
        log.info("listening tcp=%s:%d control=%s", host, bound, control)
        return int(bound)

    async def adopt(self, sock: socket.socket, *, control: str | None = None, tcp_control: bool = False,
                    max_clients: int | None = None) -> None:
        """Serve on a listening socket handed over by systemd (socket activation), with the
        policy its kind would have if we had bound it: ``control`` for a Unix socket (the
        group of ``"group"`` is the socket file's), ``tcp_control`` for TCP."""
        loop = asyncio.get_running_loop()
        sock.setblocking(False)
        name = f"fd:{sock.fileno()}"
        if sock.family == socket.AF_UNIX:
            gid = None
            where = sock.getsockname()
            if isinstance(where, str) and where and not where.startswith("\0"):
                with contextlib.suppress(OSError):  # an abstract or vanished path: no group to match
                    gid = os.stat(where).st_gid
            ep = self.endpoint(name, self._unix_policy(control, gid), max_clients)
            server = await loop.create_unix_server(lambda: ClientSession(self, ep), sock=sock)
        else:
            ep = self.endpoint(name, (lambda _t: True) if tcp_control else (lambda _t: False), max_clients)
            server = await loop.create_server(lambda: ClientSession(self, ep), sock=sock)
        self._servers.append(server)
        self.addresses.append(name)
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
        self._unix_servers.clear()
        for path, dev, ino in self._unix_paths:
            # Gone already, or its directory with it: there is nothing left to clean up, and
            # shutdown must go on for the other paths.
            with contextlib.suppress(OSError):
                st = os.stat(path)
                if (st.st_dev, st.st_ino) == (dev, ino):  # still ours: do not remove a successor's
                    path.unlink()
        self._unix_paths.clear()

    # -- used by sessions -------------------------------------------------------
    def _spend(self, ns: int) -> None:
        """Count command-serving time against this loop iteration's budget.  The budget is
        reset by a callback queued before any slice deferred to the next iteration (call_soon
        is FIFO), so every iteration starts with the whole budget."""
        self._turn_spent_ns += ns
        if not self._turn_reset_scheduled:
            self._turn_reset_scheduled = True
            asyncio.get_running_loop().call_soon(self._reset_turn)

    def _reset_turn(self) -> None:
        self._turn_reset_scheduled = False
        self._turn_spent_ns = 0

    def _attach(self, session: ClientSession) -> None:
        session.attached = True
        session.endpoint.clients += 1
        self.sessions.add(session)
        self.counters["connections"] += 1

    def _detach(self, session: ClientSession) -> None:
        if session in self.sessions:
            session.endpoint.clients -= 1
            if session.subscribed is not None:
                self.subscribers -= 1
        session.attached = False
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
        """The largest number of bytes any client has waiting (transport buffer + conflated lines).

        It looks at every client, so it is computed at most every ``BACKLOG_SAMPLE_NS``: a
        client pipelining ``status`` must not cost O(clients) per command."""
        now = self._clock_ns()
        if self._backlog_sample is None or now - self._backlog_sample[0] >= BACKLOG_SAMPLE_NS:
            self._backlog_sample = (now, max((s.backlog_bytes() for s in self.sessions), default=0))
        return self._backlog_sample[1]

    def status(self) -> dict[str, Any]:
        body: dict[str, Any] = {
            "protocol": wire.SOCKET_PROTOCOL_VERSION,
            "version": __version__,
            "uptime": round((self._clock_ns() - self.started_ns) / 1e9, 3),
            "clients": len(self.sessions),
            "subscribers": self.subscribers,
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
