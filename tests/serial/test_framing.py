"""The serial framing codec: doc test vectors, COBS, CRC, sequence tracking, limits, fuzz.

The test vectors are parsed out of docs/serial-protocol.md so the document and
the code cannot drift apart.
"""

from __future__ import annotations

import random
import re
import tracemalloc
import zlib
from pathlib import Path

import pytest
from hypothesis import given, settings
from cobs import cobs as reference_cobs
from hypothesis import strategies as st

from arcball_hid.errors import FrameError
from arcball_hid.framing import (
    MIN_FRAME,
    BadFrame,
    Decoder,
    DescriptorRequest,
    Encoder,
    FrameType,
    Hello,
    InputReport,
    SequenceTracker,
    TimeUnwrapper,
    cobs_decode,
    cobs_encode,
    encode_frame,
    frame_payload,
    hello_body,
    parse_frame,
)

DOC = Path(__file__).resolve().parents[2] / "docs" / "serial-protocol.md"


def doc_vectors() -> list[dict[str, str]]:
    """Each ```vector block of the protocol document as {key: value}, continuation lines joined."""
    vectors = []
    for block in re.findall(r"```vector\n(.*?)```", DOC.read_text(), re.S):
        fields: dict[str, str] = {}
        key = None
        for line in block.splitlines():
            if line[:1].isspace() and key is not None:
                fields[key] += " " + line.strip()
            else:
                key, _, value = line.partition(" ")
                fields[key] = value.strip()
        vectors.append(fields)
    return vectors


VECTORS = doc_vectors()


def test_the_document_has_the_promised_vectors():
    assert [v["name"] for v in VECTORS] == ["hello", "get-descriptor", "input-report", "input-report-wrap"]


@pytest.mark.parametrize("vector", VECTORS, ids=lambda v: v["name"])
def test_doc_vector_encodes_to_its_wire_bytes(vector):
    body = bytes.fromhex(vector["body"])
    if vector["type"] == "HELLO":
        assert hello_body(bytes.fromhex(vector["descriptor"]), vector["device_name"],
                          int(vector["vendor_id"], 16), int(vector["product_id"], 16)) == body
    frame_type = FrameType[vector["type"]]
    seq, t_us = int(vector["seq"]), int(vector["t_us"])
    assert frame_payload(frame_type, seq, t_us, body) == bytes.fromhex(vector["frame"])
    assert encode_frame(frame_type, seq, t_us, body) == bytes.fromhex(vector["wire"])


@pytest.mark.parametrize("vector", VECTORS, ids=lambda v: v["name"])
def test_doc_vector_decodes_to_its_fields(vector):
    wire = bytes.fromhex(vector["wire"])
    assert cobs_decode(wire[:-1]) == bytes.fromhex(vector["frame"])
    # The host's request is read by a device's decoder: each side reads only its direction.
    direction = "host_to_device" if vector["type"] == "GET_DESCRIPTOR" else "device_to_host"
    decoder = Decoder(direction=direction)
    decoder.receive_data(wire)
    (event,) = decoder.events_received()
    assert (event.seq, event.t_us) == (int(vector["seq"]), int(vector["t_us"]))
    if vector["type"] == "HELLO":
        assert isinstance(event, Hello)
        assert event.descriptor == bytes.fromhex(vector["descriptor"])
        assert event.name == vector["device_name"]
        assert (event.vendor_id, event.product_id) == (int(vector["vendor_id"], 16), int(vector["product_id"], 16))
    elif vector["type"] == "INPUT_REPORT":
        assert isinstance(event, InputReport)
        assert event.data == bytes.fromhex(vector["body"])
    else:
        assert isinstance(event, DescriptorRequest)
    assert decoder.counters["frames_ok"] == 1
    assert decoder.counters["bytes_skipped"] == 0


def test_doc_crc_check_value():
    # The document promises zlib's CRC-32; this is its standard check value.
    assert zlib.crc32(b"123456789") == 0xCBF43926


