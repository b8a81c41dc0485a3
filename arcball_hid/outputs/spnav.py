"""``spnav:[//][/PATH][?device=NAME&full_scale=N&full_scale_dps=DPS&stop_ms=MS&...]``: a spacenavd-compatible socket.

    spnav:                                     $XDG_RUNTIME_DIR/spnav.sock, the first device's motion
    spnav:///var/run/spnav.sock?device=ball    the classic path (needs write access to /var/run)

Programs built on libspnav (Blender, FreeCAD, PrusaSlicer, MeshLab, ...)
connect here unchanged, as to spacenavd, when ``SPNAV_SOCKET`` names the
socket (docs/spnav.md).  The protocol is ``arcball_hid.spnav_protocol``
(one sans-I/O ``SpnavConnection`` per client) and the mapping from
orientations to motion ``arcball_hid.spnav_motion``; this module is the
asyncio adapter: listen, accept, feed bytes in, write what comes out.

Rules (beside ``base.Output``'s):

* A server, not a client: ``_open`` binds the socket.  It never takes over
  a socket something answers on (a running spacenavd): it says so and tries
  again with the base class's backoff.  A stale socket file is replaced;
  a file that is not a socket is left alone (an error, retried).
* ``offer``/``offer_controls`` run in the device's read callback: they map
  the step once and push it into every connection, which conflates motion
  for a client that does not read; the write to a socket only goes as far
  as the transport's small buffer (``WRITE_HIGH``), so a client that never
  reads costs a bounded amount of memory and nobody else waits for it.
* Device time is the orientations' ``t_us``; the host clock (``clock``)
  times the zero event after ``stop_ms`` without motion and the handshake
  deadline (``spnav_protocol.HANDSHAKE_DEADLINE_S``), and is read only here.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import socket
import time
import typing
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import unquote

from arcball_hid.errors import ArcballHidError, OutputError
from arcball_hid.outputs.base import Output, OutputUnavailable
from arcball_hid.paths import default_spnav_socket_path
from arcball_hid.reports import Controls, Orientation
from arcball_hid.spnav_motion import TRANSLATE_CHOICES, MotionMapper, MotionScale, Step
from arcball_hid.spnav_protocol import DeviceAnswers, SharedConfig, SpnavConnection
from arcball_hid.unixsock import SocketInUse, bind_unix

log = logging.getLogger("arcball_hid.outputs.spnav")

WRITE_HIGH = 1024  # bytes the transport may hold before we keep events in the connection (conflated)
# The kernel's share of a non-reading client's backlog, kept small for the same reason.  libspnav
# reads 32 bytes at a time and cannot resync, so a send must never stop inside an event: Linux
# cuts a Unix stream send into chunks of (buffer / 2 - 64) bytes (the buffer is twice this value)
# and stops only between chunks, and with a multiple of 32 here every chunk is whole events.
SNDBUF = 4096
WRITE_BATCH = 32  # events per transport.write, so a pause is seen between batches


def _axis_choice(text: str) -> str:
    if text not in TRANSLATE_CHOICES:
        raise ValueError(f"expected one of {', '.join(repr(c) for c in TRANSLATE_CHOICES)}")
    return text


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0 or value != value or value == float("inf"):
        raise ValueError("expected a positive number")
    return value


def _count(text: str) -> int:
    value = int(text)
    if not 0 < value <= 1 << 20:
        raise ValueError("expected a positive integer")
    return value


def _mode(text: str) -> int:
    value = int(text, 8)
    if not 0 <= value <= 0o777:
        raise ValueError("expected octal permission bits, e.g. 600")
    return value


def _dials(text: str) -> tuple[str, ...]:
    return tuple(_axis_choice(part) for part in text.split(",")) if text else ()


class _Client(asyncio.Protocol):
    """One accepted connection: bytes to the SpnavConnection and back."""

    def __init__(self, output: SpnavOutput) -> None:
        self.output = output
        self.conn = output.new_connection()
        self.transport: asyncio.Transport | None = None
        self.paused = False

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # A stream transport (uvloop's are not asyncio.Transport subclasses: no isinstance check).
        self.transport = typing.cast(asyncio.Transport, transport)
        sock = transport.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):  # a smaller kernel buffer is an optimisation only
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SNDBUF)
        transport.set_write_buffer_limits(high=WRITE_HIGH, low=0)
        self.output.clients.add(self)
        self.output.counters["connections"] += 1

    def connection_lost(self, exc: Exception | None) -> None:
        self.output.clients.discard(self)
        self.output.retire(self.conn)
        self.transport = None

    def data_received(self, data: bytes) -> None:
        self.conn.receive_data(data, self.output.now())
        if self.conn.overflowed and self.transport is not None:
            log.warning("spnav client sends requests without reading the replies; closed")
            self.transport.close()
            return
        self.flush()

    def pause_writing(self) -> None:
        self.paused = True
        if self.transport is not None:
            self.transport.pause_reading()  # no new requests while its replies cannot go out

    def resume_writing(self) -> None:
        self.paused = False
        if self.transport is not None and not self.transport.is_closing():
            self.transport.resume_reading()
        self.flush()

    def flush(self) -> None:
        """Replies always (bounded by the requests read), events while the transport takes them."""
        transport = self.transport
        if transport is None or transport.is_closing():
            return
        data = self.conn.data_to_send(max_events=0 if self.paused else WRITE_BATCH)
        while True:
            if data:
                transport.write(data)
            if self.paused or not self.conn.pending_events():
                return
            data = self.conn.data_to_send(max_events=WRITE_BATCH)


class SpnavOutput(Output):
    SCHEME = "spnav"
    GRAMMAR = ("spnav:[//][/PATH][?device=NAME&full_scale=N&full_scale_dps=DPS&stop_ms=MS&wheel=AXIS"
               "&hwheel=AXIS&dials=AXIS,...&translate_gain=G&max_events=N&mode=OCTAL]")
    OPTIONS = {
        "full_scale": _positive,
        "full_scale_dps": _positive,
        "stop_ms": _positive,
        "wheel": _axis_choice,
        "hwheel": _axis_choice,
        "dials": _dials,
        "translate_gain": float,
        "max_events": _count,
        "mode": _mode,
    }

    def __init__(self, url: str, *, name: str = "", clock: Callable[[], float] = time.monotonic,
                 describe: Callable[[str], dict[str, Any] | None] | None = None) -> None:
        super().__init__(url, name=name or "spnav", clock=clock)
        if self.parts.netloc:
            raise OutputError(f"{url!r}: a spnav socket is local: no host (expected {self.GRAMMAR})")
        path = unquote(self.parts.path)
        self.path = Path(path) if path else default_spnav_socket_path()
        opts = self.options
        translate = {"wheel": opts.get("wheel", ""), "hwheel": opts.get("hwheel", "")}
        translate.update({f"dial{i}": a for i, a in enumerate(opts.get("dials", ()))})
        self.scale = MotionScale(full_scale=opts.get("full_scale", 350.0),
                                 full_scale_dps=opts.get("full_scale_dps", 180.0),
                                 translate={k: v for k, v in translate.items() if v},
                                 translate_gain=opts.get("translate_gain", 50.0))
        self.stop_s = opts.get("stop_ms", 50.0) / 1000.0
        self.max_events = opts.get("max_events", 256)
        self.mode = opts.get("mode", 0o600)
        # ``describe(device)`` -> the device's status dict (the daemon's), for the device queries.
        self.describe = describe
        self.shared = SharedConfig()
        self.mapper = MotionMapper(self.scale)
        self.clients: set[_Client] = set()
        self.counters.update({"connections": 0, "motion": 0, "buttons": 0, "stops": 0,
                              "motion_conflated": 0, "events_dropped": 0})
        self._server: asyncio.AbstractServer | None = None
        self._bound: tuple[int, int] | None = None  # (st_dev, st_ino) of the socket we made
        self._feeding: str | None = self.device  # the device feeding us (the first seen if unset)
        self._buttons: tuple[int, ...] = ()
        self._last_motion_host = 0.0
        self._last_t_us = 0
        self._moving = False

    # -- the stream ------------------------------------------------------------------
    def _feeds(self, device: str) -> bool:
        if self._feeding is None:
            self._feeding = device
        return device == self._feeding

    def offer(self, orientations: Sequence[Orientation]) -> None:
        """Map each orientation step of the feeding device to a motion event now (never blocks)."""
        pushed = False
        for o in orientations:
            if not self._feeds(o.device):
                continue
            self._last_t_us = o.t_us
            step = self.mapper.feed(o)
            if step is None:
                continue
            self._push(step)
            pushed = True
            if step.stop:
                self._stop(o.t_us)
        if pushed:
            self._flush_all()

    def offer_controls(self, controls: Controls) -> None:
        """Button changes -> press/release events; mapped wheels/dials -> translation."""
        if not self._feeds(controls.device):
            return
        if controls.new_time_base:
            self.mapper.new_time_base()
            for client in self.clients:
                client.conn.new_time_base()
        old, new = set(self._buttons), set(controls.buttons)
        self._buttons = controls.buttons
        for b in sorted(old - new):
            self._button(b, False)
        for b in sorted(new - old):
            self._button(b, True)
        step = self.mapper.feed_controls(controls)
        if step is not None:
            self._push(step)
        self._flush_all()

    def _push(self, step: Step) -> None:
        self.counters["motion"] += 1
        self._moving = True
        self._last_motion_host = self._clock()
        for client in self.clients:
            client.conn.push_motion(step.contrib, step.t_prev_us, step.t_us)

    def _button(self, bnum: int, press: bool) -> None:
        # spacenavd numbers buttons from 0; HID (and our Controls) from 1.
        self.counters["buttons"] += 1
        for client in self.clients:
            client.conn.push_button(bnum - 1, press)

    def _stop(self, t_us: int) -> None:
        if not self._moving:
            return
        self._moving = False
        self.counters["stops"] += 1
        for client in self.clients:
            client.conn.push_stop(t_us)

    def _flush_all(self) -> None:
        for client in list(self.clients):
            client.flush()

    # -- connections -----------------------------------------------------------------
    def new_connection(self) -> SpnavConnection:
        return SpnavConnection(self._answers, self.shared, max_events=self.max_events, connected_at=self.now())

    def now(self) -> float:
        """Host seconds (the output's clock), for the handshake deadline."""
        return self._clock()

    def retire(self, conn: SpnavConnection) -> None:
        """Keep a closed connection's drop counts in the totals."""
        self.counters["motion_conflated"] += conn.counters["motion_conflated"]
        self.counters["events_dropped"] += conn.counters["events_dropped"]

    def _answers(self) -> DeviceAnswers:
        name = self._feeding
        info = self.describe(name) if (self.describe is not None and name is not None) else None
        if not info:
            return DeviceAnswers(None, None, None, None, None, None)
        product = (info.get("info") or {}).get("name", "")
        vid = (info.get("info") or {}).get("vendor_id", 0)
        pid = (info.get("info") or {}).get("product_id", 0)
        buttons = info.get("buttons")
        return DeviceAnswers(
            name=f"{name} ({product})" if product else name,
            path=info.get("url", ""),
            axes=6,  # what we synthesize: three translation and three rotation axes
            buttons=buttons if isinstance(buttons, int) and buttons > 0 else 2,
            usb_id=(vid, pid) if vid and pid else None,
            dev_type=0,  # SPNAV_DEV_UNKNOWN: we are none of 3Dconnexion's devices
        )

    # -- lifecycle -------------------------------------------------------------------
    def start(self) -> None:
        # The first orientation the device publishes is already a step away from the one it
        # started from (its restored state): take that one as the anchor, or the first step is lost.
        info = self.describe(self._feeding) if (self.describe is not None and self._feeding) else None
        if info and isinstance(info.get("q"), (list, tuple)) and len(info["q"]) == 4:
            self.mapper.seed(info["q"], int(info.get("t_us", 0)))
        super().start()

    async def _run(self) -> None:
        """The base loop's open-with-backoff, then the zero-event timer (no send loop: offer sends)."""
        delay = self.RECONNECT_MIN_S
        while not self.connected:
            try:
                await self._open()
            except OutputUnavailable as exc:
                self.counters["errors"] += 1
                self._set_state(False, str(exc))
                await asyncio.sleep(delay)
                delay = min(delay * 2, self.RECONNECT_MAX_S)
                continue
            self._set_state(True, "")
        tick = max(min(self.stop_s / 2, 0.025), 0.001)
        while True:
            await asyncio.sleep(tick)
            now = self._clock()
            for client in list(self.clients):
                if client.conn.release(now):
                    client.flush()  # an old client that sent no handshake: its events go out now
            if self._moving and now - self._last_motion_host >= self.stop_s:
                # The device's time now, as far as this output knows it: the last orientation's.
                self._stop(self._last_t_us)
                self._flush_all()

    async def _open(self) -> None:
        path = self.path
        try:
            if not path.parent.exists():
                path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
            sock = bind_unix(path, self.mode, backlog=16)
        except SocketInUse as exc:
            raise OutputUnavailable(f"{path}: {exc}: spacenavd (or another server); not taking it over "
                                    f"(stop spacenavd, or set [spnav] socket to another path)") from None
        except ArcballHidError as exc:  # not a socket at the path, or the bind itself failed
            raise OutputUnavailable(str(exc)) from None
        except PermissionError as exc:
            raise OutputUnavailable(f"cannot create {path}: {exc.strerror} (the classic /var/run/spnav.sock "
                                    f"needs write access to /var/run; see docs/spnav.md)") from None
        except OSError as exc:
            raise OutputUnavailable(f"cannot bind {path}: {exc}") from None
        st = os.stat(path)
        self._bound = (st.st_dev, st.st_ino)
        self._server = await asyncio.get_running_loop().create_unix_server(lambda: _Client(self), sock=sock)
        log.info("output=%s listening socket=%s (libspnav programs: SPNAV_SOCKET=%s)", self.name, path, path)

    async def _close(self) -> None:
        if self._server is not None:
            self._server.close()
            for client in list(self.clients):
                if client.transport is not None:
                    client.transport.close()
            await self._server.wait_closed()
            self._server = None
        if self._bound is not None:
            # Remove the socket only if it is still the one we made (not a successor's).
            with contextlib.suppress(OSError):  # gone already: nothing to clean up
                st = os.stat(self.path)
                if (st.st_dev, st.st_ino) == self._bound:
                    self.path.unlink()
            self._bound = None

    async def _send(self, orientations: list[Orientation]) -> None:
        """Unused: ``offer`` maps and sends at once (see the module's rules)."""
        del orientations

    def status(self) -> dict[str, Any]:
        body = super().status()
        body["socket"] = str(self.path)
        body["feeding"] = self._feeding
        body["clients"] = [c.conn.status() for c in self.clients]
        return body


OUTPUT = SpnavOutput
