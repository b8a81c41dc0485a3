"""``arcball-hid run``: the daemon (see ``arcball_hid.service.daemon``).

With no ``--device`` and no device in the config it runs on the built-in
simulator (``sim``: a trackball playing a demo gesture over a pty), so it works
on any machine.  ``--show`` also prints the live stream from the same process
(a subscriber on the daemon's own socket), and ``--duration`` bounds the run.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import sys
from dataclasses import replace

from arcball_hid.commands.subscribe import FORMATS, format_message

NAME = "run"
DEFAULT_WEB = "127.0.0.1:8765"
HELP = "run the daemon: read the devices and publish their orientation on the local socket"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", metavar="FILE", default=None, help="config file (default: built-in defaults)")
    parser.add_argument("--device", action="append", default=[], metavar="SPEC",
                        help="device URL, or NAME=URL (repeatable; replaces the config's devices; "
                        "default: sim)")
    parser.add_argument("--socket", metavar="PATH", default="", help="Unix socket path (overrides the config)")
    parser.add_argument("--state", metavar="FILE", default="", help="state file (overrides the config)")
    parser.add_argument("--tcp", metavar="HOST:PORT", default="", help="also listen on TCP (loopback)")
    parser.add_argument("--web", metavar="[HOST:]PORT", default="",
                        help="serve the viewer page and its WebSocket there (loopback unless HOST is named; "
                        "overrides [web] listen; --show serves it on 8765 by default)")
    parser.add_argument("--output", action="append", default=[], metavar="URL",
                        help="also publish to this output (mqtt://, mqtts://, osc://, opentrack://; repeatable; "
                        "added to the config's [[output]] tables; see docs/outputs.md)")
    parser.add_argument("--spnav", action="store_true",
                        help="also serve libspnav programs on $XDG_RUNTIME_DIR/spnav.sock (see docs/spnav.md)")
    parser.add_argument("--show", action="store_true", help="also print the live orientation stream "
                        "(and serve the viewer page, see --web)")
    parser.add_argument("--show-rate", type=float, default=10.0, metavar="HZ",
                        help="messages per second per device printed by --show (default: 10)")
    parser.add_argument("--format", choices=FORMATS, default="text", help="--show output format (default: text)")
    parser.add_argument("--duration", type=float, default=0.0, metavar="S",
                        help="stop after S seconds (default: run until SIGTERM/SIGINT)")
    parser.add_argument("--log-format", choices=("logfmt", "json"), default="logfmt",
                        help="stderr log format (default: logfmt key=value)")
    parser.add_argument("--log-level", choices=("debug", "info", "warning", "error"), default=None,
                        help="overrides the config's daemon.log_level")
    parser.add_argument("--event-loop", choices=("auto", "asyncio", "uvloop"), default=None,
                        help="overrides the config's daemon.event_loop (auto: uvloop when installed)")


def run(args: argparse.Namespace) -> int:
    from arcball_hid.service import loop
    from arcball_hid.service.daemon import Options, resolve_config, run_daemon
    from arcball_hid.service.logs import setup_logging

    options = Options(
        config_path=args.config,
        devices=tuple(args.device),
        socket=args.socket,
        state_file=args.state,
        tcp=args.tcp,
        web=args.web,
        outputs=tuple(args.output),
        spnav=args.spnav,
    )
    config = resolve_config(options)  # ConfigError -> exit 2 (cli.main)
    if args.show and not config.web.listen:
        # A newcomer's first run shows the page too: on the default port, or any free one.
        options = replace(options, web=DEFAULT_WEB, web_fallback=True)
        config = resolve_config(options)
    setup_logging(args.log_level or config.daemon.log_level, args.log_format)
    if args.show_rate <= 0:
        print("arcball-hid run: --show-rate must be positive", file=sys.stderr)
        return 2

    async def companion(daemon) -> None:  # type: ignore[no-untyped-def]
        if daemon.web is not None:
            print(f"arcball-hid: viewer page at {daemon.web.url}", flush=True)
        if not args.show:
            if args.duration > 0:
                await asyncio.sleep(args.duration)
            else:
                await asyncio.get_running_loop().create_future()  # until the daemon stops
            return
        from arcball_hid.client import AsyncClient

        async def show() -> None:
            async with AsyncClient(daemon.socket_path, timeout=None) as client:
                async for msg in client.subscribe(rate=args.show_rate):
                    sys.stdout.write(format_message(msg, args.format) + "\n")
                    sys.stdout.flush()

        if args.duration > 0:
            # --duration ending the stream is how a bounded --show run finishes, not an error.
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(args.duration):
                    await show()
        else:
            await show()

    use_companion = args.show or args.duration > 0 or bool(config.web.listen)
    return loop.run(run_daemon(config, options, companion=companion if use_companion else None),
                    args.event_loop or config.daemon.event_loop)