def test_wrap_vector_is_followed_by_seq_zero_without_loss():
    enc = Encoder(first_seq=0xFFFFFFFE)
    decoder = Decoder()
    for t in (0xFFFFFF00, 0xFFFFFFF0, 0x10):  # t_us wraps too
        decoder.receive_data(enc.input_report(t, b"\x01"))
    events = decoder.events_received()
    assert [e.seq for e in events] == [0xFFFFFFFE, 0xFFFFFFFF, 0]
    assert [e.t_us for e in events] == [0xFFFFFF00, 0xFFFFFFF0, 0x1_0000_0010]
    assert decoder.counters["lost"] == 0


# -- COBS ----------------------------------------------------------------------
@pytest.mark.parametrize("data, encoded", [
    (b"", b"\x01"),
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255))),
    (bytes(range(1, 255)) + b"\x00", b"\xff" + bytes(range(1, 255)) + b"\x01\x01"),
])
def test_cobs_known_encodings(data, encoded):
    # Wikipedia's COBS examples (minimal encoding: no code byte after a final full block).
    assert cobs_encode(data) == encoded
    assert cobs_decode(encoded) == data


def test_cobs_decoder_accepts_the_redundant_final_code_too():
    assert cobs_decode(b"\xff" + bytes(range(1, 255)) + b"\x01") == bytes(range(1, 255))


@given(st.binary(max_size=1200))
def test_cobs_round_trip_and_no_zero(data):
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert len(encoded) <= len(data) + len(data) // 254 + 1
    assert cobs_decode(encoded) == data


@given(st.one_of(st.binary(max_size=1200),
                 st.lists(st.sampled_from([b"\x00", b"\x01" * 253, b"\x02" * 254, b"\x03"]),
                          max_size=8).map(b"".join)))
def test_cobs_agrees_with_the_reference_c_implementation(data):
    """Differential test against the ``cobs`` package (C extension), incl. 254-byte block edges."""
    assert cobs_encode(data) == reference_cobs.encode(data)
    assert cobs_decode(reference_cobs.encode(data)) == data


@pytest.mark.parametrize("bad", [b"\x00", b"\x05\x11", b"\x03\x11\x00"])
def test_cobs_decode_rejects(bad):
    with pytest.raises(FrameError):
        cobs_decode(bad)


# -- strict parse ---------------------------------------------------------------
def test_parse_frame_round_trips_every_type():
    desc = bytes([0x05, 0x01, 0x09, 0x02, 0xA1, 0x01, 0xC0])
    for payload, expected in [
        (frame_payload(FrameType.HELLO, 7, 9, hello_body(desc, "knob", 1, 2)), Hello(7, 9, desc, "knob", 1, 2)),
        (frame_payload(FrameType.INPUT_REPORT, 8, 10, b"\x00\x01"), InputReport(8, 10, b"\x00\x01")),
        (frame_payload(FrameType.GET_DESCRIPTOR, 9, 11), DescriptorRequest(9, 11)),
    ]:
        assert parse_frame(payload) == expected


@pytest.mark.parametrize("payload, message", [
    (b"\x01\x02", "too short"),
    (frame_payload(FrameType.INPUT_REPORT, 1, 1, b"x")[:-1] + b"\x00", "CRC"),
])
def test_parse_frame_rejects_damage(payload, message):
    with pytest.raises(FrameError, match=message):
        parse_frame(payload)


def test_other_version_and_unknown_type_are_unsupported_not_corrupt():
    head = bytes([2, 0x02]) + bytes(8) + b"abc"
    other_version = head + zlib.crc32(head).to_bytes(4, "little")
    decoder = Decoder()
    decoder.receive_data(cobs_encode(other_version) + b"\x00")
    decoder.receive_data(encode_frame(0x7E, 0, 0, b""))
    events = decoder.events_received()
    assert all(isinstance(e, BadFrame) for e in events) and len(events) == 2
    assert decoder.counters["unsupported"] == 2
    assert decoder.counters["corrupt"] == 0


