"""fields.py: bit extraction, insertion, two's complement and scaling, round trips."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from arcball_hid.hidspec.fields import extract, extract_column, insert, logical_to_physical, twos_complement


@given(st.integers(0, 40), st.integers(1, 32), st.booleans(), st.data())
def test_insert_then_extract_round_trips(offset, size, signed, data):
    low, high = (-(1 << (size - 1)), (1 << (size - 1)) - 1) if signed else (0, (1 << size) - 1)
    value = data.draw(st.integers(low, high))
    background = data.draw(st.binary(min_size=(offset + size + 7) // 8 + 1, max_size=12))
    buf = bytearray(background)
    insert(buf, offset, size, value)
    assert extract(bytes(buf), offset, size, signed) == value
    # the bits around the field are untouched
    mask = ((1 << size) - 1) << offset
    assert int.from_bytes(buf, "little") & ~mask == int.from_bytes(background, "little") & ~mask


@given(st.lists(st.binary(min_size=6, max_size=6), min_size=1, max_size=20), st.integers(0, 16), st.integers(1, 32), st.booleans())
def test_extract_column_equals_extract_per_row(rows, offset, size, signed):
    matrix = np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(len(rows), 6)
    column = extract_column(matrix, offset, size, signed)
    assert column.tolist() == [extract(r, offset, size, signed) for r in rows]


def test_twos_complement_and_edges():
    assert twos_complement(0xFF, 8) == -1
    assert twos_complement(0x7F, 8) == 127
    assert twos_complement(1, 1) == -1
    assert extract(b"\x00", 0, 0) == 0
    with pytest.raises(ValueError, match="beyond a 1-byte report"):
        extract(b"\x00", 4, 8)


def test_logical_to_physical():
    assert logical_to_physical(32767, 0, 32767, 0, 200) == 200
    assert logical_to_physical(5, -127, 127, 0, 0) == 5.0  # physical 0/0 = logical
