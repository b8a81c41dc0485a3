"""The daemon: config -> sources -> decoder -> pipeline -> server, on one asyncio loop.

One ``DeviceRunner`` per configured device, each with its own source, decoder,
pipeline (so its own Arcball) and name.  The flow of one report::

    source read  ->  [RawReport, ...]  ->  PointerDecoder.decode()  ->  PointerReport
                 ->  Pipeline.feed()  ->  Orientation  ->  Server.publish_batch()  (+ state file)

The reports of one device read go through as one batch, inside the source's
read callback when the source can push (``Source.deliver_to``: serial, sim),
else as ``source.events()`` yields them; either way each subscriber gets one
socket write per read.

Rules:

* The device side never waits for a subscriber: ``Server.publish`` never
  awaits, and the state file is written from a worker thread.
* A device that goes away keeps its orientation; when it comes back (the
  source reconnects by itself), a new pipeline starts from that orientation.
  Subscribers stay connected throughout and see ``status`` change.
* Bad input never stops the daemon: a report the decoder cannot use is
  counted there; a device whose descriptor has nothing usable is reported in
  ``status`` (state "unusable") and its reports are ignored; an exception in
  one device's task is logged and the device restarted after a pause.
* Signals: SIGTERM/SIGINT stop cleanly (state flushed, socket removed,
  ``STOPPING=1``); SIGHUP reloads the config file: devices added, removed or
  changed are started, stopped or restarted (keeping their orientation);
  ``[daemon]`` changes other than ``log_level`` need a restart (logged).
* The clock is read here, at the I/O edge, only to stamp ``set``/``reset``
  and ``tick`` in the device's time base (its last report time plus the host
  time elapsed since).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import json
import logging
import os
import signal
import sys
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from arcball_hid import __version__, systemd
from arcball_hid.config import Config, DeviceConfig, config_from_dict, load_config
from arcball_hid.errors import ArcballHidError, ConfigError, DescriptorError, SourceError
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.paths import default_config_path, default_socket_path, default_state_path
from arcball_hid.pipeline import Pipeline
from arcball_hid.reports import Orientation, RawReport
from arcball_hid.server import Server
from arcball_hid.sources import open_source
from arcball_hid.sources.base import Connected, Disconnected, Source
from arcball_hid.state import StateFile

log = logging.getLogger("arcball_hid.daemon")

IDENTITY = (1.0, 0.0, 0.0, 0.0)
TICK_INTERVAL_S = 0.02  # pipeline.tick while connected: clutch rest timeouts, filters settling
RESTART_DELAY_S = 1.0
STOP_WAIT_S = 2.0  # a device task that ignores its cancellation this long is abandoned (logged)
# A read with at least this many reports (a backlog after a stall) goes through
# decode_batch + feed_batch(published=...): 4.8 instead of 9.7 us a report at 150 a read,
# but about 100 us of numpy set-up per call, so below ~20 reports row by row is cheaper.
BATCH_READ_MIN = 32


# ---------------------------------------------------------------------------
# Logging: key=value (logfmt) or JSON lines on stderr
# ---------------------------------------------------------------------------


class LogfmtFormatter(logging.Formatter):
    """``ts=... level=info logger=arcball_hid.daemon msg="..."``, one record a line."""

    def format(self, record: logging.LogRecord) -> str:
        ts = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created)) + f".{int(record.msecs):03d}Z"
        msg = record.getMessage()
        if record.exc_info:
            msg += " | " + self.formatException(record.exc_info).replace("\n", " | ")
        return f"ts={ts} level={record.levelname.lower()} logger={record.name} msg={json.dumps(msg)}"


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        body = {
            "ts": record.created,
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        if record.exc_info:
            body["exc"] = self.formatException(record.exc_info)
        return json.dumps(body)


def setup_logging(level: str = "info", fmt: str = "logfmt") -> None:
    """Route the package's logs to stderr in ``fmt`` ("logfmt" or "json")."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(JsonFormatter() if fmt == "json" else LogfmtFormatter())
    root = logging.getLogger("arcball_hid")
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(level.upper())
    root.propagate = False


# ---------------------------------------------------------------------------
# One device
# ---------------------------------------------------------------------------