def test_hello_limits():
    with pytest.raises(FrameError, match="name"):
        hello_body(b"", "x" * 64)
    long_desc_len_lie = frame_payload(FrameType.HELLO, 0, 0, hello_body(b"\x05\x01")[:-1])
    with pytest.raises(FrameError, match="descriptor length"):
        parse_frame(long_desc_len_lie)


# -- decoder behaviour ------------------------------------------------------------
def _stream(n: int, first_seq: int = 0) -> tuple[bytes, list[InputReport]]:
    enc = Encoder(first_seq)
    frames = [InputReport(first_seq + i, 1000 * i, bytes([i % 256, 0, (i * 7) % 256])) for i in range(n)]
    return b"".join(enc.input_report(f.t_us, f.data) for f in frames), frames


@given(st.lists(st.integers(min_value=1, max_value=50), max_size=40))
def test_any_chunking_gives_the_same_events(cuts):
    wire, frames = _stream(30)
    decoder = Decoder()
    pos = 0
    for cut in cuts:
        decoder.receive_data(wire[pos:pos + cut])
        pos += cut
    decoder.receive_data(wire[pos:])
    assert decoder.events_received() == frames
    assert decoder.counters["frames_ok"] == 30
    assert decoder.counters["bytes"] == len(wire)


def test_garbage_before_a_delimiter_costs_only_itself():
    wire, frames = _stream(3)
    decoder = Decoder()
    decoder.receive_data(b"\x00\x00" + b"\x13\x37\xee" + b"\x00" + wire)
    events = decoder.events_received()
    assert [e for e in events if isinstance(e, InputReport)] == frames
    assert decoder.counters["corrupt"] == 1
    assert decoder.counters["bytes_skipped"] == 2 + 3 + 1


def test_oversize_chunk_is_dropped_to_the_next_delimiter():
    wire, frames = _stream(2)
    decoder = Decoder(max_frame=64)
    decoder.receive_data(b"\x05" * 50)
    decoder.receive_data(b"\x05" * 50)  # over the limit now: buffering stops
    decoder.receive_data(b"\x05" * 10 + b"\x00" + wire)
    assert [e for e in decoder.events_received() if isinstance(e, InputReport)] == frames
    assert decoder.counters["oversize"] == 1
    assert decoder.counters["corrupt"] == 1
    assert decoder.counters["bytes_skipped"] == 111


def test_decoder_limits_are_validated():
    with pytest.raises(ValueError):
        Decoder(max_frame=4)


def test_lost_duplicated_reordered_counted_and_late_frames_delivered():
    enc = Encoder()
    frames = [enc.input_report(i, bytes([i])) for i in range(10)]
    order = [0, 1, 3, 2, 2, 4, 7, 8, 8, 9]  # 2/3 swapped, 2 and 8 twice, 5 and 6 lost
    decoder = Decoder()
    decoder.receive_data(b"".join(frames[i] for i in order))
    events = decoder.events_received()
    assert [e.seq for e in events] == [0, 1, 3, 2, 4, 7, 8, 9]
    assert [e.late for e in events] == [False, False, False, True, False, False, False, False]
    assert [e.lost_before for e in events] == [0, 0, 1, 0, 0, 2, 0, 0]
    c = decoder.counters
    assert (c["lost"], c["duplicated"], c["reordered"], c["frames_ok"]) == (2, 2, 1, 8)


def test_sequence_tracker_window_and_resync():
    tracker = SequenceTracker(window=8)
    assert tracker.observe(100) == ("new", 0)
    assert tracker.observe(110) == ("new", 9)
    assert tracker.observe(103) == ("late", 0)  # 7 back: inside the window
    assert tracker.observe(102) == ("resync", 0)  # 8 back: the device restarted
    assert tracker.observe(103) == ("new", 0)
    assert (tracker.lost, tracker.reordered, tracker.resyncs) == (8, 1, 1)


