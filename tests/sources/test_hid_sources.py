"""hid:, hidraw:, usb: and evdev: sources against fakes of hidapi, pyusb and python-evdev.

This machine has no HID hardware, no /dev/hidraw and no uhid, so each backend
is tested against a fake of the object its library returns (``hid.device`` and
``hid.enumerate``; ``usb.core.find``'s Device and the ``usb.util`` calls on it;
``evdev.InputDevice``), see tests/devices/fakes.py.  Our Source classes, the
Source base's reconnect loop and the decoder are the real code.
"""

from __future__ import annotations

import asyncio
import dataclasses
import io
import os
import shutil
import socket
import time

import hid
import pytest
from devices import DATA, load_hex
from devices.fakes import (
    AbsInfo, FakeEndpoint, FakeEvdevNode, FakeHid, FakeInterface, FakeUsbDevice, HidWorld, hid_class_descriptor,
    install_evdev, install_usb,
)

from arcball_hid.errors import SourceError
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.hidspec.recording import Recording
from arcball_hid.reports import RawReport
from arcball_hid.sources import hidraw as hidraw_module
from arcball_hid.sources import open_source
from arcball_hid.sources.base import Connected, Disconnected, Source

MS = load_hex(DATA / "descriptors" / "microsoft-optical-mouse-tilt-wheel.hex")[0]
KENSINGTON = load_hex(DATA / "descriptors" / "kensington-expert-mouse-pro-trackball.hex")[0]
KEYBOARD = bytes([0x05, 0x01, 0x09, 0x06, 0xa1, 0x01, 0x05, 0x07, 0x19, 0xe0, 0x29, 0xe7, 0x15, 0x00, 0x25, 0x01,
                  0x75, 0x01, 0x95, 0x08, 0x81, 0x02, 0xc0])


@pytest.fixture(autouse=True)
def fast_reconnect(monkeypatch):
    monkeypatch.setattr(Source, "RECONNECT_DELAY_S", 0.01)


def one_by_one(event) -> list:
    """events() yields one list per read: its reports one by one, for tests about their content."""
    return event if isinstance(event, list) else [event]


async def run_script(source, script):
    """Drive source.events(); ``script(event, seen)`` may act (unplug...) and returns True to stop.
    ``seen`` holds the reports one by one (``reads`` the lists events() yielded)."""
    seen = []
    reads = []
    async for event in source.events():
        if isinstance(event, list):
            reads.append(event)
        stop = False
        for item in one_by_one(event):
            seen.append(item)
            stop = stop or script(item, seen)
        if stop or len(seen) > 500:
            break
    await source.close()
    return seen


def install_hid(monkeypatch, devices):
    world = HidWorld(devices)
    monkeypatch.setattr(hid, "enumerate", world.enumerate)
    monkeypatch.setattr(hid, "device", world.device)
    return world


def test_hid_source_reads_reports_and_reconnects_after_unplug(monkeypatch):
    mouse = FakeHid(b"/dev/hidraw4", 0x045E, 0x00D1, MS, manufacturer="Microsoft", product="Optical Mouse",
                    queue=[b"\x11\x01\x05\xfb\x00\x00", b"\x11\x00\x01\x01\x00\x00"])
    install_hid(monkeypatch, [mouse])
    source = open_source("hid:045e:00d1")

    def script(event, seen):
        reports = [e for e in seen if isinstance(e, RawReport)]
        if len(reports) == 2 and mouse.present and not any(isinstance(e, Disconnected) for e in seen):
            mouse.present = False  # unplugged: the next read fails
        if isinstance(event, Disconnected) and not mouse.present:
            mouse.present = True
            mouse.queue.append(b"\x11\x00\x07\x00\x00\x00")
        return len(reports) == 3

    seen = asyncio.run(run_script(source, script))
    connected = [e for e in seen if isinstance(e, Connected)]
    assert len(connected) == 2 and mouse.opens == 2
    info = connected[0].info
    assert (info.name, info.vendor_id, info.product_id, info.report_descriptor, info.phys) == (
        "Microsoft Optical Mouse", 0x045E, 0x00D1, MS, "/dev/hidraw4")
    assert any(isinstance(e, Disconnected) and "read failed" in e.reason for e in seen)
    decoder = PointerDecoder(info.report_descriptor)
    reports = [decoder.decode(e) for e in seen if isinstance(e, RawReport)]
    assert [(r.buttons, r.dx, r.dy) for r in reports] == [((1,), 5, -5), ((), 1, 1), ((), 7, 0)]
    assert source.counters["connects"] == 2 and source.counters["reports"] == 3


