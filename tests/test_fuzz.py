"""The default tier's slice of bench/fuzz.py: every registered target, a bounded seeded run.

The million-input runs are ``bench/fuzz.py`` (docs/reliability.md has their
figures).  Here each target gets its ``ci_inputs`` generated inputs from a
fixed seed (the same inputs every run, so a failure here reproduces with the
command it prints), and every file of its corpus in tests/data/corpus/ is
replayed as it is (inputs a fuzzer once found stay fixed).  A target added to
bench/fuzz.py is picked up here by itself.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "bench" / "fuzz.py"
CI_SEED = 11


def _load():
    spec = importlib.util.spec_from_file_location("bench_fuzz", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_fuzz"] = module
    spec.loader.exec_module(module)
    return module


fuzz = _load()


@pytest.mark.parametrize("name", list(fuzz.TARGETS))
def test_a_bounded_seeded_slice_finds_nothing(name):
    t = fuzz.TARGETS[name]
    result = fuzz.run_target(t, t.ci_inputs, CI_SEED, time_limit=5.0, mem_every=50)
    assert result.failures == []
    assert result.inputs == t.ci_inputs
    assert result.peak_kib > 0  # memory was traced, not skipped


@pytest.mark.parametrize("name", list(fuzz.TARGETS))
def test_every_corpus_file_runs_clean(name):
    t = fuzz.TARGETS[name]
    files = sorted((fuzz.CORPUS / t.corpus).glob("*"))
    assert files, f"tests/data/corpus/{t.corpus}/ is empty: run bench/fuzz.py --write-seeds"
    for path in files:
        exc = fuzz._call(t, path.read_bytes()[: fuzz.MAX_INPUT], 5.0)
        assert exc is None, f"{path.name}: {type(exc).__name__}: {exc}"


def test_inputs_are_reproducible_from_the_seed():
    t = fuzz.TARGETS["framing"]
    corpus = fuzz.load_corpus(t)
    assert [fuzz.make_input(t, corpus, 5, i) for i in range(50)] == [fuzz.make_input(t, corpus, 5, i) for i in range(50)]
    assert fuzz.make_input(t, corpus, 5, 3) != fuzz.make_input(t, corpus, 6, 3)


def test_an_undocumented_exception_and_a_hang_are_failures(tmp_path, monkeypatch):
    """The harness itself: a target that raises what it does not document, or never returns, fails."""
    monkeypatch.setattr(fuzz, "FAILURES", tmp_path)

    def crashes(data: bytes) -> None:
        if len(data) % 2:
            raise KeyError("found")

    def hangs(data: bytes) -> None:
        spins = 0
        while True:  # a target that never returns: the per-input CPU bound must stop it
            spins += 1

    bad = fuzz.Target("crashes", crashes, (), "framing")
    result = fuzz.run_target(bad, 40, 1, max_failures=2)
    assert len(result.failures) == 2 and "KeyError" in result.failures[0] and "--reproduce" in result.failures[0]
    assert len(list(tmp_path.iterdir())) == 2  # each failing input saved
    slow = fuzz.Target("hangs", hangs, (), "framing")
    result = fuzz.run_target(slow, 1, 1, time_limit=0.2)
    assert len(result.failures) == 1 and "Hang" in result.failures[0]


def test_the_atheris_engine_runs_a_target_under_coverage_and_the_coverage_grows(tmp_path):
    """``--engine atheris`` (libFuzzer in a child process, the target's modules instrumented):
    a short run executes what it was asked, from the corpus, and finds new edges."""
    result = fuzz.run_atheris(fuzz.TARGETS["framing"], 400, time_limit=5.0, work=tmp_path)
    assert result.failures == [] and result.exit_status == 0
    assert result.inputs == 400
    first, last = result.growth[0], result.growth[-1]
    assert last[1] > first[1] and last[2] > first[2]  # cov (edges) and ft (features) grew
    assert 0 < result.setup_cpu_seconds < result.cpu_seconds
    assert any(tmp_path.iterdir())  # what it added to the corpus, outside the repository


def test_the_atheris_engine_saves_a_failing_input_with_the_command_that_reruns_it(tmp_path):
    """The same rules as the own engine: an input over the CPU bound (here every input: the
    bound is 10 microseconds) is a failure, saved where --reproduce runs it."""
    result = fuzz.run_atheris(fuzz.TARGETS["output_url"], 100, time_limit=0.00001, work=tmp_path)
    assert result.exit_status != 0
    saved = [f for f in result.failures if "--reproduce" in f]
    assert saved and "Hang" in saved[0]
    path = fuzz.ROOT / saved[0].split("saved ", 1)[1].split(";", 1)[0]
    try:
        assert path.is_file() and path.stat().st_size <= fuzz.MAX_INPUT
    finally:
        path.unlink()
        for artifact in fuzz.FAILURES.glob("atheris-output_url-*"):  # libFuzzer's own copy
            artifact.unlink()