def test_sequence_tracker_jumping_far_ahead_builds_no_huge_integer():
    tracker = SequenceTracker(window=64)
    tracker.observe(5)
    tracemalloc.start()
    try:
        assert tracker.observe(5 + 2**31 - 1) == ("new", 2**31 - 2)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 64 * 1024, f"{peak} bytes for one frame"
    assert tracker.observe(5 + 2**31 - 2) == ("late", 0)  # the window below the new highest is intact


def test_time_unwrapper_allows_small_backward_steps():
    unwrap = TimeUnwrapper()
    assert [unwrap.unwrap(t) for t in (10, 5, 0xFFFFFFF0, 20)] == [10, 5, -16, 20]


# -- fuzz -------------------------------------------------------------------------
def _fuzz_case(rng: random.Random, sent: list[tuple[int, bytes]]) -> bytes:
    """Valid frames (recorded in ``sent``) mixed with flips, cuts and random bytes."""
    enc = Encoder(rng.randrange(1 << 32))
    out = bytearray()
    for _ in range(rng.randrange(1, 12)):
        roll = rng.random()
        data = rng.randbytes(rng.randrange(0, 12))
        frame = enc.input_report(rng.randrange(1 << 32), data)
        sent.append(((enc.seq - 1) % (1 << 32), data))
        if roll < 0.2:
            frame = bytearray(frame)
            frame[rng.randrange(len(frame) - 1)] ^= rng.randrange(1, 256)
        elif roll < 0.3:
            frame = frame[: rng.randrange(len(frame))]
        elif roll < 0.4:
            out += rng.randbytes(rng.randrange(1, 40))
        out += frame
    return bytes(out)


def _check_no_phantom(wire: bytes, sent: list[tuple[int, bytes]], split: int) -> None:
    decoder = Decoder(max_frame=256)
    decoder.receive_data(wire[:split])
    decoder.receive_data(wire[split:])
    for event in decoder.events_received():
        if isinstance(event, InputReport):
            assert (event.seq, event.data) in sent, "decoder produced a frame that was not sent"
        else:
            # Random bytes never pass as a HELLO or request: none were sent.
            assert isinstance(event, BadFrame)
    assert decoder.counters["frames_ok"] + decoder.counters["duplicated"] <= len(sent)


@given(st.binary(max_size=2000), st.integers(min_value=0, max_value=2000))
def test_fuzz_arbitrary_bytes_never_raise_nor_invent_frames(data, split):
    _check_no_phantom(data, [], split)


# The damage comes from a random.Random seeded by one drawn integer, not from st.randoms():
# that one makes every call the test body makes a choice of hypothesis's own, so the shape of
# a case's choices is the body's control flow (how many frames, which damage, their lengths),
# and the soak run of it failed with FlakyStrategyDefinition on a replay.  Drawn this way a
# case is two choices of fixed kinds, a seed and a prefix, and a seed always gives the same case.
SEEDS = st.integers(min_value=0, max_value=2**64 - 1)


@given(SEEDS, st.binary(max_size=64))
def test_fuzz_damaged_streams_yield_only_sent_frames(seed, prefix):
    rng = random.Random(seed)
    sent: list[tuple[int, bytes]] = []
    wire = prefix + _fuzz_case(rng, sent)
    _check_no_phantom(wire, sent, rng.randrange(len(wire) + 1))


def test_minimum_frame_is_fourteen_bytes():
    assert MIN_FRAME == 14


@pytest.mark.soak
@settings(max_examples=5000, deadline=None)
@given(SEEDS, st.binary(max_size=512))
def test_soak_fuzz_damaged_streams(seed, prefix):
    rng = random.Random(seed)
    sent: list[tuple[int, bytes]] = []
    wire = prefix + _fuzz_case(rng, sent) + _fuzz_case(rng, sent)
    _check_no_phantom(wire, sent, rng.randrange(len(wire) + 1))