def test_hid_source_picks_the_pointer_interface_and_the_serial(monkeypatch):
    keyboard = FakeHid(b"/dev/hidraw1", 0x047D, 0x1002, KEYBOARD, usage=6, serial="A1", queue=[b"\x00"])
    ball_a = FakeHid(b"/dev/hidraw2", 0x047D, 0x1002, KENSINGTON, serial="A1", interface=1, queue=[b"\x01\x02\x03\x00\x00"])
    ball_b = FakeHid(b"/dev/hidraw3", 0x047D, 0x1002, KENSINGTON, serial="B2", interface=1, queue=[b"\x02\x00\x00\x00\x00"])
    install_hid(monkeypatch, [keyboard, ball_a, ball_b])
    seen = asyncio.run(run_script(open_source("hid:047d:1002"), lambda e, s: isinstance(e, RawReport)))
    assert seen[0].info.phys == "/dev/hidraw2" and seen[1].data == b"\x01\x02\x03\x00\x00"
    seen = asyncio.run(run_script(open_source("hid:047d:1002:B2"), lambda e, s: isinstance(e, RawReport)))
    assert seen[0].info.phys == "/dev/hidraw3"
    seen = asyncio.run(run_script(open_source("hid:047d:1002?interface=0"), lambda e, s: True))
    assert seen[0].info.phys == "/dev/hidraw1"


class HidrawNodes:
    """A Linux hidraw world for the direct reads: sysfs entries in a tmp dir (the real
    layout: ``hidrawN/device/report_descriptor`` and ``uevent``) and, standing in for
    ``os.open("/dev/hidrawN")``, one end of a SOCK_SEQPACKET socketpair: like a hidraw
    node it is a file descriptor that is readable when a report is queued, and each read
    returns exactly one report (message boundaries).  The test holds the device end:
    ``send`` queues a report, ``unplug`` closes it (the source's read then fails, as
    hidraw's does when the device goes)."""

    def __init__(self, monkeypatch, tmp_path):
        self.sysfs = tmp_path / "sysfs"
        monkeypatch.setattr(hidraw_module, "SYSFS_HIDRAW", self.sysfs)
        monkeypatch.setattr(hidraw_module._HidapiSource, "open_node", staticmethod(self._open))
        self.devices: dict[str, socket.socket] = {}
        self.opens: list[str] = []
        self.refuse: type[OSError] | None = None

    def add(self, node, descriptor, hid_id="0003:0000045E:000000D1", name="Microsoft Optical Mouse", uniq=""):
        entry = self.sysfs / os.path.basename(node) / "device"
        entry.mkdir(parents=True, exist_ok=True)
        (entry / "report_descriptor").write_bytes(descriptor)
        (entry / "uevent").write_text(f"DRIVER=hid-generic\nHID_ID={hid_id}\nHID_NAME={name}\n"
                                      f"HID_PHYS=usb-0000:00:14.0-2/input0\nHID_UNIQ={uniq}\nMODALIAS=hid:b0003\n")

    def _open(self, node):
        if self.refuse is not None:
            raise self.refuse(13, "Permission denied")
        if not (self.sysfs / os.path.basename(node)).exists():
            raise FileNotFoundError(2, "No such file or directory", node)
        ours, device = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        ours.setblocking(False)
        self.devices[node] = device
        self.opens.append(node)
        return ours.detach()  # the source owns the descriptor now, as it would os.open's

    def send(self, node, report):
        self.devices[node].send(report)

    def unplug(self, node):
        self.devices.pop(node).close()


