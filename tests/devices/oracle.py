"""hid-tools as the oracle (tests only: it is GPL-2.0 and slow, never a runtime dependency).

``OracleDecoder`` decodes reports with ``hidtools.hid`` doing all the bit work
(its ``HidField.get_values``), and applies the same *meaning* rules our decoder
documents (first X per report is dx, buttons and absolute axes hold their last
value across report IDs, ...), written independently from ``hidspec.decode``.
The only thing it takes from our side is the resolution-multiplier scale per
axis, which hid-tools does not compute.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import hidtools.hid

GD_X, GD_Y, GD_WHEEL = 0x10030, 0x10031, 0x10038
AC_PAN = 0xC0238
DIALS = {0x10032, 0x10033, 0x10034, 0x10035, 0x10036, 0x10037}
TIP_SWITCH = 0xD0042
BUTTON_PAGE = 0x9


def oracle_descriptor(data: bytes) -> hidtools.hid.ReportDescriptor:
    return hidtools.hid.ReportDescriptor.from_bytes(list(data))


def input_report(rdesc: hidtools.hid.ReportDescriptor, rid: int) -> hidtools.hid.HidReport:
    return rdesc.input_reports[rid if rid else -1]


@dataclass
class OracleDecoder:
    """Pointer meaning on top of hid-tools' bit extraction.  ``scales``: axis -> {report_id: scale}."""

    rdesc: hidtools.hid.ReportDescriptor
    logical_min: dict[str, int]
    scales: dict[str, dict[int, int]] = field(default_factory=dict)
    held: dict[str, int] = field(default_factory=dict)
    held_buttons: dict[int, frozenset[int]] = field(default_factory=dict)

    def _named(self, f: hidtools.hid.HidField) -> str | None:
        rel = bool(f.type & 0x4)
        u = f.usage
        if u == GD_X:
            return "dx" if rel else "x"
        if u == GD_Y:
            return "dy" if rel else "y"
        if u == GD_WHEEL and rel:
            return "wheel"
        if u == AC_PAN and rel:
            return "hwheel"
        return None

    def decode(self, data: bytes, dial_names: list[str], has_buttons_page: bool) -> dict:
        """Values for one report: axis name -> value, "buttons" -> sorted tuple."""
        report = self.rdesc.get(data[0], len(data)) if self.rdesc.input_reports.get(-1) is None else self.rdesc.input_reports[-1]
        rid = max(report.report_ID, 0)
        raw = list(data)
        values: dict[str, int] = {}
        pressed: set[int] = set()
        carries_buttons = False
        tip_seen = False
        dial_index = self._dial_start(rid)
        for f in report.fields:
            if f.type & 0x1:  # constant
                continue
            vals = f.get_values(raw)
            if not f.type & 0x2:  # array
                if f.usages and any(u >> 16 == BUTTON_PAGE for u in f.usages):
                    carries_buttons = True
                    for v in vals:
                        i = v - f.logical_min
                        if 0 <= i < len(f.usages) and f.usages[i] >> 16 == BUTTON_PAGE and f.usages[i] & 0xFFFF:
                            pressed.add(f.usages[i] & 0xFFFF)
                continue
            if f.size == 0 or f.size > 32:
                continue
            value = vals[0]
            if f.logical_min < 0 and f.size == 1:
                value = -value  # hid-tools does not sign-extend 1-bit fields; the kernel does
            name = self._named(f)
            if f.usage >> 16 == BUTTON_PAGE and f.usage & 0xFFFF:
                carries_buttons = True
                if value:
                    pressed.add(f.usage & 0xFFFF)
            elif f.usage == TIP_SWITCH and not has_buttons_page:
                if not tip_seen:
                    tip_seen = True
                    carries_buttons = True
                    if value:
                        pressed.add(1)
            elif name is not None:
                # First field of that name in this report, if it matches the axis' first field.
                if name not in values and self.first_range.get(name) == (f.logical_min, f.logical_max):
                    values[name] = value * self.scales.get(name, {}).get(rid, 1)
            elif f.usage in DIALS or (f.usage in (GD_WHEEL, AC_PAN) and not f.type & 0x4):
                values[dial_names[dial_index]] = value
                dial_index += 1
        if carries_buttons:
            self.held_buttons[rid] = frozenset(pressed)
        out: dict = {}
        for name, lmin in self.logical_min.items():
            if name in values:
                out[name] = values[name]
                self.held[name] = values[name]
            elif self.relative[name]:
                out[name] = 0
            else:
                out[name] = self.held.get(name, lmin)
        out["buttons"] = tuple(sorted(set().union(*self.held_buttons.values()))) if self.held_buttons else ()
        return out

    relative: dict[str, bool] = field(default_factory=dict)
    dial_starts: dict[int, int] = field(default_factory=dict)  # dials are numbered in descriptor order
    first_range: dict[str, tuple[int, int]] = field(default_factory=dict)

    def _dial_start(self, rid: int) -> int:
        return self.dial_starts.get(rid, 0)


def oracle_for(decoder) -> OracleDecoder:
    """An OracleDecoder set up for the same descriptor as our ``PointerDecoder``."""
    rdesc = oracle_descriptor(decoder.descriptor.to_bytes())
    scales: dict[str, dict[int, int]] = {}
    for rid, controls in decoder.controls.items():
        for c in controls:
            if c.name != "buttons" and not c.name.startswith("dial"):
                scales.setdefault(c.name, {})[rid] = c.scale
    # dial numbering: count dial usages in descriptor order, report by report (hid-tools keeps the order)
    starts: dict[int, int] = {}
    count = 0
    for rid_ht, report in rdesc.input_reports.items():
        starts[max(rid_ht, 0)] = count
        for f in report.fields:
            if f.type & 0x1 or not f.type & 0x2 or f.size == 0 or f.size > 32:
                continue
            if f.usage in DIALS or (f.usage in (GD_WHEEL, AC_PAN) and not f.type & 0x4):
                count += 1
    oracle = OracleDecoder(
        rdesc=rdesc,
        logical_min={name: a.logical_min for name, a in decoder.axes.items()},
        scales=scales,
    )
    oracle.relative = {name: a.relative for name, a in decoder.axes.items()}
    oracle.dial_starts = starts
    for report in rdesc.input_reports.values():
        for f in report.fields:
            if not f.type & 0x1 and f.type & 0x2 and 0 < f.size <= 32:
                name = oracle._named(f)
                if name is not None:
                    oracle.first_range.setdefault(name, (f.logical_min, f.logical_max))
    return oracle
