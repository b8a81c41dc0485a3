"""Test devices as declarations (libinput's litest devices, hid-tools' tests_kernel/test_mouse.py).

Each class is one device: its report descriptor as a byte list with a human
comment on every line, what the decoder should make of it (``AXES``,
``BUTTONS``, and ``RANGES``: the values each axis can carry, its logical range),
and a hand-packed ``fake_report()`` built with ``struct`` from the layout a human
reads off the comments; it takes exactly the device's own keys, so a misspelt
one is a TypeError, not a silent zero.  ``tests/hidspec/test_hidspec_devices.py``
checks the hand-packed bytes against the descriptor-driven decoder and against
hid-tools, so a mistake in either shows up as a disagreement.

The ladder adds one feature per step: ButtonMouse -> WheelMouse ->
TwoWheelMouse -> HiResWheelMouse (report IDs and a Resolution Multiplier),
then the other kinds: a 16-bit trackball, an absolute tablet, an encoder box
with wrapping absolute dials, a touch screen whose only "button" is Tip Switch,
and a descriptor that uses Push/Pop around a Unit Exponent.
"""

from __future__ import annotations

import struct
from pathlib import Path

DATA = Path(__file__).resolve().parent.parent / "data" / "hid"


def load_hex(path: Path) -> tuple[bytes, dict[str, str]]:
    """A ``descriptors/*.hex`` file: ``(descriptor bytes, {"source": ..., "device": ..., ...})``."""
    meta: dict[str, str] = {}
    hexes = []
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            key, _, value = line[1:].strip().partition(":")
            meta.setdefault(key.strip(), value.strip())
        elif line.strip():
            hexes.append(line)
    return bytes.fromhex(" ".join(hexes)), meta


def shared_descriptors() -> list[Path]:
    return sorted((DATA / "descriptors").glob("*.hex"))


def shared_recordings() -> list[Path]:
    return sorted((DATA / "recordings").glob("*.hid"))


def _mask(buttons: tuple[int, ...]) -> int:
    return sum(1 << (b - 1) for b in buttons)


class BaseDevice:
    """What every test device declares.  Not collected by pytest (no ``Test`` prefix)."""

    NAME = "base"
    VENDOR_ID = 0x1234
    PRODUCT_ID = 0x0001
    DESCRIPTOR: list[int] = []
    AXES: tuple[str, ...] = ()
    BUTTONS = 0
    REPORT_ID = 0
    RANGES: dict[str, tuple[int, int]] = {}  # axis -> (logical minimum, logical maximum) it reports

    @classmethod
    def descriptor(cls) -> bytes:
        return bytes(cls.DESCRIPTOR)

    def fake_report(self, **values) -> bytes:
        raise TypeError(f"{type(self).__name__} declares no report")


class ButtonMouse(BaseDevice):
    """The boot-protocol mouse: 3 buttons, 8-bit relative X/Y, no report ID."""

    NAME = "Test Button Mouse"
    DESCRIPTOR = [
        0x05, 0x01,        # Usage Page (Generic Desktop)
        0x09, 0x02,        # Usage (Mouse)
        0xa1, 0x01,        # Collection (Application)
        0x09, 0x01,        #  Usage (Pointer)
        0xa1, 0x00,        #  Collection (Physical)
        0x05, 0x09,        #   Usage Page (Button)
        0x19, 0x01,        #   Usage Minimum (1)
        0x29, 0x03,        #   Usage Maximum (3)
        0x15, 0x00,        #   Logical Minimum (0)
        0x25, 0x01,        #   Logical Maximum (1)
        0x95, 0x03,        #   Report Count (3)
        0x75, 0x01,        #   Report Size (1)
        0x81, 0x02,        #   Input (Data,Var,Abs)        byte 0 bits 0-2: buttons
        0x95, 0x01,        #   Report Count (1)
        0x75, 0x05,        #   Report Size (5)
        0x81, 0x03,        #   Input (Cnst,Var,Abs)        byte 0 bits 3-7: padding
        0x05, 0x01,        #   Usage Page (Generic Desktop)
        0x09, 0x30,        #   Usage (X)
        0x09, 0x31,        #   Usage (Y)
        0x15, 0x81,        #   Logical Minimum (-127)
        0x25, 0x7f,        #   Logical Maximum (127)
        0x75, 0x08,        #   Report Size (8)
        0x95, 0x02,        #   Report Count (2)
        0x81, 0x06,        #   Input (Data,Var,Rel)        bytes 1, 2: X, Y
        0xc0,              #  End Collection
        0xc0,              # End Collection
    ]
    AXES = ("dx", "dy")
    BUTTONS = 3
    RANGES = {"dx": (-127, 127), "dy": (-127, 127)}

    def fake_report(self, buttons=(), dx=0, dy=0):
        return struct.pack("<Bbb", _mask(buttons), dx, dy)


