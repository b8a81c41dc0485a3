"""Time is due inside ``feed``: ``tick`` only decides how soon a rest's END or a settle
snap is *published*, never what the orientation is.

The daemon ticks its pipelines every 20 ms (host time turned into device time);
``arcball-hid replay`` never ticks (``feed_batch`` only).  The same reports must give
the same orientations either way: (a) ``feed`` alone, (b) ``feed`` with ``tick``
every 20 ms (and every 3 ms) of device time between the reports, (c) ``feed_batch``
in uneven chunks, after every report and at the end, with the same number of drags.
"""

from __future__ import annotations

import dataclasses
import random

import numpy as np
import pytest

from devices.axes import CTR, ENC, REL, TAB
from arcball_hid.config import DragSettings, FilterSettings, load_profile
from arcball_hid.pointer.pipeline import Pipeline
from arcball_hid.reports import PointerReport


# One row: (t_us, buttons mask, a, b): a, b are dx, dy (REL), the counter or tablet
# values (CTR, TAB), or dial0 and dial1 steps (ENC).
Row = tuple[int, int, int, int]


def reviewer_rows() -> list[Row]:
    """The review's case: 100 reports dx=10, 1 s gap, 100 reports dy=-10, 1 s gap, 1 report."""
    rows, t = [], 0
    for _ in range(100):
        t += 1000
        rows.append((t, 0, 10, 0))
    t += 1_000_000
    for _ in range(100):
        t += 1000
        rows.append((t, 0, 0, -10))
    t += 1_000_000
    rows.append((t, 0, 0, 0))
    return rows


def jitter_rows(button: int) -> list[Row]:
    """Motion, then +-1 count of jitter every 10 ms for 400 ms (inside the dead band: the raw
    counts keep changing, the held position does not), then motion again; ``button`` held."""
    rows, t = [], 0
    for _ in range(60):
        t += 1000
        rows.append((t, button, 12, -7))
    for i in range(40):
        t += 10_000
        rows.append((t, button, (1, -1)[i % 2], 0))
    for _ in range(60):
        t += 1000
        rows.append((t, button, -9, 4))
    t += 45_000
    rows.append((t, 0, 0, 0))
    t += 600_000
    rows.append((t, 0, 3, 0))
    return rows


def random_rows(seed: int, kind: str, n: int = 1500) -> list[Row]:
    """Gesture-like reports with gaps of every size around settle_ms and rest_ms."""
    rng = random.Random(seed)
    rows, t, pos, mask, vx, vy = [], 0, [0, 0], 0, 0, 0
    for _ in range(n):
        t += rng.choice((1000,) * 12 + (125, 0, 5000, 20_000, 31_000, 100_000, 251_000, 1_000_000))
        if rng.random() < 0.02:
            mask = rng.choice((0, 0, 1, 1, 3, 2))
        if rng.random() < 0.04:
            vx, vy = rng.choice(((0, 0), (0, 0), (rng.randint(-30, 30), rng.randint(-30, 30))))
        a, b = vx + rng.randint(-1, 1), vy + rng.randint(-1, 1)
        if kind == "ctr":
            pos[0] += a
            pos[1] += b
            a, b = ((pos[0] + 32768) % 65536 - 32768, (pos[1] + 32768) % 65536 - 32768)
        elif kind == "tab":
            pos[0] = min(4000, max(0, pos[0] + a + 20))
            pos[1] = min(4000, max(0, pos[1] + b + 20))
            a, b = pos
        elif kind == "enc":
            a, b = rng.choice((0, 0, 0, 1, -1)), rng.choice((0, 0, 1))
        rows.append((t, mask, a, b))
    return rows


def report(axes, row: Row) -> PointerReport:
    t, mask, a, b = row
    buttons = tuple(i + 1 for i in range(8) if mask >> i & 1)
    if "dial0" in axes:
        return PointerReport(t_us=t, buttons=buttons, dials=(a, b, 0))
    if "dx" in axes:
        return PointerReport(t_us=t, buttons=buttons, dx=a, dy=b)
    return PointerReport(t_us=t, buttons=buttons, x=a, y=b)


