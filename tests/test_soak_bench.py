"""bench/soak.py: its verdict rules on made-up samples (default tier), and the 60 s soak itself (-m soak)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench" / "soak.py"


@pytest.fixture(scope="module")
def soak():
    spec = importlib.util.spec_from_file_location("bench_soak", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_soak"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def samples(n: int = 60, rss=lambda i: 40.0, fds=lambda i: 17, lat=lambda i: 1.0, messages=lambda i: 900,
            rate: int = 1000) -> list[dict]:
    return [{"t_s": float(i + 1), "rss_mib": rss(i), "fds": fds(i), "cpu_pct": 20.0, "get_ms": 0.5,
             "lat_p50_ms": lat(i) / 2, "lat_p99_ms": lat(i), "messages": messages(i), "frames_ok": rate * (i + 1),
             "lost": 0, "corrupt": 0} for i in range(n)]


def test_a_steady_run_passes(soak):
    assert soak.verdict(samples(fds=lambda i: 17 + (i % 7 == 0)), 1000, []) == []


def test_a_state_write_caught_late_only_is_not_a_leak(soak):
    # Run 3 of the soak tier: 24 descriptors in every early sample, a write's two caught late.
    assert soak.verdict(samples(fds=lambda i: 26 if i == 55 else 24), 1000, []) == []


@pytest.mark.parametrize("broken, words", [
    (dict(rss=lambda i: 40.0 + 0.2 * i), "RSS grew"),
    (dict(fds=lambda i: 17 + i // 10), "descriptors grew"),
    (dict(fds=lambda i: 17 + 3 * (i == 55)), "descriptors grew"),  # more at once than a state write holds
    (dict(lat=lambda i: 1.0 + i), "latency p99 grew"),
    (dict(messages=lambda i: 0 if 30 <= i < 36 else 900), "no message"),
])
def test_each_rule_fails_a_run_that_breaks_it(soak, broken, words):
    fails = soak.verdict(samples(**broken), 1000, [])
    assert any(words in f for f in fails), fails


def test_a_run_too_short_to_judge_fails(soak):
    assert soak.verdict(samples(n=12), 1000, []) != []


@pytest.mark.soak
def test_soak_one_minute_on_the_simulator(tmp_path):
    proc = subprocess.run([sys.executable, str(BENCH), "--minutes", "1", "--rate", "250", "--csv", str(tmp_path / "s.csv")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "verdict: PASS" in proc.stdout
