"""Device models: what each simulated device *is* (its HID report descriptor) and how it packs reports.

Every model builds a real HID report descriptor, one item per line with a
human comment (as hid-tools' ``tests_kernel/test_mouse.py`` does), and packs
input reports that match it byte for byte.  Models know nothing about time,
framing or faults; ``firmware_sim.firmware.Firmware`` drives them.

A model is driven with *cumulative* integer counts per motion channel (the
counts an ideal sensor has produced since power-up) and a button bitmask:

    model.channels            -> how many motion channels (2 for trackball/tablet, N for encoders)
    model.absolute            -> True if reports carry counters/positions, False for deltas
    model.delta_limits        -> (min, max) of one relative field (relative models)
    model.pack(values, buttons) -> bytes  # values: deltas (relative) or cumulative counts (absolute)
    model.reported(cumulative) -> the value the report actually shows (mod 2**16, clamped, ...)

Models:

* ``Trackball(cpi=800, wheel=False, absolute=False)``: three buttons, X/Y as
  16-bit relative deltas, or, with ``absolute=True``, 16-bit counters that wrap
  (Input item with the Wrap flag, logical 0..65535).  The descriptor states the
  CPI exactly: logical range k*cpi over physical range k inches.
* ``Encoders(count=1..3, counts_per_rev=96, absolute=False)``: a knob box,
  one Dial per encoder (8-bit deltas or 16-bit wrapping counters) and one push
  button per encoder.  The physical range, in centidegrees, states the counts
  per revolution (rounded to 0.01 degree).
* ``Tablet(width_mm=216, height_mm=135)``: an absolute pointer, X/Y 0..32767
  over the physical size in millimetres, three buttons.  Gesture counts are
  offsets from the centre of the surface, clamped at its edges.

``report_id=N`` on any model adds a Report ID item and the leading ID byte.
"""

from __future__ import annotations

import abc
import struct
from typing import ClassVar

WRAP_RANGE = 1 << 16  # absolute counters are 16-bit and wrap


def _collection_start(usage: int, report_id: int | None) -> list[int]:
    rdesc = [
        0x05, 0x01,  # Usage Page (Generic Desktop)
        0x09, usage,  # Usage (Mouse 0x02 / Multi-axis Controller 0x08)
        0xA1, 0x01,  # Collection (Application)
    ]
    if report_id is not None:
        rdesc += [0x85, report_id]  # .Report ID (report_id)
    return rdesc


def _pointer_start(report_id: int | None) -> list[int]:
    """A Mouse application holding a Pointer (Physical) collection with three buttons:
    how both the trackball and the tablet begin (each then adds its X/Y)."""
    rdesc = _collection_start(0x02, report_id)
    rdesc += [
        0x09, 0x01,  # .Usage (Pointer)
        0xA1, 0x00,  # .Collection (Physical)
    ]
    return rdesc + _buttons(3)


def _buttons(count: int) -> list[int]:
    pad = (8 - count % 8) % 8
    rdesc = [
        0x05, 0x09,  # .Usage Page (Button)
        0x19, 0x01,  # .Usage Minimum (1)
        0x29, count,  # .Usage Maximum (count)
        0x15, 0x00,  # .Logical Minimum (0)
        0x25, 0x01,  # .Logical Maximum (1)
        0x95, count,  # .Report Count (count)
        0x75, 0x01,  # .Report Size (1)
        0x81, 0x02,  # .Input (Data,Var,Abs)
    ]
    if pad:
        rdesc += [
            0x95, 0x01,  # .Report Count (1)
            0x75, pad,  # .Report Size (pad): fill the byte
            0x81, 0x03,  # .Input (Cnst,Var,Abs)
        ]
    return rdesc