def count_drains(monkeypatch):
    calls = []
    drain = hidraw_module.NodeReader.drain

    def counting(self):
        calls.append(time.monotonic())
        return drain(self)

    monkeypatch.setattr(hidraw_module.NodeReader, "drain", counting)
    return calls


def test_hidraw_reads_the_node_itself_without_polling_and_reconnects(monkeypatch, tmp_path):
    """hidraw: on Linux: descriptor, ids, name and serial from sysfs (hidapi is never
    asked), each report read the moment it is queued, one RawReport per report, no
    reads at all while the device is idle (hidapi's path polls 1000 times a second),
    and an unplug then replug reconnects with the same reads."""
    nodes = HidrawNodes(monkeypatch, tmp_path)
    nodes.add("/dev/hidraw7", MS, uniq="SN-42")
    monkeypatch.setattr(hidraw_module, "_hid", lambda: pytest.fail("hidraw: with a sysfs entry needs no hidapi"))
    drains = count_drains(monkeypatch)
    reports = [bytes([0x11, 0x00, i, 0x100 - i, 0x00, 0x00]) for i in range(1, 6)]  # id 17: buttons, x, y, wheel, pan

    async def body():
        loop = asyncio.get_running_loop()
        source = open_source("hidraw:/dev/hidraw7")
        seen, idle = [], {}
        done = False
        async for batch in source.events():
            for event in one_by_one(batch):
                seen.append(event)
                connects = sum(isinstance(e, Connected) for e in seen)
                got = [e for e in seen if isinstance(e, RawReport)]
                if isinstance(event, Connected) and connects == 1:
                    for r in reports:
                        nodes.send("/dev/hidraw7", r)
                elif isinstance(event, RawReport) and len(got) == len(reports):
                    # Everything read: now idle for 0.3 s, then unplug.
                    idle["start"] = len(drains)
                    loop.call_later(0.3, lambda: (idle.__setitem__("end", len(drains)), nodes.unplug("/dev/hidraw7")))
                elif isinstance(event, Disconnected):
                    nodes.add("/dev/hidraw7", MS)  # plugged back (its sysfs entry never went here)
                elif isinstance(event, Connected) and connects == 2:
                    nodes.send("/dev/hidraw7", b"\x11\x00\x07\x08\x00\x00")
                elif isinstance(event, RawReport) and connects == 2:
                    done = True
            if done:
                break
        await source.close()
        return seen, idle

    seen, idle = asyncio.run(asyncio.wait_for(body(), 10))
    info = seen[0].info
    assert (info.name, info.vendor_id, info.product_id, info.bus, info.phys, info.serial) == (
        "Microsoft Optical Mouse", 0x045E, 0x00D1, 0x03, "/dev/hidraw7", "SN-42")
    assert info.report_descriptor == MS
    assert [e.data for e in seen[1:1 + len(reports)]] == reports
    assert idle["end"] - idle["start"] <= 1, "the source read the idle node (polling)"
    kinds = [type(e).__name__ for e in seen[1 + len(reports):]]
    assert kinds == ["Disconnected", "Connected", "RawReport"] and seen[-1].data == b"\x11\x00\x07\x08\x00\x00"
    assert nodes.opens == ["/dev/hidraw7", "/dev/hidraw7"]
    decoded = PointerDecoder(MS).decode(seen[1])
    assert (decoded.dx, decoded.dy) == (1, -1)


def test_hid_reads_the_hidraw_node_hidapi_names_directly(monkeypatch, tmp_path):
    """hid:VID:PID with hidapi's hidraw backend: hidapi only enumerates (strings, the
    pointer interface); the node it names is read directly, hidapi never opens it."""
    mouse = FakeHid(b"/dev/hidraw9", 0x045E, 0x00D1, MS, manufacturer="Microsoft", product="Optical Mouse",
                    serial="S1")
    install_hid(monkeypatch, [mouse])
    nodes = HidrawNodes(monkeypatch, tmp_path)
    nodes.add("/dev/hidraw9", MS)

    def script(event, seen):
        if isinstance(event, Connected):
            nodes.send("/dev/hidraw9", b"\x11\x00\x03\x04\x00\x00")
        return isinstance(event, RawReport)

    seen = asyncio.run(asyncio.wait_for(run_script(open_source("hid:045e:00d1"), script), 10))
    assert (seen[0].info.name, seen[0].info.serial, seen[0].info.phys) == ("Microsoft Optical Mouse", "S1", "/dev/hidraw9")
    assert seen[1].data == b"\x11\x00\x03\x04\x00\x00"
    assert mouse.opens == 0 and nodes.opens == ["/dev/hidraw9"]


