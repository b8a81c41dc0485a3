"""``arcball-hid view``: open the running daemon's viewer page in the browser.

The daemon's ``status`` says where its web endpoint listens (``web.url``);
this prints that URL and hands it to the ``webbrowser`` module (which honours
``$BROWSER``).  A daemon without the endpoint gets a message saying how to
turn it on (exit 1).
"""

from __future__ import annotations

import argparse
import sys
import webbrowser

NAME = "view"
HELP = "open the running daemon's viewer page (the Arcball and its feedback) in the browser"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--socket", metavar="PATH", default=None,
                        help="the daemon's socket (default: $ARCBALL_HID_SOCKET or the runtime dir)")
    parser.add_argument("--no-open", action="store_true", help="only print the page's URL")


def run(args: argparse.Namespace) -> int:
    from arcball_hid.client import Client

    client = Client(args.socket)
    try:
        with client:
            status = client.status()
    except OSError as exc:
        print(f"arcball-hid view: cannot reach the daemon at {client.where}: {exc}", file=sys.stderr)
        return 1
    web = status.get("web")
    if not web:
        print("arcball-hid view: the daemon serves no page; start it with `arcball-hid run --web 8765` "
              "or set [web] listen in its config", file=sys.stderr)
        return 1
    url = web["url"]
    print(url, flush=True)
    if not args.no_open and not webbrowser.open(url):
        print("arcball-hid view: no browser found; open the URL above", file=sys.stderr)
    return 0
