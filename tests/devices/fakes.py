"""Fakes of the objects hidapi, pyusb and python-evdev return, for machines without HID hardware.

Each fake replaces exactly the library object our backend talks to
(``hid.device``/``hid.enumerate``, ``usb.core.find`` and the Device it returns
plus the ``usb.util`` calls that act on it, ``evdev.InputDevice``/
``evdev.list_devices``); everything above them (our Source classes, the base
class's reconnect loop, the decoder) is the real code.  A ``World`` holds the
fake devices so a test can plug, unplug and queue reports.
"""

from __future__ import annotations

import asyncio
import errno
import time
from collections import namedtuple
from dataclasses import dataclass, field

import evdev
import usb.core


@dataclass
class FakeHid:
    """One HID interface as hidapi would see it."""

    path: bytes
    vendor_id: int
    product_id: int
    descriptor: bytes
    usage_page: int = 1
    usage: int = 2
    manufacturer: str = "Test"
    product: str = "Mouse"
    serial: str = ""
    interface: int = 0
    present: bool = True
    queue: list[bytes] = field(default_factory=list)
    hidapi_descriptor: bool = True  # False: get_report_descriptor fails, sysfs must be used
    opens: int = 0


class HidWorld:
    def __init__(self, devices: list[FakeHid]) -> None:
        self.devices = devices

    def enumerate(self, vendor_id: int = 0, product_id: int = 0) -> list[dict]:
        out = []
        for d in self.devices:
            if not d.present or (vendor_id and d.vendor_id != vendor_id) or (product_id and d.product_id != product_id):
                continue
            out.append({"path": d.path, "vendor_id": d.vendor_id, "product_id": d.product_id,
                        "serial_number": d.serial, "release_number": 0x100, "manufacturer_string": d.manufacturer,
                        "product_string": d.product, "usage_page": d.usage_page, "usage": d.usage,
                        "interface_number": d.interface})
        return out

    def device(self) -> "FakeHidDevice":
        return FakeHidDevice(self)


class FakeHidDevice:
    """Stands in for ``hid.device()``: open_path, set_nonblocking, read, get_report_descriptor, close."""

    def __init__(self, world: HidWorld) -> None:
        self.world = world
        self.dev: FakeHid | None = None
        self.nonblocking = False

    def open_path(self, path: bytes) -> None:
        for d in self.world.devices:
            if d.path == path and d.present:
                self.dev = d
                d.opens += 1
                return
        raise OSError("open failed")

    def set_nonblocking(self, value: int) -> int:
        self.nonblocking = bool(value)
        return 0

    def get_report_descriptor(self) -> list[int]:
        if not self.dev.hidapi_descriptor:
            raise OSError("HIDIOCGRDESC not supported")
        return list(self.dev.descriptor)

    def get_manufacturer_string(self) -> str:
        return self.dev.manufacturer

    def get_product_string(self) -> str:
        return self.dev.product

    def read(self, max_length: int, timeout_ms: int = 0) -> list[int]:
        assert self.nonblocking, "the backend must read nonblocking"
        if not self.dev.present:
            raise OSError("read error")
        if self.dev.queue:
            return list(self.dev.queue.pop(0)[:max_length])
        return []

    def close(self) -> None:
        self.dev = None


# -- pyusb -----------------------------------------------------------------------------

@dataclass
class FakeEndpoint:
    bEndpointAddress: int = 0x81
    bmAttributes: int = 0x03  # interrupt
    wMaxPacketSize: int = 8
    owner: "FakeUsbDevice | None" = None

    def read(self, size: int, timeout: int = 0) -> bytes:
        """One interrupt transfer: the next queued report, waiting up to ``timeout`` ms as libusb does
        (the backend calls it from its reader thread)."""
        dev = self.owner
        dev.reads += 1
        deadline = time.monotonic() + timeout / 1000
        while True:
            if not dev.present:
                raise usb.core.USBError("No such device", errno=errno.ENODEV)
            if dev.queue:
                return dev.queue.pop(0)[:size]
            if time.monotonic() >= deadline:
                raise usb.core.USBTimeoutError("Operation timed out", errno=errno.ETIMEDOUT)
            time.sleep(0.001)


