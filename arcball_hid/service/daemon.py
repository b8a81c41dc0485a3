"""The daemon: config -> device runners -> the socket server, the outputs and the state file.

One ``DeviceRunner`` (``runner.py``) per configured device, each with its own
source, decoder, pipeline (so its own Arcball) and name.  Every orientation a
runner produces comes back through ``Daemon.publish``, once per device read,
and goes to the Unix-socket server (``server.py``), to every output
(``arcball_hid.outputs``: each keeps a bounded, conflated mailbox and sends
from its own task) and to the state file.

Rules:

* The device side never waits for a subscriber or an output: ``publish``
  never awaits, outputs take what they are offered and send later, and the
  state file is written from a worker thread.
* A device that goes away keeps its orientation; when it comes back (the
  source reconnects by itself), a new pipeline starts from that orientation.
  Subscribers stay connected throughout and see ``status`` change.
* Bad input never stops the daemon: a report the decoder cannot use is
  counted there; a device whose descriptor has nothing usable is reported in
  ``status`` (state "unusable") and its reports are ignored; an exception in
  a stage while it handles a read is logged and that read skipped (counted in
  the device's ``errors``), one anywhere else in a device's task is logged and
  the device restarted after a pause.
* The socket file is watched (inotify, ``socket_watch``; every ``SOCKET_CHECK_S``
  while a problem is pending or without inotify): deleted under the
  running daemon, it is bound again at the same path (logged once); replaced
  by someone else's file or socket, it is left alone and ``status`` says so
  (``socket.problem``), the clients already connected are served on, and it
  is bound again once the path is free.  Not for sockets systemd hands over.
* Signals: SIGTERM/SIGINT stop cleanly (state flushed, socket removed,
  ``STOPPING=1``); SIGHUP reloads the config file: devices added, removed or
  changed are started, stopped or restarted (keeping their orientation);
  ``[daemon]`` changes other than ``log_level`` need a restart (logged).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import os
import signal
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from arcball_hid import __version__
from arcball_hid.config import Config, DeviceConfig, config_from_dict, load_config
from arcball_hid.config.loader import check_output_url
from arcball_hid.errors import ArcballHidError, ConfigError
from arcball_hid.outputs import open_output
from arcball_hid.outputs.base import Link, Output
from arcball_hid.paths import default_config_path, default_socket_path, default_state_path
from arcball_hid.quaternion import IDENTITY
from arcball_hid.reports import Controls, Orientation
from arcball_hid.service import systemd
from arcball_hid.service.loop import loop_name
from arcball_hid.service.runner import STOP_WAIT_S, DeviceRunner
from arcball_hid.service.server import ClientSession, Limits, Server
from arcball_hid.service.socket_watch import SocketWatch
from arcball_hid.sources.web import WebSource
from arcball_hid.service.state import StateFile

log = logging.getLogger("arcball_hid.service.daemon")

SOCKET_CHECK_S = 1.0  # how often the socket file is checked without inotify, or while it is not ours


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
    web: str = ""  # --web [HOST:]PORT: the viewer page's endpoint (overrides [web] listen)
    web_fallback: bool = False  # a taken web port gives way to a free one (run --show's default page)
    outputs: tuple[str, ...] = ()  # --output URLs: added to the config's [[output]] tables
    spnav: bool = False  # --spnav: serve the spacenavd-compatible socket ([spnav] enabled)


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
    extra = tuple(check_output_url(url, "", "--output", "") for url in options.outputs)
    if options.spnav:
        config = replace(config, spnav=replace(config.spnav, enabled=True))
    config = replace(config, daemon=daemon, outputs=config.outputs + extra)
    if options.web:
        try:
            config = replace(config, web=replace(config.web, listen=options.web))
        except ValueError as exc:
            raise ConfigError(str(exc), path="--web") from None
    return with_web_device(config)


def with_web_device(config: Config) -> Config:
    """``config`` with the page's own pointer device (``[web] device``, a ``web:`` source)
    when the web endpoint is on and no device of that name is configured."""
    web = config.web
    if not web.listen or not web.device:
        return config
    for dev in config.devices:
        if dev.name == web.device:
            if not dev.url.startswith("web:"):
                raise ConfigError(f"a device named {web.device!r} exists and is not a web: device "
                                  "(name another one in [web] device, or \"\" for none)",
                                  path=config.path or "<config>", key="web.device")
            return config
    table = {"name": web.device, "url": "web:", "profile": "web"}
    dev = config_from_dict({"device": [table]}, path="[web]").devices[0]
    return replace(config, devices=(*config.devices, replace(dev, index=len(config.devices))))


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
        d = config.daemon
        self.server = Server(self, max_line_bytes=d.max_line_bytes, limits=Limits(
            max_clients=d.max_clients, commands_per_turn=d.commands_per_turn,
            serve_us_per_turn=d.serve_us_per_turn, command_rate=d.command_rate,
            command_burst=d.command_burst, subscribe_rate=d.subscribe_rate, subscribe_burst=d.subscribe_burst,
            client_budget_bytes=d.client_budget_bytes))
        self.devices: dict[str, DeviceRunner] = {}
        # Every publisher of the stream other than the socket server (arcball_hid.outputs).
        self.outputs: list[Output] = []
        self.web: Any = None  # the viewer page's endpoint (outputs.web.WebEndpoint), when [web] is on  # the viewer page's endpoint, when [web] is on
        self._stop = asyncio.Event()
        self._state_task: asyncio.Task[None] | None = None
        self._state_wake = asyncio.Event()  # a change to write, or stop(): the state loop looks again
        # True while the state loop waits for a first change; False while it already knows of
        # one and sleeps until the write is due, so the reports in between do not wake it.
        self._state_idle = True
        self._state_stopping = False
        self._reload_task: asyncio.Task[None] | None = None
        self._reload_pending = False  # a SIGHUP came: reload (again, if one is running)
        self._stopping = False  # stop() began: no reload starts any more
        self._started = False
        for oc in config.outputs:  # checked at load time: building them again cannot fail
            self.add_output(open_output(oc.url, name=oc.name))
        # The socket file we bound: (st_dev, st_ino), None when systemd handed the socket over.
        self._socket_id: tuple[int, int] | None = None
        self._socket_task: asyncio.Task[None] | None = None
        self.socket_status: dict[str, Any] = {"path": str(self.socket_path), "problem": None, "rebinds": 0}

    # -- server.Controller ------------------------------------------------------
    def device_names(self) -> list[str]:
        return list(self.devices)

    def orientation(self, device: str) -> Orientation:
        return self.devices[device].orientation

    def set_orientation(self, device: str, q: tuple[float, float, float, float]) -> Orientation:
        """The server publishes the result to its subscribers itself (the requester's reply comes first)."""
        o = self.devices[device].set_orientation(q)
        self._publish_beside_server([o])
        return o

    def reset(self, device: str) -> Orientation:
        o = self.devices[device].reset()
        self._publish_beside_server([o])
        return o

    def drag(self, device: str | None, x: float, y: float, buttons: int) -> str:
        """A ``drag`` command: one pointer event into a ``web:`` device (None: the first one).
        Raises ValueError for a device that is not one (the server answers bad_request)."""
        if device is None:
            device = next((n for n, r in self.devices.items() if r.config.url.startswith("web:")), None)
            if device is None:
                raise ValueError("drag: the daemon has no web: device (turn on [web])")
        runner = self.devices[device]
        if not runner.config.url.startswith("web:"):
            raise ValueError(f"drag: device {device!r} is not a web: device; only those take drags")
        source = runner.source
        if not isinstance(source, WebSource):
            raise ValueError(f"drag: device {device!r} is not started yet")
        # The I/O edge: the command's arrival is the report's time.
        source.push(x, y, buttons, time.monotonic_ns() // 1000)
        return device

    def _control(self, device: str, q: tuple[float, float, float, float] | None) -> Orientation:
        """A set (``q``) or reset (None) that came in through an output: to everyone, like a socket's."""
        runner = self.devices[device]  # KeyError: unknown device (the output counts it)
        o = runner.reset() if q is None else runner.set_orientation(q)
        self.server.publish(o)
        self._publish_beside_server([o])
        return o

    # -- the stream -----------------------------------------------------------
    def publish(self, batch: list[Orientation]) -> None:
        """A device runner's orientations of one read, in order: to the socket, the outputs, the state file."""
        self.server.publish_batch(batch)
        self._publish_beside_server(batch)

    def _publish_beside_server(self, batch: list[Orientation]) -> None:
        for output in self.outputs:
            output.offer(batch)
        last = batch[-1]
        state = self.state
        state.update(last.device, last.q)
        if state.dirty and self._state_idle:
            self._state_idle = False
            self._state_wake.set()

    def publish_controls(self, controls: Controls) -> None:
        """A runner's button/wheel changes (in order with its orientations): to the outputs."""
        for output in self.outputs:
            output.offer_controls(controls)

    def add_output(self, output: Output) -> None:
        """Publish to ``output`` too (started now if the daemon runs, else by ``start``)."""
        output.attach(Link(seq=lambda device: self.server.seq.get(device, 0), control=self._control))
        self.outputs.append(output)
        if self._started:
            output.start()

    def status(self) -> dict[str, Any]:
        return {
            "pid": os.getpid(),
            "event_loop": loop_name(asyncio.get_running_loop()),
            "config": self.config.path,
            "state_file": str(self.state.path),
            "state": self.state.status(),
            "socket": dict(self.socket_status),
            "devices": [d.status() for d in self.devices.values()],
            "outputs": [o.status() for o in self.outputs],
            "web": self.web.status() if self.web is not None else None,
        }

    # -- lifecycle --------------------------------------------------------------
    async def start(self) -> None:
        """Restore state, listen, start the devices.  Raises ArcballHidError (e.g. socket in use)."""
        restored = self.state.load()
        if restored:
            log.info("state restored file=%s devices=%s", self.state.path, ",".join(sorted(restored)))
        inherited = systemd.listen_fds()
        d = self.config.daemon
        if inherited:
            for sock in inherited:
                await self.server.adopt(sock, control=d.control, tcp_control=d.tcp_control)
        else:
            await self.server.listen_unix(self.socket_path, mode=d.socket_mode, group=d.socket_group,
                                          control=d.control)
            st = os.stat(self.socket_path)
            self._socket_id = (st.st_dev, st.st_ino)
        if d.tcp:
            from arcball_hid.paths import parse_hostport  # the one HOST:PORT reader (config checked it)

            host, port = parse_hostport(d.tcp)
            await self.server.listen_tcp(host, port, allow_remote=d.tcp_allow_remote, control=d.tcp_control)
        if self.config.web.listen:
            await self._start_web()
        for dev in self.config.devices:
            self._add_device(dev)
        if self.config.spnav.enabled:
            self.add_output(self._spnav_output())
        for output in self.outputs:
            output.start()
        self._started = True
        self._state_task = asyncio.get_running_loop().create_task(self._state_loop(), name="state")
        if self._socket_id is not None:
            self._socket_task = asyncio.get_running_loop().create_task(self._watch_socket(), name="socket-watch")
        self._install_signals()
        # Everything allocated so far (modules, numpy, config) lives as long as the daemon:
        # move it out of the collector's sight, so a full collection scans only what the
        # stream allocates and takes microseconds, not the milliseconds that show up as
        # latency spikes at 1 kHz.
        gc.collect()
        gc.freeze()
        log.info(
            "started version=%s pid=%d loop=%s socket=%s devices=%s",
            __version__, os.getpid(), loop_name(asyncio.get_running_loop()), ",".join(self.server.addresses),
            ",".join(self.devices),
        )
        systemd.notify(f"READY=1\nSTATUS=serving {len(self.devices)} device(s) on {self.socket_path}")

    def _spnav_output(self) -> Output:
        """The ``[spnav]`` socket as an output (docs/spnav.md), fed by its configured device."""
        from urllib.parse import quote, urlencode

        from arcball_hid.outputs.spnav import SpnavOutput

        c = self.config.spnav
        device = c.device or (self.config.devices[0].name if self.config.devices else "")
        query = {"device": device, "full_scale": repr(c.full_scale), "full_scale_dps": repr(c.full_scale_dps),
                 "stop_ms": str(c.stop_ms), "translate_gain": repr(c.translate_gain),
                 "max_events": str(c.max_events), "mode": f"{c.socket_mode:o}"}
        for key in ("wheel", "hwheel"):
            if getattr(c, key):
                query[key] = getattr(c, key)
        if c.dials:
            query["dials"] = ",".join(c.dials)
        url = f"spnav:{quote(c.socket)}?{urlencode(query)}"
        return SpnavOutput(url, name="spnav", describe=self._describe_device)

    def _describe_device(self, name: str) -> dict[str, Any] | None:
        """A device's status plus its button count, for the spnav device queries."""
        runner = self.devices.get(name)
        if runner is None:
            return None
        body = runner.status()
        body["buttons"] = int(getattr(runner.decoder, "buttons", 0) or 0)
        body["q"], body["t_us"] = list(runner.orientation.q), runner.orientation.t_us
        return body

    async def _start_web(self) -> None:
        """The viewer page's endpoint: its WebSocket sessions are the socket server's own
        (``ClientSession``), read-only unless ``[web] allow_control``."""
        # Imported here: a daemon without the page never loads websockets.
        from arcball_hid.outputs.web import WebEndpoint

        web = self.config.web
        host, port = web.address or ("127.0.0.1", 0)
        # Its own endpoint of the server: its own client limit, and control only as [web] allows.
        sessions = self.server.endpoint("web", lambda _transport: web.allow_control)
        endpoint = WebEndpoint(host, port, lambda: ClientSession(self.server, sessions),
                               allowed_origins=web.allowed_origins,
                               max_message_bytes=self.config.daemon.max_line_bytes,
                               fallback_port=self.options.web_fallback)
        await endpoint.start()
        self.web = endpoint

    def _add_device(self, dev: DeviceConfig) -> None:
        q = self.state.orientations.get(dev.name, IDENTITY)
        runner = DeviceRunner(dev, q, self.publish, self.publish_controls)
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
        if self._socket_task is not None:
            self._socket_task.cancel()
            await asyncio.wait([self._socket_task])
        for runner in list(self.devices.values()):
            await runner.stop()
        for output in self.outputs:
            await output.stop()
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
        if self.web is not None:
            await self.web.close()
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
        if new.web != self.config.web:
            log.warning("reload: [web] settings take effect after a restart")
        if new.outputs != self.config.outputs:
            log.warning("reload: [[output]] changes take effect after a restart")
        logging.getLogger("arcball_hid").setLevel(new.daemon.log_level.upper())
        old = {d.name: d for d in self.config.devices}
        fresh = {d.name: d for d in new.devices}
        for name in list(self.devices):
            if name not in fresh or fresh[name] != old.get(name):
                runner = self.devices.pop(name)
                self.state.update(name, runner.orientation.q)
                self._state_wake.set()
                await runner.stop()
        for name, dev in fresh.items():
            if name not in self.devices:
                self._add_device(dev)
        self.config = replace(new, daemon=replace(self.config.daemon, log_level=new.daemon.log_level),
                              outputs=self.config.outputs)
        log.info("reloaded devices=%s", ",".join(self.devices))
        systemd.notify(f"STATUS=serving {len(self.devices)} device(s) on {self.socket_path}")

    async def _watch_socket(self) -> None:
        """Is the socket file still ours?  Checked whenever inotify says its name or directory
        changed (``socket_watch``: an idle daemon sets no timer for it), and every
        SOCKET_CHECK_S while a problem is pending or where inotify is not to be had."""
        watch: SocketWatch | None = None
        try:
            while True:
                if watch is None or not watch.alive:
                    if watch is not None:
                        watch.close()
                    watch = SocketWatch.open(self.socket_path)
                    # A change before the watch was set would go unseen: look once now.
                    await self.check_socket()
                if watch is None:
                    await asyncio.sleep(SOCKET_CHECK_S)
                else:
                    pending = self.socket_status["problem"] is not None
                    await watch.wait(SOCKET_CHECK_S if pending else None)
                await self.check_socket()
        finally:
            if watch is not None:
                watch.close()

    async def check_socket(self) -> None:
        """One check of the socket file: bind again if it was deleted, report it if it was replaced."""
        path, status = self.socket_path, self.socket_status
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            st = None
        except OSError as exc:  # the directory itself unreadable: say so, try again later
            self._socket_problem(f"cannot check ({exc.strerror})")
            return
        if st is not None and (st.st_dev, st.st_ino) == self._socket_id:
            return
        if st is not None:
            self._socket_problem("replaced by another file; new clients cannot reach this daemon")
            return
        d = self.config.daemon
        try:
            await self.server.listen_unix(path, mode=d.socket_mode, group=d.socket_group, control=d.control)
            st = os.stat(path)
        except (ArcballHidError, OSError) as exc:
            self._socket_problem(f"deleted, and binding it again failed ({exc})")
            return
        self._socket_id = (st.st_dev, st.st_ino)
        status["rebinds"] += 1
        log.warning("socket %s %s; listening there again", path,
                    "was deleted" if status["problem"] is None else "is free again")
        status["problem"] = None

    def _socket_problem(self, problem: str) -> None:
        if self.socket_status["problem"] != problem:  # once per problem, not at every check
            log.warning("socket %s: %s", self.socket_path, problem)
            self.socket_status["problem"] = problem

    async def _state_loop(self) -> None:
        """Write the state file at most every interval while it changes, until ``stop()``.

        Sleeps until there is something to write (``_state_wake`` is set by a change and
        by ``stop``), so an idle daemon does not wake for it.  Never cancelled: ``stop()``
        wakes it and awaits it, so a write in flight finishes before the final flush.
        """
        loop = asyncio.get_running_loop()
        state, wake = self.state, self._state_wake
        while not self._state_stopping:
            now = time.monotonic_ns()
            if not state.dirty or not state.due(now):
                # Clean: wait for the first change (publish wakes us once). Dirty: sleep until
                # the interval is over, with no wake-up per report in between.
                self._state_idle = not state.dirty
                timer = loop.call_later(state.ns_until_due(now) / 1e9, wake.set) if state.dirty else None
                try:
                    await wake.wait()
                finally:
                    if timer is not None:
                        timer.cancel()
                wake.clear()
                continue
            data = state.snapshot()
            # fsync may take milliseconds: never on the loop the devices run on.
            await asyncio.to_thread(state.write, data)
            state.written(now)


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
