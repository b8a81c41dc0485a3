"""The one base class every device backend fills in.

Rules of this module (as pyserial's ``SerialBase``):

* A source is made from a URL (``scheme:rest?key=value&...``).  Each backend
  declares the options it accepts in ``OPTIONS`` (name -> converter); any other
  option is rejected with a message that quotes the backend's ``GRAMMAR``.
* Backends implement only I/O: ``_connect`` (returns DeviceInfo),
  ``_read`` (returns the reports available now, waiting at most until some are),
  ``_disconnect``.  ``_read`` raises ``SourceGone`` when the device vanished.
* ``events()`` owns the policy shared by every backend: connect, read, and when the
  device goes, report it, wait, and reconnect, forever, until ``close()``.
* What one read gave travels as one list, whichever way it goes: ``events()``
  yields each ``_read``'s reports as one ``list[RawReport]``, and a backend that
  pushes (``deliver_to``) hands its sink one list per read too.  A consumer
  never sees a read cut into single reports, so a read of N reports costs the
  stages after it one call (and a subscriber one socket write), not N.
* Counters are plain ints in ``self.counters``; the daemon's status shows them.
"""

from __future__ import annotations

import abc
import asyncio
import re
from collections import deque
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from typing import Any, ClassVar
from urllib.parse import parse_qsl

from arcball_hid.errors import SourceError
from arcball_hid.reports import DeviceInfo, RawReport


class SourceGone(SourceError):
    """The device vanished (unplugged, port closed).  ``events()`` reconnects."""


@dataclass(frozen=True, slots=True)
class Connected:
    info: DeviceInfo


@dataclass(frozen=True, slots=True)
class Disconnected:
    reason: str


# ``list[RawReport]``: the reports of one read, in the order the device sent them, never empty.
SourceEvent = Connected | Disconnected | list[RawReport]


def split_url(url: str) -> tuple[str, str, dict[str, str]]:
    """``"serial:/dev/ttyACM0?baud=115200"`` -> ``("serial", "/dev/ttyACM0", {"baud": "115200"})``."""
    match = re.match(r"([A-Za-z][A-Za-z0-9+.-]*)(?::|(?=\?)|$)", url)
    if match is None:
        raise SourceError(f"{url!r}: not a device URL (expected scheme:path[?key=value&...])")
    scheme, rest = match.group(1), url[match.end():]
    path, _, query = rest.partition("?")
    if path.startswith("//"):
        path = path[2:]
    try:
        options = dict(parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query)))
    except ValueError as exc:
        raise SourceError(f"{url!r}: malformed options {query!r} ({exc})") from None
    return scheme.lower(), path, options


def push_queued(queue: deque[RawReport], sink: Callable[[list[RawReport]], None] | None,
                counters: dict[str, int]) -> None:
    """A pushing backend's ``deliver_to``: hand what queued before push delivery began to
    ``sink`` at once, as one list (counted in ``reports``)."""
    if sink is not None and queue:
        reports = list(queue)
        queue.clear()
        counters["reports"] += len(reports)
        sink(reports)


class Source(abc.ABC):
    """Base of every device backend.  Subclasses set SCHEME, GRAMMAR, OPTIONS and the three I/O hooks."""

    SCHEME: ClassVar[str]
    GRAMMAR: ClassVar[str]  # e.g. "serial:PATH[?baud=N]"; quoted in every URL error
    OPTIONS: ClassVar[dict[str, Callable[[str], Any]]] = {}
    RECONNECT_DELAY_S: ClassVar[float] = 0.5

    def __init__(self, url: str) -> None:
        self.url = url
        scheme, self.path, raw = split_url(url)
        if scheme != self.SCHEME:
            raise SourceError(f"{url!r}: not a {self.SCHEME}: URL (expected {self.GRAMMAR})")
        self.options: dict[str, Any] = {}
        for key, value in raw.items():
            if key not in self.OPTIONS:
                known = ", ".join(sorted(self.OPTIONS)) or "none"
                raise SourceError(
                    f"{url!r}: unknown option {key!r} (expected {self.GRAMMAR}; options: {known})"
                )
            try:
                self.options[key] = self.OPTIONS[key](value)
            except ValueError as exc:
                raise SourceError(f"{url!r}: bad value {value!r} for {key!r} ({exc}); expected {self.GRAMMAR}") from None
        self.info: DeviceInfo | None = None
        self.connected = False
        self.counters: dict[str, int] = {"connects": 0, "disconnects": 0, "reports": 0}
        self._closed = False

    # -- to be implemented by backends ------------------------------------------
    @abc.abstractmethod
    async def _connect(self) -> DeviceInfo:
        """Open the device; raise SourceError (or SourceGone) if it is not there."""

    @abc.abstractmethod
    async def _read(self) -> list[RawReport]:
        """Wait for and return the next reports.  Raise SourceGone when the device vanished."""

    @abc.abstractmethod
    async def _disconnect(self) -> None:
        """Release the device.  Must not raise."""

    # -- shared policy ----------------------------------------------------------
    async def events(self) -> AsyncIterator[SourceEvent]:
        """Connected, then one list of RawReports per read, then Disconnected on loss, reconnecting until close()."""
        while not self._closed:
            try:
                self.info = await self._connect()
            except SourceError as exc:
                yield Disconnected(f"cannot open: {exc}")
                await asyncio.sleep(self.RECONNECT_DELAY_S)
                continue
            self.connected = True
            self.counters["connects"] += 1
            yield Connected(self.info)
            try:
                while not self._closed:
                    reports = await self._read()
                    if reports:
                        self.counters["reports"] += len(reports)
                        yield reports
            except SourceGone as exc:
                reason = str(exc) or "device gone"
            else:
                reason = "closed"
            self.connected = False
            self.counters["disconnects"] += 1
            await self._disconnect()
            yield Disconnected(reason)
            if not self._closed:
                await asyncio.sleep(self.RECONNECT_DELAY_S)

    def deliver_to(self, sink: Callable[[list[RawReport]], None] | None) -> bool:
        """Optional: push this connection's reports to ``sink``, one list per read, instead of yielding them.

        For backends whose reads happen in an event-loop callback (serial, hidraw):
        the reports reach ``sink`` inside that callback, without a task switch.
        Call after ``events()`` yielded ``Connected``; ``events()`` then yields only
        ``Disconnected`` (which ends push delivery).  Returns False when the backend
        does not push (this default): its lists keep coming from ``events()``.
        """
        return False

    def has_unread(self) -> bool:
        """True when the device has sent bytes the source has not read yet (push backends).

        The daemon skips a tick while this holds, so a tick never runs ahead of
        reports that are readable but not yet read: event loops differ in whether
        timers or I/O callbacks run first in one iteration (uvloop runs timers
        first).  This default (pulling backends) says False.
        """
        return False

    async def close(self) -> None:
        self._closed = True
        if self.connected:
            self.connected = False
            await self._disconnect()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.url!r})"
