"""``usb:VID:PID[?interface=N]``: a USB HID device through pyusb (libusb), bypassing the kernel's HID driver.

For devices the kernel does not expose as hidraw, or to take a trackball away
from the desktop entirely.  On connect: find the device, pick its HID
interface (class 3; a boot mouse, protocol 2, first, or ``interface=N``),
detach the kernel driver from that interface if one is bound, claim it, read
the report descriptor with GET_DESCRIPTOR (HID class, type 0x22), and find
its interrupt IN endpoint.  On disconnect: release the interface and
reattach the kernel driver, so the device works as before.

Reads are blocking libusb calls, so one reader thread per connection makes
them, one interrupt transfer (one report) after the other, each with a 100 ms
timeout so the thread sees a disconnect in time; a timeout is "nothing yet".
Each report is stamped as its transfer completes and queued; ``_read`` hands
over everything queued since the last one as one list, so when the event loop
is busy a backlog goes downstream as one batch, with the times the reports
came (at most MAX_QUEUE of them: past that the oldest go, counted in
``counters["dropped"]``).  A USB error (unplugged: ENODEV, EIO, EPIPE) ends
the thread; ``_read`` delivers what was queued before it, then raises
SourceGone and ``events()`` reconnects.
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import threading
import time
from collections import deque

from arcball_hid.errors import SourceError
from arcball_hid.reports import DeviceInfo, RawReport, make_raw_report
from arcball_hid.sources.base import Source, SourceGone
from arcball_hid.sources._node import UDEV_RULE, parse_ids

HID_CLASS = 3
BOOT_MOUSE_PROTOCOL = 2
HID_REPORT_DESCRIPTOR = 0x22
HID_CLASS_DESCRIPTOR = 0x21
GET_DESCRIPTOR = 0x06
READ_TIMEOUT_MS = 100
MAX_BATCH = 512  # reports handed over per _read, so one busy device cannot starve the loop
MAX_QUEUE = 65536  # reports held for a consumer that stopped reading; older ones are dropped (counted)


def _usb():
    try:
        import usb.core
        import usb.util
    except ImportError as exc:
        raise SourceError(f"pyusb is not installed ({exc}); pip install pyusb") from None
    return usb


def descriptor_length(interface) -> int:
    """wDescriptorLength of the report descriptor from the interface's HID class descriptor (0x21)."""
    extra = bytes(getattr(interface, "extra_descriptors", b"") or b"")
    i = 0
    while i + 1 < len(extra):
        length, kind = extra[i], extra[i + 1]
        if kind == HID_CLASS_DESCRIPTOR and length >= 9:
            count = extra[i + 5]
            for k in range(count):
                at = i + 6 + 3 * k
                if at + 2 < len(extra) and extra[at] == HID_REPORT_DESCRIPTOR:
                    return extra[at + 1] | extra[at + 2] << 8
        if length == 0:
            break
        i += length
    return 4096


