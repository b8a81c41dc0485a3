"""feed_batch is feed, row for row, bit for bit (the replay fast path)."""

from __future__ import annotations

import dataclasses
import random
from pathlib import Path

import numpy as np
import pytest

from devices.axes import CTR, ENC, REL, TAB
from arcball_hid.config import ConstraintSettings, DragSettings, FilterSettings, load_profile
from arcball_hid.pointer.pipeline import Pipeline
from arcball_hid.reports import PointerReport


def script(axes, n, seed):
    """Random but gesture-like columns: bursts of motion, rests, button presses, bad rows."""
    rng = random.Random(seed)
    cols = {name: np.zeros(n, dtype=np.int64) for name in axes}
    cols["valid"] = np.ones(n, dtype=bool)
    cols["buttons"] = np.zeros(n, dtype=np.uint64)
    t = np.zeros(n, dtype=np.int64)
    now, pos, mask, vx, vy = 0, [0, 0], 0, 0, 0
    for i in range(n):
        now += rng.choice((1000, 1000, 1000, 125, 0, 50_000, 400_000)) if rng.random() < 0.05 else 1000
        t[i] = now
        if rng.random() < 0.02:
            mask = rng.choice((0, 0, 1, 1, 3, 2, 4, 5))
        if rng.random() < 0.03:
            vx, vy = rng.choice(((0, 0), (rng.randint(-40, 40), rng.randint(-40, 40))))
        cols["buttons"][i] = mask
        dx, dy = vx + rng.randint(-1, 1), vy + rng.randint(-1, 1)
        if "dx" in axes:
            cols["dx"][i], cols["dy"][i] = dx, dy
        elif "x" in axes and axes["x"].wrap:
            pos[0] += dx
            pos[1] += dy
            cols["x"][i] = (pos[0] + 32768) % 65536 - 32768
            cols["y"][i] = (pos[1] + 32768) % 65536 - 32768
        elif "x" in axes:
            pos[0] = min(4000, max(0, pos[0] + dx + 20))
            pos[1] = min(4000, max(0, pos[1] + dy + 20))
            cols["x"][i], cols["y"][i] = pos
        else:
            for j in range(3):
                cols[f"dial{j}"][i] = rng.choice((0, 0, 0, 1, -1))
        if rng.random() < 0.01:
            cols["valid"][i] = False
    return cols, t


def one_by_one(pipe: Pipeline, cols, t, published: list | None = None) -> np.ndarray:
    """feed row by row; the orientation after each row, and (into ``published``) what feed returned."""
    out = np.empty((len(t), 4))
    names = [k for k in cols if k not in ("valid", "buttons") and not k.startswith("dial")]
    dials = sorted(k for k in cols if k.startswith("dial"))
    for i in range(len(t)):
        if cols["valid"][i]:
            mask = int(cols["buttons"][i])
            buttons = tuple(b + 1 for b in range(8) if mask >> b & 1)
            kw = {k: int(cols[k][i]) for k in names}
            if dials:
                kw["dials"] = tuple(int(cols[k][i]) for k in dials)
            o = pipe.feed(PointerReport(t_us=int(t[i]), buttons=buttons, **kw))
            if o is not None and published is not None:
                published.append(o)
        out[i] = pipe.orientation.q
    return out


