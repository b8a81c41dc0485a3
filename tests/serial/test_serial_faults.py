"""Every fault firmware_sim can inject, over a real pty read by the real serial source.

For each fault the reader's counters must equal what the injector did
(``Firmware.injected``, and the exact ``Firmware.expected`` derived from the
provenance of every byte), and every report delivered must be byte-identical
to the one the firmware generated for that sequence number: no corrupted frame
is ever accepted.
"""

from __future__ import annotations

import pytest
from helpers.serial_pty import run_firmware

from firmware_sim import Faults, Firmware, Trackball, gestures

INJECTED_NAME = {"drop": "dropped", "duplicate": "duplicated", "reorder": "reordered", "corrupt": "corrupted",
                 "insert": "inserted", "truncate": "truncated", "garbage": "garbage_bursts",
                 "jitter": "jittered", "timestamp_jitter": "timestamp_jittered", "stall": "stalls",
                 "vanish": "vanishes"}

CASES = {
    "drop": Faults(seed=1, drop=0.08),
    "duplicate": Faults(seed=2, duplicate=0.08),
    "reorder": Faults(seed=3, reorder=0.08),
    "corrupt": Faults(seed=4, corrupt=0.08),
    "insert": Faults(seed=5, insert=0.08),
    "truncate": Faults(seed=6, truncate=0.08),
    "garbage": Faults(seed=7, garbage=0.08, garbage_max=64),
    "jitter": Faults(seed=8, jitter=0.2, jitter_counts=3),
    "quantize": Faults(seed=9, quantize=8),
    "timestamp_jitter": Faults(seed=10, timestamp_jitter=0.2, timestamp_jitter_us=200),
    "stall": Faults(seed=11, stall=0.006, stall_ms=40),
    "vanish": Faults(seed=12, vanish=0.004, vanish_ms=60),
    "everything": Faults(seed=13, drop=0.03, duplicate=0.03, reorder=0.03, corrupt=0.03, insert=0.03,
                         truncate=0.03, garbage=0.03, jitter=0.05, quantize=2, timestamp_jitter=0.05,
                         stall=0.004, vanish=0.006),
}


def assert_exact(fw: Firmware, run) -> None:
    # A reader that never got every report times out rather than failing: say so, or the diff misleads.
    stop = "" if run.finished else f"timed out with {len(run.reports)} of {len(fw.delivered)} reports; "
    assert {k: run.counters[k] for k in fw.expected} == fw.expected, f"{stop}counters (left) != expected (right)"
    assert len(run.reports) == len(fw.delivered)
    for report, seq in zip(run.reports, fw.delivered, strict=True):
        i = fw.truth.index_of(seq)
        assert report.data == fw.truth.reports[i], f"report seq {seq} is not what was sent"
        assert report.t_us == fw.truth.sent_t_us[i]


@pytest.mark.parametrize("name", CASES)
def test_fault_over_a_pty_is_counted_exactly(name, tmp_path):
    faults = CASES[name]
    fw = Firmware(Trackball(), gestures.make("random_walk", 1000, seed=4, duration_s=0.8), faults)
    run = run_firmware(fw, tmp_path)
    assert_exact(fw, run)
    c, inj = run.counters, fw.injected
    if name in INJECTED_NAME:
        assert inj[INJECTED_NAME[name]] >= 2, "the fault must actually have been injected"
    if name == "everything":
        assert all(inj[INJECTED_NAME[f]] >= 1 for f in INJECTED_NAME), inj
    if name == "drop":
        assert c["lost"] == inj["dropped"] and c["corrupt"] == 0
    elif name == "duplicate":
        assert c["duplicated"] == inj["duplicated"] and c["lost"] == 0
    elif name == "reorder":
        assert c["reordered"] == inj["reordered"] and c["lost"] == 0
    elif name in ("corrupt", "insert", "truncate"):
        assert c["corrupt"] == c["lost"] == inj[INJECTED_NAME[name]]
    elif name == "garbage":
        assert c["bytes_skipped"] >= inj["garbage_bytes"] and c["corrupt"] >= 1
    elif name in ("jitter", "quantize"):
        # The link is clean; the *measurement* differs from the truth, and the reader shows exactly it.
        assert c["lost"] == c["corrupt"] == 0
        assert fw.truth.reported[-1] != fw.truth.counts[-1] or inj["quantized"] or inj["jittered"]
        assert inj["jittered" if name == "jitter" else "quantized"] > 10
    elif name == "timestamp_jitter":
        moved = sum(r.t_us != fw.truth.t_us[fw.truth.index_of(s)]
                    for r, s in zip(run.reports, fw.delivered, strict=True))
        assert moved == inj["timestamp_jittered"]
    elif name == "stall":
        assert run.ticks_while_stalled > 0, "the asyncio loop was blocked during a stall"
        assert c["lost"] == 0
    if name in ("vanish", "everything"):
        assert len(run.connected) == inj["vanishes"] + 1 == c["connects"]
        assert c["disconnects"] == inj["vanishes"]
        # After each reopen the reader asked for the descriptor again and got it.
        assert inj["hello_requests"] >= inj["vanishes"] + 1
        assert all(conn.info.report_descriptor == fw.model.descriptor for conn in run.connected)


@pytest.mark.soak
@pytest.mark.parametrize("seed", range(30))
def test_soak_every_fault_at_once_many_seeds(seed, tmp_path):
    faults = Faults(seed=100 + seed, drop=0.03, duplicate=0.03, reorder=0.03, corrupt=0.03, insert=0.03,
                    truncate=0.03, garbage=0.03, jitter=0.05, quantize=2, timestamp_jitter=0.05,
                    stall=0.002, vanish=0.002)
    fw = Firmware(Trackball(), gestures.make("random_walk", 8000, seed=seed, duration_s=0.5), faults)
    assert_exact(fw, run_firmware(fw, tmp_path, timeout=60))