class DeviceRunner:
    """One device's source, decoder and pipeline, and the state the daemon shows for it.

    ``state`` is one of: "starting", "connected", "disconnected", "unusable"
    (connected but nothing decodable), "error" (the URL cannot be opened at all).
    """

    def __init__(self, daemon: Daemon, config: DeviceConfig, orientation: tuple[float, float, float, float]) -> None:
        self.daemon = daemon
        self.config = config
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
        self._lost_seen = 0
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
        self._lost_seen = self._source_lost()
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
        """The hot path, once per device read: decode and feed each report, publish all at once."""
        counters = self.counters
        counters["reports"] += len(raws)
        self._last_t_us = raws[-1].t_us
        self._last_host_ns = time.monotonic_ns()
        pipeline, decoder = self.pipeline, self.decoder
        if pipeline is None:
            return
        # Every change, negative ones too: a late (reordered) frame lowers the transport's
        # count, and the pipeline must give that loss back, or its count would keep the
        # high-water mark and miss as many later real losses.
        lost = self._source_lost()
        if lost != self._lost_seen:
            pipeline.note_losses(lost - self._lost_seen)
            self._lost_seen = lost
        out: list[Orientation] = []
        # (decode_batch's columns do not carry a report's lost_before and late, which
        # fill_lost goes by: a read with a sequence gap or a late frame goes row by row.)
        if len(raws) >= BATCH_READ_MIN and not any(raw.lost_before or raw.late for raw in raws):
            columns = decoder.decode_batch([raw.data for raw in raws])
            decoded = int(columns["valid"].sum())
            counters["decoded"] += decoded
            counters["undecoded"] += len(raws) - decoded
            pipeline.feed_batch(columns, np.fromiter((raw.t_us for raw in raws), np.int64, len(raws)), published=out)
        else:
            for raw in raws:
                report = decoder.decode(raw)
                if report is None:
                    counters["undecoded"] += 1
                    continue
                counters["decoded"] += 1
                o = pipeline.feed(report)
                if o is not None:
                    out.append(o)
        if out:
            last = self.orientation = out[-1]
            counters["published"] += len(out)
            self.daemon.server.publish_batch(out)
            self.daemon.state.update(self.name, last.q)

    def _source_lost(self) -> int:
        return int(self.source.counters.get("lost", 0)) if self.source is not None else 0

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
        self.daemon.server.publish(o)
        self.daemon.state.update(self.name, o.q)

    # -- commands from the socket -----------------------------------------------
    def set_orientation(self, q: tuple[float, float, float, float]) -> Orientation:
        t = self.device_time_us()
        if self.pipeline is not None:
            o = self.pipeline.set_orientation(q, t)
        else:
            o = Orientation(t_us=t, device=self.name, q=q)
        self.orientation = o
        self.daemon.state.update(self.name, o.q)
        return o

    def reset(self) -> Orientation:
        if self.pipeline is not None:
            o = self.pipeline.reset(self.device_time_us())
            self.orientation = o
            self.daemon.state.update(self.name, o.q)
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


# ---------------------------------------------------------------------------
# The daemon
# ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Options:
    """What ``arcball-hid run`` passes in (command-line overrides of the config file)."""

    config_path: str | None = None
    devices: tuple[str, ...] = ()
    socket: str = ""
    state_file: str = ""
    tcp: str = ""


def device_specs_to_config(specs: Sequence[str], base: Config) -> Config:
    """``--device`` specs (``URL`` or ``NAME=URL``) -> a Config with those devices and ``base``'s daemon keys.

    A device without a name is named after its scheme (``sim``, ``serial``, ...),
    with ``-2``, ``-3`` on repeats.  Raises ConfigError like a config file would.
    """
    tables: list[dict[str, Any]] = []
    used: set[str] = set()
    for spec in specs:
        name, sep, url = spec.partition("=")
        if not sep or any(c in name for c in ":?/") or not name:
            name, url = "", spec
        if not name:
            scheme = url.split(":", 1)[0].split("?", 1)[0] or "device"
            name, n = scheme, 2
            while name in used:
                name, n = f"{scheme}-{n}", n + 1
        used.add(name)
        tables.append({"name": name, "url": url})
    checked = config_from_dict({"device": tables}, path="--device")
    return replace(base, devices=checked.devices)


def resolve_config(options: Options) -> Config:
    """Load the config file (or the built-in defaults) and apply the command-line options."""
    path = options.config_path
    if path is None and default_config_path().is_file():
        path = str(default_config_path())
    config = load_config(path)
    if options.devices:
        config = device_specs_to_config(options.devices, config)
    elif not config.devices:
        config = device_specs_to_config(["sim"], config)
    daemon = config.daemon
    if options.socket:
        daemon = replace(daemon, socket=options.socket)
    if options.state_file:
        daemon = replace(daemon, state_file=options.state_file)
    if options.tcp:
        try:
            daemon = replace(daemon, tcp=options.tcp)
        except ValueError as exc:
            raise ConfigError(str(exc), path="--tcp") from None
    return replace(config, daemon=daemon)


