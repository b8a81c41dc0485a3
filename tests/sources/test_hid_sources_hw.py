"""The HID backends on real hardware (``-m hw``; this CI machine has none, so they are deselected).

Run on a machine with a mouse or trackball plugged in and the udev rule
``configs/70-arcball-hid.rules`` installed; move the device while it runs.
"""

from __future__ import annotations

import asyncio
import contextlib

import pytest

from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.reports import RawReport
from arcball_hid.sources import open_source
from arcball_hid.sources.base import Connected
from arcball_hid.sources.hidraw import is_pointer_entry

pytestmark = pytest.mark.hw


async def first_events(url: str, seconds: float) -> list:
    source = open_source(url)
    seen = []

    async def consume():
        async for event in source.events():
            seen.extend(event) if isinstance(event, list) else seen.append(event)

    with contextlib.suppress(TimeoutError):  # the time is up: what came so far is the result
        await asyncio.wait_for(consume(), timeout=seconds)
    await source.close()
    return seen


def test_first_hid_pointer_opens_and_its_reports_decode():
    import hid

    entries = [e for e in hid.enumerate() if is_pointer_entry(e)]
    if not entries:
        pytest.skip("no HID pointer connected")
    node = entries[0]["path"].decode()
    seen = asyncio.run(first_events(f"hidraw:{node}", 3.0))
    assert isinstance(seen[0], Connected), seen[0]
    decoder = PointerDecoder(seen[0].info.report_descriptor)
    reports = [e for e in seen if isinstance(e, RawReport)]
    for r in reports:
        decoder.decode(r)
    # every report is a pointer report or one of the device's other report IDs, none short or unknown
    assert decoder.counters["decoded"] + decoder.counters["ignored"] == len(reports)
