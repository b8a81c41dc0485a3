"""Declared test devices (tests/devices): hand-packed reports against the decoder and hid-tools.

As in hid-tools' tests_kernel/test_mouse.py ``test_rdesc``: the hand-packed
``fake_report()`` and the descriptor must agree, seen by two decoders.
"""

from __future__ import annotations

import random

import pytest
from devices import ALL_DEVICES, EncoderBox, HiResWheelMouse, Tablet
from devices.oracle import oracle_descriptor

from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.reports import RawReport


def sample_values(cls, rng: random.Random) -> dict:
    """Random keyword arguments for ``cls().fake_report``: buttons, and each axis within its declared range."""
    values = {"buttons": tuple(sorted(rng.sample(range(1, cls.BUTTONS + 1), rng.randint(0, cls.BUTTONS))))}
    dials = []
    for name in cls.AXES:
        value = rng.randint(*cls.RANGES[name])
        if name.startswith("dial"):
            dials.append(value)
        else:
            values[name] = value
    if dials:
        values["dials"] = tuple(dials)
    return values


@pytest.mark.parametrize("cls", ALL_DEVICES, ids=lambda c: c.__name__)
def test_declared_ranges_are_the_descriptors_logical_ranges(cls):
    decoder = PointerDecoder(cls.descriptor())
    assert set(cls.RANGES) == set(cls.AXES)
    assert {n: (a.logical_min, a.logical_max) for n, a in decoder.axes.items()} == cls.RANGES


@pytest.mark.parametrize("cls", ALL_DEVICES, ids=lambda c: c.__name__)
def test_fake_report_decodes_to_the_values_packed(cls):
    decoder = PointerDecoder(cls.descriptor())
    assert tuple(decoder.axes) == cls.AXES
    assert decoder.buttons == cls.BUTTONS
    device = cls()
    rng = random.Random(cls.__name__)
    for _ in range(50):
        values = sample_values(cls, rng)
        report = decoder.decode(RawReport(1, device.fake_report(**values)))
        assert report is not None
        assert report.buttons == values["buttons"]
        for name, value in values.items():
            if name != "buttons":
                assert getattr(report, name) == value, name


@pytest.mark.parametrize("cls", ALL_DEVICES, ids=lambda c: c.__name__)
def test_fake_report_refuses_a_key_the_device_does_not_have(cls):
    with pytest.raises(TypeError):
        cls().fake_report(buttons=(1,), dxx=3)  # a misspelt dx must not pack as 0


@pytest.mark.parametrize("cls", ALL_DEVICES, ids=lambda c: c.__name__)
def test_fake_report_has_the_size_and_fields_hid_tools_reads(cls):
    theirs = oracle_descriptor(cls.descriptor())
    report = theirs.input_reports[cls.REPORT_ID or -1]
    values = {"dx": -3, "dy": 4, "wheel": -1, "hwheel": 1, "x": 77, "y": 88}
    kwargs = {name: values[name] for name in cls.AXES if name in values}
    if any(name.startswith("dial") for name in cls.AXES):
        kwargs["dials"] = (1, -1, 2, 513)
    data = cls().fake_report(buttons=(1,), **kwargs)
    assert len(data) == report.size
    decoded = PointerDecoder(cls.descriptor()).decode(RawReport(0, data))
    by_usage = {}
    for f in report.fields:
        if not f.type & 0x1:
            by_usage.setdefault(f.usage, f.get_values(list(data))[0])
    for name, usage in (("dx", 0x10030), ("dy", 0x10031), ("x", 0x10030), ("y", 0x10031), ("wheel", 0x10038), ("hwheel", 0xC0238)):
        if name in cls.AXES:
            assert getattr(decoded, name) == by_usage[usage]


def test_hi_res_wheel_multiplier_and_tablet_ranges():
    hires = PointerDecoder(HiResWheelMouse.descriptor())
    assert {n: hires.axes[n].resolution_multiplier for n in ("wheel", "hwheel")} == HiResWheelMouse.MULTIPLIERS
    assert hires.axes["dx"].resolution_multiplier == 1
    tablet = PointerDecoder(Tablet.descriptor())
    x = tablet.axes["x"]
    assert (x.logical_min, x.logical_max, x.physical_min, x.physical_max) == (0, 32767, 0, 20)
    box = PointerDecoder(EncoderBox.descriptor())
    assert box.axes["dial3"].wrap and not box.axes["dial3"].relative
    assert box.axes["dial0"].relative and not box.axes["dial0"].wrap