class Daemon:
    """The running service.  Call order: ``await start()``, then ``await wait()`` (returns after
    ``request_stop()`` or a signal), then ``await stop()``.  ``run_daemon`` does all three."""

    def __init__(self, config: Config, options: Options | None = None) -> None:
        self.config = config
        self.options = options or Options()
        self.socket_path = Path(config.daemon.socket) if config.daemon.socket else default_socket_path()
        self.state = StateFile(
            Path(config.daemon.state_file) if config.daemon.state_file else default_state_path(),
            config.daemon.state_interval_ms,
        )
        self.server = Server(self, max_line_bytes=config.daemon.max_line_bytes)
        self.devices: dict[str, DeviceRunner] = {}
        self._stop = asyncio.Event()
        self._state_task: asyncio.Task[None] | None = None
        self._state_wake = asyncio.Event()  # ends the state loop's wait early (stop)
        self._state_stopping = False
        self._reload_task: asyncio.Task[None] | None = None
        self._reload_pending = False  # a SIGHUP came: reload (again, if one is running)
        self._stopping = False  # stop() began: no reload starts any more

    # -- server.Controller ------------------------------------------------------
    def device_names(self) -> list[str]:
        return list(self.devices)

    def orientation(self, device: str) -> Orientation:
        return self.devices[device].orientation

    def set_orientation(self, device: str, q: tuple[float, float, float, float]) -> Orientation:
        return self.devices[device].set_orientation(q)

    def reset(self, device: str) -> Orientation:
        return self.devices[device].reset()

    def status(self) -> dict[str, Any]:
        return {
            "pid": os.getpid(),
            "config": self.config.path,
            "state_file": str(self.state.path),
            "state": dict(self.state.counters),
            "devices": [d.status() for d in self.devices.values()],
        }

    # -- lifecycle --------------------------------------------------------------
    async def start(self) -> None:
        """Restore state, listen, start the devices.  Raises ArcballHidError (e.g. socket in use)."""
        restored = self.state.load()
        if restored:
            log.info("state restored file=%s devices=%s", self.state.path, ",".join(sorted(restored)))
        inherited = systemd.listen_fds()
        if inherited:
            for sock in inherited:
                await self.server.adopt(sock)
        else:
            d = self.config.daemon
            await self.server.listen_unix(self.socket_path, mode=d.socket_mode, group=d.socket_group)
        if self.config.daemon.tcp:
            from arcball_hid.paths import parse_hostport  # the one HOST:PORT reader (config checked it)

            host, port = parse_hostport(self.config.daemon.tcp)
            await self.server.listen_tcp(host, port, allow_remote=self.config.daemon.tcp_allow_remote)
        for dev in self.config.devices:
            self._add_device(dev)
        self._state_task = asyncio.get_running_loop().create_task(self._state_loop(), name="state")
        self._install_signals()
        # Everything allocated so far (modules, numpy, config) lives as long as the daemon:
        # move it out of the collector's sight, so a full collection scans only what the
        # stream allocates and takes microseconds, not the milliseconds that show up as
        # latency spikes at 1 kHz.
        gc.collect()
        gc.freeze()
        log.info(
            "started version=%s pid=%d socket=%s devices=%s",
            __version__, os.getpid(), ",".join(self.server.addresses), ",".join(self.devices),
        )
        systemd.notify(f"READY=1\nSTATUS=serving {len(self.devices)} device(s) on {self.socket_path}")

    def _add_device(self, dev: DeviceConfig) -> None:
        q = self.state.orientations.get(dev.name, IDENTITY)
        runner = DeviceRunner(self, dev, q)
        self.devices[dev.name] = runner
        runner.start()

    def _install_signals(self) -> None:
        loop = asyncio.get_running_loop()
        try:
            loop.add_signal_handler(signal.SIGTERM, self.request_stop, "SIGTERM")
            loop.add_signal_handler(signal.SIGINT, self.request_stop, "SIGINT")
            loop.add_signal_handler(signal.SIGHUP, self.request_reload)
        except (NotImplementedError, RuntimeError, ValueError):  # not the main thread (tests) or no signals
            log.debug("signal handlers not installed (not in the main thread)")

    def request_stop(self, why: str = "request") -> None:
        log.info("stopping reason=%s", why)
        self._stop.set()

    def request_reload(self) -> None:
        """SIGHUP: reload now, or once more right after the reload that is running.

        HUPs that arrive during a reload are not dropped (the config may have changed
        again after that reload read it); any number of them give one more reload.
        """
        if self._stopping:
            return
        self._reload_pending = True
        if self._reload_task is None or self._reload_task.done():
            self._reload_task = asyncio.get_running_loop().create_task(self._reload_while_pending(), name="reload")

    async def _reload_while_pending(self) -> None:
        while self._reload_pending:
            self._reload_pending = False
            await self.reload()

    async def wait(self) -> None:
        await self._stop.wait()

    async def stop(self) -> None:
        systemd.notify("STOPPING=1")
        self._stopping, self._reload_pending = True, False
        if self._reload_task is not None and not self._reload_task.done():
            # A reload starts and stops devices: let its pass end (bounded by the runners'
            # STOP_WAIT_S), so that no device it starts outlives the stop below.
            try:
                await self._reload_task
            except Exception:  # logged; the shutdown goes on
                log.exception("reload failed")
        for runner in list(self.devices.values()):
            await runner.stop()
        if self._state_task is not None:
            # Not task.cancel(): that would not stop a write already running in its worker
            # thread, and that older snapshot could then land after the flush below.  The
            # loop ends by itself once its write (if any) is done.
            self._state_stopping = True
            self._state_wake.set()
            try:
                await self._state_task
            except Exception:  # a bug in the loop must not keep the final flush from running
                log.exception("state loop failed")
            self._state_task = None
        self.state.flush(time.monotonic_ns())
        await self.server.close()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
            # The errors _install_signals tolerates: handlers that were never installed
            # (not the main thread, or a loop without signal support) need no removal.
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.remove_signal_handler(sig)
        log.info("stopped")

    async def reload(self) -> None:
        """One pass: re-read the config file; start/stop/restart the devices that changed.

        Signals go through ``request_reload``, which never runs two passes at once.
        """
        try:
            new = resolve_config(self.options)
        except ArcballHidError as exc:
            log.error("reload failed, keeping the running config: %s", exc)
            return
        if replace(new.daemon, log_level=self.config.daemon.log_level) != self.config.daemon:
            log.warning("reload: [daemon] settings other than log_level take effect after a restart")
        logging.getLogger("arcball_hid").setLevel(new.daemon.log_level.upper())
        old = {d.name: d for d in self.config.devices}
        fresh = {d.name: d for d in new.devices}
        for name in list(self.devices):
            if name not in fresh or fresh[name] != old.get(name):
                runner = self.devices.pop(name)
                self.state.update(name, runner.orientation.q)
                await runner.stop()
        for name, dev in fresh.items():
            if name not in self.devices:
                self._add_device(dev)
        self.config = replace(new, daemon=replace(self.config.daemon, log_level=new.daemon.log_level))
        log.info("reloaded devices=%s", ",".join(self.devices))
        systemd.notify(f"STATUS=serving {len(self.devices)} device(s) on {self.socket_path}")

    async def _state_loop(self) -> None:
        """Write the state file every interval while it changed, until ``stop()`` sets the flag.

        Never cancelled: ``stop()`` wakes it and awaits it, so a write in flight
        finishes before the final flush.
        """
        loop = asyncio.get_running_loop()
        interval = self.state.interval_ns / 1e9
        while not self._state_stopping:
            timer = loop.call_later(interval, self._state_wake.set)
            try:
                await self._state_wake.wait()
            finally:
                timer.cancel()
            self._state_wake.clear()
            if self._state_stopping:
                return
            now = time.monotonic_ns()
            if self.state.due(now):
                data = self.state.snapshot()
                # fsync may take milliseconds: never on the loop the devices run on.
                await asyncio.to_thread(self.state.write, data)
                self.state.written(now)


async def run_daemon(
    config: Config,
    options: Options | None = None,
    *,
    companion: Callable[[Daemon], Awaitable[None]] | None = None,
) -> int:
    """Start, serve until stopped (signal, ``request_stop``, or ``companion`` returning), stop.

    ``companion(daemon)`` runs beside the daemon in the same loop (``run --show``
    prints the stream with it); when it returns the daemon stops.  Returns 0.
    """
    daemon = Daemon(config, options)
    await daemon.start()
    extra = asyncio.get_running_loop().create_task(companion(daemon)) if companion is not None else None
    if extra is not None:
        extra.add_done_callback(lambda _t: daemon.request_stop("done"))
    try:
        await daemon.wait()
    finally:
        if extra is not None and not extra.done():
            extra.cancel()
            # asyncio.wait, not await: it raises neither the companion's cancellation nor
            # its error (that one is re-raised below, after the stop), and a cancellation
            # of run_daemon itself still goes through.
            await asyncio.wait([extra])
        await daemon.stop()
    if extra is not None and not extra.cancelled() and extra.exception() is not None:
        raise extra.exception()  # type: ignore[misc]
    return 0
