"""ReportDescriptor: parse every shared descriptor, round-trip, and refuse malformed ones clearly."""

from __future__ import annotations

import ast

import pytest
from devices import PushPopMouse, load_hex, shared_descriptors
from hypothesis import given, settings
from hypothesis import strategies as st

from arcball_hid.errors import DescriptorError
from arcball_hid.hidspec import usages as hut
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.hidspec.descriptor import ReportDescriptor, ReportType, parse_items

SHARED = {p.stem: load_hex(p) for p in shared_descriptors()}


@pytest.mark.parametrize("name", sorted(SHARED))
def test_shared_descriptor_parses_round_trips_and_has_the_documented_reports(name):
    data, meta = SHARED[name]
    desc = ReportDescriptor.from_bytes(data)
    assert desc.to_bytes() == data
    assert f"{len(data)} bytes" in meta["length"]
    # "# length: 239 bytes; input reports (id -> bytes incl. id; -1 = unnumbered): {1: 7, 2: 7, 3: 3}"
    documented = ast.literal_eval(meta["length"].split(": ", 1)[1])
    assert {(rid if rid != -1 else 0): size for rid, size in documented.items()} == {
        rid: r.size for rid, r in desc.input_reports.items()
    }
    assert desc.warnings == []
    assert PointerDecoder(desc).axes  # every shared device is a usable pointer


def test_push_pop_restores_every_global_including_units():
    desc = ReportDescriptor.from_bytes(PushPopMouse.descriptor())
    fields = [f for f in desc.input_fields() if f.usages]
    assert [f.usages for f in fields][1:] == [(hut.GD_X, hut.GD_Y), (hut.GD_WHEEL,)]
    for f in fields[1:]:
        assert (f.unit, f.unit_exponent) == (PushPopMouse.UNIT, PushPopMouse.UNIT_EXPONENT)
    assert fields[2].count == 1  # Report Count 2 inside Push/Pop did not leak out


def test_report_ids_bit_offsets_include_the_id_byte():
    desc = ReportDescriptor.from_bytes(SHARED["microsoft-optical-mouse-tilt-wheel"][0])
    assert desc.uses_report_ids
    mouse = desc.input_reports[0x11]
    assert mouse.fields[0].bit_offset == 8
    assert [hut.usage_name(u) for u in mouse.fields[0].usages] == ["Button 1", "Button 2", "Button 3"]
    assert ReportType.FEATURE in {f.report_type for r in desc.feature_reports.values() for f in r.fields}
    assert desc.applications == [hut.CONSUMER_CONTROL, hut.GD_MOUSE]


def test_usage_page_after_usages_applies_to_them_like_the_kernel():
    # Usage (0x38) declared on Generic Desktop, then Usage Page (Consumer) before the Main item.
    data = bytes([0x05, 0x01, 0x09, 0x02, 0xa1, 0x01, 0x09, 0x30, 0x05, 0x0c, 0x15, 0x81, 0x25, 0x7f,
                  0x75, 0x08, 0x95, 0x01, 0x81, 0x06, 0xc0])
    (field,) = ReportDescriptor.from_bytes(data).input_reports[0].fields
    assert field.usages == (hut.usage(hut.CONSUMER, 0x30),)


def test_logical_maximum_is_signed_only_when_minimum_is_negative():
    data = bytes([0x05, 0x01, 0xa1, 0x01, 0x09, 0x30, 0x15, 0x00, 0x25, 0xff, 0x75, 0x08, 0x95, 0x01, 0x81, 0x02,
                  0x09, 0x31, 0x15, 0x80, 0x25, 0xff, 0x81, 0x02, 0xc0])
    x, y = ReportDescriptor.from_bytes(data).input_reports[0].fields
    assert (x.logical_min, x.logical_max, x.signed) == (0, 255, False)
    assert (y.logical_min, y.logical_max, y.signed) == (-128, -1, True)


@pytest.mark.parametrize(
    "data, message",
    [
        (b"", "empty"),
        (bytes([0x05, 0x01, 0x09]), "offset 2: item 0x09 needs 1 data bytes, 0 left"),
        (bytes([0x05, 0x01, 0xa1, 0x01]), "not closed"),
        (bytes([0xc0]), "offset 0: End Collection without an open Collection"),
        (bytes([0xb4]), "offset 0: Pop with an empty global stack"),
        (bytes([0xa4] * 5), "offset 4: Push overflows"),
        (bytes([0x85, 0x00]), "Report ID 0 is invalid"),
        (bytes([0x76, 0xff, 0x01]), "offset 0: Report Size 511 exceeds 256 bits"),
        (bytes([0x19, 0x00, 0x2b, 0xff, 0xff, 0xff, 0x7f]), "exceeds 12288 usages"),
        (bytes([0x15, 0x05, 0x25, 0x01, 0x09, 0x30, 0x75, 0x08, 0x95, 0x01, 0x81, 0x02]), "Logical Maximum 1 < Logical Minimum 5"),
        (bytes([0xfe, 0x05, 0x00, 0x01]), "long item needs 5 data bytes"),
        (bytes([0xf4]), "unknown global item tag 0xf"),
    ],
)
def test_malformed_descriptors_raise_descriptor_error_with_offset(data, message):
    with pytest.raises(DescriptorError, match=message.replace("(", r"\(")):
        ReportDescriptor.from_bytes(data)


def test_reserved_items_are_skipped_with_a_warning():
    data = SHARED["qemu-usb-mouse-5button"][0] + bytes([0xfe, 0x01, 0x10, 0xaa])  # a long item at the end
    desc = ReportDescriptor.from_bytes(data)
    assert desc.to_bytes() == data
    assert desc.warnings == [f"offset {len(data) - 4}: long item skipped"]


def test_items_keep_their_raw_bytes():
    items = parse_items(bytes([0x05, 0x01, 0x27, 0x01, 0x02, 0x03, 0x04, 0x81, 0x06]))
    assert [i.raw for i in items] == [b"\x05\x01", b"\x27\x01\x02\x03\x04", b"\x81\x06"]
    assert items[1].name == "LOGICAL_MAXIMUM" and items[1].udata == 0x04030201


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=80))
def test_random_bytes_parse_or_raise_descriptor_error(data):
    try:
        desc = ReportDescriptor.from_bytes(data)
    except DescriptorError:
        return
    assert desc.to_bytes() == data
    try:
        PointerDecoder(desc)
    except DescriptorError as exc:
        assert "no usable pointer fields" in str(exc)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(SHARED)), st.integers(0, 400), st.integers(0, 255))
def test_mutated_real_descriptors_parse_or_raise_descriptor_error(name, position, value):
    data = bytearray(SHARED[name][0])
    data[position % len(data)] = value
    try:
        decoder = PointerDecoder(bytes(data))
    except DescriptorError:
        return
    assert decoder.decode_bytes(bytes(data[:8]), 0) is None or decoder.counters["decoded"] == 1