CASES = {
    "mouse": (REL, load_profile("mouse")),
    "mouse-clean-nowrap": (REL, dataclasses.replace(load_profile("mouse"), wrap=False,
                                                    filter=FilterSettings(enabled=False, dead_band=0))),
    "mouse-constrained": (REL, dataclasses.replace(load_profile("mouse"), constraint=ConstraintSettings(
        view_button=2, body_button=3, persistent=True, axes="config", config_axes=((1.0, 1.0, 0.0),)))),
    "trackball": (REL, load_profile("trackball")),
    "trackball-rotated": (REL, dataclasses.replace(load_profile("trackball"), rotation_deg=30.0, swap_xy=True)),
    "trackball-stay": (REL, dataclasses.replace(load_profile("trackball"),
                                                drag=DragSettings(mode="clutch", rest_ms=20))),
    "counter": (CTR, load_profile("trackball")),
    "tablet": (TAB, load_profile("tablet")),
    "detent": (REL, dataclasses.replace(load_profile("mouse"), constraint=ConstraintSettings(detent_deg=15))),
    "encoders": (ENC, load_profile("encoders")),
}


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("seed", [1, 2])
def test_feed_batch_equals_feed_bit_for_bit(case, seed):
    axes, settings = CASES[case]
    cols, t = script(axes, 6000, seed)
    scalar = Pipeline("d", axes, settings)
    batch = Pipeline("d", axes, settings)
    expected = one_by_one(scalar, cols, t)
    # In uneven chunks, so that drags and rests straddle the batch boundaries.
    got = []
    edges = [0, 1, 7, 1500, 1501, 4000, 6000]
    for a, b in zip(edges, edges[1:]):
        got.append(batch.feed_batch({k: v[a:b] for k, v in cols.items()}, t[a:b]))
    got = np.concatenate(got)
    assert np.array_equal(got, expected)
    # ... and the pipeline goes on exactly as if fed one by one, also after a tick whose
    # time runs ahead of the next reports (the daemon's extrapolated device time).
    assert batch.tick(int(t[-1]) + 40_000) == scalar.tick(int(t[-1]) + 40_000)
    more, t2 = script(axes, 500, seed + 10)
    t2 = t2 + t[-1]
    assert np.array_equal(batch.feed_batch(more, t2), one_by_one(scalar, more, t2))
    assert batch.status()["drags"] == scalar.status()["drags"]
    assert batch.status()["counts"] == scalar.status()["counts"]


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("seed", [1, 2])
def test_feed_batch_published_is_what_feed_returned(case, seed):
    """The daemon's many-reports path: ``published`` gets every Orientation feed returns
    (t, q, dragging, arc, axis, equal to the bit), in order, in uneven chunks (reads
    of 1, 6, 150, ... reports), with every status field equal, "published" included."""
    axes, settings = CASES[case]
    cols, t = script(axes, 6000, seed)
    scalar, batch = Pipeline("d", axes, settings), Pipeline("d", axes, settings)
    expected: list = []
    expected_q = one_by_one(scalar, cols, t, expected)
    got: list = []
    got_q = []
    edges = [0, 1, 7, 157, 158, 1500, 1501, 4000, 6000]
    for a, b in zip(edges, edges[1:]):
        got_q.append(batch.feed_batch({k: v[a:b] for k, v in cols.items()}, t[a:b], published=got))
    assert got == expected and len(got) > 100
    assert np.array_equal(np.concatenate(got_q), expected_q)
    assert any(o.dragging for o in got) and any(not o.dragging for o in got)
    if "dial0" not in axes:  # the pointer cases go through the shared loop: drags with their arcs
        assert any(o.arc is not None for o in got)
    assert batch.status() == scalar.status()
    assert batch.tick(int(t[-1]) + 40_000) == scalar.tick(int(t[-1]) + 40_000)


def test_feed_batch_empty_and_all_invalid():
    pipe = Pipeline("d", REL, load_profile("mouse"))
    assert pipe.feed_batch({"dx": np.zeros(0), "dy": np.zeros(0)}, np.zeros(0)).shape == (0, 4)
    out = pipe.feed_batch({"valid": np.zeros(3, dtype=bool), "dx": np.ones(3), "dy": np.ones(3)},
                          np.arange(3))
    assert (out == (1.0, 0.0, 0.0, 0.0)).all() and pipe.status()["reports"] == 0


RECORDINGS = sorted((Path(__file__).resolve().parents[1] / "data" / "hid" / "recordings").glob("*.hid"))


@pytest.mark.parametrize("path", RECORDINGS, ids=lambda p: p.stem)
def test_feed_batch_equals_feed_on_real_recordings(path):
    """hid-recorder files of real descriptors: decode + feed row by row == decode_batch + feed_batch."""
    from arcball_hid.config import DeviceConfig
    from arcball_hid.errors import DescriptorError
    from arcball_hid.hidspec.decode import PointerDecoder
    from arcball_hid.hidspec.recording import Recording

    rec = Recording.parse(path)
    checked = 0
    for dev in rec.devices:
        try:
            one, many = PointerDecoder(dev.info.report_descriptor), PointerDecoder(dev.info.report_descriptor)
        except DescriptorError:
            continue
        settings = DeviceConfig(name="d", url="replay:x").settings_for(dev.info)
        a, b = Pipeline("d", one.axes, settings), Pipeline("d", many.axes, settings)
        expected = np.empty((len(dev.events), 4))
        for i, raw in enumerate(dev.events):
            report = one.decode(raw)
            if report is not None:
                a.feed(report)
            expected[i] = a.orientation.q
        cols = many.decode_batch([raw.data for raw in dev.events])
        got = b.feed_batch(cols, np.array([raw.t_us for raw in dev.events], dtype=np.int64))
        assert np.array_equal(got, expected)
        checked += 1
    assert checked


from hypothesis import HealthCheck, given, settings as hsettings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@hsettings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(["mouse", "trackball", "tablet"]), st.booleans(), st.integers(0, 3),
       st.sampled_from([0.0, 5.0, 30.0]), st.sampled_from(["button", "clutch"]), st.booleans(), st.booleans(),
       st.sampled_from([0.0, 90.0, 33.0]), st.booleans(), st.integers(0, 10**6), st.integers(-2000, 400_000))
