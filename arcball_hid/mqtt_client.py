"""Consume the orientation stream from an MQTT broker (what ``outputs/mqtt.py`` publishes).

The sibling of ``client.py`` for the distributed case: the daemons publish to
a broker; a program anywhere reads them back, from every host or one::

    import asyncio
    from arcball_hid.mqtt_client import subscribe_mqtt

    async def main():
        async for m in subscribe_mqtt("mqtt://broker.lan/arcball"):
            print(m.host, m.message.device, m.message.seq, m.message.q)

    asyncio.run(main())

URL: ``mqtt[s]://[USER[:PASSWORD]@]BROKER[:PORT][/PREFIX][?host=NAME&protocol=5|3.1.1
&password_file=PATH&ca=PATH&cert=PATH&key=PATH]`` (the output's connection
options; ``host`` picks one publishing host, default all).  Each message is
the socket protocol's orientation message (``wire.OrientationMessage``), so
``commands/subscribe.format_message`` prints it in any of its formats.  The
retained ``state`` of every device comes first (``retained=True``), then the
live ``orientation`` stream.  When reading all hosts, ``device_label`` is
``HOST/DEVICE`` (device names repeat across machines); with ``host=`` it is the
plain device name.
"""

from __future__ import annotations

import json
from collections.abc import AsyncIterator
from dataclasses import dataclass, replace
from urllib.parse import parse_qsl, urlsplit

import aiomqtt

from arcball_hid import wire
from arcball_hid.errors import OutputError
from arcball_hid.outputs import mqtt_broker as conn

GRAMMAR = ("mqtt[s]://[USER[:PASSWORD]@]BROKER[:PORT][/PREFIX][?host=NAME&protocol=5|3.1.1"
           "&password_file=PATH&ca=PATH&cert=PATH&key=PATH]")
_OPTIONS = {"host": conn.topic_level, "protocol": conn.parse_protocol, "password_file": str,
            "ca": str, "cert": str, "key": str}


@dataclass(frozen=True, slots=True)
class MqttOrientation:
    """One orientation read from the broker: which host published it, and the message.

    ``message.device`` is ``HOST/DEVICE`` when reading every host, the plain name with ``host=``.
    """

    host: str
    device: str
    retained: bool
    message: wire.OrientationMessage


@dataclass(frozen=True, slots=True)
class MqttSubscription:
    """A parsed consumer URL.  ``from_url`` raises OutputError quoting the grammar."""

    broker: conn.BrokerSettings
    prefix: str
    host: str | None

    @classmethod
    def from_url(cls, url: str) -> MqttSubscription:
        parts = urlsplit(url)
        if parts.scheme.lower() not in ("mqtt", "mqtts"):
            raise OutputError(f"{url!r}: not an mqtt:// or mqtts:// URL (expected {GRAMMAR})")
        try:
            parts.port  # noqa: B018 - validates the port
            raw = dict(parse_qsl(parts.query, keep_blank_values=True, strict_parsing=bool(parts.query)))
        except ValueError as exc:
            raise OutputError(f"{url!r}: {exc} (expected {GRAMMAR})") from None
        options = {}
        for key, value in raw.items():
            if key not in _OPTIONS:
                raise OutputError(f"{url!r}: unknown option {key!r} (expected {GRAMMAR})")
            try:
                options[key] = _OPTIONS[key](value)
            except ValueError as exc:
                raise OutputError(f"{url!r}: option {key}={value!r}: {exc} (expected {GRAMMAR})") from None
        broker = conn.BrokerSettings.from_url(url, parts, options, GRAMMAR)
        return cls(broker=broker, prefix=conn.split_prefix(url, parts, GRAMMAR), host=options.get("host"))

    @property
    def topics(self) -> list[str]:
        host = self.host or "+"
        return [f"{self.prefix}/{host}/+/state", f"{self.prefix}/{host}/+/orientation"]

    def parse(self, topic: str, payload: bytes, retained: bool) -> MqttOrientation | None:
        """One broker message -> an orientation, or None (not ours, or not a valid message)."""
        levels = topic.split("/")
        if len(levels) < 3 or levels[-1] not in ("state", "orientation"):
            return None
        host, device = levels[-3], levels[-2]
        try:
            data = json.loads(payload)
            message = wire.OrientationMessage.from_json(data) if isinstance(data, dict) else None
        except (ValueError, TypeError, OverflowError):
            return None
        if message is None:
            return None
        label = device if self.host else f"{host}/{device}"
        return MqttOrientation(host=host, device=device, retained=retained, message=replace(message, device=label))


async def subscribe_mqtt(url: str, *, timeout: float = 10.0) -> AsyncIterator[MqttOrientation]:
    """Yield orientations from the broker at ``url`` until the caller stops or the connection ends.

    Raises OutputError for a bad URL, ``aiomqtt.MqttError`` when the broker cannot be
    reached or drops the connection (the caller decides whether to retry).
    """
    sub = MqttSubscription.from_url(url)
    async with aiomqtt.Client(**sub.broker.client_kwargs(), timeout=timeout) as client:
        for topic in sub.topics:
            await client.subscribe(topic, qos=0)
        async for msg in client.messages:
            payload = msg.payload if isinstance(msg.payload, bytes) else str(msg.payload).encode()
            item = sub.parse(str(msg.topic), payload, bool(msg.retain))
            if item is not None:
                yield item
