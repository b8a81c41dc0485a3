"""HID report descriptors: items in, reports and fields out (HID 1.11, section 6.2.2).

Rules of this module:

* Parsing follows the spec's item state tables, the way the Linux kernel's
  ``drivers/hid/hid-core.c`` does: a *Global* table (``_Globals``) that Push and
  Pop save and restore **whole** (hid-tools 0.12 copies ``unit_exponent`` into
  ``unit`` on Push and loses the exponent; we copy every entry), and a *Local*
  table (``_Locals``) that every Main item resets.
* Where the spec leaves room, the kernel's reading wins, because that is what
  the device was tested against: 16-bit usages take the Usage Page in effect at
  the Main item when the page changed after them; Logical/Physical Maximum are
  signed only when the matching Minimum is negative; a Main item with more
  controls than usages repeats the last usage (spec 6.2.2.8: "the third usage
  would also be assigned to the fourth and fifth controls"); a Main item with no
  usage at all is padding.
* ``ReportDescriptor.from_bytes`` raises ``DescriptorError`` naming the byte
  offset for anything it cannot make sense of; unknown Local and Main tags and
  reserved item types are skipped and listed in ``.warnings`` (as the kernel does).
* ``to_bytes()`` returns exactly the bytes parsed (items keep their raw bytes).

Report IDs: ``report_id`` 0 means "this descriptor has no Report ID items"
(the kernel's convention); bit offsets count from the first byte of the report
*as the device sends it*, so they include the report-ID byte when there is one.
"""

from __future__ import annotations

import dataclasses
import enum
from dataclasses import dataclass, field

from arcball_hid.errors import DescriptorError
from arcball_hid.hidspec import usages as hut

# Limits from the kernel (include/linux/hid.h): a descriptor that exceeds them
# does not work on Linux either, and they bound what a hostile one can make us do.
HID_MAX_DESCRIPTOR_SIZE = 4096  # bytes (usbhid refuses a longer one)
HID_MAX_USAGES = 12288
HID_MAX_FIELDS = 256  # fields with usages per report (hid_register_field: "too many fields in report")
HID_MAX_BUFFER_SIZE = 16384  # bytes per report
HID_GLOBAL_STACK_SIZE = 4
HID_COLLECTION_STACK_SIZE = 4 * 64  # generous; the kernel grows its stack on demand
MAX_REPORT_SIZE_BITS = 256


class ItemType(enum.IntEnum):
    MAIN = 0
    GLOBAL = 1
    LOCAL = 2
    RESERVED = 3


class MainTag(enum.IntEnum):
    INPUT = 0x8
    OUTPUT = 0x9
    COLLECTION = 0xA
    FEATURE = 0xB
    END_COLLECTION = 0xC


class GlobalTag(enum.IntEnum):
    USAGE_PAGE = 0x0
    LOGICAL_MINIMUM = 0x1
    LOGICAL_MAXIMUM = 0x2
    PHYSICAL_MINIMUM = 0x3
    PHYSICAL_MAXIMUM = 0x4
    UNIT_EXPONENT = 0x5
    UNIT = 0x6
    REPORT_SIZE = 0x7
    REPORT_ID = 0x8
    REPORT_COUNT = 0x9
    PUSH = 0xA
    POP = 0xB


class LocalTag(enum.IntEnum):
    USAGE = 0x0
    USAGE_MINIMUM = 0x1
    USAGE_MAXIMUM = 0x2
    DESIGNATOR_INDEX = 0x3
    DESIGNATOR_MINIMUM = 0x4
    DESIGNATOR_MAXIMUM = 0x5
    STRING_INDEX = 0x7
    STRING_MINIMUM = 0x8
    STRING_MAXIMUM = 0x9
    DELIMITER = 0xA


class ReportType(enum.IntEnum):
    """The three kinds of report; values are the Main item tags that declare them."""

    INPUT = MainTag.INPUT
    OUTPUT = MainTag.OUTPUT
    FEATURE = MainTag.FEATURE


class CollectionType(enum.IntEnum):
    PHYSICAL = 0x00
    APPLICATION = 0x01
    LOGICAL = 0x02
    REPORT = 0x03
    NAMED_ARRAY = 0x04
    USAGE_SWITCH = 0x05
    USAGE_MODIFIER = 0x06


