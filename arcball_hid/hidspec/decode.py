"""From input-report bytes to ``PointerReport``: the descriptor compiled once into offsets.

Call order: ``PointerDecoder(descriptor)`` (raises DescriptorError when the
descriptor is malformed or has no pointer axes), then ``decode(raw)`` per report
or ``decode_batch(list_of_bytes)`` for a whole recording.  Neither raises on bad
input: a report shorter than its fields, or with an unknown report ID, is
counted in ``.counters`` and gives ``None``.

What becomes what (usages as in the HID Usage Tables, see ``usages.py``):

* Generic Desktop X/Y: relative -> ``dx``/``dy``, absolute -> ``x``/``y``.
* Generic Desktop Wheel (relative) -> ``wheel``; Consumer AC Pan (relative) ->
  ``hwheel``; their Resolution Multiplier (a Feature in the same Logical
  Collection, kernel rules) goes into ``AxisInfo.resolution_multiplier`` and the
  values stay in the high-resolution units the device sends.
* Z, Rx, Ry, Rz, Slider, Dial, and absolute Wheel/AC Pan -> ``dial0``, ``dial1``...
  in descriptor order (a SpaceMouse's X/Y are ``dx``/``dy``, Z..Rz are dials), at
  most ``MAX_DIALS`` (64, the kernel's ABS_CNT); later ones are listed in ``.ignored``.
* Button page usages -> ``buttons`` (Variable bits or Array indexes), at most
  ``MAX_BUTTONS`` (256) controls and button numbers up to 256; later ones are listed in
  ``.ignored``.  A digitizer without any Button usage gets its first Tip Switch as button 1.

An axis is read from the first field that carries it in each report ID; a
second one in the same report (the next finger of a multitouch report) is
listed in ``.ignored``.  The same axis in another report ID joins only with the
same kind and logical range; its values are scaled to the first one's
resolution multiplier when that is a whole ratio (the Microsoft 2.4 GHz
transceiver sends AC Pan hi-res in report 0x1a and at x1 in report 0x1f).

State across reports, as the device means it: a report that does not carry a
relative axis moved it by 0; one that does not carry an absolute axis or a
button leaves it as it was (a SpaceMouse sends its buttons in report 3 and its
motion in reports 1 and 2).  Absolute axes read ``logical_min`` until the first
report that carries them.

Why generated code: the daemon decodes every report of an 8 kHz device on the
event loop, and a loop over field objects costs several times what straight
code does in Python.  Each report ID's plan is turned into a few lines of straight Python
(shift, mask, sign), compiled once; ``source(report_id)`` shows them, and the
tests check them against ``fields.extract`` and against hid-tools.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from arcball_hid.errors import DescriptorError
from arcball_hid.hidspec import usages as hut
from arcball_hid.hidspec.descriptor import CollectionType, HidField, ReportDescriptor, describe_field
from arcball_hid.hidspec.fields import extract_column
from arcball_hid.reports import AxisInfo, PointerReport, RawReport

NAMED_AXES = ("dx", "dy", "wheel", "hwheel", "x", "y")
DIAL_USAGES = frozenset({hut.GD_Z, hut.GD_RX, hut.GD_RY, hut.GD_RZ, hut.GD_SLIDER, hut.GD_DIAL})
MAX_FIELD_BITS = 32  # the kernel's hid_field_extract limit too
# Dials decoded per device: the kernel's ABS_CNT (hid-input gives each absolute usage an
# ABS_* code and ignores those past the last).  Each dial is generated code, and one
# Variable item can declare 12288 of them: a 20-byte descriptor cost 2 s and 93 MiB.
MAX_DIALS = 64
# Button controls decoded per device.  Far above any real device (a SpaceMouse Enterprise
# has 31 buttons, gaming mice about 20), and low enough that a hostile descriptor cannot
# make each report cost milliseconds: a 64-byte one declared 49,152 button controls, 1.7 s
# to compile and 5.3 ms a report to decode.
MAX_BUTTONS = 256

# PointerReport is frozen and slotted; its generated __init__ (keyword handling,
# object.__setattr__ per field) costs more than the whole decode.  Setting the
# slots directly is what that __init__ does, for less.  The decoder fills
# _DECODED; every other field is set to its dataclass default, so a field added
# to PointerReport with a default keeps the fast path.  Only a field without a
# default (which the decoder would have to learn about) falls back to the
# constructor; tests/hidspec/test_hidspec_decode.py checks that it does not.
_DECODED = ("t_us", "device", "buttons", "dx", "dy", "wheel", "hwheel", "x", "y", "dials")
_DEFAULTS = {f.name: f.default for f in dataclasses.fields(PointerReport)
             if f.name not in _DECODED and f.default is not dataclasses.MISSING}
_REPORT_SLOTS = tuple(PointerReport.__slots__)
_FAST_REPORTS = set(_REPORT_SLOTS) == set(_DECODED) | set(_DEFAULTS) and len(_REPORT_SLOTS) == len(_DECODED) + len(_DEFAULTS)


@dataclass(frozen=True, slots=True)
class Control:
    """One control the decoder reads: where its bits are and what they mean."""

    name: str  # axis name, or "buttons"
    report_id: int
    bit_offset: int
    size: int
    signed: bool
    usage: int
    scale: int = 1  # factor to this axis' units (resolution multiplier ratio)
    button: int = 0  # Variable button control: its 1-based button number
    array: tuple[int, ...] = ()  # Array button control: button number per (value - logical_min), 0 = none
    logical_min: int = 0


def _button_tuple(mask: int) -> tuple[int, ...]:
    out = []
    n = 1
    while mask:
        if mask & 1:
            out.append(n)
        mask >>= 1
        n += 1
    return tuple(out)


class PointerDecoder:
    """Decodes one device's input reports into PointerReports (see the module docstring)."""

    def __init__(self, descriptor: bytes | bytearray | ReportDescriptor) -> None:
        self.descriptor = descriptor if isinstance(descriptor, ReportDescriptor) else ReportDescriptor.from_bytes(descriptor)
        self.axes: dict[str, AxisInfo] = {}
        self.ignored: list[str] = []  # each refusal once, in descriptor order
        self._refused: set[str] = set()
        self._described: tuple[HidField | None, str] = (None, "")
        self.counters: dict[str, int] = {"reports": 0, "decoded": 0, "short": 0, "unknown_id": 0, "ignored": 0}
        self.controls: dict[int, list[Control]] = {}  # report ID -> controls, in bit order
        self._numbered = self.descriptor.uses_report_ids
        self._compile_controls()
        if not any(name in self.axes for name in NAMED_AXES) and not self._dials:
            raise DescriptorError(self._nothing_usable_message())
        self._order = [n for n in NAMED_AXES if n in self.axes] + list(self._dials)
        self.buttons = len({c.button for cs in self.controls.values() for c in cs if c.button}
                           | {b for cs in self.controls.values() for c in cs for b in c.array if b})
        self._compile_code()

    # -- compile: descriptor -> controls --------------------------------------------
    def _multipliers(self) -> dict[int, int]:
        """Collection index -> effective Resolution Multiplier (kernel hid_apply_multiplier)."""
        desc = self.descriptor
        out: dict[int, int] = {}
        for report in desc.feature_reports.values():
            for f in report.fields:
                if f.is_constant or hut.GD_RESOLUTION_MULTIPLIER not in f.usages:
                    continue
                m = 1
                if f.logical_max != f.logical_min:
                    # The kernel sets the feature to Logical Maximum; the effective value is then:
                    m = (f.logical_max - f.logical_min) // (f.logical_max - f.logical_min) * (f.physical_max - f.physical_min) + f.physical_min
                if m == 0 or not -255 <= m <= 255:
                    m = 1
                chain = desc.ancestors(f.collection)
                target = next((c for c in chain if c.type == CollectionType.LOGICAL), chain[-1] if chain else None)
                if target is not None:
                    out[target.index] = m
        return out

    def _field_multiplier(self, f: HidField, multipliers: dict[int, int]) -> int:
        m = 1
        for c in reversed(self.descriptor.ancestors(f.collection)):  # outermost first; inner ones win
            m = multipliers.get(c.index, m)
        return m

    def _refuse(self, f: HidField, why: str) -> None:
        """List a refused control of ``f``.  A field can carry thousands of usages (one per
        control, up to HID_MAX_USAGES) that all meet the same refusal: describing the field
        costs O(usages), so it is done once per field, and each message is kept once."""
        if self._described[0] is not f:
            self._described = (f, describe_field(f))
        message = f"{self._described[1]}: {why}"
        if message not in self._refused:
            self._refused.add(message)
            self.ignored.append(message)

    @staticmethod
    def _classify(u: int, f: HidField) -> str | None:
        if u == hut.GD_X:
            return "dx" if f.is_relative else "x"
        if u == hut.GD_Y:
            return "dy" if f.is_relative else "y"
        if u == hut.GD_WHEEL:
            return "wheel" if f.is_relative else "dial"
        if u == hut.AC_PAN:
            return "hwheel" if f.is_relative else "dial"
        if u in DIAL_USAGES:
            return "dial"
        if u >> 16 == hut.BUTTON and u & 0xFFFF:
            return "button"
        if u == hut.DIG_TIP_SWITCH:
            return "tip"
        return None

    def _compile_controls(self) -> None:
        multipliers = self._multipliers()
        self._dials: list[str] = []
        units: dict[str, int] = {}  # axis -> resolution multiplier of its first field
        tips: dict[int, Control] = {}
        has_buttons = False
        button_controls = 0
        for rid, report in self.descriptor.input_reports.items():
            controls: list[Control] = []
            seen: set[str] = set()
            for f in report.fields:
                if f.is_constant or f.is_padding:
                    continue
                if f.size == 0 or f.size > MAX_FIELD_BITS:
                    self._refuse(f, f"{f.size}-bit values are not decoded")
                    continue
                if f.is_array:
                    buttons = tuple((u & 0xFFFF) if u >> 16 == hut.BUTTON and (u & 0xFFFF) <= MAX_BUTTONS else 0
                                    for u in f.usages)
                    if any(buttons):
                        has_buttons = True
                        if button_controls + f.count > MAX_BUTTONS:
                            self._refuse(f, f"buttons past the {MAX_BUTTONS}th are not decoded")
                            continue
                        button_controls += f.count
                        for i in range(f.count):
                            controls.append(Control("buttons", rid, f.control_offset(i), f.size, f.signed,
                                                    f.usages[0], array=buttons, logical_min=f.logical_min))
                    continue
                mult = self._field_multiplier(f, multipliers)
                for i, u in enumerate(f.usages):
                    kind = self._classify(u, f)
                    if kind is None:
                        continue
                    if kind not in ("button", "tip") and not f.is_relative and f.logical_max <= f.logical_min:
                        # An absolute axis (or wrapping counter) with no range has no position to
                        # scale to the sphere: refused here, it cannot crash the pointer stage.
                        self._refuse(f, f"absolute {kind} with an empty logical "
                                            f"range [{f.logical_min}..{f.logical_max}]")
                        continue
                    offset = f.control_offset(i)
                    if kind == "button":
                        has_buttons = True
                        if button_controls >= MAX_BUTTONS or (u & 0xFFFF) > MAX_BUTTONS:
                            self._refuse(f, f"buttons past the {MAX_BUTTONS}th are not decoded")
                            continue
                        button_controls += 1
                        controls.append(Control("buttons", rid, offset, f.size, f.signed, u, button=u & 0xFFFF))
                    elif kind == "tip":
                        tips.setdefault(rid, Control("buttons", rid, offset, f.size, f.signed, u, button=1))
                    elif kind == "dial":
                        if len(self._dials) >= MAX_DIALS:
                            self._refuse(f, f"dials past the {MAX_DIALS}th are not decoded (the kernel's ABS_CNT)")
                            continue
                        name = f"dial{len(self._dials)}"
                        self._dials.append(name)
                        self.axes[name] = self._axis_info(name, f, mult)
                        controls.append(Control(name, rid, offset, f.size, f.signed, u))
                    elif kind in seen:
                        self._refuse(f, f"a second {kind} in report {rid}")
                    elif kind not in self.axes:
                        self.axes[kind] = self._axis_info(kind, f, mult)
                        units[kind] = mult
                        seen.add(kind)
                        controls.append(Control(kind, rid, offset, f.size, f.signed, u))
                    else:
                        first = self.axes[kind]
                        same = (first.relative, first.logical_min, first.logical_max) == (f.is_relative, f.logical_min, f.logical_max)
                        if not same or units[kind] % mult:
                            self._refuse(f, f"{kind} differs from its first field")
                            continue
                        seen.add(kind)
                        controls.append(Control(kind, rid, offset, f.size, f.signed, u, scale=units[kind] // mult))
            self.controls[rid] = controls
        if not has_buttons:
            for rid, tip in tips.items():
                self.controls[rid].append(tip)
        for rid in self.controls:
            self.controls[rid].sort(key=lambda c: c.bit_offset)

    @staticmethod
    def _axis_info(name: str, f: HidField, mult: int) -> AxisInfo:
        pmin, pmax = f.effective_physical
        return AxisInfo(
            name=name, relative=f.is_relative, logical_min=f.logical_min, logical_max=f.logical_max,
            wrap=f.is_wrap, physical_min=pmin, physical_max=pmax,
            resolution_multiplier=mult if name in ("wheel", "hwheel") else 1,
        )

    def _nothing_usable_message(self) -> str:
        found = [describe_field(f) for f in self.descriptor.input_fields() if not f.is_padding]
        apps = ", ".join(hut.usage_name(u) for u in self.descriptor.applications) or "none"
        listing = "; ".join(found) if found else "no input fields at all"
        refused = f"; refused: {'; '.join(self.ignored)}" if self.ignored else ""
        return (
            "descriptor has no usable pointer fields (relative or absolute X/Y, Wheel, AC Pan, "
            f"Z/Rx/Ry/Rz/Slider/Dial); applications: {apps}; found: {listing}{refused}"
        )

    # -- compile: controls -> code ------------------------------------------------------
    def _compile_code(self) -> None:
        held_index: dict[str, int] = {}
        for name in self._order:
            if not self.axes[name].relative:
                held_index[name] = len(held_index)
        button_groups = [rid for rid, cs in self.controls.items() if any(c.name == "buttons" for c in cs)]
        for rid in button_groups:
            held_index[f"buttons{rid}"] = len(held_index)
        self._held_index = held_index
        self._held: list[int] = [0] * len(held_index)
        for name, k in held_index.items():
            if not name.startswith("buttons"):
                self._held[k] = self.axes[name].logical_min
        self._button_cache: dict[int, tuple[int, ...]] = {0: ()}
        self._plans: dict[int, object] = {}
        self._sources: dict[int, str] = {}
        self._need: dict[int, int] = {}
        namespace_base = {
            "from_bytes": int.from_bytes, "counters": self.counters, "H": self._held,
            "BT": self._button_cache, "bt": self._buttons_for, "PR": PointerReport,
            "new": object.__new__,
        }
        if _FAST_REPORTS:
            for slot in _REPORT_SLOTS:
                namespace_base[f"s_{slot}"] = PointerReport.__dict__[slot].__set__
            namespace_base.update({f"D_{name}": value for name, value in _DEFAULTS.items()})
        for rid, controls in self.controls.items():
            if not controls:
                continue
            source, namespace = self._plan_source(rid, controls, held_index, button_groups)
            namespace.update(namespace_base)
            exec(compile(source, f"<PointerDecoder report {rid}>", "exec"), namespace)  # noqa: S102 - our own generated code
            self._plans[rid] = namespace["decode_report"]
            self._sources[rid] = source

    def _buttons_for(self, mask: int) -> tuple[int, ...]:
        buttons = _button_tuple(mask)
        if len(self._button_cache) < 4096:  # hostile input cannot grow it without bound
            self._button_cache[mask] = buttons
        return buttons

    def _plan_source(self, rid: int, controls: list[Control], held_index: dict[str, int],
                     button_groups: list[int]) -> tuple[str, dict]:
        need = max((c.bit_offset + c.size + 7) // 8 for c in controls)
        self._need[rid] = need
        lines = [
            "def decode_report(data, t_us, device):",
            f"    if len(data) < {need}:",
            "        counters['short'] += 1",
            "        return None",
            "    counters['decoded'] += 1",
            "    v = from_bytes(data, 'little')",
        ]
        namespace: dict = {}
        carried: set[str] = set()
        buttons = [c for c in controls if c.name == "buttons"]
        for c in controls:
            if c.name == "buttons":
                continue
            var = f"a_{c.name}"
            lines.append(f"    {var} = (v >> {c.bit_offset}) & {(1 << c.size) - 1:#x}")
            if c.signed:
                lines.append(f"    {var} -= ({var} & {1 << (c.size - 1):#x}) << 1")
            if c.scale != 1:
                lines.append(f"    {var} *= {c.scale}")
            if c.name in held_index:
                lines.append(f"    H[{held_index[c.name]}] = {var}")
            carried.add(c.name)
        if buttons:
            lines.append("    m = 0")
            lines.extend(self._button_lines(buttons, namespace))
            lines.append(f"    H[{held_index[f'buttons{rid}']}] = m")
        if button_groups:
            mask = " | ".join(f"H[{held_index[f'buttons{g}']}]" for g in button_groups)
            lines.append(f"    b = {mask}")
            lines.append("    buttons = BT.get(b)")
            lines.append("    if buttons is None:")
            lines.append("        buttons = bt(b)")
        else:
            lines.append("    buttons = ()")

        def expr(name: str) -> str:
            if name in carried:
                return f"a_{name}"
            if name not in self.axes:
                return "None"
            return f"H[{held_index[name]}]" if name in held_index else "0"

        values = {name: expr(name) for name in NAMED_AXES}
        dials = "(" + "".join(f"{expr(d)}, " for d in self._dials) + ")"
        args = ["t_us", "device", "buttons"] + [values[n] for n in NAMED_AXES] + [dials]
        if _FAST_REPORTS:
            given = dict(zip(_DECODED, args))
            lines.append("    r = new(PR)")
            lines.extend(f"    s_{slot}(r, {given.get(slot, f'D_{slot}')})" for slot in _REPORT_SLOTS)
            lines.append("    return r")
        else:
            lines.append(f"    return PR({', '.join(args)})")
        return "\n".join(lines) + "\n", namespace

    @staticmethod
    def _button_lines(buttons: list[Control], namespace: dict) -> list[str]:
        lines: list[str] = []
        i = 0
        while i < len(buttons):
            c = buttons[i]
            if c.array:
                table = f"ARR{len(namespace)}"
                namespace[table] = tuple((1 << (b - 1)) if b else 0 for b in c.array)
                lines.append(f"    e = (v >> {c.bit_offset}) & {(1 << c.size) - 1:#x}")
                if c.signed:
                    lines.append(f"    e -= (e & {1 << (c.size - 1):#x}) << 1")
                lines.append(f"    e -= {c.logical_min}")
                lines.append(f"    if 0 <= e < {len(c.array)}:")
                lines.append(f"        m |= {table}[e]")
                i += 1
                continue
            # A run of 1-bit buttons numbered like their bits becomes one shift and mask.
            j = i + 1
            while (j < len(buttons) and c.size == 1 and buttons[j].size == 1 and not buttons[j].array
                   and buttons[j].bit_offset == c.bit_offset + (j - i)
                   and buttons[j].button == c.button + (j - i)):
                j += 1
            run = j - i
            if c.size == 1:
                shift = c.button - 1 - c.bit_offset
                part = f"(v >> {c.bit_offset}) & {(1 << run) - 1:#x}"
                lines.append(f"    m |= ({part}) << {c.button - 1}" if shift else f"    m |= v & {((1 << run) - 1) << c.bit_offset:#x}")
            else:
                lines.append(f"    if (v >> {c.bit_offset}) & {(1 << c.size) - 1:#x}:")
                lines.append(f"        m |= {1 << (c.button - 1):#x}")
            i = j
        return lines

    # -- decoding --------------------------------------------------------------------
    def source(self, report_id: int) -> str:
        """The generated code for one report ID (for debugging and review)."""
        return self._sources[report_id]

    def decode(self, raw: RawReport) -> PointerReport | None:
        """One report -> PointerReport, or None (no pointer fields in that report ID, short, unknown ID)."""
        report = self.decode_bytes(raw.data, raw.t_us, raw.device)
        if (raw.lost_before or raw.late) and report is not None:  # rare (serial faults): passed on
            report = dataclasses.replace(report, lost_before=raw.lost_before, late=raw.late)
        return report

    def decode_bytes(self, data: bytes, t_us: int, device: int = 0) -> PointerReport | None:
        """``decode`` without the RawReport wrapper, for hot loops."""
        self.counters["reports"] += 1
        if self._numbered:
            if not data:
                self.counters["short"] += 1
                return None
            rid = data[0]
        else:
            rid = 0
        plan = self._plans.get(rid)
        if plan is None:
            self.counters["ignored" if rid in self.descriptor.input_reports else "unknown_id"] += 1
            return None
        return plan(data, t_us, device)

    def decode_batch(self, data: list[bytes]) -> dict[str, np.ndarray]:
        """Decode many reports at once: column arrays with the values ``decode`` gives row by row.

        Columns: ``"valid"`` (bool: decode would return a report), ``"buttons"``
        (uint64 mask, bit n-1 = button n; object ints past 64 buttons), and one
        int64 column per axis in ``.axes``.  Counters and the held state advance
        exactly as if each row had gone through ``decode``.
        """
        n = len(data)
        lengths = np.fromiter(map(len, data), dtype=np.int64, count=n)
        flat = np.frombuffer(b"".join(data), dtype=np.uint8)
        starts = np.zeros(n, dtype=np.int64)
        if n > 1:
            np.cumsum(lengths[:-1], out=starts[1:])
        return self.decode_packed(flat, starts, lengths)

    def decode_packed(self, flat: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> dict[str, np.ndarray]:
        """``decode_batch`` on packed reports: report i is ``flat[starts[i]:starts[i] + lengths[i]]``
        (what ``recording.PackedReports`` holds), so a recording is decoded without making bytes objects."""
        n = len(starts)
        self.counters["reports"] += n
        if n and len(flat) == 0:
            flat = np.zeros(1, dtype=np.uint8)
        if self._numbered:
            nonempty = lengths > 0
            rids = np.full(n, -1, dtype=np.int64)
            rids[nonempty] = flat[starts[nonempty]]
            self.counters["short"] += int(n - nonempty.sum())
        else:
            rids = np.zeros(n, dtype=np.int64)
        wide = self.buttons and max(
            [c.button for cs in self.controls.values() for c in cs] + [b for cs in self.controls.values() for c in cs for b in c.array]
        ) > 64
        mask_dtype = object if wide else np.uint64
        valid = np.zeros(n, dtype=bool)
        values: dict[str, np.ndarray] = {}
        carried: dict[str, np.ndarray] = {}  # absolute axes and button groups: rows that set them
        known = rids >= 0
        for rid, report in self.descriptor.input_reports.items():
            if rid not in self._plans:
                hits = rids == rid
                self.counters["ignored"] += int(hits.sum())
                known &= ~hits
        for rid, plan in self._plans.items():
            hits = rids == rid
            known &= ~hits
            need = self._need[rid]
            ok = hits & (lengths >= need)
            self.counters["short"] += int((hits & ~ok).sum())
            count = int(ok.sum())
            self.counters["decoded"] += count
            valid |= ok
            if not count:
                continue
            rows = flat[starts[ok][:, None] + np.arange(need)]
            masks = None
            for c in self.controls[rid]:
                col = extract_column(rows, c.bit_offset, c.size, c.signed)
                if c.name == "buttons":
                    if c.array:
                        table = np.array([(1 << (b - 1)) if b else 0 for b in c.array] + [0], dtype=mask_dtype)
                        idx = col - c.logical_min
                        idx = np.where((idx >= 0) & (idx < len(c.array)), idx, len(c.array))
                        part = table[idx]
                    else:
                        part = (col != 0).astype(np.uint64)
                        part = part.astype(object) << (c.button - 1) if wide else part << np.uint64(c.button - 1)
                    masks = part if masks is None else masks | part
                    continue
                if c.scale != 1:
                    col = col * c.scale
                full = values.setdefault(c.name, np.zeros(n, dtype=np.int64))
                full[ok] = col
                if c.name in self._held_index:
                    carried[c.name] = carried.get(c.name, np.zeros(n, dtype=bool)) | ok
            if masks is not None:
                key = f"buttons{rid}"
                full = values.setdefault(key, np.zeros(n, dtype=mask_dtype))
                full[ok] = masks
                carried[key] = ok
        self.counters["unknown_id"] += int(known.sum())

        # Held state: forward-fill every absolute axis and button group from the rows that carry it.
        index = np.arange(n)
        for name, k in self._held_index.items():
            rows_set = carried.get(name)
            dtype = mask_dtype if name.startswith("buttons") else np.int64
            if rows_set is None or n == 0:
                values[name] = np.full(n, self._held[k], dtype=dtype)
                continue
            last = np.maximum.accumulate(np.where(rows_set, index, -1))
            col = values[name][np.maximum(last, 0)]
            if dtype is object:
                col = np.where(last >= 0, col, self._held[k])
            else:
                col = np.where(last >= 0, col, np.array(self._held[k], dtype=dtype))
            values[name] = col
            self._held[k] = int(col[-1])

        out: dict[str, np.ndarray] = {"valid": valid}
        buttons = np.zeros(n, dtype=mask_dtype)
        for name in self._held_index:
            if name.startswith("buttons"):
                buttons = buttons | values[name]
        out["buttons"] = buttons
        for name in self._order:
            out[name] = values.get(name, np.zeros(n, dtype=np.int64))
        return out

    # -- description -------------------------------------------------------------------
    def describe(self) -> str:
        """One line: ``"3 buttons, dx dy (16-bit rel), wheel x12"`` style, for listings."""
        parts = [f"{self.buttons} buttons"] if self.buttons else []
        for name in self._order:
            a = self.axes[name]
            text = name + ("" if a.relative else f" [{a.logical_min}..{a.logical_max}]")
            if a.resolution_multiplier != 1:
                text += f" x{a.resolution_multiplier}"
            if a.wrap:
                text += " wrap"
            parts.append(text)
        return ", ".join(parts)


def buttons_from_mask(mask: int) -> tuple[int, ...]:
    """Bit n-1 set -> button n pressed (the ``"buttons"`` column of ``decode_batch``)."""
    return _button_tuple(int(mask))