class WheelMouse(ButtonMouse):
    """Adds a vertical wheel: a fourth byte."""

    NAME = "Test Wheel Mouse"
    DESCRIPTOR = ButtonMouse.DESCRIPTOR[:-2] + [
        0x09, 0x38,        #   Usage (Wheel)
        0x95, 0x01,        #   Report Count (1)
        0x81, 0x06,        #   Input (Data,Var,Rel)        byte 3: wheel
        0xc0,              #  End Collection
        0xc0,              # End Collection
    ]
    AXES = ("dx", "dy", "wheel")
    RANGES = {**ButtonMouse.RANGES, "wheel": (-127, 127)}

    def fake_report(self, buttons=(), dx=0, dy=0, wheel=0):
        return struct.pack("<Bbbb", _mask(buttons), dx, dy, wheel)


class TwoWheelMouse(WheelMouse):
    """Adds AC Pan (horizontal wheel) on the Consumer page: a fifth byte."""

    NAME = "Test Two-Wheel Mouse"
    DESCRIPTOR = WheelMouse.DESCRIPTOR[:-2] + [
        0x05, 0x0c,        #   Usage Page (Consumer)
        0x0a, 0x38, 0x02,  #   Usage (AC Pan)
        0x95, 0x01,        #   Report Count (1)
        0x81, 0x06,        #   Input (Data,Var,Rel)        byte 4: AC Pan
        0xc0,              #  End Collection
        0xc0,              # End Collection
    ]
    AXES = ("dx", "dy", "wheel", "hwheel")
    RANGES = {**WheelMouse.RANGES, "hwheel": (-127, 127)}

    def fake_report(self, buttons=(), dx=0, dy=0, wheel=0, hwheel=0):
        return struct.pack("<Bbbbb", _mask(buttons), dx, dy, wheel, hwheel)


class HiResWheelMouse(BaseDevice):
    """Report ID 1, 5 buttons, 16-bit X/Y, wheel and AC Pan with a Resolution
    Multiplier feature (report 2, Physical Maximum 8) in their Logical Collection,
    like the kernel selftests' ResolutionMultiplierMouse."""

    NAME = "Test Hi-Res Wheel Mouse"
    REPORT_ID = 1
    DESCRIPTOR = [
        0x05, 0x01,        # Usage Page (Generic Desktop)
        0x09, 0x02,        # Usage (Mouse)
        0xa1, 0x01,        # Collection (Application)
        0x05, 0x01,        #  Usage Page (Generic Desktop)
        0x09, 0x02,        #  Usage (Mouse)
        0xa1, 0x02,        #  Collection (Logical)
        0x85, 0x01,        #   Report ID (1)               byte 0: report ID
        0x09, 0x01,        #   Usage (Pointer)
        0xa1, 0x00,        #   Collection (Physical)
        0x05, 0x09,        #    Usage Page (Button)
        0x19, 0x01,        #    Usage Minimum (1)
        0x29, 0x05,        #    Usage Maximum (5)
        0x15, 0x00,        #    Logical Minimum (0)
        0x25, 0x01,        #    Logical Maximum (1)
        0x95, 0x05,        #    Report Count (5)
        0x75, 0x01,        #    Report Size (1)
        0x81, 0x02,        #    Input (Data,Var,Abs)       byte 1 bits 0-4: buttons
        0x95, 0x01,        #    Report Count (1)
        0x75, 0x03,        #    Report Size (3)
        0x81, 0x01,        #    Input (Cnst,Arr,Abs)       byte 1 bits 5-7: padding
        0x05, 0x01,        #    Usage Page (Generic Desktop)
        0x09, 0x30,        #    Usage (X)
        0x09, 0x31,        #    Usage (Y)
        0x16, 0x01, 0x80,  #    Logical Minimum (-32767)
        0x26, 0xff, 0x7f,  #    Logical Maximum (32767)
        0x75, 0x10,        #    Report Size (16)
        0x95, 0x02,        #    Report Count (2)
        0x81, 0x06,        #    Input (Data,Var,Rel)       bytes 2-5: X, Y (int16 LE)
        0xa1, 0x02,        #    Collection (Logical)
        0x85, 0x02,        #     Report ID (2)
        0x09, 0x48,        #     Usage (Resolution Multiplier)
        0x15, 0x00,        #     Logical Minimum (0)
        0x25, 0x01,        #     Logical Maximum (1)
        0x35, 0x01,        #     Physical Minimum (1)
        0x45, 0x08,        #     Physical Maximum (8)      wheel: 8 units per detent
        0x75, 0x02,        #     Report Size (2)
        0x95, 0x01,        #     Report Count (1)
        0xb1, 0x02,        #     Feature (Data,Var,Abs)
        0x35, 0x00,        #     Physical Minimum (0)
        0x45, 0x00,        #     Physical Maximum (0)
        0x75, 0x06,        #     Report Size (6)
        0xb1, 0x01,        #     Feature (Cnst,Arr,Abs)
        0x85, 0x01,        #     Report ID (1)
        0x09, 0x38,        #     Usage (Wheel)
        0x15, 0x81,        #     Logical Minimum (-127)
        0x25, 0x7f,        #     Logical Maximum (127)
        0x75, 0x08,        #     Report Size (8)
        0x95, 0x01,        #     Report Count (1)
        0x81, 0x06,        #     Input (Data,Var,Rel)      byte 6: wheel
        0x05, 0x0c,        #     Usage Page (Consumer)
        0x0a, 0x38, 0x02,  #     Usage (AC Pan)
        0x81, 0x06,        #     Input (Data,Var,Rel)      byte 7: AC Pan
        0xc0,              #    End Collection
        0xc0,              #   End Collection
        0xc0,              #  End Collection
        0xc0,              # End Collection
    ]
    AXES = ("dx", "dy", "wheel", "hwheel")
    BUTTONS = 5
    MULTIPLIERS = {"wheel": 8, "hwheel": 8}
    RANGES = {"dx": (-32767, 32767), "dy": (-32767, 32767), "wheel": (-127, 127), "hwheel": (-127, 127)}

    def fake_report(self, buttons=(), dx=0, dy=0, wheel=0, hwheel=0):
        return struct.pack("<BBhhbb", 1, _mask(buttons), dx, dy, wheel, hwheel)


