"""Sequence tracking at the edges docs/serial-protocol.md 1.6 and 1.7 spell out.

One test per statement of the document: a HELLO restarts tracking (1.5.5), a
host-direction type from the device touches nothing (1.4), a numbered
unsupported frame takes its number, the frame that triggers a resync is
delivered, duplicates' bytes are not skipped bytes; and the clock restarts
with the counter (times continue from the last, never back).
"""

from __future__ import annotations

import pytest

from arcball_hid.framing import (
    SEQ_MOD,
    BadFrame,
    Decoder,
    Encoder,
    FrameType,
    Hello,
    InputReport,
    encode_frame,
    hello_body,
)

DESCRIPTOR = bytes.fromhex("05010902a1010901a10005091901290315002501950375018102c0c0")


def hello(seq: int, t_us: int = 0) -> bytes:
    return encode_frame(FrameType.HELLO, seq, t_us, hello_body(DESCRIPTOR, "dev"))


def report(seq: int, t_us: int = 0, data: bytes = b"\x01\x02\x03") -> bytes:
    return encode_frame(FrameType.INPUT_REPORT, seq, t_us, data)


def counts(decoder: Decoder, *names: str) -> tuple[int, ...]:
    return tuple(decoder.counters[n] for n in names)


@pytest.mark.parametrize("old_highest", [5, 1000, 2**31 - 1, 2**31, 2**31 + 12345, SEQ_MOD - 1])
def test_a_hello_restarts_sequence_tracking(old_highest):
    """A device that restarts its counter announces it with a HELLO (1.5.5): no resync, no loss."""
    decoder = Decoder()
    decoder.receive_data(hello(old_highest - 3) + b"".join(report(s) for s in range(old_highest - 2, old_highest + 1)))
    decoder.receive_data(hello(0) + report(1) + report(2))
    events = decoder.events_received()
    assert [type(e) for e in events] == [Hello, InputReport, InputReport, InputReport, Hello, InputReport, InputReport]
    assert counts(decoder, "lost", "resyncs", "duplicated", "reordered") == (0, 0, 0, 0)
    assert counts(decoder, "hellos", "frames_ok") == (2, 7)
    assert [e.lost_before for e in events if isinstance(e, InputReport)] == [0] * 5


def test_reports_after_a_restarting_hello_are_tracked_from_it():
    """After the restart, a gap is a loss again and a repeat a duplicate: tracking goes on from the HELLO."""
    decoder = Decoder()
    decoder.receive_data(hello(3_000_000_000) + report(3_000_000_001))
    decoder.receive_data(hello(0) + report(1) + report(4) + report(4))
    assert counts(decoder, "lost", "duplicated", "resyncs") == (2, 1, 0)


def test_a_hello_that_continues_the_numbering_still_counts_the_gap_before_it():
    """A HELLO answering a GET_DESCRIPTOR mid-stream carries the next number: frames it skipped are lost,
    and a report from before it that arrives after it is still recognised as late."""
    decoder = Decoder()
    decoder.receive_data(report(10) + report(11) + hello(14) + report(15) + report(13))
    events = decoder.events_received()
    assert counts(decoder, "lost", "reordered", "resyncs") == (1, 1, 0)  # 12 lost, 13 late
    assert [e.late for e in events if isinstance(e, InputReport)] == [False, False, False, True]


def test_a_repeated_hello_with_an_old_number_restarts_instead_of_being_dropped():
    """A device that rebooted quickly sends HELLO 0 while the host's highest is 3: the HELLO and the
    reports after it are delivered, not dropped as duplicates."""
    decoder = Decoder()
    decoder.receive_data(hello(0) + report(1) + report(2) + report(3))
    decoder.receive_data(hello(0) + report(1) + report(2))
    reports = [e for e in decoder.events_received() if isinstance(e, InputReport)]
    assert len(reports) == 5
    assert counts(decoder, "duplicated", "lost", "resyncs", "hellos") == (0, 0, 0, 2)