def test_hidraw_pushes_to_a_consumer_and_events_yields_only_the_unplug(monkeypatch, tmp_path):
    """deliver_to (the daemon's fast path): the node's reader callback hands the reports to
    the sink as they are queued, events() yields no report, then Disconnected on unplug."""
    nodes = HidrawNodes(monkeypatch, tmp_path)
    nodes.add("/dev/hidraw7", MS)
    reports = [bytes([0x11, 0x01, i, i, 0x00, 0x00]) for i in range(1, 9)]

    async def body():
        source = open_source("hidraw:/dev/hidraw7")
        pushed, yielded = [], []

        def sink(batch):
            assert batch
            pushed.extend(batch)
            if len(pushed) == len(reports):
                nodes.unplug("/dev/hidraw7")

        async for event in source.events():
            yielded.append(event)
            if isinstance(event, Connected):
                assert source.deliver_to(sink) is True
                for r in reports:
                    nodes.send("/dev/hidraw7", r)
            elif isinstance(event, Disconnected):
                break
        await source.close()
        return pushed, yielded, dict(source.counters)

    pushed, yielded, counters = asyncio.run(asyncio.wait_for(body(), 10))
    assert [r.data for r in pushed] == reports
    assert [type(e).__name__ for e in yielded] == ["Connected", "Disconnected"]
    assert "the device closed" in yielded[-1].reason
    assert counters["reports"] == len(reports)


def test_the_daemon_streams_a_hidraw_device_and_keeps_its_subscriber_across_a_replug(monkeypatch, tmp_path):
    """The real in-process daemon on hidraw:/dev/hidraw7 (node and sysfs faked as above):
    button 1 held and motion publish orientations to a subscriber on the daemon's real
    socket, pushed from the node's callback; an unplug and replug keep the subscriber,
    which gets the orientations after the replug too."""
    from helpers.daemon import short_dir
    from helpers.sockets import LineClient
    from arcball_hid.config import load_config
    from arcball_hid.service.daemon import Daemon, device_specs_to_config

    nodes = HidrawNodes(monkeypatch, tmp_path)
    nodes.add("/dev/hidraw7", MS)
    monkeypatch.setattr(Source, "RECONNECT_DELAY_S", 0.05)
    work = short_dir()
    config = device_specs_to_config(["ball=hidraw:/dev/hidraw7"], load_config(None))
    config = dataclasses.replace(config, daemon=dataclasses.replace(
        config.daemon, socket=str(work / "d.sock"), state_file=str(work / "state.json")))

    async def until(pred, what):
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 10
        while not pred():
            assert loop.time() < deadline, f"timed out waiting for {what}"
            await asyncio.sleep(0.005)

    async def body():
        daemon = Daemon(config)
        await daemon.start()
        try:
            runner = daemon.devices["ball"]
            await until(lambda: runner.state == "connected", "connected")
            client, first = await LineClient.subscribed(work / "d.sock")
            for i in range(1, 6):
                nodes.send("/dev/hidraw7", bytes([0x11, 0x01, 4, 0xFD, 0x00, 0x00]))  # button 1, dx 4, dy -3
            moved = [await client.recv() for _ in range(5)]
            assert runner.source._reader.sink is not None  # pushed, not pulled
            nodes.unplug("/dev/hidraw7")
            await until(lambda: runner.state == "disconnected", "the unplug")
            nodes.add("/dev/hidraw7", MS)
            await until(lambda: runner.state == "connected" and len(nodes.opens) == 2, "the replug")
            nodes.send("/dev/hidraw7", bytes([0x11, 0x01, 4, 0xFD, 0x00, 0x00]))
            after = await client.recv_until(lambda m: m.get("type") == "orientation")
            await client.close()
            return first, moved, after, dict(runner.counters)
        finally:
            await daemon.stop()

    try:
        first, moved, after, counters = asyncio.run(asyncio.wait_for(body(), 30))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    assert first["seq"] == 0 and first["device"] == "ball"
    assert [m["seq"] for m in moved] == [1, 2, 3, 4, 5] and all(m["dragging"] for m in moved)
    assert moved[-1]["q"] != first["q"]
    assert after["seq"] > 5 and after["device"] == "ball"
    assert counters["reports"] == 6 and counters["errors"] == 0


