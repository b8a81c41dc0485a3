"""The ``arcball-hid`` command: one subcommand per module in ``arcball_hid.commands``.

Each command module exports ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``.  Exit codes: 0 ok, 1 runtime failure, 2 usage or config error.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from arcball_hid import __version__
from arcball_hid.errors import ArcballHidError, ConfigError

# Order here is the order in --help.
COMMAND_MODULES: tuple[str, ...] = (
    "demo",
    "run",
    "subscribe",
    "view",
    "ctl",
    "devices",
    "record",
    "replay",
)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The command line; ``only`` (a command's name): that command alone, so that
    ``arcball-hid ctl get`` imports neither numpy nor the HID stack it never uses."""
    parser = argparse.ArgumentParser(
        prog="arcball-hid",
        description="Any mouse, trackball, tablet or encoder box as a 3-D orientation controller.",
    )
    parser.add_argument("--version", action="version", version=f"arcball-hid {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES if only is None else (only,):
        module = importlib.import_module(f"arcball_hid.commands.{name}")
        command = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(command)
        command.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args_in = sys.argv[1:] if argv is None else argv
    # The command is the first word (no global option takes a value); without one, or with
    # --help, --version or a misspelt one, every command is loaded for the full help.
    first = next((a for a in args_in if not a.startswith("-")), None)
    parser = build_parser(first if first in COMMAND_MODULES and args_in[0] == first else None)
    args = parser.parse_args(args_in)
    if not getattr(args, "_run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args._run(args) or 0)
    except ConfigError as exc:
        print(f"arcball-hid: config error: {exc}", file=sys.stderr)
        return 2
    except ArcballHidError as exc:
        print(f"arcball-hid: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # `arcball-hid replay x.hid | head` is normal use, not an error.
        sys.stderr.close()
        return 0
