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
  policy: reopen with backoff, count errors, and log once per change of state
  (``connected`` / not), never once per message.
* Counters are plain ints in ``self.counters`` (sent, conflated, errors);
  ``status()`` is what the daemon's status shows.
"""

from __future__ import annotations

import abc
import asyncio
import logging
import math
import time
from collections.abc import Callable, Sequence
from typing import Any, ClassVar
from urllib.parse import SplitResult, parse_qsl, urlsplit

from arcball_hid.errors import OutputError
from arcball_hid.reports import Orientation

log = logging.getLogger("arcball_hid.outputs")


class OutputUnavailable(OutputError):
    """The destination is not there now (refused, down, unreachable): retried with backoff."""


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
    RECONNECT_MIN_S: ClassVar[float] = 0.5
    RECONNECT_MAX_S: ClassVar[float] = 10.0

    def __init__(self, url: str, *, name: str = "", clock: Callable[[], float] = time.monotonic) -> None:
        self.url = url
        self.name = name or url
        self.parts: SplitResult = self._split(url)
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

    @classmethod
    def _split(cls, url: str) -> SplitResult:
        try:
            parts = urlsplit(url)
        except ValueError as exc:  # a bad bracketed host: "[]", "[::1", "[8:1]"
            raise OutputError(f"{url!r}: malformed URL ({exc}; expected {cls.GRAMMAR})") from None
        if parts.scheme.lower() != cls.SCHEME:
            raise OutputError(f"{url!r}: not a {cls.SCHEME}:// URL (expected {cls.GRAMMAR})")
        try:
            parts.port  # noqa: B018 - validates the port digits and range
        except ValueError:
            raise OutputError(f"{url!r}: bad port (expected {cls.GRAMMAR})") from None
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

    # -- lifecycle ---------------------------------------------------------------
    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run(), name=f"output:{self.name}")

    async def stop(self) -> None:
        """End the task, send nothing more, release the destination.  Never raises."""
        if self._task is not None:
            self._task.cancel()
            await asyncio.wait([self._task])
            self._task = None
        try:
            await self._close()
        except Exception:  # a backend's close must not stop the daemon's shutdown
            log.exception("output=%s close failed", self.name)
        self.connected, self.reason = False, "stopped"
        log.info("output=%s stopped", self.name)

    async def _run(self) -> None:
        delay = self.RECONNECT_MIN_S
        while True:
            if not self.connected:
                try:
                    await self._open()
                except OutputUnavailable as exc:
                    self.counters["errors"] += 1
                    self._set_state(False, str(exc))
                    await asyncio.sleep(delay)
                    delay = min(delay * 2, self.RECONNECT_MAX_S)
                    continue
                delay = self.RECONNECT_MIN_S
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
                self.counters["sent"] += len(batch)
            except OutputUnavailable as exc:
                self.counters["errors"] += 1
                self._set_state(False, str(exc))
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # a bug in a backend: count, log, keep the daemon and the output
                self.counters["errors"] += 1
                log.exception("output=%s send failed", self.name)
                self.reason = f"internal error: {exc!r}"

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
        """Release the destination.  Called once, also when never opened."""