def test_a_hidraw_node_this_user_cannot_open_names_the_udev_rule(monkeypatch, tmp_path):
    nodes = HidrawNodes(monkeypatch, tmp_path)
    nodes.add("/dev/hidraw3", MS)
    nodes.refuse = PermissionError
    seen = asyncio.run(run_script(open_source("hidraw:/dev/hidraw3"), lambda e, s: True))
    assert isinstance(seen[0], Disconnected)
    assert "permission denied on /dev/hidraw3" in seen[0].reason and "configs/70-arcball-hid.rules" in seen[0].reason


def test_a_hidraw_node_without_sysfs_goes_through_hidapi(monkeypatch, tmp_path):
    """No sysfs entry for the node (a container without /sys): hidapi opens and reads it."""
    mouse = FakeHid(b"/dev/hidraw6", 0x045E, 0x00D1, MS, queue=[b"\x11\x00\x01\x01\x00\x00"])
    install_hid(monkeypatch, [mouse])
    monkeypatch.setattr(hidraw_module, "SYSFS_HIDRAW", tmp_path / "no-sysfs")
    seen = asyncio.run(asyncio.wait_for(run_script(open_source("hidraw:/dev/hidraw6"),
                                                   lambda e, s: isinstance(e, RawReport)), 10))
    assert isinstance(seen[0], Connected) and seen[0].info.report_descriptor == MS
    assert seen[1].data == b"\x11\x00\x01\x01\x00\x00" and mouse.opens == 1


def test_not_connected_and_permission_denied_say_why(monkeypatch, tmp_path):
    """The node is a real file; as root every access check passes, so the source's
    permission probe (``may_open``, os.access by default) is told "no"."""
    install_hid(monkeypatch, [])
    seen = asyncio.run(run_script(open_source("hid:1234:5678"), lambda e, s: True))
    assert "no HID device 1234:5678 is connected" in seen[0].reason
    node = tmp_path / "hidraw5"
    node.write_bytes(b"")
    mouse = FakeHid(str(node).encode(), 0x045E, 0x00D1, MS)
    world = install_hid(monkeypatch, [mouse])

    class Refusing(type(world.device())):
        def open_path(self, path):
            raise OSError("open failed")

    monkeypatch.setattr(hid, "device", lambda: Refusing(world))
    monkeypatch.setattr(hidraw_module.HidSource, "may_open", staticmethod(lambda node: False))
    seen = asyncio.run(run_script(open_source("hid:045e:00d1"), lambda e, s: True))
    assert f"permission denied on {node}" in seen[0].reason and "configs/70-arcball-hid.rules" in seen[0].reason


def test_bad_specs_fail_at_construction():
    for url, message in (("hid:zz:1", "expected hid:VID:PID"), ("hidraw:/dev/sda", "expected hidraw:/dev/hidrawN"),
                         ("usb:1", "expected usb:VID:PID"), ("hid:1:2?iface=1", "unknown option 'iface'"),
                         ("evdev:/dev/input/event1?grab=maybe", "bad value 'maybe'")):
        with pytest.raises(SourceError, match=message):
            open_source(url)


def usb_trackball() -> FakeUsbDevice:
    keyboard = FakeInterface(0, 3, 1, hid_class_descriptor(len(KEYBOARD)), [FakeEndpoint(0x82)])
    ball = FakeInterface(1, 3, 2, hid_class_descriptor(len(KENSINGTON)), [FakeEndpoint(0x02, 0x03), FakeEndpoint(0x81, 0x03, 5)])
    return FakeUsbDevice(0x047D, 0x1002, KENSINGTON, [keyboard, ball])