def test_feed_batch_equals_feed_for_any_settings(profile, enabled, band, settle, mode, home, wrap, rot, swap, seed,
                                                 tick_us):
    axes = {"mouse": REL, "trackball": CTR, "tablet": TAB}[profile]
    base = load_profile("tablet" if profile == "tablet" else "mouse")
    settings = dataclasses.replace(
        base, wrap=wrap, rotation_deg=rot, swap_xy=swap,
        filter=FilterSettings(enabled=enabled, dead_band=band, settle_ms=settle),
        drag=DragSettings(mode=mode, rest_ms=20.0, start_counts=2, return_to_center=home),
        constraint=ConstraintSettings(view_button=2, toggle_button=3, axes="body"))
    cols, t = script(axes, 400, seed)
    # Between the two batches a tick, at a time that may run ahead of the next reports.
    scalar, batch = Pipeline("d", axes, settings), Pipeline("d", axes, settings)
    first = one_by_one(scalar, {k: v[:150] for k, v in cols.items()}, t[:150])
    tick = scalar.tick(int(t[149]) + tick_us)
    expected = np.concatenate([first, one_by_one(scalar, {k: v[150:] for k, v in cols.items()}, t[150:])])
    got_first = batch.feed_batch({k: v[:150] for k, v in cols.items()}, t[:150])
    assert batch.tick(int(t[149]) + tick_us) == tick
    got = np.concatenate([got_first, batch.feed_batch({k: v[150:] for k, v in cols.items()}, t[150:])])
    assert np.array_equal(got, expected)
    # Every status field but "published" (feed_batch publishes once per batch, at its last row).
    assert {**batch.status(), "published": 0} == {**scalar.status(), "published": 0}
    # And the many-reports path of the daemon, on the same settings and script.
    scalar, rows = Pipeline("d", axes, settings), Pipeline("d", axes, settings)
    expected_pub: list = []
    one_by_one(scalar, {k: v[:150] for k, v in cols.items()}, t[:150], expected_pub)
    got_pub: list = []
    rows.feed_batch({k: v[:150] for k, v in cols.items()}, t[:150], published=got_pub)
    assert rows.tick(int(t[149]) + tick_us) == scalar.tick(int(t[149]) + tick_us)
    one_by_one(scalar, {k: v[150:] for k, v in cols.items()}, t[150:], expected_pub)
    rows.feed_batch({k: v[150:] for k, v in cols.items()}, t[150:], published=got_pub)
    assert got_pub == expected_pub and rows.status() == scalar.status()


@pytest.mark.soak
@pytest.mark.parametrize("seed", range(20))
def test_soak_feed_batch_equals_feed_long_scripts(seed):
    """Long scripts (60 000 rows each) for every case: bit-identical, no NaN, unit quaternions."""
    for case in sorted(CASES):
        axes, settings = CASES[case]
        cols, t = script(axes, 60_000, 1000 + seed)
        expected_pub, got_pub = [], []
        expected = one_by_one(Pipeline("d", axes, settings), cols, t, expected_pub)
        got = Pipeline("d", axes, settings).feed_batch(cols, t)
        assert np.array_equal(got, expected)
        assert np.isfinite(got).all() and np.allclose(np.einsum("ij,ij->i", got, got), 1.0, atol=1e-9)
        rows = Pipeline("d", axes, settings)
        for a in range(0, len(t), 150):  # reads of a backlog's size
            rows.feed_batch({k: v[a:a + 150] for k, v in cols.items()}, t[a:a + 150], published=got_pub)
        assert got_pub == expected_pub


def test_the_constraint_feedback_sends_only_armed_rows_row_by_row(monkeypatch):
    """A trackball profile has modifier and toggle buttons; a backlog without them pressed
    keeps the shared loop (only rows where a constraint may be armed need feed's state)."""
    axes, settings = CASES["trackball"]
    cols, t = script(axes, 2000, 3)
    cols["buttons"][:] = 0
    calls = []
    rows = Pipeline._feed_rows
    monkeypatch.setattr(Pipeline, "_feed_rows", lambda self, *a, **k: calls.append(1) or rows(self, *a, **k))
    batch, scalar = Pipeline("d", axes, settings), Pipeline("d", axes, settings)
    got: list = []
    expected: list = []
    batch.feed_batch(cols, t, published=got)
    one_by_one(scalar, cols, t, expected)
    assert calls == [] and got == expected
    cols["buttons"][700:900] = 2  # the body-axes modifier held for a while: row by row, same result
    batch, scalar = Pipeline("d", axes, settings), Pipeline("d", axes, settings)
    got, expected = [], []
    batch.feed_batch(cols, t, published=got)
    one_by_one(scalar, cols, t, expected)
    assert calls == [1] and got == expected and any(o.hover is not None for o in got)