@dataclass
class FakeInterface:
    bInterfaceNumber: int
    bInterfaceClass: int
    bInterfaceProtocol: int
    extra_descriptors: bytes
    endpoints: list[FakeEndpoint]

    def __iter__(self):
        return iter(self.endpoints)


class FakeUsbDevice:
    """Stands in for ``usb.core.Device``: configurations of interfaces, kernel-driver calls, ctrl_transfer."""

    def __init__(self, vendor_id: int, product_id: int, descriptor: bytes, interfaces: list[FakeInterface]) -> None:
        self.idVendor, self.idProduct = vendor_id, product_id
        self.descriptor = descriptor
        self.interfaces = interfaces
        self.iManufacturer, self.iProduct = 1, 2
        self.bus, self.address = 1, 7
        self.kernel_driver = {i.bInterfaceNumber: True for i in interfaces}
        self.claimed: set[int] = set()
        self.calls: list[tuple] = []
        self.present = True
        self.queue: list[bytes] = []
        self.reads = 0  # transfers started (the reader thread starts the next one once a report is queued)
        for i in interfaces:
            for e in i.endpoints:
                e.owner = self

    def __iter__(self):
        return iter([self.interfaces])  # one configuration

    def is_kernel_driver_active(self, number: int) -> bool:
        return self.kernel_driver[number]

    def detach_kernel_driver(self, number: int) -> None:
        self.calls.append(("detach", number))
        self.kernel_driver[number] = False

    def attach_kernel_driver(self, number: int) -> None:
        self.calls.append(("attach", number))
        self.kernel_driver[number] = True

    def ctrl_transfer(self, bmRequestType, bRequest, wValue, wIndex, length):
        self.calls.append(("ctrl", bmRequestType, bRequest, wValue, wIndex, length))
        return bytes(self.descriptor[:length])


def hid_class_descriptor(report_descriptor_length: int) -> bytes:
    """The 9-byte HID class descriptor (0x21) that announces a report descriptor of that length."""
    return bytes([9, 0x21, 0x11, 0x01, 0, 1, 0x22, report_descriptor_length & 0xFF, report_descriptor_length >> 8])


def install_usb(monkeypatch, devices: list[FakeUsbDevice]) -> None:
    import usb.util

    def find(idVendor=None, idProduct=None, **_):
        for d in devices:
            if d.present and d.idVendor == idVendor and d.idProduct == idProduct:
                return d
        return None

    def claim(dev, number):
        dev.calls.append(("claim", number))
        dev.claimed.add(number)

    def release(dev, number):
        dev.calls.append(("release", number))
        dev.claimed.discard(number)

    monkeypatch.setattr(usb.core, "find", find)
    monkeypatch.setattr(usb.util, "claim_interface", claim)
    monkeypatch.setattr(usb.util, "release_interface", release)
    monkeypatch.setattr(usb.util, "dispose_resources", lambda dev: dev.calls.append(("dispose",)))
    monkeypatch.setattr(usb.util, "get_string", lambda dev, index: {1: "Kensington", 2: "Expert Mouse"}[index])


# -- python-evdev ---------------------------------------------------------------------------

DeviceInfoTuple = namedtuple("DeviceInfoTuple", "bustype vendor product version")
AbsInfo = evdev.AbsInfo


