"""``arcball-hid demo``: the README quick start's first command.

Runs the real command in a subprocess (``python -m arcball_hid demo``, the same
entry point as the ``arcball-hid`` console script) and in-process through
``cli.main`` to check what it prints against the Arcball math.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

from arcball_hid import cli
from arcball_hid.arcball import quat_angle


def _json_rows(capsys, *args):
    assert cli.main(["demo", "--format", "json", *args]) == 0
    return [json.loads(line) for line in capsys.readouterr().out.splitlines()]


def test_demo_command_runs_and_prints_a_table():
    done = subprocess.run(
        [sys.executable, "-m", "arcball_hid", "demo"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("Arcball demo")
    names = {line.split()[0] for line in lines[2:]}
    assert names == {"right", "loop", "constrained", "detent", "wrap"}


def test_demo_json_lines_show_the_papers_behaviour(capsys):
    rows = _json_rows(capsys)
    by = {}
    for row in rows:
        by.setdefault(row["drag"], []).append(row)
        assert len(row["q"]) == 4 and all(math.isfinite(c) for c in row["q"])
        assert math.isclose(math.sqrt(sum(c * c for c in row["q"])), 1.0, rel_tol=1e-8)
    # Centre to rim: 180 degrees.
    assert math.isclose(by["right"][-1]["net_deg"], 180.0, abs_tol=1e-6)
    # Closed loop: back to the start orientation.
    assert by["loop"][-1]["net_deg"] < 1e-6
    assert quat_angle(by["loop"][0]["q"], by["loop"][-1]["q"]) < 1e-8
    # Constrained: one view axis for the whole drag.
    axes = {tuple(r["axis"]) for r in by["constrained"]}
    assert len(axes) == 1 and axes.pop() in {(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)}
    # Detents: net angles are multiples of 15 degrees.
    for r in by["detent"]:
        assert abs(r["net_deg"] / 15.0 - round(r["net_deg"] / 15.0)) < 1e-6
    # Wrap: three radii straight out turn 540 degrees, in small steps.
    assert math.isclose(by["wrap"][-1]["turned_deg"], 540.0, abs_tol=1e-3)


def test_demo_rejects_bad_steps(capsys):
    assert cli.main(["demo", "--steps", "0"]) == 2
    assert "--steps" in capsys.readouterr().err


def test_demo_single_drag_with_more_steps(capsys):
    rows = _json_rows(capsys, "--drag", "right", "--steps", "50")
    assert [r["drag"] for r in rows] == ["right"] * 51
    assert rows[0]["q"] == [1.0, 0.0, 0.0, 0.0]
