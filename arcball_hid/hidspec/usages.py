"""Usage pages and usages, named as in the HID Usage Tables (HUT 1.4).

Only the pages and usages this package acts on are listed: copied from the HUT,
names turned into ``UPPER_SNAKE`` (``"AC Pan"`` -> ``AC_PAN``).  The test
``tests/hidspec/test_hidspec_usages.py`` checks every value and name here against the
HUT data that hid-tools ships, so a typo cannot hide.

A *usage* in this package is always the 32-bit extended form
``usage_page << 16 | usage_id``, as the kernel and the HID spec (6.2.2.8) use it.
"""

from __future__ import annotations

# -- Usage pages (HUT chapter 3) -------------------------------------------------
GENERIC_DESKTOP = 0x01
SIMULATION_CONTROLS = 0x02
GENERIC_DEVICE_CONTROLS = 0x06
KEYBOARD = 0x07
LEDS = 0x08
BUTTON = 0x09
CONSUMER = 0x0C
DIGITIZERS = 0x0D
VENDOR_MIN = 0xFF00  # 0xFF00..0xFFFF are vendor-defined pages

PAGE_NAMES: dict[int, str] = {
    GENERIC_DESKTOP: "Generic Desktop",
    SIMULATION_CONTROLS: "Simulation Controls",
    GENERIC_DEVICE_CONTROLS: "Generic Device Controls",
    KEYBOARD: "Keyboard",
    LEDS: "LEDs",
    BUTTON: "Button",
    CONSUMER: "Consumer",
    DIGITIZERS: "Digitizers",
}


def usage(page: int, usage_id: int) -> int:
    """The 32-bit extended usage of ``usage_id`` on ``page``."""
    return (page << 16) | usage_id


# -- Generic Desktop page (0x01) -------------------------------------------------
GD_POINTER = usage(GENERIC_DESKTOP, 0x01)
GD_MOUSE = usage(GENERIC_DESKTOP, 0x02)
GD_JOYSTICK = usage(GENERIC_DESKTOP, 0x04)
GD_GAME_PAD = usage(GENERIC_DESKTOP, 0x05)
GD_KEYBOARD = usage(GENERIC_DESKTOP, 0x06)
GD_KEYPAD = usage(GENERIC_DESKTOP, 0x07)
GD_MULTI_AXIS = usage(GENERIC_DESKTOP, 0x08)  # "Multi-axis Controller" (SpaceMouse)
GD_X = usage(GENERIC_DESKTOP, 0x30)
GD_Y = usage(GENERIC_DESKTOP, 0x31)
GD_Z = usage(GENERIC_DESKTOP, 0x32)
GD_RX = usage(GENERIC_DESKTOP, 0x33)
GD_RY = usage(GENERIC_DESKTOP, 0x34)
GD_RZ = usage(GENERIC_DESKTOP, 0x35)
GD_SLIDER = usage(GENERIC_DESKTOP, 0x36)
GD_DIAL = usage(GENERIC_DESKTOP, 0x37)
GD_WHEEL = usage(GENERIC_DESKTOP, 0x38)
GD_RESOLUTION_MULTIPLIER = usage(GENERIC_DESKTOP, 0x48)
GD_SYSTEM_CONTROL = usage(GENERIC_DESKTOP, 0x80)

# -- Consumer page (0x0C) ----------------------------------------------------------
CONSUMER_CONTROL = usage(CONSUMER, 0x01)
AC_PAN = usage(CONSUMER, 0x238)

# -- Digitizers page (0x0D) --------------------------------------------------------
DIG_DIGITIZER = usage(DIGITIZERS, 0x01)
DIG_PEN = usage(DIGITIZERS, 0x02)
DIG_TOUCH_SCREEN = usage(DIGITIZERS, 0x04)
DIG_TOUCH_PAD = usage(DIGITIZERS, 0x05)
DIG_FINGER = usage(DIGITIZERS, 0x22)
DIG_TIP_PRESSURE = usage(DIGITIZERS, 0x30)
DIG_IN_RANGE = usage(DIGITIZERS, 0x32)
DIG_TIP_SWITCH = usage(DIGITIZERS, 0x42)
DIG_BARREL_SWITCH = usage(DIGITIZERS, 0x44)
DIG_ERASER = usage(DIGITIZERS, 0x45)

# Names the package prints (``devices``, error messages); the HUT's own words.
USAGE_NAMES: dict[int, str] = {
    GD_POINTER: "Pointer",
    GD_MOUSE: "Mouse",
    GD_JOYSTICK: "Joystick",
    GD_GAME_PAD: "Game Pad",
    GD_KEYBOARD: "Keyboard",
    GD_KEYPAD: "Keypad",
    GD_MULTI_AXIS: "Multi-axis Controller",
    GD_X: "X",
    GD_Y: "Y",
    GD_Z: "Z",
    GD_RX: "Rx",
    GD_RY: "Ry",
    GD_RZ: "Rz",
    GD_SLIDER: "Slider",
    GD_DIAL: "Dial",
    GD_WHEEL: "Wheel",
    GD_RESOLUTION_MULTIPLIER: "Resolution Multiplier",
    GD_SYSTEM_CONTROL: "System Control",
    CONSUMER_CONTROL: "Consumer Control",
    AC_PAN: "AC Pan",
    DIG_DIGITIZER: "Digitizer",
    DIG_PEN: "Pen",
    DIG_TOUCH_SCREEN: "Touch Screen",
    DIG_TOUCH_PAD: "Touch Pad",
    DIG_FINGER: "Finger",
    DIG_TIP_PRESSURE: "Tip Pressure",
    DIG_IN_RANGE: "In Range",
    DIG_TIP_SWITCH: "Tip Switch",
    DIG_BARREL_SWITCH: "Barrel Switch",
    DIG_ERASER: "Eraser",
}


def usage_name(extended_usage: int) -> str:
    """``0x00010030`` -> ``"X"``; ``Button 3``; ``Vendor 0xff00:0x0001`` for the rest."""
    name = USAGE_NAMES.get(extended_usage)
    if name is not None:
        return name
    page, usage_id = extended_usage >> 16, extended_usage & 0xFFFF
    if page == BUTTON:
        return f"Button {usage_id}"
    if page >= VENDOR_MIN:
        return f"Vendor 0x{page:04x}:0x{usage_id:04x}"
    page_name = PAGE_NAMES.get(page, f"Page 0x{page:02x}")
    return f"{page_name} 0x{usage_id:02x}"


def application_kind(extended_usage: int) -> str:
    """A short word for a top-level collection's usage, for listings: mouse, pointer, digitizer..."""
    page = extended_usage >> 16
    if extended_usage == GD_MOUSE:
        return "mouse"
    if extended_usage == GD_POINTER:
        return "pointer"
    if extended_usage == GD_MULTI_AXIS:
        return "multi-axis"
    if extended_usage in (GD_JOYSTICK, GD_GAME_PAD):
        return "joystick"
    if extended_usage in (GD_KEYBOARD, GD_KEYPAD):
        return "keyboard"
    if extended_usage == GD_SYSTEM_CONTROL:
        return "system-control"
    if page == DIGITIZERS:
        return {DIG_TOUCH_SCREEN: "touchscreen", DIG_TOUCH_PAD: "touchpad", DIG_PEN: "pen"}.get(extended_usage, "digitizer")
    if page == CONSUMER:
        return "consumer-control"
    if page >= VENDOR_MIN:
        return "vendor"
    return usage_name(extended_usage).lower()