def _rotation(logical_min: int, logical_max: int, counts_per_rev: int) -> list[int]:
    """Physical range in centidegrees so the descriptor states counts per revolution (HID 1.11 6.2.2.7)."""
    def centidegrees(counts: int) -> int:
        return round(counts * 36000 / counts_per_rev)

    return [
        0x37, *struct.pack("<i", centidegrees(logical_min)),  # .Physical Minimum (logical_min in 0.01 deg)
        0x47, *struct.pack("<i", centidegrees(logical_max)),  # .Physical Maximum (logical_max in 0.01 deg)
        0x65, 0x14,  # .Unit (English Rotation: degrees)
        0x55, 0x0E,  # .Unit Exponent (-2): centidegrees
    ]


_RESET_PHYSICAL = [
    0x35, 0x00,  # .Physical Minimum (0): reset the globals for what follows
    0x45, 0x00,  # .Physical Maximum (0)
    0x65, 0x00,  # .Unit (None)
    0x55, 0x00,  # .Unit Exponent (0)
]


def _wrapping_counters(usages: list[int], counts_per_rev: int | None = None) -> list[int]:
    rdesc = [0x05, 0x01]  # .Usage Page (Generic Desktop)
    for usage in usages:
        rdesc += [0x09, usage]  # .Usage (X 0x30 / Y 0x31 / Dial 0x37)
    rdesc += [
        0x15, 0x00,  # .Logical Minimum (0)
        0x27, 0xFF, 0xFF, 0x00, 0x00,  # .Logical Maximum (65535): 4-byte item, 65535 is not an int16
    ]
    if counts_per_rev:
        rdesc += _rotation(0, 65535, counts_per_rev)
    rdesc += [
        0x75, 0x10,  # .Report Size (16)
        0x95, len(usages),  # .Report Count (channels)
        0x81, 0x0A,  # .Input (Data,Var,Abs,Wrap): counter rolls over 65535 -> 0
    ]
    if counts_per_rev:
        rdesc += _RESET_PHYSICAL
    return rdesc


