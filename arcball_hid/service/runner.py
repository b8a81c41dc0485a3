"""One device: its source, decoder and pipeline, and the state the daemon shows for it.

The flow of one read::

    source read  ->  [RawReport, ...]  ->  PointerDecoder  ->  Pipeline  ->  [Orientation, ...]  ->  publish()

``publish`` is what the daemon hands in (the socket server, the outputs and
the state file behind it); the runner knows none of them.  The list a source
gives for one read goes on unchanged, whichever way it comes: pushed from the
source's read callback when the source can push (``Source.deliver_to``), else
yielded by ``source.events()``.  Both reach ``_push``, so a read of N reports
is one ``publish`` either way, split only where a ``Controls`` falls between
its reports: ``publish_controls`` (optional) gets one (buttons, wheel and
relative dial counts) for each report where the buttons changed or such an
axis moved, and once per connection (a new time base), in order with the
orientations (those of the read's earlier reports are published first).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from arcball_hid.config import DeviceConfig
from arcball_hid.errors import ConfigError, DescriptorError, SourceError
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.pointer.pipeline import Pipeline
from arcball_hid.quaternion import IDENTITY
from arcball_hid.reports import Controls, Orientation, PointerReport, RawReport
from arcball_hid.sources import open_source
from arcball_hid.sources.base import Connected, Disconnected, Source

log = logging.getLogger("arcball_hid.service.runner")

TICK_INTERVAL_S = 0.02  # pipeline.tick after reads stop: clutch rest timeouts, filters settling
RESTART_DELAY_S = 1.0
STOP_WAIT_S = 2.0  # a device task that ignores its cancellation this long is abandoned (logged)


class DeviceRunner:
    """One device's source, decoder and pipeline, and the state the daemon shows for it.

    ``state`` is one of: "starting", "connected", "disconnected", "unusable"
    (connected but nothing decodable), "error" (the URL cannot be opened at all).
    """

    def __init__(self, config: DeviceConfig, orientation: tuple[float, float, float, float],
                 publish: Callable[[list[Orientation]], None],
                 publish_controls: Callable[[Controls], None] | None = None) -> None:
        self.config = config
        self.publish = publish  # every orientation the device produces, one list per read
        self.publish_controls = publish_controls  # buttons and wheels, for outputs that want them
        self._controls_buttons: tuple[int, ...] = ()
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
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tick: asyncio.TimerHandle | None = None  # the next tick (see _arm_tick), None: none due
        self._last_t_us = 0
        self._last_host_ns = time.monotonic_ns()
        self._stopping = False

    # -- lifecycle --------------------------------------------------------------
    def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._task = self._loop.create_task(self._run(), name=f"device:{self.name}")

    async def stop(self) -> None:
        """Cancel the device's tasks, then release the device.  Never raises; waits at most STOP_WAIT_S.

        The sources let a cancellation through wherever they wait (none waits in
        ``asyncio.wait_for``, which on Python 3.11 can swallow one), so one cancel
        ends the task; the bound only guards against a backend bug, which is
        logged rather than hanging the shutdown.
        """
        self._stopping = True
        if self.source is not None:
            self.source.deliver_to(None)  # no more reports into this runner while it stops
        self._cancel_tick()
        tasks = [task for task in (self._task,) if task is not None]
        for task in tasks:
            task.cancel()
        if tasks:
            done, pending = await asyncio.wait(tasks, timeout=STOP_WAIT_S)
            for task in pending:
                log.error("device=%s task %s did not stop within %.1fs; abandoned", self.name, task.get_name(), STOP_WAIT_S)
            for task in done:
                if not task.cancelled() and task.exception() is not None:
                    log.error("device=%s task %s ended with %r", self.name, task.get_name(), task.exception())
        self._task = None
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
                    if isinstance(event, list):
                        self._push(event)  # one read's reports, as pushed ones go: one batch, one publish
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
        if self.publish_controls is not None:
            self.publish_controls(Controls(t_us=self._last_t_us, device=self.name, new_time_base=True))
        log.info(
            "device=%s connected name=%r vid=%04x pid=%04x axes=%s",
            self.name, event.info.name, event.info.vendor_id, event.info.product_id, ",".join(self.decoder.axes),
        )
        self._loop = asyncio.get_running_loop()
        self._arm_tick()
        # The fast path: reports straight from the source's read callback (no task switch per
        # read); sources that cannot push keep yielding them from events().
        if self.source is not None:
            self.source.deliver_to(self._push)

    def _on_disconnected(self, event: Disconnected) -> None:
        was = self.state
        self.state, self.reason = "disconnected", event.reason
        self.pipeline = None
        self._cancel_tick()  # nothing falls due without a pipeline; the next connection arms it
        if self._controls_buttons and self.publish_controls is not None:
            # A device that went away holds no buttons: release them, or a program keeps one stuck.
            self._controls_buttons = ()
            self.publish_controls(Controls(t_us=self._last_t_us, device=self.name))
        if self._stopping:
            log.info("device=%s closed", self.name)
        elif was != "disconnected":
            log.warning("device=%s disconnected reason=%r", self.name, event.reason)

    def _push(self, raws: list[RawReport]) -> None:
        """Every read's reports, pushed (in the source's read callback, so nothing may escape
        from here) or yielded by ``events()``: one failing read is skipped, the device stays."""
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
        tick = self._tick
        if tick is None or tick.when() < self._loop.time() + TICK_INTERVAL_S / 2:  # type: ignore[union-attr]
            self._arm_tick()
        before = pipeline.reports
        if self.publish_controls is None:
            out = pipeline.feed_read(raws, decoder)
        else:
            out = pipeline.feed_read(raws, decoder, on_report=self._report_controls, on_batch=self._batch_controls)
        decoded = pipeline.reports - before  # the reports the decoder made of the read
        counters["decoded"] += decoded
        counters["undecoded"] += len(raws) - decoded
        self._flush(out)

    def _report_controls(self, report: PointerReport, out: list[Orientation]) -> None:
        """Before ``report`` is fed: its buttons/wheels to the outputs, after the orientations before it."""
        c = self._controls_of(report)
        if c is not None:
            self._flush(out)
            self.publish_controls(c)  # type: ignore[misc]

    def _batch_controls(self, columns: Any, t_us: Any, out: list[Orientation]) -> None:
        """After a backlog went through the batch path: its controls follow its orientations
        (the order within it is lost)."""
        controls = self._controls_of_columns(columns, t_us.tolist())
        if controls:
            self._flush(out)
            for c in controls:
                self.publish_controls(c)  # type: ignore[misc]

    def _flush(self, out: list[Orientation]) -> None:
        """Publish ``out`` (if anything) and empty it."""
        if out:
            self.orientation = out[-1]
            self.counters["published"] += len(out)
            self.publish(list(out))
            out.clear()

    def _controls_of(self, report: PointerReport) -> Controls | None:
        """The Controls of one report, or None when no button changed and no wheel/dial moved."""
        axes = []
        if report.wheel:
            axes.append(("wheel", report.wheel))
        if report.hwheel:
            axes.append(("hwheel", report.hwheel))
        if report.dials and self.decoder is not None:
            for i, v in enumerate(report.dials):
                info = self.decoder.axes.get(f"dial{i}")
                if v and info is not None and info.relative:
                    axes.append((f"dial{i}", v))
        if not axes and report.buttons == self._controls_buttons:
            return None
        self._controls_buttons = report.buttons
        return Controls(t_us=report.t_us, device=self.name, buttons=report.buttons, axes=tuple(axes))

    def _controls_of_columns(self, columns: Any, t_us: list[int]) -> list[Controls]:
        """``_controls_of`` for a decode_batch read (only the rows that changed something)."""
        valid = columns["valid"]
        masks = columns.get("buttons")
        names = [n for n in ("wheel", "hwheel") if n in columns]
        names += [n for n in columns if n.startswith("dial") and self.decoder.axes[n].relative]
        # Only the rows that can matter go through Python: a moved axis or a changed mask
        # (a backlog is mostly motion with the same buttons).
        candidates = np.zeros(len(valid), dtype=bool)
        for n in names:
            candidates |= columns[n] != 0
        if masks is not None and len(masks):
            m = np.asarray(masks)
            changed = np.ones(len(m), dtype=bool)
            changed[1:] = m[1:] != m[:-1]
            candidates |= changed
        out = []
        for i in np.flatnonzero(valid & candidates):
            mask = int(masks[i]) if masks is not None else 0
            buttons = tuple(b + 1 for b in range(mask.bit_length()) if mask >> b & 1)
            axes = tuple((n, int(columns[n][i])) for n in names if columns[n][i])
            if not axes and buttons == self._controls_buttons:
                continue
            self._controls_buttons = buttons
            out.append(Controls(t_us=t_us[i], device=self.name, buttons=buttons, axes=axes))
        return out

    def _arm_tick(self) -> None:
        """(Re)schedule the next tick TICK_INTERVAL_S from now.

        Ticks publish what falls due with no report coming (a rested drag's end, the
        filter's settle snap); ``feed`` does the same work at each report, so while
        reads keep coming a tick has nothing to add.  Every read therefore pushes the
        tick out (re-arming only once it is due within half an interval, so at 1 kHz
        that is one timer every 10 ms, not one per read): a device that keeps sending,
        at any rate above 100 Hz, is never ticked, and one that stops is ticked every
        TICK_INTERVAL_S until nothing more can fall due, then not at all.
        """
        if self._tick is not None:
            self._tick.cancel()
        self._tick = self._loop.call_later(TICK_INTERVAL_S, self._on_tick)  # type: ignore[union-attr]

    def _cancel_tick(self) -> None:
        if self._tick is not None:
            self._tick.cancel()
            self._tick = None

    def _on_tick(self) -> None:
        """A timer callback (nothing may escape): tick the pipeline, then tick again or go quiet.

        * No tick while the source has bytes it has not read (``has_unread``): the
          estimated device time must not run ahead of reports sitting unread, on any
          event loop (uvloop runs overdue timers before I/O callbacks); the read comes
          first and the next tick after it.
        * Everything that falls due does so within ``quiet_us`` of the last report (the
          clutch's rest, the filter's settle time).  Past that no tick is armed until
          the next read, so an idle device costs no wake-ups.
        * A report held up in transit longer than rest_ms (a port stall) can still arrive
          after a tick ended its drag: it was not readable, and no estimate can wait for it.
        """
        self._tick = None
        pipeline = self.pipeline
        if pipeline is None or self._stopping:
            return
        try:
            if self.source is not None and self.source.has_unread():
                self._arm_tick()
                return
            now = self.device_time_us()
            o = pipeline.tick(now)
            if o is not None:
                self._publish(o)
            settings = pipeline.settings
            quiet_us = 1000 * max(settings.drag.rest_ms, settings.filter.settle_ms) + 2_000_000 * TICK_INTERVAL_S
            if now - self._last_t_us <= quiet_us:
                self._arm_tick()
        except Exception:  # a bug in a stage: log it, keep the device (the next read re-arms)
            self.counters["errors"] += 1
            log.exception("device=%s tick failed", self.name)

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
