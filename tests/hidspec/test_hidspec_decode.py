"""PointerDecoder against hid-tools (the oracle), on every shared descriptor and test device.

hid-tools is imported here only, never by the package (GPL-2.0, and several
times slower than the decoder; see bench/bench_decode.py).  Reports are random bytes from a seeded generator, so a failure
reproduces; the sequence mixes report IDs so held state (buttons, absolute
axes) is exercised across reports.
"""

from __future__ import annotations

import random

import numpy as np
import pytest
from devices import ALL_DEVICES, load_hex, shared_descriptors
from devices.oracle import oracle_for
from hypothesis import given, settings
from hypothesis import strategies as st

from arcball_hid.errors import DescriptorError
from arcball_hid.hidspec.decode import PointerDecoder, buttons_from_mask
from arcball_hid.hidspec.descriptor import ReportDescriptor
from arcball_hid.hidspec.fields import extract
from arcball_hid.reports import PointerReport, RawReport

DESCRIPTORS = {p.stem: load_hex(p)[0] for p in shared_descriptors()}
DESCRIPTORS.update({f"device-{cls.__name__}": cls.descriptor() for cls in ALL_DEVICES})


def random_reports(decoder: PointerDecoder, rng: random.Random, n: int) -> list[bytes]:
    """n random reports of the descriptor's input report IDs, each at its declared size."""
    reports = list(decoder.descriptor.input_reports.values())
    out = []
    for _ in range(n):
        r = rng.choice(reports)
        body = bytes(rng.getrandbits(8) for _ in range(r.size - (1 if r.numbered else 0)))
        out.append((bytes([r.report_id]) if r.numbered else b"") + body)
    return out


def as_dict(report: PointerReport, decoder: PointerDecoder) -> dict:
    out = {"buttons": report.buttons}
    for name in decoder.axes:
        if name.startswith("dial"):
            out[name] = report.dials[int(name[4:])]
        else:
            out[name] = getattr(report, name)
    return out


@pytest.mark.parametrize("name", sorted(DESCRIPTORS))
def test_decoder_agrees_with_hid_tools_on_random_reports(name):
    decoder = PointerDecoder(DESCRIPTORS[name])
    oracle = oracle_for(decoder)
    has_button_page = any(c.button and c.usage >> 16 == 0x9 for cs in decoder.controls.values() for c in cs)
    dial_names = [n for n in decoder.axes if n.startswith("dial")]
    rng = random.Random(name)
    compared = 0
    for data in random_reports(decoder, rng, 300):
        ours = decoder.decode(RawReport(0, data))
        expected = oracle.decode(data, dial_names, has_button_page)
        if ours is None:
            assert data[0] not in decoder.controls or not decoder.controls[data[0]]
            continue
        assert as_dict(ours, decoder) == expected, f"{name}: report {data.hex(' ')}"
        compared += 1
    assert compared > 0


# Report 3 (System Control) of these declares Usage 0x82, 0x81, 0x83 *and* Usage
# Minimum 1 / Maximum 3 for three controls.  The spec and the kernel take the usages
# in order (0x82, 0x81, 0x83 first); hid-tools drops the Usage items when a range
# is present.  We follow the kernel; no pointer field is involved.
USAGE_ORDER_DIVERGENCES = {("elecom-huge-plus-trackball-01aa", 3), ("rapoo-m50-plus-silent", 3)}


@pytest.mark.parametrize("name", sorted(DESCRIPTORS))
def test_descriptor_fields_agree_with_hid_tools(name):
    """Every variable Data control: same bit offset, size, usage and logical range in both parsers."""
    ours = ReportDescriptor.from_bytes(DESCRIPTORS[name])
    theirs = oracle_for(PointerDecoder(DESCRIPTORS[name])).rdesc
    for rid_ht, report_ht in theirs.input_reports.items():
        report = ours.input_reports[max(rid_ht, 0)]
        assert report.bit_size == report_ht.bitsize
        controls = {}
        for f in report.fields:
            if f.is_variable and not f.is_constant and f.usages:
                for i, u in enumerate(f.usages):
                    controls[f.control_offset(i)] = (f.size, u, f.logical_min, f.logical_max)
        for f in report_ht.fields:
            if f.type & 0x1 or not f.type & 0x2:
                continue
            size, usage, lmin, lmax = controls[f.start]
            if (name, max(rid_ht, 0)) in USAGE_ORDER_DIVERGENCES:
                usage = f.usage
            assert (size, usage, lmin) == (f.size, f.usage, f.logical_min), f"{name} bit {f.start}"
            # hid-tools never sign-extends Logical Maximum; the kernel (and we) do when Minimum < 0.
            assert lmax == f.logical_max or (lmin < 0 <= f.logical_max and f.logical_max - lmax in (1 << 8, 1 << 16, 1 << 32))


