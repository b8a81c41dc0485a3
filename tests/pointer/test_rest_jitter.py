"""Jitter at rest is held at the rest point, whether the rest follows a drag or not.

The dead band follows motion count by count while it keeps its direction, so
the first jitter count after a drag, in the drag's direction, looks like one
more count of the drag and is followed.  The jitter back must then take that
count back: at rest the held point is where the counts stopped, exactly as for
a rest that no drag came before (docs/config.md, "Filter").  Scalar (``feed``)
and batch (``feed_batch``) alike.
"""

from __future__ import annotations

import dataclasses
import random

import numpy as np
import pytest

from devices.axes import REL
from arcball_hid.config import load_profile
from arcball_hid.pointer.coords import Counts
from arcball_hid.pointer.pipeline import Pipeline
from arcball_hid.reports import PointerReport

STEP_US = 1000  # 1 kHz
DRAG = (4, 3)  # counts per report while dragging: to the right and up (sphere frame)
DRAG_REPORTS = 100
STILL_REPORTS = 5  # the counts stop: the rest begins
JITTER_REPORTS = 400


def mouse() -> Pipeline:
    return Pipeline("m", REL, dataclasses.replace(load_profile("mouse"), counts_per_radius=2000.0))


def jitter(amplitude: int, seed: int) -> list[tuple[int, int]]:
    """Offsets (sphere frame) from the rest point, one per report, within +-amplitude on each
    axis; the first that moves is one count in the drag's direction (right and up)."""
    rng = random.Random(seed)
    out = [(1, 1)]
    for _ in range(JITTER_REPORTS - 1):
        out.append((rng.randint(-amplitude, amplitude), rng.randint(-amplitude, amplitude)))
    return out


def script(drag: bool, offsets: list[tuple[int, int]]) -> tuple[list[PointerReport], Counts, int]:
    """Button 1 held throughout: a drag (or none), a few still reports, then the jitter.
    Returns the reports, the rest point (sphere-frame counts) and the index of the first
    report after which the jitter has come back against the drag's direction on both axes."""
    reports, t, pos = [], 0, (0, 0)

    def to(x: int, y: int) -> None:
        nonlocal t, pos
        t += STEP_US
        # HID y grows downward: the sphere's "up" is a negative dy.
        reports.append(PointerReport(t_us=t, buttons=(1,), dx=x - pos[0], dy=-(y - pos[1])))
        pos = (x, y)

    if drag:
        for i in range(1, DRAG_REPORTS + 1):
            to(DRAG[0] * i, DRAG[1] * i)
    rest = pos
    for _ in range(STILL_REPORTS):
        to(*rest)
    first = len(reports)
    back_x = back_y = None
    for k, (ox, oy) in enumerate(offsets):
        to(rest[0] + ox, rest[1] + oy)
        if back_x is None and ox < 1:
            back_x = first + k
        if back_y is None and oy < 1:
            back_y = first + k
    return reports, Counts(*rest), max(back_x, back_y)


def columns(reports: list[PointerReport]) -> tuple[dict, np.ndarray]:
    return ({"dx": np.array([r.dx for r in reports], dtype=np.int64),
             "dy": np.array([r.dy for r in reports], dtype=np.int64),
             "buttons": np.array([1 for _ in reports], dtype=np.uint64),
             "valid": np.ones(len(reports), dtype=bool)},
            np.array([r.t_us for r in reports], dtype=np.int64))


def still_reference(drag: bool) -> tuple[float, float, float, float]:
    """The orientation at the same rest point with no jitter at all, once settled."""
    reports, _, _ = script(drag, [(0, 0)] * JITTER_REPORTS)
    pipe = mouse()
    for r in reports:
        pipe.feed(r)
    return pipe.orientation.q


SETTLE_REPORTS = 31  # settle_ms (30) after the jitter back: the 1-euro's lag is gone


@pytest.mark.parametrize("amplitude", [1, 2])
@pytest.mark.parametrize("drag", [True, False], ids=["after-drag", "no-drag"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_jitter_at_rest_holds_the_rest_point_scalar(amplitude, drag, seed):
    reports, rest, back = script(drag, jitter(amplitude, seed))
    q_rest = still_reference(drag)
    pipe = mouse()
    held, qs = [], []
    for r in reports:
        pipe.feed(r)
        held.append(pipe.filter.held)
        qs.append(pipe.orientation.q)
    assert all(h == rest for h in held[back:]), "the held point is not the rest point"
    assert all(q == q_rest for q in qs[back + SETTLE_REPORTS:])
    assert pipe.arcball.dragging == drag or not drag


@pytest.mark.parametrize("amplitude", [1, 2])
@pytest.mark.parametrize("drag", [True, False], ids=["after-drag", "no-drag"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_jitter_at_rest_holds_the_rest_point_batch(amplitude, drag, seed):
    reports, rest, back = script(drag, jitter(amplitude, seed))
    q_rest = still_reference(drag)
    cols, t = columns(reports)
    pipe = mouse()
    # One call for the drag and the start of the rest, a second for the jitter.
    q = np.concatenate([pipe.feed_batch({k: v[:back] for k, v in cols.items()}, t[:back]),
                        pipe.feed_batch({k: v[back:] for k, v in cols.items()}, t[back:])])
    assert pipe.filter.held == rest
    assert (q[back + SETTLE_REPORTS:] == np.array(q_rest)).all()


def test_the_first_jitter_count_after_a_drag_is_taken_back():
    """The scenario of the bug: one count right and up, then back; held returns to the rest point."""
    reports, rest, _ = script(True, [(1, 1), (0, 0), (1, 1), (0, 0), (-1, -1), (0, 0)] * 20)
    pipe = mouse()
    for r in reports[:DRAG_REPORTS + STILL_REPORTS + 1]:
        pipe.feed(r)
    assert pipe.filter.held == Counts(rest.x + 1, rest.y + 1)  # followed: it looked like motion
    pipe.feed(reports[DRAG_REPORTS + STILL_REPORTS + 1])
    assert pipe.filter.held == rest                             # the jitter back: it was not
    for r in reports[DRAG_REPORTS + STILL_REPORTS + 2:]:
        pipe.feed(r)
        assert pipe.filter.held == rest