def test_usb_source_detaches_claims_reads_and_reattaches(monkeypatch):
    dev = usb_trackball()
    dev.queue = [b"\x01\xff\x02\x00\x00", b"\x00\x01\x00\x01\x00"]
    install_usb(monkeypatch, [dev])
    seen = asyncio.run(run_script(open_source("usb:047d:1002"),
                                  lambda e, s: sum(isinstance(x, RawReport) for x in s) == 2))
    info = seen[0].info
    assert (info.name, info.report_descriptor, info.phys) == ("Kensington Expert Mouse", KENSINGTON, "usb-1-7/input1")
    assert [e.data for e in seen if isinstance(e, RawReport)] == [b"\x01\xff\x02\x00\x00", b"\x00\x01\x00\x01\x00"]
    # GET_DESCRIPTOR(Report) on interface 1 with the length from its HID class descriptor
    assert ("ctrl", 0x81, 0x06, 0x2200, 1, len(KENSINGTON)) in dev.calls
    steps = [c[0] for c in dev.calls if c[0] != "ctrl"]
    assert steps == ["detach", "claim", "release", "attach", "dispose"]
    assert dev.kernel_driver[1] is True and dev.kernel_driver[0] is True  # the keyboard interface was left alone


def test_usb_source_reconnects_when_the_device_comes_back(monkeypatch):
    dev = usb_trackball()
    dev.queue = [b"\x01\x00\x00\x00\x00"]
    install_usb(monkeypatch, [dev])

    def script(event, seen):
        if isinstance(event, RawReport) and len([e for e in seen if isinstance(e, RawReport)]) == 1:
            dev.present = False
        if isinstance(event, Disconnected) and not dev.present:
            dev.present = True
            dev.queue.append(b"\x02\x00\x00\x00\x00")
        return len([e for e in seen if isinstance(e, RawReport)]) == 2

    seen = asyncio.run(run_script(open_source("usb:047d:1002"), script))
    assert sum(isinstance(e, Connected) for e in seen) == 2
    assert any(isinstance(e, Disconnected) and "read failed" in e.reason for e in seen)
    assert dev.calls.count(("attach", 1)) == 2  # the kernel driver went back both times


def evdev_mouse() -> FakeEvdevNode:
    caps = {1: [0x110, 0x111, 0x112], 2: [0, 1, 6, 8, 11, 12]}
    return FakeEvdevNode("/dev/input/event5", "Kensington SlimBlade Trackball", caps)


def test_evdev_source_grabs_synthesizes_hid_and_packs_frames(monkeypatch):
    node = evdev_mouse()
    node.keys_down = {0x111}  # right button already held when we connect
    node.push((2, 0, 3), (2, 0, 2), (2, 1, -4), (2, 11, 60), (0, 0, 0))  # REL_X 3+2, REL_Y -4, wheel hi-res 60
    node.push((1, 0x110, 1), (2, 12, -120), (0, 0, 0))  # left down, hwheel hi-res -120
    node.push((1, 0x111, 0), (0, 0, 0))  # right up
    install_evdev(monkeypatch, [node])
    source = open_source("evdev:/dev/input/event5")
    seen = asyncio.run(run_script(source, lambda e, s: sum(isinstance(x, RawReport) for x in s) == 3))
    assert node.grabs == 1 and not node.grabbed  # grabbed while open, released by close()
    info = seen[0].info
    assert info.name == "Kensington SlimBlade Trackball" and (info.vendor_id, info.product_id) == (0x047D, 0x2041)
    decoder = PointerDecoder(info.report_descriptor)
    assert decoder.axes["wheel"].resolution_multiplier == 120 and decoder.buttons == 3
    reports = [decoder.decode(e) for e in seen if isinstance(e, RawReport)]
    assert [(r.buttons, r.dx, r.dy, r.wheel, r.hwheel) for r in reports] == [
        ((2,), 5, -4, 60, 0), ((1, 2), 0, 0, 0, -120), ((1,), 0, 0, 0, 0)]


