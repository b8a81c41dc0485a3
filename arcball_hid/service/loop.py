"""Which asyncio event loop the daemon runs on: the standard one or uvloop.

Per device read the daemon does a few microseconds of its own work; the
event loop's turn around it (the epoll wake-up, the reader callback, the
socket writes through the transports) costs as much again on the standard
loop, and uvloop (libuv, in C) does the same turn for a fraction of that.
So ``auto`` (the default) takes uvloop when it is installed and falls back
to the standard loop when it is not; ``asyncio`` and ``uvloop`` choose one
(``uvloop`` not installed is a config error).  Everything in the daemon uses
only the asyncio API both loops implement.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

from arcball_hid.errors import ConfigError

LOOPS = ("auto", "asyncio", "uvloop")

T = TypeVar("T")


def loop_factory(name: str) -> Callable[[], asyncio.AbstractEventLoop] | None:
    """The factory for ``asyncio.Runner`` (None: the policy's, for ``auto`` without uvloop).
    Raises ConfigError."""
    if name not in LOOPS:
        raise ConfigError(f"got {name!r}, expected one of: {', '.join(LOOPS)}", key="daemon.event_loop")
    if name == "asyncio":
        # Explicitly the standard loop, whatever the policy says (tests set uvloop's).
        return asyncio.SelectorEventLoop
    try:
        import uvloop
    except ImportError:
        if name == "uvloop":
            raise ConfigError("uvloop is not installed (pip install uvloop), or choose \"auto\" or \"asyncio\"",
                              key="daemon.event_loop") from None
        return None
    return uvloop.new_event_loop


def run(coro: Coroutine[Any, Any, T], name: str = "auto") -> T:
    """``asyncio.run`` on the chosen loop."""
    with asyncio.Runner(loop_factory=loop_factory(name)) as runner:
        return runner.run(coro)


def loop_name(loop: asyncio.AbstractEventLoop) -> str:
    """"uvloop" or "asyncio", for status and logs."""
    return "uvloop" if type(loop).__module__.startswith("uvloop") else "asyncio"