@pytest.mark.parametrize("frame_type", [0x80, FrameType.GET_DESCRIPTOR, 0x82, 0xC0, 0xFF])
def test_a_host_direction_type_from_the_device_is_unsupported_and_touches_no_sequence(frame_type):
    """An echoing tty sends the host's own GET_DESCRIPTOR (its own counter) back: unsupported, skipped."""
    decoder = Decoder()
    decoder.receive_data(hello(100) + report(101))
    echoed = encode_frame(frame_type, 5000, 0)  # the host's counter, far from the device's
    decoder.receive_data(echoed + report(102) + echoed + report(103))
    events = decoder.events_received()
    assert sum(isinstance(e, BadFrame) for e in events) == 2
    assert [e.seq for e in events if isinstance(e, InputReport)] == [101, 102, 103]
    assert counts(decoder, "unsupported", "lost", "resyncs", "reordered", "duplicated") == (2, 0, 0, 0, 0)
    assert decoder.counters["bytes_skipped"] == 2 * len(echoed)


def test_the_device_side_decoder_accepts_only_host_direction_types():
    """The firmware's decoder (``direction="host_to_device"``) sees GET_DESCRIPTOR; a device's own
    types echoed back to it are unsupported there."""
    decoder = Decoder(track_sequence=False, direction="host_to_device")
    decoder.receive_data(Encoder().descriptor_request(0) + report(7) + hello(8))
    events = decoder.events_received()
    assert [type(e).__name__ for e in events] == ["DescriptorRequest", "BadFrame", "BadFrame"]
    assert decoder.counters["unsupported"] == 2


def test_a_numbered_unsupported_frame_takes_its_number():
    """A CRC-valid version-1 frame of an unknown device type (a newer firmware's) was numbered by the
    device: it is counted unsupported, not lost, and the report after it has no loss before it."""
    decoder = Decoder()
    decoder.receive_data(report(1) + encode_frame(0x7E, 2, 0, b"future") + report(3))
    reports = [e for e in decoder.events_received() if isinstance(e, InputReport)]
    assert [r.lost_before for r in reports] == [0, 0]
    assert counts(decoder, "unsupported", "lost", "frames_ok") == (1, 0, 2)


def test_a_malformed_hello_takes_its_number_but_restarts_nothing():
    bad = encode_frame(FrameType.HELLO, 2, 0, b"\x01\x02")  # body too short
    decoder = Decoder()
    decoder.receive_data(report(1) + bad + report(3) + report(1))
    assert counts(decoder, "unsupported", "lost", "duplicated", "hellos") == (1, 0, 1, 0)


def test_another_version_touches_no_sequence():
    """Its header may mean something else: its number is not trusted, so the gap stays a loss."""
    import zlib
    from arcball_hid.framing import cobs_encode

    head = bytes([2, 0x02]) + (2).to_bytes(4, "little") + bytes(4)
    other = cobs_encode(head + zlib.crc32(head).to_bytes(4, "little")) + b"\x00"
    decoder = Decoder()
    decoder.receive_data(report(1) + other + report(3))
    assert counts(decoder, "unsupported", "lost") == (1, 1)


def test_the_frame_that_triggers_a_resync_is_delivered():
    decoder = Decoder(reorder_window=8)
    decoder.receive_data(report(100) + report(50, data=b"resync") + report(51))
    events = decoder.events_received()
    assert [(e.seq, e.data[:6]) for e in events][1] == (50, b"resync")
    assert [e.seq for e in events] == [100, 50, 51]
    assert counts(decoder, "resyncs", "frames_ok", "lost") == (1, 3, 0)
    assert not events[1].late and events[1].lost_before == 0


def test_duplicates_bytes_are_not_skipped_bytes():
    """A duplicate is a valid frame (it passed COBS and CRC): dropped and counted ``duplicated``,
    its bytes not in ``bytes_skipped``."""
    decoder = Decoder()
    frame = report(1)
    decoder.receive_data(frame + frame + frame)
    assert counts(decoder, "duplicated", "frames_ok", "bytes_skipped", "bytes") == (2, 1, 0, 3 * len(frame))