class Trackball16(BaseDevice):
    """A trackball with 4 buttons in 4 bits, 12-bit signed X/Y packed across bytes
    (odd bit sizes straddling byte boundaries, as some Logitech receivers send)."""

    NAME = "Test 12-bit Trackball"
    DESCRIPTOR = [
        0x05, 0x01,        # Usage Page (Generic Desktop)
        0x09, 0x02,        # Usage (Mouse)
        0xa1, 0x01,        # Collection (Application)
        0x09, 0x01,        #  Usage (Pointer)
        0xa1, 0x00,        #  Collection (Physical)
        0x05, 0x09,        #   Usage Page (Button)
        0x19, 0x01,        #   Usage Minimum (1)
        0x29, 0x04,        #   Usage Maximum (4)
        0x15, 0x00,        #   Logical Minimum (0)
        0x25, 0x01,        #   Logical Maximum (1)
        0x95, 0x04,        #   Report Count (4)
        0x75, 0x01,        #   Report Size (1)
        0x81, 0x02,        #   Input (Data,Var,Abs)        bits 0-3: buttons
        0x05, 0x01,        #   Usage Page (Generic Desktop)
        0x09, 0x30,        #   Usage (X)
        0x09, 0x31,        #   Usage (Y)
        0x16, 0x01, 0xf8,  #   Logical Minimum (-2047)
        0x26, 0xff, 0x07,  #   Logical Maximum (2047)
        0x75, 0x0c,        #   Report Size (12)
        0x95, 0x02,        #   Report Count (2)
        0x81, 0x06,        #   Input (Data,Var,Rel)        bits 4-15: X, bits 16-27: Y
        0x75, 0x04,        #   Report Size (4)
        0x95, 0x01,        #   Report Count (1)
        0x81, 0x03,        #   Input (Cnst,Var,Abs)        bits 28-31: padding
        0xc0,              #  End Collection
        0xc0,              # End Collection
    ]
    AXES = ("dx", "dy")
    BUTTONS = 4
    RANGES = {"dx": (-2047, 2047), "dy": (-2047, 2047)}

    def fake_report(self, buttons=(), dx=0, dy=0):
        word = _mask(buttons) | (dx & 0xFFF) << 4 | (dy & 0xFFF) << 16
        return struct.pack("<I", word)


