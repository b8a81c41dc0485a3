"""The hot path's fast constructors build exactly what the dataclass constructors build,
for every field the classes have (a field added later cannot be skipped silently)."""

from __future__ import annotations

import dataclasses

import pytest

from arcball_hid import framing
from arcball_hid.reports import Orientation, RawReport, fast_constructor, make_orientation, make_raw_report


def test_make_raw_report_equals_the_constructor_positionally_and_by_keyword():
    assert make_raw_report(5, b"\x01\x02") == RawReport(5, b"\x01\x02")
    full = dict(t_us=7, data=b"\x03", device=2, lost_before=3, late=True)
    assert make_raw_report(**full) == RawReport(**full)
    assert [f.name for f in dataclasses.fields(RawReport)] == list(full)
    with pytest.raises(dataclasses.FrozenInstanceError):
        make_raw_report(1, b"").t_us = 2  # type: ignore[misc]


def test_make_orientation_sets_every_field_and_keeps_the_defaults():
    every = {f.name: f"v{i}" for i, f in enumerate(dataclasses.fields(Orientation))}
    built = make_orientation(**every)
    assert all(getattr(built, name) == value for name, value in every.items())
    assert make_orientation(t_us=1, device="d", q=(1.0, 0.0, 0.0, 0.0)) == Orientation(1, "d", (1.0, 0.0, 0.0, 0.0))


def test_the_decoders_input_report_is_the_dataclasss():
    d = framing.Decoder()
    d.receive_data(framing.Encoder().input_report(1234, b"\x01\x02\x03"))
    (event,) = d.events_received()
    assert type(event) is framing.InputReport
    assert event == framing.InputReport(0, 1234, b"\x01\x02\x03", 0, False)


def test_fast_constructor_refuses_what_it_cannot_build():
    @dataclasses.dataclass(frozen=True)
    class NoSlots:
        a: int

    @dataclasses.dataclass(frozen=True, slots=True)
    class Factory:
        a: list = dataclasses.field(default_factory=list)

    for cls in (NoSlots, Factory):
        with pytest.raises(TypeError):
            fast_constructor(cls)
