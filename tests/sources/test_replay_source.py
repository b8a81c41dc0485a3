"""``replay:`` source: a recording file as a device, through the Source base's events() loop."""

from __future__ import annotations

import asyncio

import pytest
from devices import DATA

from arcball_hid.errors import SourceError
from arcball_hid.hidspec.recording import Recording
from arcball_hid.reports import RawReport
from arcball_hid.sources import open_source
from arcball_hid.sources.base import Connected, Disconnected

TABLET = DATA / "recordings" / "generated-qemu-usb-tablet.hid"
MULTI = DATA / "recordings" / "generated-multi-slimblade-and-tablet.hid"


async def collect(url: str, limit: int = 10_000) -> list:
    source = open_source(url)
    out = []
    async for event in source.events():
        out.extend(event) if isinstance(event, list) else out.append(event)  # a list: one read's reports
        if len(out) >= limit:
            break
    await source.close()
    return out


def test_plays_once_as_fast_as_possible_then_ends():
    events = asyncio.run(collect(f"replay:{TABLET}?speed=0"))
    assert isinstance(events[0], Connected) and events[0].info.name == "QEMU usb-tablet"
    assert events[-1] == Disconnected("end of recording")
    reports = [e for e in events if isinstance(e, RawReport)]
    assert reports == Recording.parse(TABLET).packed.reports()


def test_loop_plays_again_with_the_clock_continuing():
    events = asyncio.run(collect(f"replay:{TABLET}?speed=0&loop=1"))
    reports = [e for e in events if isinstance(e, RawReport)]
    assert len(reports) == 600
    assert [r.data for r in reports[:300]] == [r.data for r in reports[300:]]
    times = [r.t_us for r in reports]
    assert times == sorted(times) and times[300] > times[299]


def test_paced_playback_keeps_order_and_offsets():
    events = asyncio.run(collect(f"replay:{TABLET}?speed=50", limit=40))
    reports = [e for e in events if isinstance(e, RawReport)]
    original = Recording.parse(TABLET).packed.reports()[: len(reports)]
    assert [r.data for r in reports] == [r.data for r in original]
    base = reports[0].t_us - original[0].t_us / 50
    assert all(abs(r.t_us - (base + o.t_us / 50)) <= 1 for r, o in zip(reports, original))


def test_device_option_picks_a_device_of_a_multi_device_file():
    events = asyncio.run(collect(f"replay:{MULTI}?speed=0&device=1"))
    assert events[0].info.name == "QEMU usb-tablet"
    assert sum(isinstance(e, RawReport) for e in events) == 150


def test_bad_urls_and_missing_files():
    with pytest.raises(SourceError, match=r"unknown option 'sped'.*replay:PATH\[\?speed=1.0&loop=0&device=0\]"):
        open_source(f"replay:{TABLET}?sped=2")
    with pytest.raises(SourceError, match="bad value '-1'"):
        open_source(f"replay:{TABLET}?speed=-1")
    events = asyncio.run(collect("replay:/nonexistent/x.hid", limit=1))
    assert isinstance(events[0], Disconnected) and "cannot read /nonexistent/x.hid" in events[0].reason
