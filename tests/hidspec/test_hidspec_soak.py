"""Long fuzz runs of the HID path (``-m soak``; bounded defaults, a minute or so).

Mutated real descriptors and random reports through parser, decoder (one by
one and batched) and the recording reader: only DescriptorError or
RecordingError may come out, counters always add up, batch equals one by one.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
from devices import load_hex, shared_descriptors

from arcball_hid.errors import DescriptorError, RecordingError
from arcball_hid.hidspec.decode import PointerDecoder, buttons_from_mask
from arcball_hid.hidspec.recording import Recording
from arcball_hid.reports import RawReport

pytestmark = pytest.mark.soak

SHARED = [load_hex(p)[0] for p in shared_descriptors()]


def test_mutated_descriptors_and_random_reports():
    rng = random.Random(4)
    decoders = 0
    for _ in range(3000):
        data = bytearray(rng.choice(SHARED))
        for _ in range(rng.randint(1, 4)):
            data[rng.randrange(len(data))] = rng.getrandbits(8)
        try:
            one, batch = PointerDecoder(bytes(data)), PointerDecoder(bytes(data))
        except DescriptorError:
            continue
        decoders += 1
        reports = [bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 12))) for _ in range(40)]
        singles = [one.decode(RawReport(0, r)) for r in reports]
        columns = batch.decode_batch(reports)
        assert one.counters == batch.counters
        c = one.counters
        assert c["decoded"] + c["short"] + c["unknown_id"] + c["ignored"] == c["reports"] == 40
        for i, report in enumerate(singles):
            assert bool(columns["valid"][i]) == (report is not None)
            if report is not None:
                assert buttons_from_mask(columns["buttons"][i]) == report.buttons
    assert decoders > 500


def test_garbage_recordings_raise_recording_error_or_parse():
    rng = random.Random(5)
    base = (f"R: {len(SHARED[0])} {SHARED[0].hex(' ')}\nN: x\nI: 3 1 2\n"
            + "".join(f"E: 000000.{i:06d} 7 01 02 03 04 05 06 07\n" for i in range(50)))
    for _ in range(2000):
        text = bytearray(base.encode())
        for _ in range(rng.randint(1, 10)):
            text[rng.randrange(len(text))] = rng.choice(b"0123456789abcdefEDRNI: .#\n\r\x00\xff")
        try:
            rec = Recording.from_bytes(bytes(text))
        except RecordingError:
            continue
        assert len(rec) + len(rec.warnings) <= 60
        assert np.all(rec.packed.lengths >= 0)