# Main item data bits (HID 1.11, 6.2.2.5)
CONSTANT = 1 << 0
VARIABLE = 1 << 1
RELATIVE = 1 << 2
WRAP = 1 << 3
NONLINEAR = 1 << 4
NO_PREFERRED = 1 << 5
NULL_STATE = 1 << 6
VOLATILE = 1 << 7
BUFFERED_BYTES = 1 << 8

LONG_ITEM_PREFIX = 0xFE


@dataclass(frozen=True, slots=True)
class Item:
    """One descriptor item as it appeared: ``raw`` is its bytes, ``data`` its payload."""

    offset: int
    type: ItemType
    tag: int
    raw: bytes
    data: bytes
    long: bool = False

    @property
    def udata(self) -> int:
        return int.from_bytes(self.data, "little")

    @property
    def sdata(self) -> int:
        return int.from_bytes(self.data, "little", signed=True) if self.data else 0

    @property
    def name(self) -> str:
        tags = {ItemType.MAIN: MainTag, ItemType.GLOBAL: GlobalTag, ItemType.LOCAL: LocalTag}.get(self.type)
        try:
            return tags(self.tag).name if tags else f"reserved tag 0x{self.tag:x}"
        except ValueError:
            return f"unknown {self.type.name.lower()} tag 0x{self.tag:x}"


@dataclass(frozen=True, slots=True)
class Collection:
    index: int
    type: int  # CollectionType value (or a vendor value 0x80..0xFF)
    usage: int  # 32-bit extended usage, 0 if none
    parent: int  # index of the enclosing collection, -1 for top level
    offset: int


@dataclass(frozen=True, slots=True)
class HidField:
    """One Main item of an Input, Output or Feature report (the kernel's ``struct hid_field``).

    ``usages`` for a Variable item has one usage per control (``len == count``; the
    last declared usage repeats, per spec); for an Array item it lists the usages a
    control can select (``usages[value - logical_min]``); padding has ``()``.
    """

    report_type: ReportType
    report_id: int
    bit_offset: int
    size: int
    count: int
    flags: int
    usages: tuple[int, ...]
    logical_min: int
    logical_max: int
    physical_min: int
    physical_max: int
    unit: int
    unit_exponent: int
    collection: int  # index into ReportDescriptor.collections, -1 = outside any
    application: int  # usage of the enclosing top-level Application collection, 0 = none
    offset: int  # byte offset of the Main item in the descriptor (for messages)

    @property
    def is_constant(self) -> bool:
        return bool(self.flags & CONSTANT)

    @property
    def is_variable(self) -> bool:
        return bool(self.flags & VARIABLE)

    @property
    def is_array(self) -> bool:
        return not self.flags & VARIABLE

    @property
    def is_relative(self) -> bool:
        return bool(self.flags & RELATIVE)

    @property
    def is_wrap(self) -> bool:
        return bool(self.flags & WRAP)

    @property
    def is_padding(self) -> bool:
        return not self.usages

    @property
    def signed(self) -> bool:
        """Values are two's complement when Logical Minimum is negative (spec 6.2.2.7, kernel)."""
        return self.logical_min < 0

    @property
    def effective_physical(self) -> tuple[int, int]:
        """Physical range, or the logical range when both physical bounds are 0 (spec 6.2.2.7)."""
        if self.physical_min == 0 and self.physical_max == 0:
            return self.logical_min, self.logical_max
        return self.physical_min, self.physical_max

    def control_offset(self, index: int) -> int:
        """Bit offset of control ``index`` (0 <= index < count) from the start of the report."""
        return self.bit_offset + index * self.size

    @property
    def bit_end(self) -> int:
        return self.bit_offset + self.size * self.count


@dataclass(frozen=True, slots=True)
class HidReport:
    """All fields of one (report type, report ID), in the order the bits are sent."""

    report_type: ReportType
    report_id: int
    fields: tuple[HidField, ...]
    bit_size: int  # including the 8 bits of the report-ID byte when numbered

    @property
    def size(self) -> int:
        """Bytes the device sends for this report, report-ID byte included."""
        return (self.bit_size + 7) // 8

    @property
    def numbered(self) -> bool:
        return self.report_id != 0


