"""The latency bench's own bookkeeping: which deliveries a machine pause covers, and
the collector's line parser.  docs/benchmarks.md quotes figures that rest on both."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from arcball_hid import wire
from arcball_hid.reports import Orientation

BENCH = Path(__file__).resolve().parent.parent / "bench" / "bench_latency.py"


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_latency", BENCH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_pauses_of_both_cpus_merge_into_their_union(bench):
    # CPU 0 paused 100..200 and 500..520, CPU 1 150..260 (overlapping) and 1000..1010.
    p = bench.Pauses([(500, 520), (100, 200), (1000, 1010), (150, 260)])
    assert p.spans == [(100, 260), (500, 520), (1000, 1010)]
    s = p.summary(0, 2000)
    assert s["count"] == 3 and s["longest"] == 160 / 1e6
    assert s["share"] == pytest.approx((160 + 20 + 10) / 2000)
    assert p.summary(400, 900)["count"] == 1  # only the pauses inside the span


@pytest.mark.parametrize(("start", "end", "hit"), [
    (0, 99, False),      # before the first pause
    (0, 100, True),      # ends as it begins
    (120, 130, True),    # inside
    (259, 400, True),    # begins in its last instant
    (261, 499, False),   # between two pauses
    (400, 2000, True),   # spans several
    (1011, 5000, False),  # after the last
])
def test_a_delivery_overlaps_a_pause_when_its_span_meets_one(bench, start, end, hit):
    p = bench.Pauses([(100, 260), (500, 520), (1000, 1010)])
    assert p.overlaps(start, end) is hit


def test_deliveries_are_left_out_only_where_they_overlap_a_pause(bench):
    written = {("daemon", 1000): 10_000_000, ("daemon", 2000): 11_000_000}
    arrivals = [(1000, 10_300_000), (2000, 11_200_000), (3000, 12_000_000)]  # 3000 was never written
    pauses = bench.Pauses([(11_100_000, 11_150_000)])
    every = bench.latencies(arrivals, written, "daemon", range(0, 10_000))
    clear = bench.latencies(arrivals, written, "daemon", range(0, 10_000), pauses)
    assert every == [(1000, 0.3), (2000, 0.2)]
    assert clear == [(1000, 0.3)]


def test_the_collector_finds_seq_and_time_of_real_stream_lines_across_reads(bench):
    lines = b"".join(
        wire.encode_orientation(Orientation(t_us=t, device="bench", q=(1.0, 0.0, 0.0, 0.0), dragging=True,
                                            arc=((0.0, 0.0, 1.0), (0.0, 0.6, 0.8))), seq)
        for seq, t in ((0, 5), (1, 1_234_567), (2, 4_000_000_001)))
    other = json.dumps({"type": "ok", "cmd": "subscribe", "devices": ["bench"]}).encode() + b"\n"
    data = other + lines
    buf = bytearray()
    got = []
    for i in range(0, len(data), 37):  # any chunking
        got += bench.parse_lines(buf, data[i:i + 37])
    assert got == [1_234_567, 4_000_000_001]  # seq 0 (the state at subscribe) is not a report
    assert buf == b""


def test_what_the_daemon_adds_counts_only_reports_clear_of_pauses_in_both(bench):
    floor = [(1, 0.10), (1, 0.12), (2, 0.10), (2, 0.11), (3, 0.10), (3, 0.10)]
    daemon = [(1, 0.30), (1, 0.32), (2, 5.00), (2, 0.20), (3, 0.25), (3, 0.26)]
    floor_clear = [s for s in floor if s[0] != 3]  # one of report 3's relay deliveries met a pause
    daemon_clear = [s for s in daemon if s != (2, 5.00)]  # and one of report 2's daemon deliveries
    added = bench.added_per_report(floor, daemon, floor_clear, daemon_clear)
    assert added == [pytest.approx(0.32 - 0.12)]