@pytest.mark.parametrize("name", sorted(DESCRIPTORS))
def test_decode_batch_equals_decode_one_by_one(name):
    rng = random.Random(f"batch-{name}")
    one = PointerDecoder(DESCRIPTORS[name])
    batch = PointerDecoder(DESCRIPTORS[name])
    data = random_reports(one, rng, 400) + [b"", b"\xee", b"\x01"]
    rng.shuffle(data)
    reports = [one.decode(RawReport(0, d)) for d in data]
    columns = batch.decode_batch(data[:150])
    rest = batch.decode_batch(data[150:])  # a second call continues the held state
    columns = {k: np.concatenate([columns[k], rest[k]]) for k in columns}
    assert one.counters == batch.counters
    for i, report in enumerate(reports):
        assert bool(columns["valid"][i]) == (report is not None)
        if report is None:
            continue
        assert buttons_from_mask(columns["buttons"][i]) == report.buttons
        for name_, value in as_dict(report, one).items():
            if name_ != "buttons":
                assert columns[name_][i] == value


def test_generated_code_matches_fields_extract():
    """The straight-line code of each plan reads the same bits as the pure extractor."""
    for name, data in DESCRIPTORS.items():
        decoder = PointerDecoder(data)
        rng = random.Random(name)
        for rid, controls in decoder.controls.items():
            for report_bytes in random_reports(decoder, rng, 50):
                if (report_bytes[0] if decoder.descriptor.uses_report_ids else 0) != rid:
                    continue
                got = decoder.decode(RawReport(0, report_bytes))
                for c in controls:
                    if c.name in ("buttons",) or got is None:
                        continue
                    value = getattr(got, c.name) if not c.name.startswith("dial") else got.dials[int(c.name[4:])]
                    assert value == extract(report_bytes, c.bit_offset, c.size, c.signed) * c.scale


@settings(max_examples=200, deadline=None)
@given(st.binary(max_size=12))
def test_garbage_reports_are_counted_never_raise(data):
    for name in ("microsoft-2.4ghz-transceiver-v9-mouse", "qemu-usb-tablet", "3dconnexion-spacemouse-pro"):
        decoder = PointerDecoder(DESCRIPTORS[name])
        report = decoder.decode(RawReport(0, data))
        c = decoder.counters
        assert c["reports"] == 1
        assert (report is not None) == (c["decoded"] == 1)
        assert c["decoded"] + c["short"] + c["unknown_id"] + c["ignored"] == 1


def test_short_and_unknown_reports_are_counted():
    decoder = PointerDecoder(DESCRIPTORS["microsoft-optical-mouse-tilt-wheel"])
    assert decoder.decode(RawReport(0, b"\x11\x01")) is None  # report 0x11 needs 6 bytes
    assert decoder.decode(RawReport(0, b"\x42\x00\x00")) is None  # no report 0x42
    assert decoder.decode(RawReport(0, b"")) is None
    assert decoder.counters == {"reports": 3, "decoded": 0, "short": 2, "unknown_id": 1, "ignored": 0}
    longer = decoder.decode(RawReport(7, b"\x11\x01\x02\x03\x04\x05\xff\xff"))  # extra bytes are ignored, like the kernel
    assert longer is not None and longer.dx == 2 and longer.t_us == 7


def test_descriptor_without_pointer_fields_is_refused_naming_what_it_found():
    keyboard_like = bytes([
        0x05, 0x0c, 0x09, 0x01, 0xa1, 0x01,  # Consumer Control application
        0x85, 0x02, 0x19, 0x01, 0x2a, 0x8c, 0x02, 0x15, 0x01, 0x26, 0x8c, 0x02,
        0x75, 0x10, 0x95, 0x01, 0x81, 0x00,  # one 16-bit array of consumer usages
        0xc0,
    ])
    with pytest.raises(DescriptorError) as info:
        PointerDecoder(keyboard_like)
    message = str(info.value)
    assert "no usable pointer fields" in message
    assert "Consumer Control" in message and "report 2" in message


def test_buttons_only_descriptor_is_refused():
    buttons_only = bytes([0x05, 0x09, 0xa1, 0x01, 0x19, 0x01, 0x29, 0x08, 0x15, 0x00, 0x25, 0x01,
                          0x75, 0x01, 0x95, 0x08, 0x81, 0x02, 0xc0])
    with pytest.raises(DescriptorError, match="Button 1..Button 8"):
        PointerDecoder(buttons_only)


