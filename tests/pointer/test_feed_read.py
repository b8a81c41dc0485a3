"""Pipeline.feed_read: what one read of a device gave, decided by the pipeline."""

from __future__ import annotations

import dataclasses

import pytest

from devices import ButtonMouse
from arcball_hid.config import load_profile
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.pointer.pipeline import BATCH_READ_MIN, Pipeline
from arcball_hid.reports import RawReport

SETTINGS = dataclasses.replace(load_profile("mouse"), counts_per_radius=2000.0)


def raws(n: int, t0: int = 1000) -> list[RawReport]:
    """A drag with button 1 for most of the read, released at the end."""
    dev = ButtonMouse()
    return [RawReport(t_us=t0 + 1000 * i, data=dev.fake_report(buttons=(1,) if i < n * 3 // 4 else (),
                                                              dx=3 + i % 4, dy=(i % 5) - 2))
            for i in range(n)]


def one_by_one(read: list[RawReport]) -> tuple[list, dict]:
    decoder = PointerDecoder(ButtonMouse.descriptor())
    pipe = Pipeline("m", decoder.axes, SETTINGS)
    out = []
    for raw in read:
        report = decoder.decode(raw)
        if report is not None and (o := pipe.feed(report)) is not None:
            out.append(o)
    return out, pipe.status()


@pytest.mark.parametrize("n, batched", [(BATCH_READ_MIN - 1, False), (BATCH_READ_MIN, True), (400, True)])
def test_feed_read_gives_what_feed_gives_and_batches_big_reads(n, batched, monkeypatch):
    calls = []
    feed_batch = Pipeline.feed_batch
    monkeypatch.setattr(Pipeline, "feed_batch", lambda self, *a, **kw: calls.append(1) or feed_batch(self, *a, **kw))
    read = raws(n)
    decoder = PointerDecoder(ButtonMouse.descriptor())
    pipe = Pipeline("m", decoder.axes, SETTINGS)
    got = pipe.feed_read(read, decoder)
    expected, status = one_by_one(read)
    assert got == expected and any(o.dragging for o in got) and not got[-1].dragging
    assert pipe.status() == status
    assert bool(calls) == batched


def test_a_read_with_losses_goes_report_by_report_and_counts_them_once():
    """Losses travel with the reports: a gap before one, a late one giving its loss back,
    and a gap before a report that does not decode (too short), all counted."""
    read = raws(BATCH_READ_MIN * 2)
    read[10] = dataclasses.replace(read[10], lost_before=3)
    read[11] = dataclasses.replace(read[11], late=True)
    read[20] = RawReport(t_us=read[20].t_us, data=b"\x01", lost_before=2)
    decoder = PointerDecoder(ButtonMouse.descriptor())
    pipe = Pipeline("m", decoder.axes, SETTINGS)
    calls = []
    pipe.feed_batch = lambda *a, **kw: calls.append(1)  # must not be taken
    got = pipe.feed_read(read, decoder)
    assert not calls
    expected, _ = one_by_one(read)
    assert got == expected
    assert pipe.status()["lost"] == 3 - 1 + 2
    assert pipe.status()["reports"] == len(read) - 1
