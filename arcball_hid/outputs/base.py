"""The one base class of every publisher of the orientation stream other than the Unix socket.

Rules of this module (as ``sources.base`` is for the input side):

* An output is made from a URL (``scheme://host[:port]/path?key=value&...``).
  Every output takes ``device=NAME`` (only that device; default: all) and
  ``rate=HZ`` (at most this many sends a second; 0 = as fast as they come);
  each backend declares its further options in ``OPTIONS`` (name -> converter)
  and any other option is rejected with a message quoting its ``GRAMMAR``.
* The daemon calls ``offer(orientations)`` from the device's read callback.
  It never blocks and never grows: the output keeps only the newest
  orientation per device (``pending``), replacing an older one not yet sent
  (counted as ``conflated``), the same bounded, conflated backlog a slow Unix
  subscriber gets.  The output's own task sends what is pending, at most
  ``rate`` times a second, so a slow, absent or broken destination delays
  nothing but itself.
* Backends implement only I/O: ``_open`` (connect; raise ``OutputUnavailable``
  when the destination is not there), ``_send(orientations)`` (raise
  ``OutputUnavailable`` when it went away), ``_close``.  The loop here owns the
  policy: a stream output whose send failed is closed and reopened with
  backoff (0.5 s doubling to 10 s, or the ``retry_s`` the error asks for);
  errors are counted, and the state (``connected`` / not, with a ``reason``)
  is logged once per change, never once per message.  Any other exception
  from a hook is a bug in the backend: counted, logged with its traceback,
  shown as the reason, and the output goes on (it never dies silently).
* URLs may carry a password (``user:password@``): ``url``, ``name``, the
  status and every message show it as ``***`` (``redact``).
* Datagram outputs (``DATAGRAM = True``: OSC, OpenTrack) have no connection
  to lose: a refused send (ECONNREFUSED from an ICMP port-unreachable on a
  connected UDP socket) marks them not connected without reopening, and they
  count as connected again only after ``RECOVER_AFTER_SENDS`` sends in a row
  went out, because the kernel reports a refusal on every other send at most
  (the first send after one succeeds again): without this the state would
  flip, and be logged, once per message.
* What the daemon lends an output is one ``Link`` (``attach``): the socket's
  ``seq`` per device, so an output's messages carry the same numbers as the
  Unix subscribers see, and ``control`` to apply a set/reset that came in
  through the output (MQTT's opt-in command topic).  Nothing else of the
  daemon is reachable from here.
* Counters are plain ints in ``self.counters`` (sent, conflated, errors, and
  a backend's own); ``status()`` is what the daemon's status shows.
"""

from __future__ import annotations

import abc
import asyncio
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar
from urllib.parse import SplitResult, parse_qsl, urlsplit

from arcball_hid.errors import OutputError
from arcball_hid.reports import Controls, Orientation

log = logging.getLogger("arcball_hid.outputs")


class OutputUnavailable(OutputError):
    """The destination is not there now (refused, down, unreachable): retried with backoff.

    ``retry_s``: wait this long before the next try instead of the backoff (e.g. a
    broker that refused the credentials: trying again at once cannot help).
    """

    def __init__(self, message: str, *, retry_s: float | None = None) -> None:
        super().__init__(message)
        self.retry_s = retry_s


def _no_control(device: str, q: tuple[float, float, float, float] | None) -> Orientation:
    raise OutputError("this output is not attached to a daemon")


@dataclass(frozen=True, slots=True)
class Link:
    """What the daemon lends an output (see the module rules).

    ``seq(device)``: the socket's seq of the device's newest orientation (0: none yet).
    ``control(device, q)``: set the device to ``q`` (a validated unit quaternion), or
    reset it when ``q`` is None; publishes it to every subscriber and output and
    returns it.  Raises KeyError for an unknown device.
    """

    seq: Callable[[str], int] = lambda device: 0
    control: Callable[[str, tuple[float, float, float, float] | None], Orientation] = _no_control


def redact(url: str) -> str:
    """``url`` with the password of its userinfo (if any) replaced by ``***``: what status and logs show."""
    parts = urlsplit(url)
    if parts.password is None:
        return url
    user = parts.username or ""
    host = parts.netloc.rpartition("@")[2]
    return parts._replace(netloc=f"{user}:***@{host}").geturl()


def parse_bool(text: str) -> bool:
    value = text.strip().lower()
    if value in ("1", "true", "yes", "on"):
        return True
    if value in ("0", "false", "no", "off"):
        return False
    raise ValueError("expected 1/0, true/false, yes/no or on/off")