class FakeEvdevNode:
    """The kernel side of one /dev/input/eventN: capabilities, state and a queue of event batches."""

    def __init__(self, path: str, name: str, caps: dict, keys_down=(), vendor=0x047D, product=0x2041) -> None:
        self.path, self.name, self.caps = path, name, caps
        self.keys_down = set(keys_down)
        self.abs_values: dict[int, int] = {}
        self.vendor, self.product = vendor, product
        self.batches: list[list[evdev.InputEvent]] = []
        self.present = True
        self.readable = True
        self.grabbed = False
        self.grabs = 0
        self.ioctls: list[tuple[int, bytes]] = []  # (request, argument) of each ioctl our code made on it
        self.clock_ioctl = True  # False: a kernel without EVIOCSCLOCKID (before 3.4) refuses it

    def push(self, *events: tuple[int, int, int], t_us: int = 0) -> None:
        """Queue one read's events, stamped ``t_us`` (the kernel stamps a frame's events alike)."""
        sec, usec = divmod(t_us, 1_000_000)
        self.batches.append([evdev.InputEvent(sec, usec, t, c, v) for t, c, v in events])

    def push_frames(self, *frames: tuple[int, list[tuple[int, int, int]]]) -> None:
        """Queue one read of several frames: ``(t_us, events)`` each, SYN_REPORT added after each."""
        batch = []
        for t_us, events in frames:
            sec, usec = divmod(t_us, 1_000_000)
            batch += [evdev.InputEvent(sec, usec, t, c, v) for t, c, v in (*events, (0, 0, 0))]
        self.batches.append(batch)


class FakeInputDevice:
    """Stands in for ``evdev.InputDevice(path)``."""

    nodes: dict[str, FakeEvdevNode] = {}
    fds: dict[int, FakeEvdevNode] = {}
    opened = 0

    def __init__(self, path: str) -> None:
        node = self.nodes.get(path)
        if node is None or not node.present:
            raise FileNotFoundError(2, "No such file or directory", path)
        if not node.readable:
            raise PermissionError(13, "Permission denied", path)
        self.node, self.path = node, path
        FakeInputDevice.opened += 1
        self.fd = FAKE_FD_BASE + FakeInputDevice.opened  # what python-evdev's os.open gave; see fake_ioctl
        FakeInputDevice.fds[self.fd] = node
        self.name, self.phys, self.uniq = node.name, "usb-0000:00:14.0-1/input0", ""
        self.info = DeviceInfoTuple(3, node.vendor, node.product, 0x111)

    def capabilities(self, verbose: bool = False, absinfo: bool = True) -> dict:
        return self.node.caps

    def active_keys(self) -> list[int]:
        return sorted(self.node.keys_down)

    def absinfo(self, code: int) -> AbsInfo:
        for c, info in self.node.caps.get(3, []):
            if c == code:
                return info._replace(value=self.node.abs_values.get(code, info.value))
        raise KeyError(code)

    def grab(self) -> None:
        if self.node.grabbed:
            raise OSError(errno.EBUSY, "Device or resource busy")
        self.node.grabbed = True
        self.node.grabs += 1

    def ungrab(self) -> None:
        self.node.grabbed = False

    async def async_read(self) -> list:
        while True:
            if not self.node.present:
                raise OSError(errno.ENODEV, "No such device")
            if self.node.batches:
                return self.node.batches.pop(0)
            await asyncio.sleep(0.001)

    def close(self) -> None:
        self.node.grabbed = False


FAKE_FD_BASE = 1 << 20  # above any descriptor this process has open


def fake_ioctl(real_ioctl):
    """``fcntl.ioctl`` for the evdev backend: on a fake node's descriptor it records the call
    (python-evdev wraps no EVIOCSCLOCKID, so the backend issues that one itself), anything
    else goes to the real call."""

    def ioctl(fd, request, arg=0, *rest):
        node = FakeInputDevice.fds.get(fd)
        if node is None:
            return real_ioctl(fd, request, arg, *rest)
        node.ioctls.append((request, bytes(arg) if isinstance(arg, (bytes, bytearray)) else arg))
        if not node.clock_ioctl:
            raise OSError(errno.EINVAL, "Invalid argument")
        return arg

    return ioctl


def install_evdev(monkeypatch, nodes: list[FakeEvdevNode]) -> None:
    import fcntl
    import types

    from arcball_hid.sources import evdev as evdev_source

    FakeInputDevice.nodes = {n.path: n for n in nodes}
    monkeypatch.setattr(evdev, "InputDevice", FakeInputDevice)
    monkeypatch.setattr(evdev, "list_devices", lambda: sorted(FakeInputDevice.nodes))
    # Only the backend's own view of fcntl: the rest of the process keeps the real module.
    monkeypatch.setattr(evdev_source, "fcntl", types.SimpleNamespace(ioctl=fake_ioctl(fcntl.ioctl)))
