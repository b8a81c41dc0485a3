"""One device: its source, decoder and pipeline, and the state the daemon shows for it.

The flow of one read::

    source read  ->  [RawReport, ...]  ->  PointerDecoder  ->  Pipeline  ->  [Orientation, ...]  ->  publish()

``publish`` is what the daemon hands in (the socket server, the outputs and
the state file behind it); the runner knows none of them.  The reports of one
read go through as one batch, inside the source's read callback when the
source can push (``Source.deliver_to``), else as ``source.events()`` yields
them.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import Any

from arcball_hid.config import DeviceConfig
from arcball_hid.errors import ConfigError, DescriptorError, SourceError
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.pointer.pipeline import Pipeline
from arcball_hid.quaternion import IDENTITY
from arcball_hid.reports import Orientation, RawReport
from arcball_hid.sources import open_source
from arcball_hid.sources.base import Connected, Disconnected, Source

log = logging.getLogger("arcball_hid.service.runner")

TICK_INTERVAL_S = 0.02  # pipeline.tick while connected: clutch rest timeouts, filters settling
RESTART_DELAY_S = 1.0
STOP_WAIT_S = 2.0  # a device task that ignores its cancellation this long is abandoned (logged)


class DeviceRunner:
    """One device's source, decoder and pipeline, and the state the daemon shows for it.

    ``state`` is one of: "starting", "connected", "disconnected", "unusable"
    (connected but nothing decodable), "error" (the URL cannot be opened at all).
    """

    def __init__(self, config: DeviceConfig, orientation: tuple[float, float, float, float],
                 publish: Callable[[list[Orientation]], None]) -> None:
        self.config = config
        self.publish = publish  # every orientation the device produces, one list per read
        self.name = config.name
        self.orientation = Orientation(t_us=0, device=self.name, q=orientation)
        self.state = "starting"
        self.reason = ""
        self.source: Source | None = None
        self.decoder: Any = None
        self.pipeline: Any = None
        self.info: Any = None
        self.counters = {"reports": 0, "decoded": 0, "published": 0, "undecoded": 0, "errors": 0}
        self._task: asyncio.Task[None] | None = None
        self._tick_task: asyncio.Task[None] | None = None
        self._last_t_us = 0
        self._last_host_ns = time.monotonic_ns()
        self._stopping = False

    # -- lifecycle --------------------------------------------------------------
    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run(), name=f"device:{self.name}")

    async def stop(self) -> None:
        """Cancel the device's tasks, then release the device.  Never raises; waits at most STOP_WAIT_S.

        The sources let a cancellation through wherever they wait (the serial
        source no longer uses ``asyncio.wait_for``, which on Python 3.11 could
        drop one), so one cancel ends the task; the bound only guards against a
        backend bug, which is logged rather than hanging the shutdown.
        """
        self._stopping = True
        if self.source is not None:
            self.source.deliver_to(None)  # no more reports into this runner while it stops
        tasks = [task for task in (self._tick_task, self._task) if task is not None]
        for task in tasks:
            task.cancel()
        if tasks:
            done, pending = await asyncio.wait(tasks, timeout=STOP_WAIT_S)
            for task in pending:
                log.error("device=%s task %s did not stop within %.1fs; abandoned", self.name, task.get_name(), STOP_WAIT_S)
            for task in done:
                if not task.cancelled() and task.exception() is not None:
                    log.error("device=%s task %s ended with %r", self.name, task.get_name(), task.exception())
        self._task = self._tick_task = None
        if self.source is not None:
            try:
                await self.source.close()
            except Exception:  # a backend's close must not stop the shutdown
                log.exception("device=%s close failed", self.name)
            self.source = None

    async def _run(self) -> None:
        while True:
            try:
                self.source = open_source(self.config.url)
            except SourceError as exc:
                self.state, self.reason = "error", str(exc)
                log.error("device=%s url=%s cannot open: %s", self.name, self.config.url, exc)
                return
            try:
                async for event in self.source.events():
                    if isinstance(event, RawReport):
                        self._on_reports([event])
                    elif isinstance(event, Connected):
                        self._on_connected(event)
                    elif isinstance(event, Disconnected):
                        self._on_disconnected(event)
                return
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # a bug in a stage: log it, keep the daemon, restart the device
                self.counters["errors"] += 1
                self.state, self.reason = "disconnected", f"internal error: {exc!r}"
                log.exception("device=%s failed; restarting in %.1fs", self.name, RESTART_DELAY_S)
                try:
                    await self.source.close()
                except Exception as close_exc:  # the restart goes on: the next open starts afresh
                    log.warning("device=%s close after the failure failed too: %r", self.name, close_exc)
                await asyncio.sleep(RESTART_DELAY_S)

    # -- events -----------------------------------------------------------------
    def _on_connected(self, event: Connected) -> None:
        self.info = event.info
        try:
            self.decoder = PointerDecoder(event.info.report_descriptor)
            settings = self.config.settings_for(event.info)
            # Inside the try: a descriptor (or settings) the pipeline cannot scale, e.g. counts
            # per radius that are not finite, is this device's problem, not a bug to restart
            # on; a restart would only fail the same way every RESTART_DELAY_S.
            self.pipeline = Pipeline(self.name, self.decoder.axes, settings, orientation=self.orientation.q)
        except (DescriptorError, ConfigError, ValueError) as exc:
            self.decoder = self.pipeline = None
            self.state, self.reason = "unusable", str(exc)
            log.error("device=%s name=%r unusable: %s", self.name, event.info.name, exc)
            return
        self.state, self.reason = "connected", ""
        log.info(
            "device=%s connected name=%r vid=%04x pid=%04x axes=%s",
            self.name, event.info.name, event.info.vendor_id, event.info.product_id, ",".join(self.decoder.axes),
        )
        if self._tick_task is None or self._tick_task.done():
            self._tick_task = asyncio.get_running_loop().create_task(self._tick_loop(), name=f"tick:{self.name}")
        # The fast path: reports straight from the source's read callback (no task switch per
        # read); sources that cannot push keep yielding them from events().
        if self.source is not None:
            self.source.deliver_to(self._push)

    def _on_disconnected(self, event: Disconnected) -> None:
        was = self.state
        self.state, self.reason = "disconnected", event.reason
        self.pipeline = None
        if self._stopping:
            log.info("device=%s closed", self.name)
        elif was != "disconnected":
            log.warning("device=%s disconnected reason=%r", self.name, event.reason)

    def _push(self, raws: list[RawReport]) -> None:
        """The source's push sink: runs in its read callback, so nothing may escape from here."""
        try:
            self._on_reports(raws)
        except Exception:  # a bug in a stage: log it, skip these reports, keep the device
            self.counters["errors"] += 1
            log.exception("device=%s failed on %d report(s); skipped", self.name, len(raws))

    def _on_reports(self, raws: list[RawReport]) -> None:
        """The hot path, once per device read: the pipeline takes the read, the runner publishes."""
        counters = self.counters
        counters["reports"] += len(raws)
        self._last_t_us = raws[-1].t_us
        self._last_host_ns = time.monotonic_ns()
        pipeline, decoder = self.pipeline, self.decoder
        if pipeline is None:
            return
        before = pipeline.counters["reports"]
        out = pipeline.feed_read(raws, decoder)
        decoded = pipeline.counters["reports"] - before  # the reports the decoder made of the read
        counters["decoded"] += decoded
        counters["undecoded"] += len(raws) - decoded
        if out:
            self.orientation = out[-1]
            counters["published"] += len(out)
            self.publish(out)

    async def _tick_loop(self) -> None:
        # Can the estimated device time run ahead of reports that are already readable?
        # Checked, and no (not beyond the loop's own work since its last select):
        # * A long stall (device silent, or this process not scheduled): when the loop
        #   wakes, one select sees both the readable port and the overdue timer; reader
        #   callbacks run before timers in that iteration, so the backlog is read (and
        #   _last_t_us/_last_host_ns moved to its newest report) before this task resumes.
        #   A backlog over one read (64 KiB) leaves reports stamped after _last_t_us,
        #   and the estimate is then only microseconds past it.
        # * A reconnect: until the new connection's first report the estimate is in the
        #   old connection's time base, but the pipeline is new and has nothing due
        #   (reports queued before Connected are fed in _on_connected, before any tick).
        # A report that arrives during the loop's own work is read right after this tick;
        # Pipeline.feed takes a report stamped before a tick as a new sample.  Only a
        # report held up in transit longer than rest_ms (a port stall) can arrive after a
        # tick ended its drag: it was not readable, and no estimate made here can wait for it.
        while True:
            await asyncio.sleep(TICK_INTERVAL_S)
            if self.pipeline is not None:
                o = self.pipeline.tick(self.device_time_us())
                if o is not None:
                    self._publish(o)

    def device_time_us(self) -> int:
        """Now, in the device's time base: its last report time plus host time since."""
        return self._last_t_us + (time.monotonic_ns() - self._last_host_ns) // 1000

    def _publish(self, o: Orientation) -> None:
        self.orientation = o
        self.counters["published"] += 1
        self.publish([o])

    # -- commands from the socket -----------------------------------------------
    def set_orientation(self, q: tuple[float, float, float, float]) -> Orientation:
        t = self.device_time_us()
        if self.pipeline is not None:
            o = self.pipeline.set_orientation(q, t)
        else:
            o = Orientation(t_us=t, device=self.name, q=q)
        self.orientation = o
        return o

    def reset(self) -> Orientation:
        if self.pipeline is not None:
            o = self.pipeline.reset(self.device_time_us())
            self.orientation = o
            return o
        return self.set_orientation(IDENTITY)

    def status(self) -> dict[str, Any]:
        body: dict[str, Any] = {
            "name": self.name,
            "url": self.config.url,
            "state": self.state,
            "connected": self.state == "connected",
            "reason": self.reason,
            "counters": dict(self.counters),
            "transport": dict(self.source.counters) if self.source is not None else {},
        }
        if self.info is not None:
            body["info"] = {
                "name": self.info.name,
                "vendor_id": self.info.vendor_id,
                "product_id": self.info.product_id,
                "bus": self.info.bus,
            }
        if self.decoder is not None:
            body["decoder"] = dict(getattr(self.decoder, "counters", {}))
        if self.pipeline is not None:
            try:
                body["pipeline"] = self.pipeline.status()
            except Exception:  # status must never take the daemon down
                log.exception("device=%s pipeline.status failed", self.name)
        return body
