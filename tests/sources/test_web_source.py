"""The web: source: its synthetic descriptor through the real decoder and pipeline."""

from __future__ import annotations

import asyncio

import pytest

from arcball_hid import arcball
from arcball_hid.config import load_profile
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.pointer.pipeline import Pipeline
from arcball_hid.reports import RawReport
from arcball_hid.sources import open_source
from arcball_hid.sources.web import COUNTS_PER_RADIUS, DESCRIPTOR, LOGICAL_MAX, MIDDLE, WebSource, make_report


def test_the_profile_and_the_source_agree_on_the_scale():
    assert load_profile("web").counts_per_radius == COUNTS_PER_RADIUS
    assert MIDDLE + 2 * COUNTS_PER_RADIUS == LOGICAL_MAX  # the area reaches two radii each way


@pytest.mark.parametrize("x, y, buttons", [(0.0, 0.0, 0), (0.5, -0.25, 1), (-2.0, 2.0, 6), (9.0, -9.0, 255)])
def test_reports_decode_to_the_cursor_they_were_made_from(x, y, buttons):
    decoder = PointerDecoder(DESCRIPTOR)
    report = decoder.decode(RawReport(t_us=1, data=make_report(x, y, buttons)))
    clamp = max(-MIDDLE, min(LOGICAL_MAX - MIDDLE, round(x * COUNTS_PER_RADIUS)))
    assert report.x - MIDDLE == clamp
    assert MIDDLE - report.y == max(-MIDDLE - 1, min(MIDDLE, round(y * COUNTS_PER_RADIUS)))  # HID y is down
    assert report.buttons == tuple(b + 1 for b in range(8) if buttons >> b & 1)


def test_a_drag_through_the_real_pipeline_is_the_arcball_of_the_same_points():
    decoder = PointerDecoder(DESCRIPTOR)
    pipe = Pipeline("web", decoder.axes, load_profile("web"))
    t = 0
    for x, y, b in [(0.0, 0.0, 0), (0.0, 0.0, 1), (0.3, 0.2, 1), (0.6, 0.1, 1), (0.6, 0.1, 0)]:
        t += 1000
        out = pipe.feed(decoder.decode(RawReport(t_us=t, data=make_report(x, y, b))))
    ball = arcball.Arcball()
    ball.begin(0.0, 0.0)
    ball.drag(0.6, 0.1)
    expected = ball.end()
    assert out is not None and max(abs(a - b) for a, b in zip(out.q, expected)) < 1e-3  # 1/8192 radius steps


def test_pushes_go_to_the_sink_in_order_with_rising_times():
    async def main():
        src = open_source("web:")
        assert isinstance(src, WebSource)
        events = src.events()
        await anext(events)  # Connected
        got = []
        src.push(0.1, 0.1, 0, 50)  # before anyone takes pushes: kept
        assert src.deliver_to(got.extend)
        src.push(0.1, 0.1, 1, 50)
        src.push(0.3, 0.1, 1, 40)  # a clock that stepped back still gives rising times
        assert [r.t_us for r in got] == [50, 51, 52]
        await src.close()

    asyncio.run(main())


def test_a_press_somewhere_new_first_moves_there_with_the_button_up():
    # A finger lands without hovering first: the drag must begin where it landed.
    src = WebSource("web:")
    got = []
    src.deliver_to(got.extend)
    src.push(0.6, 0.0, 0, 10)  # the pointer was last here (a hover)
    src.push(0.0, 0.0, 1, 20)  # pressed at the centre
    src.push(0.0, 0.5, 1, 30)
    assert [r.data for r in got] == [make_report(0.6, 0.0, 0), make_report(0.0, 0.0, 0),
                                     make_report(0.0, 0.0, 1), make_report(0.0, 0.5, 1)]
    assert [r.t_us for r in got] == [10, 20, 21, 30]
    decoder = PointerDecoder(DESCRIPTOR)
    pipe = Pipeline("web", decoder.axes, load_profile("web"))
    for raw in got:
        pipe.feed(decoder.decode(raw))
    q = pipe.orientation.q
    assert q[1] < -0.4 and abs(q[2]) < 1e-12  # straight up from the centre: about -x only
