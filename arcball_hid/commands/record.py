"""``arcball-hid record DEVICE -o FILE.hid``: record a device in the hid-recorder format.

DEVICE is any device URL (``hid:046d:c52b``, ``hidraw:/dev/hidraw3``,
``usb:...``, ``evdev:/dev/input/event5``, ``serial:...``, ``sim``,
``replay:other.hid``).  The file is what hid-tools' ``hid-recorder`` writes
(``hid-decode``/``hid-replay`` read it): the descriptor header when the
device connects, then one ``E:`` line per input report, flushed line by line
so a recording stopped with Ctrl-C is complete up to its last report.

A device that goes away is waited for; when it comes back the recording
continues (a ``#`` comment marks the gap).  ``--count`` and ``--duration``
stop the recording; a ``replay:`` source stops at its end.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import sys
import time
from typing import TextIO

from arcball_hid.errors import ArcballHidError
from arcball_hid.hidspec.recording import RecordingWriter
from arcball_hid.reports import RawReport
from arcball_hid.sources import open_source
from arcball_hid.sources.base import Connected, Disconnected

NAME = "record"
HELP = "record a device's HID reports to a hid-recorder file"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("device", metavar="DEVICE", help="device URL, e.g. hid:046d:c52b or hidraw:/dev/hidraw3")
    parser.add_argument("-o", "--output", metavar="FILE.hid", help="file to write (default: stdout)")
    parser.add_argument("--count", type=int, metavar="N", help="stop after N reports")
    parser.add_argument("--duration", type=float, metavar="SECONDS", help="stop after this long")


async def record(url: str, out: TextIO, err: TextIO, *, count: int | None = None, duration: float | None = None) -> int:
    """Record until count/duration/end of source.  Returns the number of reports written."""
    source = open_source(url)
    writer: RecordingWriter | None = None
    descriptor = b""
    deadline = None if duration is None else time.monotonic() + duration
    written = 0
    last_reason = ""

    async def consume() -> None:
        nonlocal writer, descriptor, written, last_reason
        async for event in source.events():
            if isinstance(event, Connected):
                info = event.info
                if writer is None:
                    writer = RecordingWriter(out, [info], flush=True)
                    descriptor = info.report_descriptor
                    print(f"arcball-hid: recording {info.name or url} ({info.vendor_id:04x}:{info.product_id:04x})",
                          file=err)
                else:
                    writer.comment(f"device connected again: {info.name}")
                    if info.report_descriptor != descriptor:
                        writer.comment("its report descriptor changed: the reports below use the new one")
            elif isinstance(event, Disconnected):
                if writer is not None:
                    writer.comment(f"device gone: {event.reason}")
                # The source retries forever; say each new reason once, not twice a second.
                if event.reason != last_reason:
                    print(f"arcball-hid: {url}: {event.reason}; waiting for the device (Ctrl-C to stop)", file=err)
                    last_reason = event.reason
            elif isinstance(event, list) and writer is not None:
                for raw in event:
                    writer.write(RawReport(raw.t_us, raw.data, 0))
                    written += 1
                    if count is not None and written >= count:
                        return

    try:
        # --duration elapsing is the normal end of a timed recording, not an error.
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(None if deadline is None else max(deadline - time.monotonic(), 0)):
                await consume()
    finally:
        await source.close()
    return written


def run(args: argparse.Namespace) -> int:
    if args.count is not None and args.count <= 0:
        raise ArcballHidError("--count must be positive")
    try:
        out = open(args.output, "w", encoding="utf-8") if args.output else sys.stdout
    except OSError as exc:
        raise ArcballHidError(f"cannot write {args.output}: {exc.strerror}") from None
    try:
        written = asyncio.run(record(args.device, out, sys.stderr, count=args.count, duration=args.duration))
    except KeyboardInterrupt:
        return 0  # Ctrl-C is how a recording normally ends; every line is already flushed
    finally:
        if args.output:
            out.close()
    print(f"arcball-hid: {written} report(s) recorded", file=sys.stderr)
    return 0
