"""`arcball-hid subscribe` output formats, checked against the transformations package (a peer)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import transformations
from hypothesis import given
from hypothesis import strategies as st

from arcball_hid import wire
from arcball_hid.commands.subscribe import format_message
from arcball_hid.quaternion import euler_xyz
from arcball_hid.quaternion import quat_to_matrix as rotation_matrix

unit_quats = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
    lambda q: math.fsum(c * c for c in q) > 1e-3
).map(lambda q: tuple(c / math.sqrt(math.fsum(v * v for v in q)) for c in q))


@given(unit_quats)
def test_rotation_matrix_matches_transformations(q):
    ours = np.array(rotation_matrix(q))
    theirs = transformations.quaternion_matrix(q)[:3, :3]
    assert np.allclose(ours, theirs, atol=1e-12)


@given(unit_quats)
def test_euler_matches_transformations_sxyz(q):
    ours = np.array(rotation_matrix(q))
    angles = euler_xyz(q)
    back = transformations.euler_matrix(*angles, axes="sxyz")[:3, :3]
    # Angles are not unique at gimbal lock; the rotation is.  Near the lock the roll
    # comes from atan2 of entries ~1e-7, conditioned to ~1e-9 (the peer's own
    # euler_from_quaternion is off by 2.5e-9 at q = (1.1e-7, 0.7071, 0, 0.7071)).
    assert np.allclose(back, ours, atol=1e-7)
    cy = math.hypot(ours[0][0], ours[1][0])
    if cy > 1e-6:
        assert np.allclose(angles, transformations.euler_from_quaternion(q, axes="sxyz"), atol=1e-9)


def test_formats_one_line_each():
    msg = wire.OrientationMessage("ball", 7, 1.5, (math.cos(0.25), math.sin(0.25), 0.0, 0.0), dragging=True,
                                  axis=(1.0, 0.0, 0.0))
    line = format_message(msg, "json")
    assert json.loads(line)["q"] == list(msg.q)
    euler = format_message(msg, "euler").split()
    assert euler[:3] == ["ball", "7", "1.500000"]
    assert float(euler[3]) == pytest.approx(28.648, abs=1e-3)  # 0.5 rad about x
    matrix = format_message(msg, "matrix").split()
    assert len(matrix) == 3 + 9 and float(matrix[3]) == pytest.approx(1.0)
    text = format_message(msg, "text")
    assert "ball" in text and "dragging" in text and "\n" not in text
