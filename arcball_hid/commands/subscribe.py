"""``arcball-hid subscribe``: print the daemon's orientation stream (the ``gpspipe`` of arcball-hid).

Formats (``--format``):

* ``json`` (default): the protocol's own lines, unchanged, one per message;
* ``text``: one human-readable line per message;
* ``euler``: ``device seq t x y z`` with the angles in degrees, static-axes
  x-y-z (R = Rz·Ry·Rx; the same numbers as ``transformations.euler_from_quaternion(q, "sxyz")``);
* ``matrix``: ``device seq t`` followed by the 3x3 rotation matrix, row-major.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence

from arcball_hid import wire
from arcball_hid.errors import ArcballHidError
from arcball_hid.quaternion import euler_xyz, quat_to_matrix

NAME = "subscribe"
HELP = "print the live orientation stream of a running daemon"
FORMATS = ("json", "text", "euler", "matrix")


def format_message(msg: wire.OrientationMessage, fmt: str) -> str:
    """One stream message as one line of output in ``fmt`` (one of FORMATS)."""
    if fmt == "json":
        return json.dumps(msg.to_json(), separators=(",", ":"))
    head = f"{msg.device} {msg.seq} {msg.t:.6f}"
    if fmt == "euler":
        return head + " " + " ".join(f"{math.degrees(a):+.3f}" for a in euler_xyz(msg.q))
    if fmt == "matrix":
        return head + " " + " ".join(f"{v:+.6f}" for row in quat_to_matrix(msg.q) for v in row)
    q = " ".join(f"{c:+.5f}" for c in msg.q)
    ax, ay, az = (math.degrees(a) for a in euler_xyz(msg.q))
    extra = ""
    if msg.dragging:
        extra += "  dragging"
    if msg.axis is not None:
        extra += "  axis=(" + ", ".join(f"{c:+.2f}" for c in msg.axis) + ")"
    return (
        f"{msg.device:<10} #{msg.seq:<7d} t={msg.t:9.3f}s  q=[{q}]  "
        f"xyz=({ax:+7.2f}, {ay:+7.2f}, {az:+7.2f})deg{extra}"
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--socket", metavar="PATH", default=None,
                        help="daemon socket (default: $ARCBALL_HID_SOCKET or $XDG_RUNTIME_DIR/arcball-hid.sock; "
                        "tcp:HOST:PORT for TCP)")
    parser.add_argument("--device", action="append", default=None, metavar="NAME",
                        help="only this device (repeatable; default: all)")
    parser.add_argument("--rate", type=float, default=None, metavar="HZ",
                        help="at most this many messages per second per device (default: every update)")
    parser.add_argument("--format", choices=FORMATS, default="json", help="output format (default: json)")
    parser.add_argument("--from", dest="source", metavar="URL", default=None,
                        help="read from an MQTT broker instead of the socket: mqtt[s]://BROKER[:PORT]/PREFIX"
                        "[?host=NAME] (devices are HOST/DEVICE unless host= picks one; see docs/outputs.md)")
    parser.add_argument("--count", type=int, default=0, metavar="N", help="stop after N messages (0 = never)")
    parser.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S seconds (0 = never)")


def run(args: argparse.Namespace) -> int:
    from arcball_hid.client import Client

    if args.rate is not None and not wire.MIN_RATE_HZ <= args.rate <= wire.MAX_RATE_HZ:
        print(f"arcball-hid subscribe: --rate must be from {wire.MIN_RATE_HZ:g} to {wire.MAX_RATE_HZ:g} Hz",
              file=sys.stderr)
        return 2
    if args.source is not None:
        return _run_mqtt(args)
    deadline = time.monotonic() + args.duration if args.duration > 0 else None
    timeout = min(1.0, args.duration) if deadline else None
    try:
        client = Client(args.socket, timeout=timeout if timeout else 5.0)
    except ArcballHidError as exc:  # a malformed tcp: address
        print(f"arcball-hid subscribe: --socket {exc}", file=sys.stderr)
        return 2
    try:
        client.connect()
    except OSError as exc:
        how = "" if args.socket else " (the default socket; --socket or $ARCBALL_HID_SOCKET choose another)"
        print(f"arcball-hid subscribe: cannot connect to the daemon at {client.where}{how}: {exc}", file=sys.stderr)
        return 1
    # Connected with a bounded timeout; now receive with the stream's own (None: block).
    client.timeout = timeout
    shown = 0
    out = sys.stdout
    try:
        stream = client.subscribe(devices=args.device, rate=args.rate)
        while True:
            if deadline is not None and time.monotonic() >= deadline:
                break
            try:
                msg = next(stream)
            except TimeoutError:
                stream = client.messages()
                continue
            out.write(format_message(msg, args.format) + "\n")
            out.flush()
            shown += 1
            if args.count and shown >= args.count:
                break
    except ConnectionError as exc:
        print(f"arcball-hid subscribe: {exc}", file=sys.stderr)
        return 1
    finally:
        client.close()
    return 0


def _run_mqtt(args: argparse.Namespace) -> int:
    """``--from mqtt://...``: the same output, read from a broker (``arcball_hid.mqtt_client``)."""
    import asyncio
    import contextlib

    import aiomqtt

    from arcball_hid.mqtt_client import MqttSubscription, subscribe_mqtt
    from arcball_hid.outputs.base import redact

    try:
        MqttSubscription.from_url(args.source)
    except ArcballHidError as exc:
        print(f"arcball-hid subscribe: --from {exc}", file=sys.stderr)
        return 2
    wanted = set(args.device) if args.device else None
    interval = 1.0 / args.rate if args.rate else 0.0
    last: dict[str, float] = {}

    async def stream() -> int:
        shown = 0
        async for item in subscribe_mqtt(args.source):
            msg = item.message
            if wanted is not None and msg.device not in wanted and item.device not in wanted:
                continue
            now = time.monotonic()
            if interval and now - last.get(msg.device, -interval) < interval:
                continue  # --rate: at most this many per second per device, as the socket would
            last[msg.device] = now
            sys.stdout.write(format_message(msg, args.format) + "\n")
            sys.stdout.flush()
            shown += 1
            if args.count and shown >= args.count:
                break
        return 0

    async def bounded() -> int:
        if args.duration <= 0:
            return await stream()
        with contextlib.suppress(TimeoutError):  # --duration ending the stream is the normal end
            async with asyncio.timeout(args.duration):
                return await stream()
        return 0

    try:
        return asyncio.run(bounded())
    except aiomqtt.MqttError as exc:
        print(f"arcball-hid subscribe: --from {redact(args.source)}: {exc}", file=sys.stderr)
        return 1
