"""``arcball-hid ctl get|set|reset|status``: send one command to the running daemon, print the reply.

The reply is printed as the protocol's JSON (``status`` indented for reading).
Exit status: 0 ok, 1 the daemon is not reachable (the message names the
socket path it tried) or answered with an error, 2 a malformed ``--socket`` or
``set`` quaternion.
"""

from __future__ import annotations

import argparse
import json
import sys

from arcball_hid import wire
from arcball_hid.errors import ArcballHidError

NAME = "ctl"
HELP = "send a command to the running daemon: get, set, reset, status"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--socket", metavar="PATH", default=None,
                        help="daemon socket (default: as the daemon finds it; tcp:HOST:PORT for TCP)")
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    get = sub.add_parser("get", help="print a device's orientation")
    get.add_argument("--device", default=None, help="device name (default: the first)")
    setp = sub.add_parser("set", help="set a device's orientation to the quaternion W X Y Z (normalized)")
    for c in "wxyz":
        setp.add_argument(c, type=float)
    setp.add_argument("--device", default=None, help="device name (default: the first)")
    reset = sub.add_parser("reset", help="set a device back to the identity orientation")
    reset.add_argument("--device", default=None, help="device name (default: the first)")
    sub.add_parser("status", help="devices, connection state, counters, subscribers, uptime")


def run(args: argparse.Namespace) -> int:
    from arcball_hid.client import Client, RequestFailed

    q = None
    if args.action == "set":
        # Checked before connecting: a bad quaternion is a usage error whether or not a daemon runs.
        try:
            q = wire.validate_quaternion([args.w, args.x, args.y, args.z])
        except ValueError as exc:
            print(f"arcball-hid ctl set: {exc}", file=sys.stderr)
            return 2
    try:
        client = Client(args.socket)
    except ArcballHidError as exc:  # a malformed tcp: address
        print(f"arcball-hid ctl: --socket {exc}", file=sys.stderr)
        return 2
    try:
        with client:
            if args.action == "get":
                reply = client.get(args.device).to_json()
            elif q is not None:
                reply = client.set(q, args.device).to_json()
            elif args.action == "reset":
                reply = client.reset(args.device).to_json()
            else:
                reply = {"type": "status", **client.status()}
                print(json.dumps(reply, indent=2))
                return 0
    except RequestFailed as exc:
        print(f"arcball-hid ctl {args.action}: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        how = "" if args.socket else " (the default socket; --socket or $ARCBALL_HID_SOCKET choose another)"
        print(f"arcball-hid ctl: cannot reach the daemon at {client.where}{how}: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(reply, separators=(",", ":")))
    return 0
