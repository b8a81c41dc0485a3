"""Work bounded by the descriptor: a field's usages are described once, and the kernel's caps on
fields per report (HID_MAX_FIELDS) and absolute axes (ABS_CNT: dials).

The descriptor in tests/data/corpus/descriptor/finding-slow-bd273e3f014f.bin
(231 bytes, found by bench/fuzz.py) declares one input field with 5135 usages
that all meet the same refusal; describing the field once per usage made
``PointerDecoder`` quadratic in the field's usage count.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from arcball_hid.errors import DescriptorError
from arcball_hid.hidspec import decode
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.hidspec.descriptor import HID_MAX_FIELDS, ReportDescriptor

FINDING = Path(__file__).resolve().parents[1] / "data" / "corpus" / "descriptor" / "finding-slow-bd273e3f014f.bin"


def test_a_field_with_thousands_of_refused_usages_is_described_once(monkeypatch):
    calls = []
    real = decode.describe_field

    def counting(f):
        calls.append(f)
        return real(f)

    monkeypatch.setattr(decode, "describe_field", counting)
    data = FINDING.read_bytes()
    desc = ReportDescriptor.from_bytes(data)
    fields = list(desc.input_fields())
    assert max(len(f.usages) for f in fields) > 5000  # the input is still the one that was slow
    decoder = PointerDecoder(desc)
    assert len(calls) <= len(fields)
    assert len({id(f) for f in calls}) == len(calls)  # no field twice
    assert decoder.ignored and len(set(decoder.ignored)) == len(decoder.ignored)


def _report_with_fields(n: int, *, padding: int = 0, report_id: int | None = None) -> bytes:
    """An application collection whose input report has n one-bit fields with a usage each
    (Button 1), plus ``padding`` fields without usages, after one X axis."""
    out = bytearray([0x05, 0x01, 0x09, 0x02, 0xa1, 0x01])
    if report_id is not None:
        out += bytes([0x85, report_id])
    out += bytes([0x09, 0x30, 0x15, 0x81, 0x25, 0x7f, 0x75, 0x08, 0x95, 0x01, 0x81, 0x06])  # X, relative
    out += bytes([0x15, 0x00, 0x25, 0x01, 0x75, 0x01])
    for _ in range(n - 1):
        out += bytes([0x05, 0x09, 0x09, 0x01, 0x81, 0x02])  # Button 1, Data,Var,Abs
    out += bytes([0x81, 0x01]) * padding  # Cnst without usages: padding
    out += bytes([0xc0])
    return bytes(out)


def test_a_report_may_have_the_kernels_maximum_of_fields_and_padding_does_not_count():
    desc = ReportDescriptor.from_bytes(_report_with_fields(HID_MAX_FIELDS, padding=40))
    assert len(desc.input_reports[0].fields) == HID_MAX_FIELDS + 40
    assert "dx" in PointerDecoder(desc).axes


def test_one_field_over_the_kernels_maximum_is_a_descriptor_error_naming_the_limit():
    assert HID_MAX_FIELDS == 256  # include/linux/hid.h
    with pytest.raises(DescriptorError, match=r"input report 7 has more than 256 fields with usages "
                                              r"\(the kernel's HID_MAX_FIELDS\)"):
        ReportDescriptor.from_bytes(_report_with_fields(HID_MAX_FIELDS + 1, report_id=7))


def test_the_field_limit_is_per_report():
    one = _report_with_fields(200, report_id=1)
    two = _report_with_fields(200, report_id=2)
    desc = ReportDescriptor.from_bytes(one + two)
    assert [len(r.fields) for r in desc.input_reports.values()] == [200, 200]


def _dials(count: int) -> bytes:
    """One Variable input item declaring ``count`` one-bit Dial controls (20 bytes for any count)."""
    return bytes([0x05, 0x01, 0x09, 0x08, 0xa1, 0x01, 0x15, 0x00, 0x25, 0x01, 0x75, 0x01,
                  0x96, count & 0xFF, count >> 8, 0x09, 0x37, 0x81, 0x02, 0xc0])


def test_dials_past_the_kernels_abs_cnt_are_refused_not_compiled():
    assert decode.MAX_DIALS == 64  # include/uapi/linux/input-event-codes.h: ABS_CNT
    decoder = PointerDecoder(_dials(12288))  # the kernel's HID_MAX_USAGES controls in one item
    assert decoder._dials == [f"dial{i}" for i in range(64)]
    assert [n for n in decoder.axes if n.startswith("dial")] == decoder._dials
    assert len(decoder.controls[0]) == 64
    assert decoder.ignored == ["report 0: 12288 x 1-bit Dial (Data,Var,Abs): dials past the 64th are not decoded "
                               "(the kernel's ABS_CNT)"]


def test_up_to_the_limit_every_dial_is_decoded():
    decoder = PointerDecoder(_dials(64))
    assert len(decoder._dials) == 64 and decoder.ignored == []
    report = decoder.decode_bytes(b"\xff" * 8, 0)
    assert report is not None and report.dials == (1,) * 64


def _buttons(count: int, fields: int = 1) -> bytes:
    """``fields`` Variable input items of ``count`` one-bit buttons each (usages 1..count), then
    relative 8-bit X and Y (a pointer needs an axis)."""
    item = bytes([0x19, 0x01, 0x2a, count & 0xFF, count >> 8, 0x15, 0x00, 0x25, 0x01, 0x75, 0x01,
                  0x96, count & 0xFF, count >> 8, 0x81, 0x02])
    xy = bytes([0x05, 0x01, 0x09, 0x30, 0x09, 0x31, 0x15, 0x81, 0x25, 0x7f, 0x75, 0x08, 0x95, 0x02, 0x81, 0x06])
    return bytes([0x05, 0x01, 0x09, 0x02, 0xa1, 0x01, 0x05, 0x09]) + item * fields + xy + bytes([0xc0])


def test_buttons_past_the_limit_are_refused_not_compiled():
    assert decode.MAX_BUTTONS == 256
    # 72 bytes: four fields of the kernel's HID_MAX_USAGES buttons (49,152 controls before the cap).
    decoder = PointerDecoder(_buttons(12288, fields=4))
    assert sum(1 for c in decoder.controls[0] if c.name == "buttons") == 256
    assert decoder.ignored and all("buttons past the 256th" in m for m in decoder.ignored)
    report = decoder.decode_bytes(b"\xff" * (4 * 12288 // 8) + b"\x00\x00", 0)
    assert report is not None and report.buttons == tuple(range(1, 257))


def test_up_to_the_limit_every_button_is_decoded():
    decoder = PointerDecoder(_buttons(256))
    assert decoder.ignored == []
    report = decoder.decode_bytes(b"\x00" * 31 + b"\x80\x00\x00", 0)
    assert report is not None and report.buttons == (256,)


def test_a_descriptor_longer_than_the_kernels_maximum_is_an_error_naming_it():
    from arcball_hid.hidspec.descriptor import HID_MAX_DESCRIPTOR_SIZE

    padding = bytes([0x05, 0x01]) * 2048  # 4096 bytes of Usage Page items: at the limit, fine
    ReportDescriptor.from_bytes(padding)
    with pytest.raises(DescriptorError, match="at most 4096 .*HID_MAX_DESCRIPTOR_SIZE"):
        ReportDescriptor.from_bytes(padding + b"\xc0")
    assert HID_MAX_DESCRIPTOR_SIZE == 4096