@dataclass(slots=True)
class _Globals:
    """The spec's Global item state table; Push saves a copy of all of it."""

    usage_page: int = 0
    logical_min: int = 0
    logical_max: int = 0
    physical_min: int = 0
    physical_max: int = 0
    unit_exponent: int = 0
    unit: int = 0
    report_size: int = 0
    report_id: int = 0
    report_count: int = 0


@dataclass(slots=True)
class _Locals:
    """The spec's Local item state table; every Main item resets it."""

    usages: list[int] = field(default_factory=list)  # 32-bit extended usages, in order
    usage_sizes: list[int] = field(default_factory=list)  # payload size of each Usage item
    usage_minimum: int = 0
    usage_minimum_size: int = 0
    delimiter_depth: int = 0
    delimiter_sets: int = 0  # closed delimiter sets so far; usages after the first set are alternatives


def parse_items(data: bytes) -> list[Item]:
    """Split a descriptor into items.  Raises DescriptorError naming the offset of a truncated item."""
    items: list[Item] = []
    pos, end = 0, len(data)
    while pos < end:
        prefix = data[pos]
        if prefix == LONG_ITEM_PREFIX:
            # Long item (6.2.2.3): bDataSize, bLongItemTag, data.  No tag is defined; keep and skip.
            if pos + 3 > end:
                raise DescriptorError(f"offset {pos}: long item header truncated")
            size = data[pos + 1]
            stop = pos + 3 + size
            if stop > end:
                raise DescriptorError(f"offset {pos}: long item needs {size} data bytes, {end - pos - 3} left")
            items.append(Item(pos, ItemType.RESERVED, data[pos + 2], data[pos:stop], data[pos + 3:stop], long=True))
            pos = stop
            continue
        size = (0, 1, 2, 4)[prefix & 0x3]
        stop = pos + 1 + size
        if stop > end:
            raise DescriptorError(
                f"offset {pos}: item 0x{prefix:02x} needs {size} data bytes, {end - pos - 1} left (truncated descriptor)"
            )
        items.append(Item(pos, ItemType((prefix >> 2) & 0x3), prefix >> 4, data[pos:stop], data[pos + 1:stop]))
        pos = stop
    return items


