"""``mqtt://[USER[:PASSWORD]@]BROKER[:PORT][/PREFIX][?...]``: publish to an MQTT broker (aiomqtt).

For the distributed case: devices on several machines, consumers on others,
one broker as the bus.  Topics (``mqtt_broker`` has the layout) under
``PREFIX/HOST`` (PREFIX default ``arcball``, HOST this machine's name):

* ``.../DEVICE/orientation``: the socket protocol's orientation message as
  JSON (``seq`` as the socket numbers it), QoS 0, at most ``rate`` a second
  per device (default 30);
* ``.../DEVICE/state``: the same message, retained, at most once a second per
  device: at once when a second has passed since the last one, else (a drag's
  end included) when the second is up (checked four times a second), so it
  lags at most about a second and a consumer that connects later gets the
  latest orientation at once;
* ``.../status``: ``online`` once connected, ``offline`` at a clean stop and
  as the connection's last will (QoS 1, retained);
* ``.../DEVICE/set`` (only with ``control=1``): a command as on the socket,
  ``{"cmd":"set","q":[w,x,y,z]}`` or ``{"cmd":"reset"}``, checked by
  ``wire`` exactly as the socket checks it; anything else is counted
  (``rejected``) and ignored.

Options: ``host=NAME`` (the HOST level), ``protocol=5|3.1.1`` (default 5),
``password_file=PATH`` (its first line; or the password in the URL),
``control=1``, ``keepalive=S`` (default 30), ``client_id=ID``; ``mqtts://``
(TLS, default port 8883) adds ``ca=PATH``, ``cert=PATH``, ``key=PATH``.

Publishes await the client's write (aiomqtt returns from a QoS-0 publish once
paho has handed it to the socket), so a broker that stops reading holds up
only this output's task, and what waits meanwhile is the base's one
conflated orientation per device: nothing grows.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import socket
from typing import Any, ClassVar

import aiomqtt

from arcball_hid import wire
from arcball_hid.errors import OutputError
from arcball_hid.outputs import mqtt_broker as conn
from arcball_hid.outputs.base import Output, OutputUnavailable, parse_bool
from arcball_hid.reports import Orientation

log = logging.getLogger("arcball_hid.outputs.mqtt")
# paho's own chatter (every PINGREQ at debug) stays out of the daemon's log unless asked for.
_paho_log = logging.getLogger("arcball_hid.outputs.mqtt.paho")
_paho_log.setLevel(logging.WARNING)

STATE_INTERVAL_S = 1.0
CONNECT_TIMEOUT_S = 5.0
CLOSE_TIMEOUT_S = 2.0
MAX_COMMAND_BYTES = 4096
# A bounded kernel send buffer: a broker that stops reading should stall this output
# after some 64 KiB, not after the megabytes of stale orientations loopback autotuning
# would queue (which would also all be delivered, late, when it reads again).
SEND_BUFFER_BYTES = 64 * 1024


def _keepalive(text: str) -> int:
    value = int(text)
    if not 5 <= value <= 3600:
        raise ValueError("expected seconds from 5 to 3600")
    return value


class MqttOutput(Output):
    SCHEME: ClassVar[str] = "mqtt"
    GRAMMAR: ClassVar[str] = ("mqtt://[USER[:PASSWORD]@]BROKER[:PORT][/PREFIX][?device=NAME&rate=HZ&host=NAME"
                              "&protocol=5|3.1.1&password_file=PATH&control=0|1&keepalive=S&client_id=ID]")
    OPTIONS: ClassVar[dict[str, Any]] = {
        "host": conn.topic_level,
        "protocol": conn.parse_protocol,
        "password_file": str,
        "control": parse_bool,
        "keepalive": _keepalive,
        "client_id": str,
    }
    DEFAULT_RATE: ClassVar[float] = 30.0

    def __init__(self, url: str, **kw: Any) -> None:
        super().__init__(url, **kw)
        self.broker = conn.BrokerSettings.from_url(self.url, self.parts, self.options, self.GRAMMAR)
        self.prefix = conn.split_prefix(self.url, self.parts, self.GRAMMAR)
        self.host = self.options.get("host") or conn.default_host()
        self.base_topic = f"{self.prefix}/{self.host}"
        self.status_topic = f"{self.base_topic}/status"
        self.control = bool(self.options.get("control", False))
        self.counters.update(state=0, commands=0, rejected=0)
        self._client: aiomqtt.Client | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._latest: dict[str, bytes] = {}  # device -> the orientation payload last sent
        self._state_at: dict[str, float] = {}  # device -> when its state was last published
        self._state_dirty: set[str] = set()

    # -- I/O hooks -----------------------------------------------------------------
    async def _open(self) -> None:
        client = aiomqtt.Client(
            **self.broker.client_kwargs(),
            identifier=self.options.get("client_id") or f"arcball-hid-{self.host}-{os.getpid()}-{id(self):x}",
            will=aiomqtt.Will(self.status_topic, b"offline", qos=1, retain=True),
            keepalive=self.options.get("keepalive", 30),
            timeout=CONNECT_TIMEOUT_S,
            logger=_paho_log,
            socket_options=((socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES),),
        )
        try:
            await client.__aenter__()
        except aiomqtt.MqttError as exc:
            reason, refused = conn.describe(exc)
            # Refused credentials stay refused: retry slowly rather than hammer the broker.
            raise OutputUnavailable(f"{self.broker.host}:{self.broker.port}: {reason}",
                                    retry_s=self.RECONNECT_MAX_S if refused else None) from None
        self._client = client
        try:
            await client.publish(self.status_topic, b"online", qos=1, retain=True)
            for device, payload in self._latest.items():
                await self._publish_state(device, payload)  # what changed while the broker was away
            if self.control:
                await client.subscribe(f"{self.base_topic}/+/set", qos=0)
                self._tasks.append(asyncio.get_running_loop().create_task(self._commands(client)))
        except aiomqtt.MqttError as exc:
            await self._close()
            raise OutputUnavailable(f"{self.broker.host}:{self.broker.port}: {conn.describe(exc)[0]}") from None
        self._tasks.append(asyncio.get_running_loop().create_task(self._state_loop()))

    async def _send(self, orientations: list[Orientation]) -> None:
        client = self._client
        if client is None:
            raise OutputUnavailable("not connected")
        try:
            for o in orientations:
                payload = wire.encode_orientation(o, self.link.seq(o.device))[:-1]
                await client.publish(f"{self.base_topic}/{o.device}/orientation", payload, qos=0)
                self._latest[o.device] = payload
                last = self._state_at.get(o.device)
                if last is None or self._clock() - last >= STATE_INTERVAL_S:
                    await self._publish_state(o.device, payload)
                else:
                    # Within the second after the last state: the state loop sends the newest
                    # when the second is up (the end of a drag included).
                    self._state_dirty.add(o.device)
        except aiomqtt.MqttError as exc:
            raise OutputUnavailable(f"{self.broker.host}:{self.broker.port}: {conn.describe(exc)[0]}") from None

    async def _close(self) -> None:
        for task in self._tasks:
            task.cancel()
        if self._tasks:
            await asyncio.wait(self._tasks)
        self._tasks.clear()
        client, self._client = self._client, None
        if client is None:
            return
        # A clean stop says so (the will is only for a connection that drops); a broker
        # that is gone already makes both steps fail fast.  A hung one must not hold up
        # the daemon's shutdown: both together get CLOSE_TIMEOUT_S, then the client is dropped.
        try:
            async with asyncio.timeout(CLOSE_TIMEOUT_S):
                with contextlib.suppress(aiomqtt.MqttError, OSError):
                    await client.publish(self.status_topic, b"offline", qos=1, retain=True)
                with contextlib.suppress(aiomqtt.MqttError, OSError):
                    await client.__aexit__(None, None, None)
        except TimeoutError:
            log.warning("output=%s the broker did not answer the disconnect within %.0f s", self.name,
                        CLOSE_TIMEOUT_S)

    # -- retained state ------------------------------------------------------------
    async def _publish_state(self, device: str, payload: bytes) -> None:
        assert self._client is not None
        await self._client.publish(f"{self.base_topic}/{device}/state", payload, qos=0, retain=True)
        self._state_at[device] = self._clock()
        self._state_dirty.discard(device)
        self.counters["state"] += 1

    async def _state_loop(self) -> None:
        """The trailing state publish: a change that came less than a second after the
        last state lands within the next second, even if no orientation follows it."""
        while True:
            await asyncio.sleep(STATE_INTERVAL_S / 4)
            now = self._clock()
            for device in [d for d in self._state_dirty if now - self._state_at.get(d, 0.0) >= STATE_INTERVAL_S]:
                try:
                    await self._publish_state(device, self._latest[device])
                except aiomqtt.MqttError:
                    return  # the connection is gone; the next send finds out and reopens

    # -- commands in (control=1) -----------------------------------------------------
    async def _commands(self, client: aiomqtt.Client) -> None:
        with contextlib.suppress(aiomqtt.MqttError):  # disconnected: the next send finds out and reopens
            async for message in client.messages:
                device = str(message.topic).split("/")[-2]
                payload = message.payload if isinstance(message.payload, bytes) else str(message.payload).encode()
                self.apply_command(device, payload)

    def apply_command(self, device: str, payload: bytes) -> bool:
        """One payload from ``.../DEVICE/set``: a set/reset applied, or counted as rejected."""
        why = self._check_command(device, payload)
        if isinstance(why, str):
            self.counters["rejected"] += 1
            log.debug("output=%s rejected a command for device=%s: %s", self.name, device, why)
            return False
        try:
            self.link.control(device, why)
        except (KeyError, OutputError) as exc:
            self.counters["rejected"] += 1
            log.debug("output=%s rejected a command for device=%s: %s", self.name, device, exc)
            return False
        self.counters["commands"] += 1
        return True

    def _check_command(self, device: str, payload: bytes) -> str | tuple[float, float, float, float] | None:
        """The quaternion to set (None: reset), or why the command is refused (a str)."""
        if not self.wants(device):
            return f"this output serves device {self.device!r} only"
        if len(payload) > MAX_COMMAND_BYTES or b"\n" in payload:
            return "one command of at most 4096 bytes, on one line"
        parser = wire.ServerConnection(max_line_bytes=MAX_COMMAND_BYTES)
        parser.receive_data(payload + b"\n")
        events = parser.events_received()
        event = events[0] if events else None
        if isinstance(event, wire.BadRequest):
            return event.message
        if not isinstance(event, (wire.Set, wire.Reset)):
            return "only set and reset are accepted here"
        if event.device is not None and event.device != device:
            return f"device {event.device!r} does not match the topic's {device!r}"
        return event.q if isinstance(event, wire.Set) else None


OUTPUT = MqttOutput