def test_evdev_syn_dropped_resyncs_and_is_counted(monkeypatch):
    node = evdev_mouse()
    node.push((2, 0, 1), (0, 3, 0), (2, 0, 50), (1, 0x110, 1), (0, 0, 0))  # SYN_DROPPED: the rest of the frame is stale
    node.push((2, 0, 2), (0, 0, 0))
    install_evdev(monkeypatch, [node])
    source = open_source("evdev:/dev/input/event5?grab=0")
    node.keys_down = {0x112}  # what the device says is held when we re-read after the drop
    seen = asyncio.run(run_script(source, lambda e, s: sum(isinstance(x, RawReport) for x in s) == 2))
    decoder = PointerDecoder(seen[0].info.report_descriptor)
    reports = [decoder.decode(e) for e in seen if isinstance(e, RawReport)]
    assert [(r.buttons, r.dx) for r in reports] == [((3,), 0), ((3,), 2)]
    assert source.counters["dropped"] == 1 and node.grabs == 0


def test_evdev_unplug_reconnect_permission_and_tablet(monkeypatch):
    node = evdev_mouse()
    node.push((2, 0, 1), (0, 0, 0))
    install_evdev(monkeypatch, [node])

    def script(event, seen):
        if isinstance(event, RawReport) and node.present and sum(isinstance(x, Connected) for x in seen) == 1:
            node.present = False
        if isinstance(event, Disconnected) and not node.present:
            node.present = True
            node.push((2, 1, 9), (0, 0, 0))
        return sum(isinstance(x, RawReport) for x in seen) == 2

    seen = asyncio.run(run_script(open_source("evdev:/dev/input/event5"), script))
    assert sum(isinstance(e, Connected) for e in seen) == 2 and node.grabs == 2
    node.readable = False
    seen = asyncio.run(run_script(open_source("evdev:/dev/input/event5"), lambda e, s: True))
    assert "configs/70-arcball-hid.rules" in seen[0].reason
    tablet = FakeEvdevNode("/dev/input/event9", "Tablet", {1: [0x14A], 3: [(0, AbsInfo(100, 0, 4095, 0, 0, 10)), (1, AbsInfo(200, 0, 2047, 0, 0, 10))]})
    tablet.push((3, 0, 1000), (1, 0x14A, 1), (0, 0, 0))
    install_evdev(monkeypatch, [tablet])
    seen = asyncio.run(run_script(open_source("evdev:/dev/input/event9"), lambda e, s: isinstance(e, RawReport)))
    decoder = PointerDecoder(seen[0].info.report_descriptor)
    report = decoder.decode(seen[-1])
    assert (report.buttons, report.x, report.y) == ((1,), 1000, 200)  # y from the absinfo read at connect
    assert decoder.axes["x"].logical_max == 4095 and decoder.axes["y"].logical_max == 2047


def test_record_an_evdev_device_and_replay_it(monkeypatch, tmp_path):
    """The synthesized descriptor makes an evdev device recordable like any HID device."""
    from arcball_hid.commands.record import record

    node = evdev_mouse()
    for i in range(5):
        node.push((2, 0, i), (2, 1, -i), (0, 0, 0))
    install_evdev(monkeypatch, [node])
    out = io.StringIO()
    written = asyncio.run(record("evdev:/dev/input/event5", out, io.StringIO(), count=5))
    assert written == 5
    rec = Recording.from_text(out.getvalue())
    decoder = PointerDecoder(rec.infos[0].report_descriptor)
    assert [(r.dx, r.dy) for r in map(decoder.decode, rec.packed.reports())] == [(i, -i) for i in range(5)]


def test_usb_without_a_libusb_backend_says_what_to_install(monkeypatch):
    """pyusb raises NoBackendError from ``usb.core.find`` when the libusb C library is
    missing; that library-boundary call is what is faked.  The source turns it into a
    SourceError naming the package, which the daemon logs and retries on, not a traceback."""
    import usb.core

    def no_backend(**_):
        raise usb.core.NoBackendError("No backend available")

    monkeypatch.setattr(usb.core, "find", no_backend)
    source = open_source("usb:047d:1002")
    with pytest.raises(SourceError, match="libusb-1.0"):
        asyncio.run(source._connect())