class ReportDescriptor:
    """A parsed report descriptor: its items, collections and reports.

    Build with ``ReportDescriptor.from_bytes(data)`` (may raise DescriptorError);
    ``to_bytes()`` gives the same bytes back.  Reports are in ``input_reports``,
    ``output_reports`` and ``feature_reports``, dicts keyed by report ID (0 = no IDs).
    """

    def __init__(self, items: list[Item]) -> None:
        self.items: tuple[Item, ...] = tuple(items)
        self.collections: list[Collection] = []
        self.warnings: list[str] = []
        self.uses_report_ids = False
        self._fields: dict[tuple[ReportType, int], list[HidField]] = {}
        self._bits: dict[tuple[ReportType, int], int] = {}
        self._used_fields: dict[tuple[ReportType, int], int] = {}

        # Variables used only while parsing (deleted at the end, as hid-tools does).
        self._glob = _Globals()
        self._stack: list[_Globals] = []
        self._local = _Locals()
        self._open: list[int] = []  # indexes of open collections
        for item in self.items:
            self._parse_item(item)
        if self._open:
            raise DescriptorError(f"offset {len(self.to_bytes())}: {len(self._open)} collection(s) not closed at end of descriptor")
        del self._glob, self._stack, self._local, self._open

        reports: dict[ReportType, dict[int, HidReport]] = {t: {} for t in ReportType}
        for (rtype, rid), fields in self._fields.items():
            reports[rtype][rid] = HidReport(rtype, rid, tuple(fields), self._bits[(rtype, rid)])
        del self._fields, self._bits, self._used_fields
        self.input_reports: dict[int, HidReport] = reports[ReportType.INPUT]
        self.output_reports: dict[int, HidReport] = reports[ReportType.OUTPUT]
        self.feature_reports: dict[int, HidReport] = reports[ReportType.FEATURE]

    # -- named constructors and their inverse ------------------------------------
    @classmethod
    def from_bytes(cls, data: bytes | bytearray | list[int]) -> "ReportDescriptor":
        """Parse a descriptor.  Raises DescriptorError (message names the byte offset)."""
        try:
            raw = bytes(data)
        except (TypeError, ValueError) as exc:
            raise DescriptorError(f"not a byte string: {exc}") from None
        if not raw:
            raise DescriptorError("offset 0: empty report descriptor")
        if len(raw) > HID_MAX_DESCRIPTOR_SIZE:
            raise DescriptorError(f"{len(raw)} bytes: a report descriptor has at most {HID_MAX_DESCRIPTOR_SIZE} "
                                  "(the kernel's HID_MAX_DESCRIPTOR_SIZE)")
        return cls(parse_items(raw))

    def to_bytes(self) -> bytes:
        return b"".join(item.raw for item in self.items)

    # -- queries -----------------------------------------------------------------
    @property
    def applications(self) -> list[int]:
        """Usages of the top-level Application collections, in order (e.g. GD_MOUSE)."""
        return [c.usage for c in self.collections if c.parent == -1 and c.type == CollectionType.APPLICATION]

    def ancestors(self, collection: int) -> list[Collection]:
        """The collection itself and every enclosing one, innermost first."""
        chain = []
        while collection != -1:
            c = self.collections[collection]
            chain.append(c)
            collection = c.parent
        return chain

    def input_fields(self) -> list[HidField]:
        return [f for r in self.input_reports.values() for f in r.fields]

    def __repr__(self) -> str:
        ids = sorted(self.input_reports)
        return f"ReportDescriptor({len(self.to_bytes())} bytes, input reports {ids})"

    # -- the parser ----------------------------------------------------------------
    def _parse_item(self, item: Item) -> None:
        if item.long or item.type == ItemType.RESERVED:
            self.warnings.append(f"offset {item.offset}: {'long' if item.long else 'reserved'} item skipped")
        elif item.type == ItemType.MAIN:
            self._parse_main(item)
        elif item.type == ItemType.GLOBAL:
            self._parse_global(item)
        else:
            self._parse_local(item)

    def _parse_global(self, item: Item) -> None:
        g = self._glob
        tag = item.tag
        if tag == GlobalTag.USAGE_PAGE:
            g.usage_page = item.udata & 0xFFFF
        elif tag == GlobalTag.LOGICAL_MINIMUM:
            g.logical_min = item.sdata
        elif tag == GlobalTag.LOGICAL_MAXIMUM:
            g.logical_max = item.sdata if g.logical_min < 0 else item.udata
        elif tag == GlobalTag.PHYSICAL_MINIMUM:
            g.physical_min = item.sdata
        elif tag == GlobalTag.PHYSICAL_MAXIMUM:
            g.physical_max = item.sdata if g.physical_min < 0 else item.udata
        elif tag == GlobalTag.UNIT_EXPONENT:
            raw = item.udata
            # 1.11 defines a 4-bit signed nibble (0xE = -2); larger payloads are plain signed.
            g.unit_exponent = (raw - 16 if raw > 7 else raw) if raw <= 0xF else item.sdata
        elif tag == GlobalTag.UNIT:
            g.unit = item.udata
        elif tag == GlobalTag.REPORT_SIZE:
            if item.udata > MAX_REPORT_SIZE_BITS:
                raise DescriptorError(f"offset {item.offset}: Report Size {item.udata} exceeds {MAX_REPORT_SIZE_BITS} bits")
            g.report_size = item.udata
        elif tag == GlobalTag.REPORT_ID:
            rid = item.udata
            if rid == 0 or rid > 255:
                raise DescriptorError(f"offset {item.offset}: Report ID {rid} is invalid (must be 1..255)")
            g.report_id = rid
            self.uses_report_ids = True
        elif tag == GlobalTag.REPORT_COUNT:
            if item.udata > HID_MAX_USAGES:
                raise DescriptorError(f"offset {item.offset}: Report Count {item.udata} exceeds {HID_MAX_USAGES}")
            g.report_count = item.udata
        elif tag == GlobalTag.PUSH:
            if len(self._stack) >= HID_GLOBAL_STACK_SIZE:
                raise DescriptorError(f"offset {item.offset}: Push overflows the global stack ({HID_GLOBAL_STACK_SIZE} deep)")
            self._stack.append(dataclasses.replace(g))  # a copy of every entry, unit exponent included
        elif tag == GlobalTag.POP:
            if not self._stack:
                raise DescriptorError(f"offset {item.offset}: Pop with an empty global stack")
            self._glob = self._stack.pop()
        else:
            raise DescriptorError(f"offset {item.offset}: unknown global item tag 0x{tag:x}")

    def _add_usage(self, value: int, size: int, offset: int) -> None:
        loc = self._local
        if loc.delimiter_sets > 0 and loc.delimiter_depth > 0:
            return  # an alternative usage of a delimited set: the first set wins (kernel)
        if len(loc.usages) >= HID_MAX_USAGES:
            raise DescriptorError(f"offset {offset}: more than {HID_MAX_USAGES} usages before one Main item")
        # A 1- or 2-byte usage is a usage ID on the current page; 4 bytes carry their own page.
        loc.usages.append(value if size == 4 else (self._glob.usage_page << 16) | (value & 0xFFFF))
        loc.usage_sizes.append(size)

    def _parse_local(self, item: Item) -> None:
        loc = self._local
        tag = item.tag
        size = len(item.data)
        if tag == LocalTag.USAGE:
            self._add_usage(item.udata, size, item.offset)
        elif tag == LocalTag.USAGE_MINIMUM:
            loc.usage_minimum = item.udata
            loc.usage_minimum_size = size
        elif tag == LocalTag.USAGE_MAXIMUM:
            low, high = loc.usage_minimum, item.udata
            if size == 4 and loc.usage_minimum_size < 4:
                low |= high & 0xFFFF0000
            elif size < 4 and loc.usage_minimum_size == 4:
                high |= low & 0xFFFF0000
                size = 4
            if high - low + 1 + len(loc.usages) > HID_MAX_USAGES:
                raise DescriptorError(
                    f"offset {item.offset}: usage range {low:#x}..{high:#x} exceeds {HID_MAX_USAGES} usages"
                )
            if loc.delimiter_sets > 0 and loc.delimiter_depth > 0:
                return  # as in _add_usage: an alternative set of a delimiter
            if size < 4:  # both ends are 16-bit usage IDs (at most 0xffff) on the current page
                page = self._glob.usage_page << 16
                low, high = page | low, page | high
            # One extend rather than a call per usage: a range holds up to HID_MAX_USAGES.
            loc.usages.extend(range(low, high + 1))
            loc.usage_sizes.extend([size] * max(high - low + 1, 0))
        elif tag == LocalTag.DELIMITER:
            if item.udata == 1:
                if loc.delimiter_depth:
                    raise DescriptorError(f"offset {item.offset}: nested Delimiter")
                loc.delimiter_depth = 1
            else:
                if not loc.delimiter_depth:
                    raise DescriptorError(f"offset {item.offset}: Delimiter close without open")
                loc.delimiter_depth = 0
                loc.delimiter_sets += 1
        elif tag not in LocalTag._value2member_map_:
            self.warnings.append(f"offset {item.offset}: unknown local item tag 0x{tag:x} skipped")
        # (the other local items, designators and strings, are nothing the pointer path uses)

    def _concatenate_last_usage_page(self) -> None:
        """Kernel ``hid_concatenate_last_usage_page``: a Usage Page set after the last
        16-bit usages applies to them, back to the first usage already on that page."""
        loc, page = self._local, self._glob.usage_page
        for i in range(len(loc.usages) - 1, -1, -1):
            if loc.usage_sizes[i] == 4:
                continue
            if loc.usages[i] >> 16 == page:
                break
            loc.usages[i] = (page << 16) | (loc.usages[i] & 0xFFFF)

    def _parse_main(self, item: Item) -> None:
        tag = item.tag
        if tag == MainTag.COLLECTION:
            self._concatenate_last_usage_page()
            if len(self._open) >= HID_COLLECTION_STACK_SIZE:
                raise DescriptorError(f"offset {item.offset}: collections nested deeper than {HID_COLLECTION_STACK_SIZE}")
            usage = self._local.usages[0] if self._local.usages else 0
            parent = self._open[-1] if self._open else -1
            index = len(self.collections)
            self.collections.append(Collection(index, item.udata & 0xFF, usage, parent, item.offset))
            self._open.append(index)
        elif tag == MainTag.END_COLLECTION:
            if not self._open:
                raise DescriptorError(f"offset {item.offset}: End Collection without an open Collection")
            self._open.pop()
        elif tag in (MainTag.INPUT, MainTag.OUTPUT, MainTag.FEATURE):
            self._concatenate_last_usage_page()
            self._add_field(ReportType(tag), item)
        else:
            self.warnings.append(f"offset {item.offset}: unknown main item tag 0x{tag:x} skipped")
        self._local = _Locals()

    def _add_field(self, rtype: ReportType, item: Item) -> None:
        g, loc = self._glob, self._local
        if g.logical_max < g.logical_min:  # the kernel refuses the whole descriptor too
            raise DescriptorError(
                f"offset {item.offset}: Logical Maximum {g.logical_max} < Logical Minimum {g.logical_min}"
            )
        key = (rtype, g.report_id)
        start = self._bits.setdefault(key, 8 if g.report_id else 0)
        self._fields.setdefault(key, [])
        total = start + g.report_size * g.report_count
        if total > (HID_MAX_BUFFER_SIZE - 1) * 8:
            raise DescriptorError(f"offset {item.offset}: report {g.report_id} is longer than {HID_MAX_BUFFER_SIZE} bytes")
        self._bits[key] = total

        flags = item.udata
        usages: tuple[int, ...] = ()
        if loc.usages:
            # The kernel counts only fields with usages (it drops padding before registering).
            fields = self._used_fields[key] = self._used_fields.get(key, 0) + 1
            if fields > HID_MAX_FIELDS:
                raise DescriptorError(
                    f"offset {item.offset}: {rtype.name.lower()} report {g.report_id} has more than "
                    f"{HID_MAX_FIELDS} fields with usages (the kernel's HID_MAX_FIELDS)"
                )
            if flags & VARIABLE:
                n = max(g.report_count, 0)
                # Fewer usages than controls: the last one repeats (spec 6.2.2.8).
                usages = tuple(loc.usages[:n]) + (loc.usages[-1],) * (n - len(loc.usages))
            else:
                usages = tuple(loc.usages)
        application = 0
        for c in (self.collections[i] for i in self._open):
            if c.type == CollectionType.APPLICATION:
                application = c.usage
                break
        self._fields[key].append(
            HidField(
                report_type=rtype,
                report_id=g.report_id,
                bit_offset=start,
                size=g.report_size,
                count=g.report_count,
                flags=flags,
                usages=usages,
                logical_min=g.logical_min,
                logical_max=g.logical_max,
                physical_min=g.physical_min,
                physical_max=g.physical_max,
                unit=g.unit,
                unit_exponent=g.unit_exponent,
                collection=self._open[-1] if self._open else -1,
                application=application,
                offset=item.offset,
            )
        )


def describe_field(f: HidField) -> str:
    """``"report 1: 5 x 1-bit Button 1..5 (Data,Var,Abs)"`` for messages and listings."""
    kind = "Cnst" if f.is_constant else "Data"
    kind += ",Var" if f.is_variable else ",Arr"
    kind += ",Rel" if f.is_relative else ",Abs"
    if f.is_wrap:
        kind += ",Wrap"
    if not f.usages:
        what = "padding"
    else:
        first, last = hut.usage_name(f.usages[0]), hut.usage_name(f.usages[-1])
        distinct = list(dict.fromkeys(f.usages))
        if len(distinct) == 1:
            what = first
        elif len(distinct) <= 3:
            what = ", ".join(hut.usage_name(u) for u in distinct)
        else:
            what = f"{first}..{last}"
    return f"report {f.report_id}: {f.count} x {f.size}-bit {what} ({kind})"