class Tablet(BaseDevice):
    """An absolute pointer like QEMU's usb-tablet: 3 buttons, X/Y 0..32767 with a
    physical range of 0..200 mm (Unit cm, exponent -1), no wheel."""

    NAME = "Test Tablet"
    DESCRIPTOR = [
        0x05, 0x01,        # Usage Page (Generic Desktop)
        0x09, 0x02,        # Usage (Mouse)
        0xa1, 0x01,        # Collection (Application)
        0x09, 0x01,        #  Usage (Pointer)
        0xa1, 0x00,        #  Collection (Physical)
        0x05, 0x09,        #   Usage Page (Button)
        0x19, 0x01,        #   Usage Minimum (1)
        0x29, 0x03,        #   Usage Maximum (3)
        0x15, 0x00,        #   Logical Minimum (0)
        0x25, 0x01,        #   Logical Maximum (1)
        0x95, 0x03,        #   Report Count (3)
        0x75, 0x01,        #   Report Size (1)
        0x81, 0x02,        #   Input (Data,Var,Abs)        byte 0 bits 0-2: buttons
        0x95, 0x01,        #   Report Count (1)
        0x75, 0x05,        #   Report Size (5)
        0x81, 0x01,        #   Input (Cnst,Arr,Abs)        padding
        0x05, 0x01,        #   Usage Page (Generic Desktop)
        0x09, 0x30,        #   Usage (X)
        0x09, 0x31,        #   Usage (Y)
        0x15, 0x00,        #   Logical Minimum (0)
        0x26, 0xff, 0x7f,  #   Logical Maximum (32767)
        0x35, 0x00,        #   Physical Minimum (0)
        0x45, 0x14,        #   Physical Maximum (20)
        0x65, 0x11,        #   Unit (SI Linear: cm)
        0x55, 0x0f,        #   Unit Exponent (-1)          -> 200 mm
        0x75, 0x10,        #   Report Size (16)
        0x95, 0x02,        #   Report Count (2)
        0x81, 0x02,        #   Input (Data,Var,Abs)        bytes 1-4: X, Y (uint16 LE)
        0xc0,              #  End Collection
        0xc0,              # End Collection
    ]
    AXES = ("x", "y")
    BUTTONS = 3
    RANGES = {"x": (0, 32767), "y": (0, 32767)}

    def fake_report(self, buttons=(), x=0, y=0):
        return struct.pack("<BHH", _mask(buttons), x, y)


class EncoderBox(BaseDevice):
    """A rotary-encoder box: three relative 8-bit Dials, then one absolute 10-bit
    Dial 0..1023 with the Wrap flag (a free-spinning absolute encoder), then 2 buttons."""

    NAME = "Test Encoder Box"
    DESCRIPTOR = [
        0x05, 0x01,        # Usage Page (Generic Desktop)
        0x09, 0x08,        # Usage (Multi-axis Controller)
        0xa1, 0x01,        # Collection (Application)
        0x09, 0x37,        #  Usage (Dial)
        0x09, 0x37,        #  Usage (Dial)
        0x09, 0x37,        #  Usage (Dial)
        0x15, 0x81,        #  Logical Minimum (-127)
        0x25, 0x7f,        #  Logical Maximum (127)
        0x75, 0x08,        #  Report Size (8)
        0x95, 0x03,        #  Report Count (3)
        0x81, 0x06,        #  Input (Data,Var,Rel)         bytes 0-2: dial0..dial2
        0x09, 0x37,        #  Usage (Dial)
        0x15, 0x00,        #  Logical Minimum (0)
        0x26, 0xff, 0x03,  #  Logical Maximum (1023)
        0x75, 0x0a,        #  Report Size (10)
        0x95, 0x01,        #  Report Count (1)
        0x81, 0x0a,        #  Input (Data,Var,Abs,Wrap)    bits 24-33: dial3
        0x05, 0x09,        #  Usage Page (Button)
        0x19, 0x01,        #  Usage Minimum (1)
        0x29, 0x02,        #  Usage Maximum (2)
        0x25, 0x01,        #  Logical Maximum (1)
        0x75, 0x01,        #  Report Size (1)
        0x95, 0x02,        #  Report Count (2)
        0x81, 0x02,        #  Input (Data,Var,Abs)         bits 34-35: buttons
        0x75, 0x04,        #  Report Size (4)
        0x95, 0x01,        #  Report Count (1)
        0x81, 0x03,        #  Input (Cnst,Var,Abs)         bits 36-39: padding
        0xc0,              # End Collection
    ]
    AXES = ("dial0", "dial1", "dial2", "dial3")
    BUTTONS = 2
    RANGES = {"dial0": (-127, 127), "dial1": (-127, 127), "dial2": (-127, 127), "dial3": (0, 1023)}

    def fake_report(self, buttons=(), dials=(0, 0, 0, 0)):
        tail = (dials[3] & 0x3FF) | _mask(buttons) << 10
        return struct.pack("<bbbH", dials[0], dials[1], dials[2], tail)


