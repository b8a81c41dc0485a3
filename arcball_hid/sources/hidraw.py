"""``hid:VID:PID[:SERIAL][?interface=N]`` and ``hidraw:/dev/hidrawN``: HID devices through hidapi.

* ``hid:046d:c52b`` opens the first HID interface of that USB id whose
  top-level usage is a pointer (Mouse, Pointer, Multi-axis, a Digitizer),
  else the first one; ``:SERIAL`` narrows to one unit, ``interface=N`` to one
  USB interface.  ``hidraw:/dev/hidraw3`` opens that node.
* On Linux, where the node is a ``/dev/hidrawN`` that sysfs describes (every
  hidraw node; hidapi's hidraw backend names them so too), the source reads the
  node itself: the kernel queues each input report and one ``read`` returns one,
  so the event loop waits on the descriptor and a report is read the moment it
  arrives, with no wake-ups while the device is idle; ``deliver_to`` pushes the
  reports from the reader callback (the daemon's fast path, as for ``serial:``).
  Descriptor and ids come from sysfs (``/sys/class/hidraw/hidrawN/device/``
  ``report_descriptor`` and ``uevent``, readable without access to the node).
* Anywhere else (hidapi's libusb backend, other systems) hidapi opens and reads
  the device: the descriptor from ``get_report_descriptor`` (hidapi >= 0.14);
  reads are nonblocking, and when nothing is queued ``_read`` sleeps 1 ms
  (hidapi exposes no file descriptor to wait on), so a report waits at most
  about 1 ms and an 8 kHz device is read in batches.
* ``hid:`` takes a non-pointer interface only if it never found a pointer one: a
  pointer that is unplugged is waited for, not replaced by a keyboard with its ids.
* A read error (unplugged) raises SourceGone; ``events()`` reopens the device
  when it comes back.  Opening fails with a message that names the node and,
  when the node exists but is not readable, points to the udev rule
  ``configs/70-arcball-hid.rules``.
"""

from __future__ import annotations

import abc
import asyncio
import contextlib
import importlib
import os
import re
import select
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from arcball_hid.errors import DescriptorError, SourceError
from arcball_hid.hidspec import usages as hut
from arcball_hid.hidspec.descriptor import ReportDescriptor
from arcball_hid.reports import DeviceInfo, RawReport, make_raw_report
from arcball_hid.sources._node import UDEV_RULE, node_open_error, parse_ids, permission_hint
from arcball_hid.sources.base import Source, SourceGone, split_url

SYSFS_HIDRAW = Path("/sys/class/hidraw")
HIDRAW_NODE = re.compile(r"/dev/hidraw\d+")
POLL_S = 0.001
NODE_READ_SIZE = 4096  # more than any report: hidraw returns one report per read, whole
MAX_BATCH = 512  # reports drained per _read, so one busy device cannot starve the loop
POINTER_USAGES = {hut.GD_MOUSE, hut.GD_POINTER, hut.GD_MULTI_AXIS}

# hidapi's hid_bus_type (hidapi >= 0.14) -> linux/input.h BUS_*
BUS_FROM_HIDAPI = {1: 0x03, 2: 0x05, 3: 0x18, 4: 0x1C}


def sysfs_descriptor(node: str) -> bytes | None:
    """The descriptor the kernel read at probe, from sysfs (readable without access to the node)."""
    name = os.path.basename(node)
    try:
        return (SYSFS_HIDRAW / name / "device" / "report_descriptor").read_bytes()
    except OSError:
        return None


def sysfs_uevent(node: str) -> dict[str, str]:
    """The HID_* keys of the node's sysfs ``uevent`` (HID_ID=0003:0000046D:0000C52B,
    HID_NAME, HID_PHYS, HID_UNIQ); empty when there is none."""
    try:
        text = (SYSFS_HIDRAW / os.path.basename(node) / "device" / "uevent").read_text(errors="replace")
    except OSError:
        return {}
    return dict(line.split("=", 1) for line in text.splitlines() if line.startswith("HID_") and "=" in line)


def uevent_ids(uevent: dict[str, str]) -> tuple[int, int, int]:
    """(bus, vendor_id, product_id) from HID_ID; zeros when it is missing or malformed."""
    parts = uevent.get("HID_ID", "").split(":")
    try:
        bus, vendor, product = (int(part, 16) for part in parts)
    except ValueError:
        return 0, 0, 0
    return bus, vendor & 0xFFFF, product & 0xFFFF