class UsbSource(Source):
    SCHEME = "usb"
    GRAMMAR = "usb:VID:PID[?interface=N]"
    OPTIONS = {"interface": int}

    def __init__(self, url: str) -> None:
        super().__init__(url)
        self.vendor_id, self.product_id, _ = parse_ids(self.path, url, self.GRAMMAR)
        self._dev = None
        self._interface = None
        self._endpoint = None
        self._detached = False
        self._reader: _Reader | None = None
        self.counters["dropped"] = 0

    def _pick_interface(self, dev):
        interfaces = [i for cfg in dev for i in cfg if i.bInterfaceClass == HID_CLASS]
        if "interface" in self.options:
            interfaces = [i for i in interfaces if i.bInterfaceNumber == self.options["interface"]]
        if not interfaces:
            raise SourceError(f"{self.url!r}: {self.vendor_id:04x}:{self.product_id:04x} has no HID interface"
                              + (f" {self.options['interface']}" if "interface" in self.options else ""))
        mice = [i for i in interfaces if i.bInterfaceProtocol == BOOT_MOUSE_PROTOCOL]
        return (mice or interfaces)[0]

    async def _connect(self) -> DeviceInfo:
        usb = _usb()
        try:
            dev = usb.core.find(idVendor=self.vendor_id, idProduct=self.product_id)
        except usb.core.NoBackendError:
            # pyusb needs the libusb C library; without it every find() fails the same way.
            raise SourceError(f"{self.url!r}: pyusb found no libusb backend: install libusb-1.0 "
                              "(Debian/Ubuntu: apt install libusb-1.0-0)") from None
        except usb.core.USBError as exc:
            raise SourceError(f"{self.url!r}: cannot list USB devices: {exc}") from None
        if dev is None:
            raise SourceGone(f"{self.url!r}: no USB device {self.vendor_id:04x}:{self.product_id:04x} is connected")
        try:
            intf = self._pick_interface(dev)
            number = intf.bInterfaceNumber
            if dev.is_kernel_driver_active(number):
                dev.detach_kernel_driver(number)
                self._detached = True
            usb.util.claim_interface(dev, number)
            self._dev, self._interface = dev, number
            descriptor = bytes(dev.ctrl_transfer(0x81, GET_DESCRIPTOR, HID_REPORT_DESCRIPTOR << 8, number,
                                                 descriptor_length(intf)))
            endpoint = usb.util.find_descriptor(
                intf, custom_match=lambda e: usb.util.endpoint_direction(e.bEndpointAddress) == usb.util.ENDPOINT_IN
                and usb.util.endpoint_type(e.bmAttributes) == usb.util.ENDPOINT_TYPE_INTR)
            if endpoint is None:
                raise SourceError(f"{self.url!r}: interface {number} has no interrupt IN endpoint")
            self._endpoint = endpoint
            name = " ".join(p for p in (_string(usb, dev, dev.iManufacturer), _string(usb, dev, dev.iProduct)) if p)
        except usb.core.USBError as exc:
            await self._disconnect()
            if exc.errno in (errno.EACCES, errno.EPERM):
                raise SourceError(f"{self.url!r}: permission denied on the USB device: install the udev rule "
                                  f"{UDEV_RULE} and replug") from None
            raise SourceError(f"{self.url!r}: cannot open: {exc}") from None
        except SourceError:
            await self._disconnect()
            raise
        return DeviceInfo(name=name or f"USB {self.vendor_id:04x}:{self.product_id:04x}", report_descriptor=descriptor,
                          bus=0x03, vendor_id=self.vendor_id, product_id=self.product_id,
                          phys=f"usb-{getattr(dev, 'bus', 0)}-{getattr(dev, 'address', 0)}/input{number}")

    async def _read(self) -> list[RawReport]:
        if self._reader is None:
            self._reader = _Reader(self._endpoint, asyncio.get_running_loop(), self.counters)
        return await self._reader.read(self.url)

    def has_unread(self) -> bool:
        """Reports the reader thread has taken from the device and ``_read`` not yet handed
        over (the daemon holds its ticks back for them)."""
        reader = self._reader
        return reader is not None and reader.pending()

    async def _disconnect(self) -> None:
        usb = _usb()
        reader, self._reader = self._reader, None
        if reader is not None:
            # The thread must be out of its transfer before the interface is released.
            await asyncio.get_running_loop().run_in_executor(None, reader.stop)
        dev, number = self._dev, self._interface
        self._dev = self._interface = self._endpoint = None
        if dev is None:
            return
        for step in (lambda: usb.util.release_interface(dev, number),
                     lambda: dev.attach_kernel_driver(number) if self._detached else None,
                     lambda: usb.util.dispose_resources(dev)):
            # The device may be gone; releasing and reattaching are best effort.
            with contextlib.suppress(Exception):
                step()
        self._detached = False


class _Reader:
    """The reader thread of one connection: transfers in, stamped reports queued for ``read``."""

    def __init__(self, endpoint, loop: asyncio.AbstractEventLoop, counters: dict[str, int]) -> None:
        self._endpoint = endpoint
        self._loop = loop
        self._counters = counters
        self._queue: deque[RawReport] = deque(maxlen=MAX_QUEUE)
        self._ready = asyncio.Event()
        self._stop = threading.Event()
        self.ended: str | None = None  # why the thread ended: the USB error, or "closed"
        self._thread = threading.Thread(target=self._pump, name="usb-reader", daemon=True)
        self._thread.start()

    def _pump(self) -> None:
        usb = _usb()
        ep = self._endpoint
        ended = "closed"
        while not self._stop.is_set():
            try:
                data = bytes(ep.read(ep.wMaxPacketSize, timeout=READ_TIMEOUT_MS))
            except usb.core.USBTimeoutError:
                continue
            except usb.core.USBError as exc:
                ended = f"read failed ({exc})"
                break
            if data:
                if len(self._queue) == MAX_QUEUE:
                    self._counters["dropped"] += 1  # the append below pushes out the oldest
                self._queue.append(make_raw_report(time.monotonic_ns() // 1000, data))
                self._wake()
        self.ended = ended
        self._wake()

    def _wake(self) -> None:
        with contextlib.suppress(RuntimeError):  # the loop closed while the thread finished
            self._loop.call_soon_threadsafe(self._ready.set)

    async def read(self, url: str) -> list[RawReport]:
        """Everything queued (at most MAX_BATCH), waiting until there is something.  Raises
        SourceGone once the thread has ended and every report it queued is delivered."""
        queue = self._queue
        while True:
            ended = self.ended  # before looking at the queue: the thread queues nothing after it
            if queue:
                return [queue.popleft() for _ in range(min(len(queue), MAX_BATCH))]
            if ended is not None:
                raise SourceGone(f"{url!r}: {ended}")
            # _ready is set on this loop (call_soon_threadsafe), never between the checks
            # above and the clear: whatever the thread does meanwhile wakes the wait below.
            self._ready.clear()
            await self._ready.wait()

    def pending(self) -> bool:
        return bool(self._queue)

    def stop(self) -> None:
        """Blocking: ask the thread to end and wait for it (within one read timeout)."""
        self._stop.set()
        self._thread.join()


def _string(usb, dev, index: int) -> str:
    if not index:
        return ""
    try:
        return usb.util.get_string(dev, index) or ""
    except (usb.core.USBError, ValueError):
        return ""


SOURCE = UsbSource