class TouchScreen(BaseDevice):
    """A single-touch screen: Tip Switch and In Range bits, 12-bit X/Y; no Button page,
    so Tip Switch is button 1."""

    NAME = "Test Touch Screen"
    REPORT_ID = 3
    DESCRIPTOR = [
        0x05, 0x0d,        # Usage Page (Digitizers)
        0x09, 0x04,        # Usage (Touch Screen)
        0xa1, 0x01,        # Collection (Application)
        0x85, 0x03,        #  Report ID (3)                byte 0
        0x09, 0x22,        #  Usage (Finger)
        0xa1, 0x02,        #  Collection (Logical)
        0x09, 0x42,        #   Usage (Tip Switch)
        0x09, 0x32,        #   Usage (In Range)
        0x15, 0x00,        #   Logical Minimum (0)
        0x25, 0x01,        #   Logical Maximum (1)
        0x75, 0x01,        #   Report Size (1)
        0x95, 0x02,        #   Report Count (2)
        0x81, 0x02,        #   Input (Data,Var,Abs)        byte 1 bit 0 tip, bit 1 in range
        0x95, 0x06,        #   Report Count (6)
        0x81, 0x03,        #   Input (Cnst,Var,Abs)        padding
        0x05, 0x01,        #   Usage Page (Generic Desktop)
        0x09, 0x30,        #   Usage (X)
        0x09, 0x31,        #   Usage (Y)
        0x26, 0xff, 0x0f,  #   Logical Maximum (4095)
        0x75, 0x10,        #   Report Size (16)
        0x95, 0x02,        #   Report Count (2)
        0x81, 0x02,        #   Input (Data,Var,Abs)        bytes 2-5: X, Y
        0xc0,              #  End Collection
        0xc0,              # End Collection
    ]
    AXES = ("x", "y")
    BUTTONS = 1
    RANGES = {"x": (0, 4095), "y": (0, 4095)}

    def fake_report(self, buttons=(), x=0, y=0, in_range=1):
        return struct.pack("<BBHH", 3, (1 if 1 in buttons else 0) | in_range << 1, x, y)


class PushPopMouse(ButtonMouse):
    """ButtonMouse whose X/Y are declared between Push and Pop, after a Unit (cm) and
    Unit Exponent (-2); the wheel after Pop sees the restored Report Count 1.
    hid-tools 0.12 copies unit_exponent into unit on Push (its X/Y get unit -2,
    exponent 0); every field here must keep Unit 0x11, Unit Exponent -2."""
    UNIT, UNIT_EXPONENT = 0x11, -2

    NAME = "Test Push/Pop Mouse"
    DESCRIPTOR = ButtonMouse.DESCRIPTOR[:34] + [
        0x15, 0x81,        #   Logical Minimum (-127)
        0x25, 0x7f,        #   Logical Maximum (127)
        0x75, 0x08,        #   Report Size (8)
        0x65, 0x11,        #   Unit (SI Linear: cm)
        0x55, 0x0e,        #   Unit Exponent (-2)
        0xa4,              #   Push                        saves all of the above
        0x09, 0x30,        #   Usage (X)
        0x09, 0x31,        #   Usage (Y)
        0x95, 0x02,        #   Report Count (2)
        0x81, 0x06,        #   Input (Data,Var,Rel)        bytes 1, 2: X, Y in cm e-2
        0xb4,              #   Pop                         Report Count back to 1
        0x09, 0x38,        #   Usage (Wheel)
        0x81, 0x06,        #   Input (Data,Var,Rel)        byte 3: wheel
        0xc0,              #  End Collection
        0xc0,              # End Collection
    ]
    AXES = ("dx", "dy", "wheel")
    RANGES = WheelMouse.RANGES

    def fake_report(self, buttons=(), dx=0, dy=0, wheel=0):
        return struct.pack("<Bbbb", _mask(buttons), dx, dy, wheel)


ALL_DEVICES: tuple[type[BaseDevice], ...] = (
    ButtonMouse, WheelMouse, TwoWheelMouse, HiResWheelMouse, Trackball16, Tablet, EncoderBox, TouchScreen, PushPopMouse,
)
