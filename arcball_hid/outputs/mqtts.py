"""``mqtts://[USER[:PASSWORD]@]BROKER[:PORT][/PREFIX][?...&ca=PATH&cert=PATH&key=PATH]``: MQTT over TLS.

The MQTT output (``outputs/mqtt.py``, all its options) on a TLS connection,
default port 8883: ``ca`` the CA file to verify the broker with (default: the
system's), ``cert``/``key`` a client certificate for brokers that ask for one.
"""

from __future__ import annotations

from typing import Any, ClassVar

from arcball_hid.outputs.mqtt import MqttOutput


class MqttsOutput(MqttOutput):
    SCHEME: ClassVar[str] = "mqtts"
    GRAMMAR: ClassVar[str] = MqttOutput.GRAMMAR.replace("mqtt://", "mqtts://").replace(
        "&client_id=ID]", "&client_id=ID&ca=PATH&cert=PATH&key=PATH]")
    OPTIONS: ClassVar[dict[str, Any]] = {**MqttOutput.OPTIONS, "ca": str, "cert": str, "key": str}


OUTPUT = MqttsOutput
