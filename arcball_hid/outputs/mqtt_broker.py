"""What the MQTT output and the MQTT consumer share: the broker URL's connection
settings (user, password, TLS, protocol version), the topic layout, and the
words for a broker's refusal.  Pure but for reading the password and
certificate files named in the URL (at build time, so a bad path is a config
error, not a reconnect loop).

Topics, under ``PREFIX/HOST``:

* ``PREFIX/HOST/DEVICE/orientation``: the protocol's orientation message (JSON), QoS 0;
* ``PREFIX/HOST/DEVICE/state``: the same, retained (the latest, for late consumers);
* ``PREFIX/HOST/status``: ``online`` / ``offline``, retained, ``offline`` also the last will;
* ``PREFIX/HOST/DEVICE/set``: commands in (opt-in: ``control=1``).
"""

from __future__ import annotations

import socket
import ssl
from dataclasses import dataclass
from typing import Any
from urllib.parse import SplitResult, unquote

import aiomqtt
from aiomqtt.exceptions import MqttConnectError

from arcball_hid.errors import OutputError

PROTOCOLS = {"3.1.1": aiomqtt.ProtocolVersion.V311, "5": aiomqtt.ProtocolVersion.V5}
# CONNACK codes that mean "these credentials are refused": 3.1.1's 4 and 5, MQTT 5's 0x86/0x87.
AUTH_REFUSALS = {4, 5, 0x86, 0x87}
_TOPIC_FORBIDDEN = set("/+#\0")


def parse_protocol(text: str) -> str:
    if text not in PROTOCOLS:
        raise ValueError(f"expected one of {', '.join(PROTOCOLS)}")
    return text


def topic_level(text: str) -> str:
    """A single topic level (a host or device name): no '/', '+', '#', not empty."""
    if not text or any(c in _TOPIC_FORBIDDEN for c in text):
        raise ValueError("expected a non-empty name without '/', '+' or '#'")
    return text


def default_host() -> str:
    """This machine's name as a topic level (the characters a topic level cannot hold become '_')."""
    return "".join("_" if c in _TOPIC_FORBIDDEN else c for c in socket.gethostname()) or "localhost"


def split_prefix(url: str, parts: SplitResult, grammar: str) -> str:
    prefix = parts.path.strip("/") or "arcball"
    if any(not level or set(level) & _TOPIC_FORBIDDEN - {"/"} for level in prefix.split("/")):
        raise OutputError(f"{url!r}: bad topic prefix {prefix!r}: levels must be non-empty, "
                          f"without '+' or '#' (expected {grammar})")
    return prefix


@dataclass(frozen=True)
class BrokerSettings:
    """How to reach and log in to one broker (from a URL and its options)."""

    host: str
    port: int
    username: str | None
    password: str | None
    protocol: str
    tls: ssl.SSLContext | None

    @classmethod
    def from_url(cls, url: str, parts: SplitResult, options: dict[str, Any], grammar: str) -> BrokerSettings:
        if not parts.hostname:
            raise OutputError(f"{url!r}: needs a broker host (expected {grammar})")
        tls = parts.scheme.lower() == "mqtts"
        password = unquote(parts.password) if parts.password is not None else None
        if "password_file" in options:
            if password is not None:
                raise OutputError(f"{url!r}: a password in the URL and password_file: give one (expected {grammar})")
            try:
                with open(options["password_file"], encoding="utf-8") as f:
                    password = f.readline().rstrip("\r\n")
            except OSError as exc:
                raise OutputError(f"{url!r}: option password_file: cannot read {options['password_file']!r} "
                                  f"({exc.strerror}) (expected {grammar})") from None
        tls_keys = [k for k in ("ca", "cert", "key") if k in options]
        if tls_keys and not tls:
            raise OutputError(f"{url!r}: option {tls_keys[0]} needs TLS: use mqtts:// (expected {grammar})")
        if "key" in options and "cert" not in options:
            raise OutputError(f"{url!r}: option key needs cert (expected {grammar})")
        context = None
        if tls:
            try:
                context = ssl.create_default_context(cafile=options.get("ca"))
                if "cert" in options:
                    context.load_cert_chain(options["cert"], options.get("key"))
            except (OSError, ssl.SSLError) as exc:
                raise OutputError(f"{url!r}: TLS files: {exc} (expected {grammar})") from None
        return cls(
            host=parts.hostname,
            port=parts.port or (8883 if tls else 1883),
            username=unquote(parts.username) if parts.username else None,
            password=password,
            protocol=options.get("protocol", "5"),
            tls=context,
        )

    def client_kwargs(self) -> dict[str, Any]:
        return {
            "hostname": self.host,
            "port": self.port,
            "username": self.username,
            "password": self.password,
            "protocol": PROTOCOLS[self.protocol],
            "tls_context": self.tls,
        }


def describe(exc: Exception) -> tuple[str, bool]:
    """An aiomqtt error in words for ``status``, and whether it is a refusal of the credentials."""
    rc = getattr(exc, "rc", None)
    code = getattr(rc, "value", rc)
    # Only a CONNACK carries these codes; the same numbers from a publish are paho's own
    # error codes (4 there is "not connected").
    if isinstance(exc, MqttConnectError) and code in AUTH_REFUSALS:
        return f"the broker refused the login ({exc}): check the user name and password", True
    return str(exc) or type(exc).__name__, False