# -- the clock restarts with the counter (docs/serial-protocol.md 1.6, timestamps) --------

RAN_US = [600_000_000, 2**31 + 5_000_000]  # ran 10 minutes; ran past 2**31 us (a jump back would look ahead)


@pytest.mark.parametrize("ran_us", RAN_US)
def test_times_continue_across_a_restarting_hello(ran_us):
    """A device that restarts (HELLO with a new counter) restarts its clock too: its next
    frames are placed right after the last time, never back by how long it ran, never ahead."""
    decoder = Decoder()
    decoder.receive_data(hello(7, ran_us) + report(8, ran_us + 1000) + report(9, ran_us + 2000))
    decoder.receive_data(hello(0, 0) + report(1, 1000) + report(2, 2500))
    times = [e.t_us for e in decoder.events_received()]
    last = ran_us + 2000
    assert times == [ran_us, ran_us + 1000, last, last, last + 1000, last + 2500]


@pytest.mark.parametrize("ran_us", RAN_US)
def test_times_continue_across_a_resync(ran_us):
    """A restart without a HELLO (the counter jumped back a window or more): the same."""
    decoder = Decoder()
    decoder.receive_data(hello(1000, ran_us) + report(1001, ran_us + 1000))
    decoder.receive_data(report(0, 0) + report(1, 1000))
    assert decoder.counters["resyncs"] == 1
    last = ran_us + 1000
    assert [e.t_us for e in decoder.events_received()] == [ran_us, last, last, last + 1000]


def test_a_hello_that_continues_the_numbering_keeps_the_clock():
    """A HELLO answering a GET_DESCRIPTOR mid-stream is no restart: times unwrap as ever."""
    decoder = Decoder()
    decoder.receive_data(report(1, 5000) + hello(2, 6000) + report(3, 7000))
    assert [e.t_us for e in decoder.events_received()] == [5000, 6000, 7000]


def test_the_pointer_keeps_moving_after_the_device_restarts():
    """Through the HID decoder and the default pipeline (the 1-euro filter on): a drag right
    after a restart turns the ball at once.  (With times back by ten minutes the filter
    held its output still until the new clock caught up.)"""
    from arcball_hid.config import DeviceConfig
    from arcball_hid.hidspec.decode import PointerDecoder
    from arcball_hid.pointer.pipeline import Pipeline
    from arcball_hid.reports import DeviceInfo, RawReport
    from firmware_sim import Trackball

    model = Trackball()
    info = DeviceInfo(name=model.name, report_descriptor=model.descriptor, bus=0x06, vendor_id=1, product_id=2)
    pointer = PointerDecoder(model.descriptor)
    pipeline = Pipeline("dev", pointer.axes, DeviceConfig(name="dev", url="serial:/dev/null").settings_for(info))
    framing = Decoder()

    def drag(first_seq: int, t0: int, n: int) -> list:
        framing.receive_data(b"".join(
            encode_frame(FrameType.INPUT_REPORT, first_seq + i, t0 + 1000 * i, model.pack((4, 0), 1)) for i in range(n)))
        out = []
        for e in framing.events_received():
            o = pipeline.feed(pointer.decode(RawReport(t_us=e.t_us, data=e.data)))
            if o is not None:
                out.append(o)
        return out

    framing.receive_data(hello(0, 600_000_000))
    framing.events_received()
    before = drag(1, 600_001_000, 50)
    framing.receive_data(hello(0, 0))  # the device restarted
    framing.events_received()
    after = drag(1, 1000, 50)
    assert len(after) == 50
    w0, w1 = abs(before[-1].q[0]), abs(after[-1].q[0])
    assert w1 < w0 - 0.005  # it went on turning (w = cos of half the angle from identity)
    assert all(x.t_us < y.t_us for x, y in zip(after, after[1:]))
