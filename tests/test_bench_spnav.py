"""bench_spnav's placement of libspnav events in device time (docs/benchmarks.md quotes figures on it)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

BENCH = Path(__file__).resolve().parent.parent / "bench" / "bench_spnav.py"


def test_events_are_placed_by_the_sum_of_their_periods_and_only_moving_ones_count():
    spec = importlib.util.spec_from_file_location("bench_spnav", BENCH)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    lines = ["100 1 1 5",       # the first: one ms after the first orientation (the anchor)
             "200 1 1 7",
             "250 2 0 0",       # a button event: no period
             "300 1 3 -1",      # merged three reports: it counts for the newest
             "400 1 0 0"]       # a zero event: not a delivery of a report
    assert bench.spnav_arrivals(lines, 9_999) == [(10_000_000, 100), (10_001_000, 200), (10_004_000, 300)]