def fed(axes, settings, rows: list[Row], tick_every_us: int = 0) -> tuple[np.ndarray, dict]:
    """(a) feed alone, or (b) with a tick at each multiple of ``tick_every_us`` (offset 7 ms,
    so the ticks fall at every phase of the reports) between one report and the next."""
    pipe = Pipeline("d", axes, settings)
    out = np.empty((len(rows), 4))
    last = 0
    for i, row in enumerate(rows):
        if tick_every_us:
            tick = 7000 + (max(last - 7000, 0) // tick_every_us + 1) * tick_every_us
            while tick < row[0]:
                pipe.tick(tick)
                tick += tick_every_us
        pipe.feed(report(axes, row))
        out[i] = pipe.orientation.q
        last = row[0]
    return out, pipe.status()


def batched(axes, settings, rows: list[Row]) -> tuple[np.ndarray, dict]:
    """(c) feed_batch, in uneven chunks (drags and rests straddle the chunk edges)."""
    pipe = Pipeline("d", axes, settings)
    t = np.array([r[0] for r in rows], dtype=np.int64)
    masks = np.array([r[1] for r in rows], dtype=np.uint64)
    a = np.array([r[2] for r in rows], dtype=np.int64)
    b = np.array([r[3] for r in rows], dtype=np.int64)
    if "dial0" in axes:
        cols = {"dial0": a, "dial1": b, "dial2": np.zeros_like(a)}
    elif "dx" in axes:
        cols = {"dx": a, "dy": b}
    else:
        cols = {"x": a, "y": b}
    cols["buttons"] = masks
    cols["valid"] = np.ones(len(rows), dtype=bool)
    n = len(rows)
    edges = sorted({0, 1, 3, n // 3, n // 3 + 1, n // 2, n})
    out = np.concatenate([pipe.feed_batch({k: v[i:j] for k, v in cols.items()}, t[i:j])
                          for i, j in zip(edges, edges[1:])])
    return out, pipe.status()


TRACKBALL = load_profile("trackball")
MOUSE = load_profile("mouse")
SETTINGS = {
    "trackball": (REL, TRACKBALL),
    "trackball-stay": (REL, dataclasses.replace(TRACKBALL, drag=dataclasses.replace(
        TRACKBALL.drag, return_to_center=False))),
    "trackball-slow-settle": (REL, dataclasses.replace(TRACKBALL, filter=dataclasses.replace(
        TRACKBALL.filter, settle_ms=120.0), drag=DragSettings(mode="clutch", rest_ms=80.0, start_counts=2))),
    "trackball-nofilter": (REL, dataclasses.replace(TRACKBALL, filter=FilterSettings(enabled=False,
                                                                                     dead_band=2))),
    "counter": (CTR, TRACKBALL),
    "mouse": (REL, MOUSE),
    "tablet": (TAB, load_profile("tablet")),
    "encoders": (ENC, load_profile("encoders")),
}


def assert_same(axes, settings, rows):
    """(a), (b) at 20 ms and at 3 ms, and (c) agree after every report, bit for bit."""
    q_a, st_a = fed(axes, settings, rows)
    for variant, (q, st) in {"ticks 20 ms": fed(axes, settings, rows, 20_000),
                             "ticks 3 ms": fed(axes, settings, rows, 3000),
                             "feed_batch": batched(axes, settings, rows)}.items():
        bad = np.flatnonzero((q != q_a).any(axis=1))
        assert not len(bad), f"{variant}: row {bad[0]} q={q[bad[0]]} but feed alone gives {q_a[bad[0]]}"
        # Every status field but "published" (ticks and batches publish at other times).
        assert {**st, "published": 0} == {**st_a, "published": 0}, variant
    return q_a, st_a


def test_the_reviewers_case_ends_the_rested_drag_without_a_tick():
    """The trackball's first drag rested 1 s: the dy motion is a second drag from the center."""
    q, st = assert_same(REL, TRACKBALL, reviewer_rows())
    assert st["drags"] == 2
    assert np.allclose(q[-1], (0.75, -0.4330127, 0.4330127, -0.25), atol=1e-6)


@pytest.mark.parametrize("case, button", [("trackball", 0), ("trackball-stay", 0), ("trackball-slow-settle", 0),
                                          ("mouse", 1), ("tablet", 1)])
def test_jitter_at_rest_during_a_drag(case, button):
    """The settle snap (held position, then the exact counts) falls due between reports."""
    axes, settings = SETTINGS[case]
    assert settings.filter.enabled
    assert_same(axes, settings, jitter_rows(button))


@pytest.mark.parametrize("case", sorted(SETTINGS))
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_gestures_give_the_same_orientation_with_or_without_ticks(case, seed):
    axes, settings = SETTINGS[case]
    kind = {id(CTR): "ctr", id(TAB): "tab", id(ENC): "enc"}.get(id(axes), "rel")
    _, st = assert_same(axes, settings, random_rows(seed, kind))
    assert st["drags"] + st["encoder_turns"] > 3  # the scripts do begin and end drags


def test_a_tick_publishes_the_end_of_a_rested_drag_the_next_report_would_apply():
    """What a tick adds: the END is published when it falls due, not at the next report."""
    pipe = Pipeline("d", REL, TRACKBALL)
    for i in range(50):
        pipe.feed(PointerReport(t_us=1000 * (i + 1), dx=10, dy=0))
    assert pipe.orientation.dragging
    pipe.tick(50_000 + 100_000)
    assert pipe.orientation.dragging  # settled (the snap published), still dragging
    o = pipe.tick(50_000 + 250_000)
    assert o is not None and not o.dragging and o.t_us == 300_000
    assert pipe.status()["drags"] == 1