def open_node(node: str) -> int:
    """The node's file descriptor for nonblocking reads."""
    return os.open(node, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)


class NodeReader:
    """Input reports from a hidraw node's file descriptor, read when the loop says it is
    readable (``add_reader``): no polling, and nothing runs while the device is idle.

    Pull: ``read()`` waits for the next reports.  Push (the daemon's fast path, as the
    serial source's): with a ``sink`` set, the reader callback drains the node and
    hands the reports to it at once, and ``read()`` only waits for the node to go.
    """

    def __init__(self, fd: int, node: str, counters: dict[str, int]) -> None:
        self.fd = fd
        self.node = node
        self.counters = counters
        self.sink: Callable[[list[RawReport]], None] | None = None
        self.gone: str | None = None
        self._ready = asyncio.Event()
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(fd, self._on_readable)

    def drain(self) -> list[RawReport]:
        """The reports queued now (at most MAX_BATCH).  Raises SourceGone when the node is gone."""
        out: list[RawReport] = []
        while len(out) < MAX_BATCH:
            try:
                data = os.read(self.fd, NODE_READ_SIZE)
            except BlockingIOError:
                break
            except OSError as exc:  # EIO/ENODEV: unplugged
                if out:
                    break  # deliver what arrived; the next read reports the loss
                raise SourceGone(f"{self.node}: read failed ({exc})") from None
            if not data:
                if out:
                    break
                raise SourceGone(f"{self.node}: the device closed")
            out.append(make_raw_report(time.monotonic_ns() // 1000, data))
        return out

    def _on_readable(self) -> None:
        sink = self.sink
        if sink is None:
            self._ready.set()  # wake read()
            return
        try:
            out = self.drain()
        except SourceGone as exc:
            self._mark_gone(str(exc))
            return
        if out:
            self.counters["reports"] += len(out)
            sink(out)  # the sink catches its own errors (it runs in the loop's callback)

    def _mark_gone(self, reason: str) -> None:
        self.gone, self.sink = reason, None
        with contextlib.suppress(ValueError, OSError):  # stop the callback firing on a dead node
            self._loop.remove_reader(self.fd)
        self._ready.set()

    def deliver_to(self, sink: Callable[[list[RawReport]], None] | None) -> None:
        self.sink = sink
        self._ready.set()  # read() looks again at which way reports go

    async def read(self) -> list[RawReport]:
        while True:
            if self.gone is not None:
                raise SourceGone(self.gone)
            if self.sink is None:
                out = self.drain()
                if out:
                    return out
            # Level-triggered: while a report waits unread, every loop iteration calls
            # _on_readable again, so clearing the event here cannot lose one.
            self._ready.clear()
            await self._ready.wait()

    def close(self) -> None:
        self.sink = None
        with contextlib.suppress(ValueError, OSError):  # already removed, or the loop is gone
            self._loop.remove_reader(self.fd)
        with contextlib.suppress(OSError):  # a vanished device: nothing left to release
            os.close(self.fd)
        if self.gone is None:
            self.gone = "closed"
        self._ready.set()  # a read() still waiting ends


def _text(value: Any) -> str:
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    return value or ""


def is_pointer_entry(entry: dict) -> bool:
    usage = (entry.get("usage_page", 0) << 16) | entry.get("usage", 0)
    return usage in POINTER_USAGES or entry.get("usage_page") == hut.DIGITIZERS


# hidapi's wheels carry two modules: ``hidraw``, its Linux hidraw backend (enumerate() names
# /dev/hidrawN nodes, which this module then reads itself), and ``hid``, which on Linux is the
# libusb backend (paths like "1-1:1.0"; opening one detaches the kernel driver).  A real kernel
# showed ``hid`` alone never finds a node, so on Linux ``hidraw`` comes first.
HIDAPI_MODULES = ("hidraw", "hid") if sys.platform.startswith("linux") else ("hid",)


def hidapi():
    """hidapi's module (see HIDAPI_MODULES), or None when hidapi is not installed."""
    for name in HIDAPI_MODULES:
        try:
            return importlib.import_module(name)
        except ImportError:
            continue
    return None


def _hid():
    module = hidapi()
    if module is None:
        raise SourceError("hidapi is not installed; pip install hidapi")
    return module


def _may_open(node: str) -> bool:
    return os.access(node, os.R_OK | os.W_OK)


class _HidapiSource(Source):
    """Shared by hid: and hidraw:: open a path with hidapi, read nonblocking."""

    #: Why an open failed: can this user read and write the node?  A class attribute
    #: so tests (which run as root, where every access check passes) can say "no".
    may_open = staticmethod(_may_open)
    #: How a hidraw node is opened for direct reads: a class attribute so tests, on a
    #: machine without /dev/hidraw, can hand in a socket that reads like one.
    open_node = staticmethod(open_node)

    def __init__(self, url: str) -> None:
        super().__init__(url)
        self._dev = None
        self._reader: NodeReader | None = None
        self._node = ""
        self._read_size = 64

    @abc.abstractmethod
    def _find(self) -> dict:
        """The hidapi enumerate() entry to open; raise SourceGone when it is not connected."""

    async def _connect(self) -> DeviceInfo:
        entry = self._find()
        path = entry["path"]
        self._node = _text(path)
        direct = self._connect_node(entry)
        if direct is not None:
            return direct
        hid = _hid()
        dev = hid.device()
        try:
            dev.open_path(path)
        except (OSError, ValueError) as exc:
            if os.path.exists(self._node) and not self.may_open(self._node):
                raise SourceError(f"{self.url!r}: {permission_hint(self._node)}") from None
            raise SourceError(f"{self.url!r}: cannot open {self._node}: {exc}") from None
        try:
            descriptor = bytes(dev.get_report_descriptor())
        except (AttributeError, OSError, ValueError):
            descriptor = b""  # an hidapi older than 0.14 (a hidraw node sysfs knows never gets here)
        if not descriptor:
            dev.close()
            raise SourceError(f"{self.url!r}: hidapi gives no report descriptor for {self._node} "
                              "(hidapi >= 0.14 does)")
        try:
            reports = ReportDescriptor.from_bytes(descriptor).input_reports.values()
            self._read_size = max([r.size for r in reports] + [8]) + 1
        except DescriptorError:
            self._read_size = 64
        dev.set_nonblocking(1)
        self._dev = dev
        manufacturer = _text(entry.get("manufacturer_string")) or _safe(dev.get_manufacturer_string)
        product = _text(entry.get("product_string")) or _safe(dev.get_product_string)
        name = " ".join(p for p in (manufacturer, product) if p) or self._node
        return DeviceInfo(
            name=name, report_descriptor=descriptor, bus=BUS_FROM_HIDAPI.get(entry.get("bus_type", 1), 0x03),
            vendor_id=entry.get("vendor_id", 0), product_id=entry.get("product_id", 0),
            phys=self._node, serial=_text(entry.get("serial_number")),
        )

    def _connect_node(self, entry: dict) -> DeviceInfo | None:
        """Open a hidraw node that sysfs describes for direct reads; None to use hidapi."""
        node = self._node
        descriptor = sysfs_descriptor(node) if HIDRAW_NODE.fullmatch(node) else None
        if not descriptor:
            return None
        try:
            fd = self.open_node(node)
        except OSError as exc:
            raise node_open_error(self.url, node, exc) from None
        self._reader = NodeReader(fd, node, self.counters)
        uevent = sysfs_uevent(node)
        bus, vendor_id, product_id = uevent_ids(uevent)
        manufacturer, product = _text(entry.get("manufacturer_string")), _text(entry.get("product_string"))
        name = " ".join(p for p in (manufacturer, product) if p) or uevent.get("HID_NAME", "") or node
        return DeviceInfo(
            name=name, report_descriptor=descriptor,
            bus=BUS_FROM_HIDAPI.get(entry["bus_type"], 0x03) if "bus_type" in entry else (bus or 0x03),
            vendor_id=entry.get("vendor_id") or vendor_id, product_id=entry.get("product_id") or product_id,
            phys=node, serial=_text(entry.get("serial_number")) or uevent.get("HID_UNIQ", ""),
        )

    def deliver_to(self, sink: Callable[[list[RawReport]], None] | None) -> bool:
        """Push reports to ``sink`` from the node's reader callback (direct reads only: hidapi's
        polled path returns False and keeps yielding them from ``events()``)."""
        if self._reader is None:
            return False
        self._reader.deliver_to(sink)
        return True

    def has_unread(self) -> bool:
        if self._reader is None or self._reader.sink is None or self._reader.gone is not None:
            return False
        readable, _, _ = select.select([self._reader.fd], [], [], 0)
        return bool(readable)

    async def _read(self) -> list[RawReport]:
        if self._reader is not None:
            return await self._reader.read()
        dev = self._dev
        while True:
            out = []
            try:
                while len(out) < MAX_BATCH:
                    data = dev.read(self._read_size)
                    if not data:
                        break
                    out.append(make_raw_report(time.monotonic_ns() // 1000, bytes(data)))
            except (OSError, ValueError) as exc:
                if out:
                    return out  # deliver what arrived; the next read reports the loss
                raise SourceGone(f"{self._node}: read failed ({exc})") from None
            if out:
                return out
            await asyncio.sleep(POLL_S)

    async def _disconnect(self) -> None:
        reader, self._reader = self._reader, None
        if reader is not None:
            reader.close()
        dev, self._dev = self._dev, None
        if dev is not None:
            # Closing a vanished device may fail any way; there is nothing left to release.
            with contextlib.suppress(Exception):
                dev.close()


def _safe(getter) -> str:
    try:
        return _text(getter())
    except (OSError, ValueError):
        return ""


class HidSource(_HidapiSource):
    SCHEME = "hid"
    GRAMMAR = "hid:VID:PID[:SERIAL][?interface=N]"
    OPTIONS = {"interface": int}

    def __init__(self, url: str) -> None:
        super().__init__(url)
        self.vendor_id, self.product_id, self.serial = parse_ids(self.path, url, self.GRAMMAR)
        self._had_pointer = False  # once a pointer interface was opened, only a pointer will do

    def _find(self) -> dict:
        entries = _hid().enumerate(self.vendor_id, self.product_id)
        if self.serial:
            entries = [e for e in entries if _text(e.get("serial_number")) == self.serial]
        if "interface" in self.options:
            entries = [e for e in entries if e.get("interface_number") == self.options["interface"]]
        if not entries:
            raise SourceGone(f"{self.url!r}: no HID device {self.vendor_id:04x}:{self.product_id:04x}"
                             + (f" with serial {self.serial!r}" if self.serial else "") + " is connected")
        pointers = [e for e in entries if is_pointer_entry(e)]
        if pointers:
            self._had_pointer = True
            return pointers[0]
        if self._had_pointer:
            # It was a pointer: while it is unplugged, another interface with the same ids (QEMU's
            # keyboard shares its mouse's 0627:0001) is not it, and taking that one would keep
            # the source on it after the pointer is back (seen on a real kernel).
            raise SourceGone(f"{self.url!r}: no pointer interface of {self.vendor_id:04x}:{self.product_id:04x} "
                             f"is connected ({len(entries)} other interface(s) with these ids)")
        return entries[0]


class HidrawSource(_HidapiSource):
    SCHEME = "hidraw"
    GRAMMAR = "hidraw:/dev/hidrawN"

    def __init__(self, url: str) -> None:
        super().__init__(url)
        if not re.fullmatch(r"/dev/hidraw\d+", self.path):
            raise SourceError(f"{url!r}: expected {self.GRAMMAR}")

    def _find(self) -> dict:
        node = self.path
        if sysfs_descriptor(node):  # read directly: sysfs names it, hidapi is not needed
            return {"path": node.encode()}
        for entry in _hid().enumerate():
            if _text(entry.get("path")) == node:
                return entry
        if not os.path.exists(node):
            raise SourceGone(f"{self.url!r}: {node} does not exist (device unplugged?)")
        return {"path": node.encode(), "vendor_id": 0, "product_id": 0}


def SOURCE(url: str) -> Source:  # noqa: N802 - the registry's name for "the Source class of this module"
    """hid: and hidraw: share this module: pick the class by scheme."""
    scheme, _, _ = split_url(url)
    return HidrawSource(url) if scheme == "hidraw" else HidSource(url)
