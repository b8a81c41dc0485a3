"""usages.py names and values against the HID Usage Tables data hid-tools ships."""

from __future__ import annotations

import re

from hidtools.hut import HUT

from arcball_hid.hidspec import usages as hut


def normalize(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


def test_every_usage_name_matches_the_hut():
    for extended, name in hut.USAGE_NAMES.items():
        page, usage_id = extended >> 16, extended & 0xFFFF
        theirs = HUT[page][usage_id].name
        assert normalize(theirs) == normalize(name) or normalize(name).startswith(normalize(theirs)), (name, theirs)


def test_every_page_name_matches_the_hut():
    for page, name in hut.PAGE_NAMES.items():
        assert normalize(HUT[page].page_name).startswith(normalize(name)[:8]), (name, HUT[page].page_name)


def test_constants_are_named_after_their_hut_names():
    for attr in dir(hut):
        value = getattr(hut, attr)
        if not attr.isupper() or not isinstance(value, int) or value < 0x10000:
            continue
        prefix, _, rest = attr.partition("_")
        name = HUT[value >> 16][value & 0xFFFF].name
        suffix = rest if prefix in ("GD", "DIG") else attr
        assert normalize(suffix) in normalize(name) or normalize(name) in normalize(suffix), (attr, name)


def test_usage_name_fallbacks():
    assert hut.usage_name(hut.usage(hut.BUTTON, 7)) == "Button 7"
    assert hut.usage_name(0xFF000001) == "Vendor 0xff00:0x0001"
    assert hut.usage_name(hut.GD_WHEEL) == "Wheel"
