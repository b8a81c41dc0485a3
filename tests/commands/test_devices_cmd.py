"""``arcball-hid devices`` against fakes of hidapi's enumerate() and python-evdev.

No HID hardware here: ``hid.enumerate`` and ``evdev.InputDevice``/``list_devices``
are the fakes of tests/devices/fakes.py; sysfs is a temporary directory holding
real descriptors (``SYSFS_HIDRAW``); ``os.access`` is patched for the node that
plays "no permission" (the tests run as root, who may open anything).
"""

from __future__ import annotations

import json

import evdev
import hid
from devices import DATA, load_hex
from devices.fakes import AbsInfo, FakeEvdevNode, FakeHid, FakeInputDevice, HidWorld

from arcball_hid.cli import main
from arcball_hid.commands import devices as devices_cmd
from arcball_hid.sources import hidraw as hidraw_module

ELECOM = load_hex(DATA / "descriptors" / "elecom-huge-trackball.hex")[0]
TABLET = load_hex(DATA / "descriptors" / "qemu-usb-tablet.hex")[0]
KEYBOARD = bytes([0x05, 0x01, 0x09, 0x06, 0xa1, 0x01, 0x05, 0x07, 0x19, 0xe0, 0x29, 0xe7, 0x15, 0x00, 0x25, 0x01,
                  0x75, 0x01, 0x95, 0x08, 0x81, 0x02, 0xc0])


def setup(monkeypatch, tmp_path):
    fakes = [
        FakeHid(b"/dev/hidraw0", 0x056E, 0x010C, ELECOM, manufacturer="ELECOM", product="HUGE TrackBall"),
        FakeHid(b"/dev/hidraw1", 0x0627, 0x0001, TABLET, manufacturer="QEMU", product="QEMU USB Tablet"),
        FakeHid(b"/dev/hidraw2", 0x046D, 0xC31C, KEYBOARD, usage=6, manufacturer="Logitech", product="Keyboard"),
    ]
    world = HidWorld(fakes)
    monkeypatch.setattr(hidraw_module, "HIDAPI_MODULES", ("hid",))  # the fakes stand in for module hid
    monkeypatch.setattr(hid, "enumerate", world.enumerate)
    for f in fakes:
        node = tmp_path / f.path.decode().rsplit("/", 1)[1] / "device"
        node.mkdir(parents=True)
        (node / "report_descriptor").write_bytes(f.descriptor)
    monkeypatch.setattr(hidraw_module, "SYSFS_HIDRAW", tmp_path)
    monkeypatch.setattr(devices_cmd, "_accessible", lambda node: node != "/dev/hidraw1")
    ball = FakeEvdevNode("/dev/input/event3", "ELECOM HUGE TrackBall", {1: [0x110], 2: [0, 1, 8]}, vendor=0x056E, product=0x010C)
    keys = FakeEvdevNode("/dev/input/event4", "Logitech Keyboard", {1: [30, 31]})
    locked = FakeEvdevNode("/dev/input/event6", "Locked Mouse", {})
    locked.readable = False
    FakeInputDevice.nodes = {n.path: n for n in (ball, keys, locked)}
    monkeypatch.setattr(evdev, "InputDevice", FakeInputDevice)
    monkeypatch.setattr(evdev, "list_devices", lambda: sorted(FakeInputDevice.nodes))
    sysfs_input = tmp_path / "input"
    caps = sysfs_input / "event6" / "device" / "capabilities"
    caps.mkdir(parents=True)
    (sysfs_input / "event6" / "device" / "name").write_text("Locked Mouse\n")
    (caps / "rel").write_text("143\n")  # REL_X, REL_Y, REL_HWHEEL, REL_WHEEL
    (caps / "abs").write_text("0\n")
    monkeypatch.setattr(devices_cmd, "SYSFS_INPUT", sysfs_input)


def test_lists_pointers_with_spec_usage_fields_and_why_not(monkeypatch, tmp_path, capsys):
    setup(monkeypatch, tmp_path)
    assert main(["devices"]) == 0
    out = capsys.readouterr().out
    assert "hid:056e:010c" in out and "ELECOM HUGE TrackBall" in out and "mouse" in out
    assert "ok: 5 buttons, dx, dy, wheel, hwheel" in out
    assert "hid:0627:0001" in out and "cannot use: permission denied on /dev/hidraw1" in out
    assert "configs/70-arcball-hid.rules" in out
    assert "also: hidraw:/dev/hidraw0, usb:056e:010c" in out
    assert "evdev:/dev/input/event3" in out and "evdev:/dev/input/event6" in out
    assert "Keyboard" not in out and "device(s) without pointer fields hidden" in out


def test_json_and_all(monkeypatch, tmp_path, capsys):
    setup(monkeypatch, tmp_path)
    assert main(["devices", "--all", "--json"]) == 0
    entries = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    by_spec = {e["spec"]: e for e in entries}
    assert by_spec["hid:046d:c31c"]["usage"] == "keyboard" and by_spec["hid:046d:c31c"]["pointer"] == ""
    assert "no pointer fields" in by_spec["hid:046d:c31c"]["reason"]
    tablet = by_spec["hid:0627:0001"]
    assert (tablet["openable"], tablet["usage"]) == (False, "mouse")
    assert tablet["pointer"].startswith("3 buttons, wheel, x [0..32767]")
    locked = by_spec["evdev:/dev/input/event6"]
    assert (locked["name"], locked["usage"], locked["openable"]) == ("Locked Mouse", "mouse", False)
    assert by_spec["evdev:/dev/input/event4"]["usage"] == "other"


def test_an_evdev_tablet_is_a_tablet_with_x_and_y(monkeypatch, tmp_path, capsys):
    # python-evdev's capabilities() lists EV_ABS as (code, AbsInfo) pairs unless absinfo=False;
    # QEMU's usb-tablet under a real kernel was listed as an "encoder" with only its wheel.
    setup(monkeypatch, tmp_path)
    span = AbsInfo(value=0, min=0, max=32767, fuzz=0, flat=0, resolution=0)
    tablet = FakeEvdevNode("/dev/input/event7", "QEMU QEMU USB Tablet", {1: [0x110], 2: [8], 3: [(0, span), (1, span)]},
                           vendor=0x0627, product=0x0001)
    FakeInputDevice.nodes[tablet.path] = tablet
    assert main(["devices", "--json"]) == 0
    by_spec = {e["spec"]: e for e in map(json.loads, capsys.readouterr().out.splitlines())}
    assert (by_spec["evdev:/dev/input/event7"]["usage"], by_spec["evdev:/dev/input/event7"]["pointer"]) == \
        ("tablet", "wheel, x, y")


def test_nothing_found(monkeypatch, capsys):
    monkeypatch.setattr(hidraw_module, "HIDAPI_MODULES", ("hid",))
    monkeypatch.setattr(hid, "enumerate", lambda *a: [])
    monkeypatch.setattr(evdev, "list_devices", lambda: [])
    assert main(["devices"]) == 0
    assert capsys.readouterr().out == "no HID or input pointer devices found\n"
