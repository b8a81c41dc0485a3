"""Golden replays (gpsfake-style): committed captures over a real pty through the real reader.

Regenerate after an intended change: ``.venv/bin/python -m tests.golden_serial --regen``
(see tests/helpers/golden_serial.py), then review the diff of tests/data/serial/.
"""

from __future__ import annotations

import pytest
from helpers.golden_serial import DATA, RECIPES, expected_text, recipe_firmware, replay

from firmware_sim.capture import read_capture


@pytest.mark.parametrize("name", RECIPES)
def test_replay_matches_the_committed_output(name, tmp_path):
    got = expected_text(name, replay(read_capture(DATA / f"{name}.bin"), tmp_path))
    want = (DATA / f"{name}.expected").read_text()
    assert got.splitlines() == want.splitlines()


@pytest.mark.parametrize("name", RECIPES)
def test_capture_is_what_the_recipe_produces_and_counts_agree(name):
    fw = recipe_firmware(name)
    assert fw.stream() == read_capture(DATA / f"{name}.bin"), "simulator output changed: regenerate"
    lines = (DATA / f"{name}.expected").read_text().splitlines()
    counters = dict(item.split("=") for item in lines[-1].split()[1:])
    assert {k: int(counters[k]) for k in fw.expected} == fw.expected
    assert sum(line.startswith("report ") for line in lines) == len(fw.delivered)
