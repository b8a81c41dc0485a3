"""COBS decoding of damaged chunks: ``framing.cobs_decode`` against the ``cobs`` C extension.

``cobs_decode`` has an in-place fast path (frames without 254-byte runs, i.e.
every input report) and a block-by-block walk for the rest; on any zero-free
input, valid or damaged, both must decode what the reference decodes and
refuse what it refuses.
"""

from __future__ import annotations

import pytest
from cobs import cobs as reference_cobs
from hypothesis import given
from hypothesis import strategies as st

from arcball_hid.errors import FrameError
from arcball_hid.framing import cobs_decode

zero_free = st.binary(max_size=600).map(lambda b: b.replace(b"\x00", b"\x01"))
with_full_blocks = st.lists(st.sampled_from([b"\xff" + b"\x07" * 254, b"\x03\x01\x02", b"\x02\x09", b"\x05"]),
                            max_size=6).map(b"".join)


@given(st.one_of(zero_free, with_full_blocks))
def test_cobs_decode_of_any_zero_free_bytes_agrees_with_the_reference(data):
    try:
        expected = reference_cobs.decode(data)
    except reference_cobs.DecodeError:
        with pytest.raises(FrameError):
            cobs_decode(data)
    else:
        assert cobs_decode(data) == expected