def test_evdev_frames_carry_the_kernels_event_time_on_the_monotonic_clock(monkeypatch):
    """Three frames made 4 ms apart but read together (one read, as after a busy loop):
    each report carries its SYN_REPORT's sec/usec, so the filters see the 4 ms steps,
    not the microseconds between packing them; on connect the node's clock was set to
    CLOCK_MONOTONIC (linux/input.h: EVIOCSCLOCKID = _IOW('E', 0xa0, int)), as libinput does."""
    import struct

    node = evdev_mouse()
    base = 5_123_456_789  # microseconds on the monotonic clock: 5123.456789 s
    node.push_frames((base, [(2, 0, 1)]), (base + 4000, [(2, 0, 2)]), (base + 8000, [(2, 0, 3)]))
    install_evdev(monkeypatch, [node])
    source = open_source("evdev:/dev/input/event5")
    reads = []

    async def body():
        async for event in source.events():
            if isinstance(event, list):
                reads.append(event)
                break
        await source.close()

    asyncio.run(asyncio.wait_for(body(), 10))
    ev_ioc_w, ev_ioc_size, clock_monotonic = 1, 4, 1  # _IOC_WRITE, sizeof(int), CLOCK_MONOTONIC
    request = ev_ioc_w << 30 | ev_ioc_size << 16 | ord("E") << 8 | 0xA0
    assert node.ioctls == [(request, struct.pack("i", clock_monotonic))]
    assert len(reads) == 1 and [r.t_us for r in reads[0]] == [base, base + 4000, base + 8000]
    assert source.counters["read_stamped"] == 0


def test_evdev_without_the_clock_ioctl_stamps_at_the_read_and_says_so(monkeypatch):
    """A kernel that refuses EVIOCSCLOCKID stamps events with CLOCK_REALTIME, a time base
    no other source uses: the source stamps such frames with the host's monotonic clock
    at the read instead, and counts that in ``read_stamped``."""
    node = evdev_mouse()
    node.clock_ioctl = False
    node.push_frames((1_700_000_000_000_000, [(2, 0, 1)]))  # a wall-clock stamp: not used
    install_evdev(monkeypatch, [node])
    source = open_source("evdev:/dev/input/event5")
    lo = time.monotonic_ns() // 1000
    seen = asyncio.run(run_script(source, lambda e, s: isinstance(e, RawReport)))
    hi = time.monotonic_ns() // 1000
    assert lo <= seen[-1].t_us <= hi
    assert source.counters["read_stamped"] == 1


def test_usb_reports_queued_past_the_bound_drop_the_oldest_and_are_counted(monkeypatch):
    """A consumer that stops reading (the loop blocked here on purpose) cannot grow the
    reader thread's queue without bound: past MAX_QUEUE the oldest reports go, counted."""
    from arcball_hid.sources import usb as usb_module

    monkeypatch.setattr(usb_module, "MAX_QUEUE", 3)
    dev = usb_trackball()
    install_usb(monkeypatch, [dev])
    packets = [bytes([0, i, 0, 0, 0]) for i in range(1, 6)]

    async def body():
        source = open_source("usb:047d:1002")
        async for event in source.events():
            if isinstance(event, Connected):
                break
        task = asyncio.ensure_future(source._read())  # starts the reader thread
        await asyncio.sleep(0)
        started = dev.reads
        dev.queue.extend(packets)
        deadline = time.monotonic() + 10
        while dev.reads < started + len(packets) + 1:  # block the loop until all 5 are taken
            assert time.monotonic() < deadline
            time.sleep(0.001)
        unread = source.has_unread()  # taken by the thread, not yet handed over: ticks wait
        got = await asyncio.wait_for(task, 10)
        assert unread and not source.has_unread()
        counters = dict(source.counters)
        await source.close()
        return got, counters

    got, counters = asyncio.run(asyncio.wait_for(body(), 20))
    assert [r.data for r in got] == packets[2:]
    assert counters["dropped"] == 2