class DeviceModel(abc.ABC):
    """Shared packing for the models below.  Subclasses set the layout in __init__."""

    name: str
    vendor_id: ClassVar[int] = 0x1209  # pid.codes open-source VID
    product_id: ClassVar[int]
    channels: int
    absolute: bool
    buttons: int
    delta_limits: tuple[int, int] = (0, 0)
    clamped: ClassVar[bool] = False  # absolute values clamp at an edge (tablet) instead of wrapping
    descriptor: bytes

    def __init__(self, report_id: int | None) -> None:
        if report_id is not None and not 1 <= report_id <= 255:
            raise ValueError(f"report_id {report_id} out of 1..255")
        self.report_id = report_id

    def _prefix(self) -> bytes:
        return bytes([self.report_id]) if self.report_id is not None else b""

    def reported(self, cumulative: int) -> int:
        """The value an absolute report shows for ``cumulative`` counts."""
        return cumulative % WRAP_RANGE

    @abc.abstractmethod
    def pack(self, values: tuple[int, ...], buttons: int) -> bytes:
        """One input report: ``values`` are deltas (relative) or ``reported()`` values (absolute)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r})"


class Trackball(DeviceModel):
    """Two-axis optical trackball: 3 buttons, X/Y, optional wheel.

    Gestures drive X and Y (``channels == 2``); the wheel field, when present,
    is relative and sends ``values[2]`` if given, else 0.
    """

    product_id = 0xAB01

    def __init__(self, cpi: int = 800, wheel: bool = False, absolute: bool = False,
                 report_id: int | None = None) -> None:
        super().__init__(report_id)
        if not 100 <= cpi <= 32767:
            raise ValueError(f"cpi {cpi} out of 100..32767")
        self.cpi, self.wheel, self.absolute = cpi, wheel, absolute
        self.buttons = 3
        self.channels = 2
        kind = "abs" if absolute else "rel"
        self.name = f"firmware_sim trackball {cpi} cpi {kind}" + (" wheel" if wheel else "")
        self.delta_limits = (-32767, 32767)
        self.descriptor = bytes(self._descriptor())

    def _descriptor(self) -> list[int]:
        rdesc = _pointer_start(self.report_id)
        if self.absolute:
            rdesc += _wrapping_counters([0x30, 0x31])  # X, Y
        else:
            inches = 32767 // self.cpi  # logical k*cpi over k inches: resolution is exactly cpi
            logical = inches * self.cpi
            rdesc += [
                0x05, 0x01,  # .Usage Page (Generic Desktop)
                0x09, 0x30,  # .Usage (X)
                0x09, 0x31,  # .Usage (Y)
                0x16, *struct.pack("<h", -logical),  # .Logical Minimum (-k*cpi)
                0x26, *struct.pack("<h", logical),  # .Logical Maximum (k*cpi)
                0x36, *struct.pack("<h", -inches),  # .Physical Minimum (-k)
                0x46, *struct.pack("<h", inches),  # .Physical Maximum (k)
                0x65, 0x13,  # .Unit (English Linear: inch)
                0x55, 0x00,  # .Unit Exponent (0)
                0x75, 0x10,  # .Report Size (16)
                0x95, 0x02,  # .Report Count (2)
                0x81, 0x06,  # .Input (Data,Var,Rel)
                0x35, 0x00,  # .Physical Minimum (0): reset the globals for what follows
                0x45, 0x00,  # .Physical Maximum (0)
                0x65, 0x00,  # .Unit (None)
            ]
            self.delta_limits = (-logical, logical)
        if self.wheel:
            rdesc += [
                0x09, 0x38,  # .Usage (Wheel)
                0x15, 0x81,  # .Logical Minimum (-127)
                0x25, 0x7F,  # .Logical Maximum (127)
                0x75, 0x08,  # .Report Size (8)
                0x95, 0x01,  # .Report Count (1)
                0x81, 0x06,  # .Input (Data,Var,Rel)
            ]
        rdesc += [
            0xC0,  # .End Collection
            0xC0,  # End Collection
        ]
        return rdesc

    def pack(self, values: tuple[int, ...], buttons: int) -> bytes:
        x, y = values[0], values[1]
        if self.absolute:
            body = struct.pack("<BHH", buttons & 0x07, x % WRAP_RANGE, y % WRAP_RANGE)
        else:
            body = struct.pack("<Bhh", buttons & 0x07, x, y)
        if self.wheel:
            # The wheel is relative in both modes; absolute mode still sends its delta.
            body += struct.pack("<b", values[2] if len(values) > 2 else 0)
        return self._prefix() + body


class Encoders(DeviceModel):
    """A box of 1-3 quadrature rotary encoders, each a Dial with a push button."""

    product_id = 0xAB02

    def __init__(self, count: int = 2, counts_per_rev: int = 96, absolute: bool = False,
                 report_id: int | None = None) -> None:
        super().__init__(report_id)
        if not 1 <= count <= 3:
            raise ValueError(f"encoder count {count} out of 1..3")
        if counts_per_rev < 1:
            raise ValueError(f"counts_per_rev {counts_per_rev} must be positive")
        self.count, self.counts_per_rev, self.absolute = count, counts_per_rev, absolute
        self.channels = count
        self.buttons = count
        kind = "abs" if absolute else "rel"
        self.name = f"firmware_sim encoders x{count} {counts_per_rev} cpr {kind}"
        self.delta_limits = (-127, 127)
        self.descriptor = bytes(self._descriptor())

    def _descriptor(self) -> list[int]:
        rdesc = _collection_start(0x08, self.report_id)
        rdesc += _buttons(self.count)
        if self.absolute:
            rdesc += _wrapping_counters([0x37] * self.count, self.counts_per_rev)  # Dial per encoder
        else:
            rdesc += [0x05, 0x01]  # .Usage Page (Generic Desktop)
            rdesc += [0x09, 0x37] * self.count  # .Usage (Dial), one per encoder
            rdesc += [
                0x15, 0x81,  # .Logical Minimum (-127)
                0x25, 0x7F,  # .Logical Maximum (127)
            ]
            rdesc += _rotation(-127, 127, self.counts_per_rev)
            rdesc += [
                0x75, 0x08,  # .Report Size (8)
                0x95, self.count,  # .Report Count (encoders)
                0x81, 0x06,  # .Input (Data,Var,Rel)
            ]
            rdesc += _RESET_PHYSICAL
        rdesc += [0xC0]  # End Collection
        return rdesc

    def pack(self, values: tuple[int, ...], buttons: int) -> bytes:
        mask = (1 << self.count) - 1
        fmt = "<B" + ("H" if self.absolute else "b") * self.count
        vals = [v % WRAP_RANGE for v in values] if self.absolute else list(values)
        return self._prefix() + struct.pack(fmt, buttons & mask, *vals[: self.count])


class Tablet(DeviceModel):
    """Absolute pointer (a tablet or touch surface): X/Y 0..32767 over width x height mm, 3 buttons."""

    product_id = 0xAB03
    LOGICAL_MAX = 32767
    clamped = True

    def __init__(self, width_mm: int = 216, height_mm: int = 135, report_id: int | None = None) -> None:
        super().__init__(report_id)
        if not (1 <= width_mm <= 32767 and 1 <= height_mm <= 32767):
            raise ValueError("tablet size out of 1..32767 mm")
        self.width_mm, self.height_mm = width_mm, height_mm
        self.absolute = True
        self.channels = 2
        self.buttons = 3
        self.name = f"firmware_sim tablet {width_mm}x{height_mm} mm"
        self.descriptor = bytes(self._descriptor())

    def _descriptor(self) -> list[int]:
        rdesc = _pointer_start(self.report_id)
        rdesc += [
            0x05, 0x01,  # .Usage Page (Generic Desktop)
            0x15, 0x00,  # .Logical Minimum (0)
            0x26, 0xFF, 0x7F,  # .Logical Maximum (32767)
            0x35, 0x00,  # .Physical Minimum (0)
            0x65, 0x11,  # .Unit (SI Linear: cm)
            0x55, 0x0F,  # .Unit Exponent (-1): millimetres
            0x75, 0x10,  # .Report Size (16)
            0x95, 0x01,  # .Report Count (1)
            0x09, 0x30,  # .Usage (X)
            0x46, *struct.pack("<h", self.width_mm),  # .Physical Maximum (width mm)
            0x81, 0x02,  # .Input (Data,Var,Abs)
            0x09, 0x31,  # .Usage (Y)
            0x46, *struct.pack("<h", self.height_mm),  # .Physical Maximum (height mm)
            0x81, 0x02,  # .Input (Data,Var,Abs)
            0x45, 0x00,  # .Physical Maximum (0): reset the globals
            0x65, 0x00,  # .Unit (None)
            0x55, 0x00,  # .Unit Exponent (0)
            0xC0,  # .End Collection
            0xC0,  # End Collection
        ]
        return rdesc

    def reported(self, cumulative: int) -> int:
        """Gesture counts are offsets from the centre; the surface clamps at its edges."""
        return min(max(cumulative + (self.LOGICAL_MAX + 1) // 2, 0), self.LOGICAL_MAX)

    def pack(self, values: tuple[int, ...], buttons: int) -> bytes:
        return self._prefix() + struct.pack("<BHH", buttons & 0x07, values[0], values[1])


def make_model(device: str = "trackball", **params) -> DeviceModel:
    """Build a model by name ("trackball", "encoders", "tablet"); params go to its constructor."""
    table = {"trackball": Trackball, "encoders": Encoders, "tablet": Tablet}
    if device not in table:
        raise ValueError(f"unknown device {device!r} (expected one of {', '.join(table)})")
    return table[device](**params)