def parse_rate(text: str) -> float:
    rate = float(text)
    if not (math.isfinite(rate) and 0.0 <= rate <= 100_000.0):
        raise ValueError("expected a rate in Hz from 0 (unlimited) to 100000")
    return rate


class Output(abc.ABC):
    """Base of every output.  Subclasses set SCHEME, GRAMMAR, OPTIONS and the three I/O hooks."""

    SCHEME: ClassVar[str]
    GRAMMAR: ClassVar[str]  # e.g. "osc://HOST:PORT[/PREFIX][?device=NAME&rate=HZ]"
    OPTIONS: ClassVar[dict[str, Callable[[str], Any]]] = {}
    DEFAULT_RATE: ClassVar[float] = 0.0
    DATAGRAM: ClassVar[bool] = False
    RECOVER_AFTER_SENDS: ClassVar[int] = 3  # datagram outputs only (see the module rules)
    RECONNECT_MIN_S: ClassVar[float] = 0.5
    RECONNECT_MAX_S: ClassVar[float] = 10.0
    #: how long ``stop`` asks the task to end before it gives up on it (logged)
    STOP_WAIT_S: ClassVar[float] = 2.0

    def __init__(self, url: str, *, name: str = "", clock: Callable[[], float] = time.monotonic) -> None:
        self.parts: SplitResult = self._split(url)
        url = self.url = redact(url)  # the password stays in self.parts only
        self.name = name or url
        raw = self._query(url, self.parts.query)
        self.device: str | None = raw.pop("device", None) or None
        try:
            self.rate = parse_rate(raw.pop("rate")) if "rate" in raw else self.DEFAULT_RATE
        except ValueError as exc:
            raise OutputError(f"{url!r}: option rate: {exc} (expected {self.GRAMMAR})") from None
        self.options: dict[str, Any] = {}
        for key, value in raw.items():
            if key not in self.OPTIONS:
                known = ", ".join(["device", "rate", *sorted(self.OPTIONS)])
                raise OutputError(f"{url!r}: unknown option {key!r} (known: {known}; expected {self.GRAMMAR})")
            try:
                self.options[key] = self.OPTIONS[key](value)
            except (TypeError, ValueError) as exc:
                raise OutputError(f"{url!r}: option {key}={value!r}: {exc} (expected {self.GRAMMAR})") from None
        self._clock = clock
        self.pending: dict[str, Orientation] = {}
        self.counters = {"sent": 0, "conflated": 0, "errors": 0}
        self.connected = False
        self.reason = "not started"
        self._logged: bool | None = None  # the state last logged (None: none yet)
        self._wake = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self._next_send = 0.0
        self._good_sends = 0  # datagram outputs: sends in a row that went out
        self.link = Link()

    def attach(self, link: Link) -> None:
        """Called by the daemon before ``start``."""
        self.link = link

    @classmethod
    def _split(cls, url: str) -> SplitResult:
        try:
            parts = urlsplit(url)
        except ValueError as exc:  # a bad bracketed host: "[]", "[::1", "[8:1]"
            raise OutputError(f"{url!r}: malformed URL ({exc}; expected {cls.GRAMMAR})") from None
        if parts.scheme.lower() != cls.SCHEME:
            raise OutputError(f"{redact(url)!r}: not a {cls.SCHEME}:// URL (expected {cls.GRAMMAR})")
        try:
            parts.port  # noqa: B018 - validates the port digits and range
        except ValueError:
            raise OutputError(f"{redact(url)!r}: bad port (expected {cls.GRAMMAR})") from None
        return parts

    @classmethod
    def _query(cls, url: str, query: str) -> dict[str, str]:
        try:
            return dict(parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query)))
        except ValueError as exc:
            raise OutputError(f"{url!r}: malformed options {query!r} ({exc})") from None

    # -- the stream (the daemon's side) ----------------------------------------
    def wants(self, device: str) -> bool:
        return self.device is None or device == self.device

    def offer(self, orientations: Sequence[Orientation]) -> None:
        """Take a read's orientations; keeps the newest per device.  Never blocks."""
        pending = self.pending
        took = False
        for o in orientations:
            if self.device is not None and o.device != self.device:
                continue
            if o.device in pending:
                self.counters["conflated"] += 1
            pending[o.device] = o
            took = True
        if took:
            self._wake.set()

    def offer_controls(self, controls: Controls) -> None:
        """A device's buttons or wheel/dial counts changed (see ``reports.Controls``).

        Most outputs publish orientations only and ignore this; one that uses it
        (spnav) must, like ``offer``, never block and never grow without bound.
        """
        del controls  # not used by an orientation-only output

    # -- lifecycle ---------------------------------------------------------------
    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run(), name=f"output:{self.name}")

    async def stop(self) -> None:
        """End the task, send nothing more, release the destination.  Never raises."""
        task, self._task = self._task, None
        if task is not None:
            # One cancel ends the task unless a library it awaits swallows it: Python 3.11's
            # asyncio.wait_for does when its inner future completes at the same moment, and
            # aiomqtt's publish waits in it.  The task then goes back to waiting for work,
            # and only another cancel ends it.
            loop = asyncio.get_running_loop()
            deadline = loop.time() + self.STOP_WAIT_S
            while not task.done() and loop.time() < deadline:
                task.cancel()
                await asyncio.wait([task], timeout=0.05)
            if not task.done():
                log.error("output=%s task did not stop within %.1f s; abandoned", self.name, self.STOP_WAIT_S)
        await self._close_quietly()
        self.connected, self.reason = False, "stopped"
        log.info("output=%s stopped", self.name)

    async def _run(self) -> None:
        delay = self.RECONNECT_MIN_S
        opened = False
        while True:
            if not opened:
                try:
                    await self._open()
                except OutputUnavailable as exc:
                    self.counters["errors"] += 1
                    self._set_state(False, str(exc))
                    await asyncio.sleep(exc.retry_s if exc.retry_s is not None else delay)
                    delay = min(delay * 2, self.RECONNECT_MAX_S)
                    continue
                except asyncio.CancelledError:
                    raise
                except Exception as exc:  # a bug in a backend: the output must not die silently
                    self.counters["errors"] += 1
                    log.exception("output=%s open failed", self.name)
                    self._set_state(False, f"internal error: {exc!r}")
                    await self._close_quietly()
                    await asyncio.sleep(self.RECONNECT_MAX_S)
                    continue
                delay, opened = self.RECONNECT_MIN_S, True
                if self.DATAGRAM:
                    self.reason = "open; nothing sent yet"
                else:
                    self._set_state(True, "")
            await self._wake.wait()
            if self.rate:
                wait = self._next_send - self._clock()
                if wait > 0:
                    await asyncio.sleep(wait)
                self._next_send = self._clock() + 1.0 / self.rate
            self._wake.clear()
            batch = list(self.pending.values())
            self.pending.clear()
            if not batch:
                continue
            try:
                await self._send(batch)
            except OutputUnavailable as exc:
                self.counters["errors"] += 1
                self._set_state(False, str(exc))
                self._good_sends = 0
                if not self.DATAGRAM:
                    # A stream connection that failed is done: release it, then reopen (with backoff).
                    await self._close_quietly()
                    opened = False
                continue
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # a bug in a backend: count, log, keep the daemon and the output
                self.counters["errors"] += 1
                log.exception("output=%s send failed", self.name)
                self.reason = f"internal error: {exc!r}"
                continue
            self.counters["sent"] += len(batch)
            if self.DATAGRAM and not self.connected:
                self._good_sends += 1
                if self._good_sends >= self.RECOVER_AFTER_SENDS:
                    self._set_state(True, "")

    async def _close_quietly(self) -> None:
        try:
            await self._close()
        except Exception:  # a backend's close must not stop the output's loop or the shutdown
            log.exception("output=%s close failed", self.name)

    def _set_state(self, connected: bool, reason: str) -> None:
        """Log a change of state once, not once per message."""
        if connected != self._logged:
            self._logged = connected
            if connected:
                log.info("output=%s url=%s connected", self.name, self.url)
            else:
                log.warning("output=%s url=%s not connected: %s", self.name, self.url, reason)
        self.connected, self.reason = connected, reason

    def status(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "url": self.url,
            "device": self.device,
            "rate": self.rate,
            "connected": self.connected,
            "reason": self.reason,
            "counters": dict(self.counters),
            "pending": len(self.pending),
        }

    # -- I/O hooks -----------------------------------------------------------------
    @abc.abstractmethod
    async def _open(self) -> None:
        """Connect to the destination; raise OutputUnavailable when it is not there."""

    @abc.abstractmethod
    async def _send(self, orientations: list[Orientation]) -> None:
        """Send the newest orientation of each device (at most one per device)."""

    @abc.abstractmethod
    async def _close(self) -> None:
        """Release the destination: at ``stop`` (also when never opened) and, for a stream
        output, after a send failed and before it is reopened.  Must not raise when called
        twice or when nothing is open."""