def test_axes_and_multipliers_of_real_devices():
    ms = PointerDecoder(DESCRIPTORS["microsoft-2.4ghz-transceiver-v9-mouse"])
    assert ms.axes["wheel"].resolution_multiplier == 12
    assert ms.axes["hwheel"].resolution_multiplier == 12
    # report 0x1f sends AC Pan at x1: scaled to the x12 units of the axis
    assert ms.decode(RawReport(0, b"\x1f\x01\x00")).hwheel == 12
    tilt = PointerDecoder(DESCRIPTORS["microsoft-optical-mouse-tilt-wheel"])
    assert tilt.axes["wheel"].resolution_multiplier == 4
    assert tilt.axes["hwheel"].resolution_multiplier == 1  # AC Pan is outside the multiplier's collection
    tablet = PointerDecoder(DESCRIPTORS["qemu-usb-tablet"])
    assert (tablet.axes["x"].relative, tablet.axes["x"].logical_max, tablet.axes["x"].physical_max) == (False, 32767, 32767)
    space = PointerDecoder(DESCRIPTORS["3dconnexion-spacemouse-compact"])
    assert [n for n in space.axes] == ["dx", "dy", "dial0", "dial1", "dial2", "dial3"]
    assert space.axes["dx"].logical_min == -350
    dt225 = PointerDecoder(DESCRIPTORS["ch-products-dt225-trackball"])
    assert dt225.buttons == 1  # Usage Max 1 with Report Count 4: all four bits are Button 1 (spec 6.2.2.8)
    assert dt225.decode(RawReport(0, b"\x08\x01\xff")).buttons == (1,)


def test_spacemouse_buttons_hold_across_motion_reports():
    space = PointerDecoder(DESCRIPTORS["3dconnexion-spacemouse-compact"])
    space.decode(RawReport(0, b"\x03\x02\x00"))  # report 3: button 2 down
    motion = space.decode(RawReport(1, b"\x01\x10\x00\xf0\xff\x00\x00"))  # report 1: X=16, Y=-16, Z=0
    assert motion.buttons == (2,) and (motion.dx, motion.dy) == (16, -16)
    assert motion.dials == (0, 0, 0, 0)  # relative dials not in report 1 moved by 0


def test_absolute_axes_with_an_empty_logical_range_are_refused_by_name():
    """X/Y absolute with Logical Minimum = Logical Maximum = 0 have no position to scale
    (it made the pointer stage raise); the decoder refuses them and says why."""
    empty_range = bytes([
        0x05, 0x01, 0x09, 0x02, 0xa1, 0x01,  # Generic Desktop, Mouse application
        0x09, 0x30, 0x09, 0x31,              # Usage X, Usage Y
        0x15, 0x00, 0x25, 0x00,              # Logical Minimum 0, Logical Maximum 0
        0x75, 0x08, 0x95, 0x02, 0x81, 0x02,  # 2 x 8 bits, Input (Data,Var,Abs)
        0xc0,
    ])
    with pytest.raises(DescriptorError, match=r"empty logical range \[0\.\.0\]"):
        PointerDecoder(empty_range)
    with_motion = empty_range[:-1] + bytes([0x09, 0x30, 0x15, 0x81, 0x25, 0x7f, 0x95, 0x01, 0x81, 0x06, 0xc0])
    decoder = PointerDecoder(with_motion)  # a relative X beside them is still usable
    assert "dx" in decoder.axes and "x" not in decoder.axes and decoder.ignored


@pytest.mark.parametrize("name", sorted(DESCRIPTORS))
def test_the_generated_code_takes_the_fast_path_and_equals_the_constructor(name, monkeypatch):
    """The decoder builds PointerReports by setting their slots (``new(PR)``), not through
    the dataclass constructor, on every descriptor: a field added to PointerReport must
    not turn this off unnoticed.  Against a decoder made to use the constructor, the
    reports are equal field for field, the ones the decoder does not fill
    (``lost_before``, ``late``) included."""
    from arcball_hid.hidspec import decode as decode_module

    assert decode_module._FAST_REPORTS, "PointerReport has a field the decoder can neither fill nor default"
    fast = PointerDecoder(DESCRIPTORS[name])
    for rid in fast._plans:
        source = fast.source(rid)
        assert "r = new(PR)" in source and "PR(" not in source, source
    monkeypatch.setattr(decode_module, "_FAST_REPORTS", False)
    plain = PointerDecoder(DESCRIPTORS[name])
    assert all("return PR(" in plain.source(rid) for rid in plain._plans)
    for data in random_reports(fast, random.Random(name), 50):
        got, want = fast.decode(RawReport(7, data, 2)), plain.decode(RawReport(7, data, 2))
        assert got == want
        if got is not None:
            assert (got.lost_before, got.late) == (0, False)
