"""One road for reports: what one read of a pulling source gave reaches a subscriber in one write.

The real in-process daemon (runner, decoder, pipeline, socket server) on a real
Unix socket, a real subscriber.  This machine has no HID hardware, so evdev,
usb and hid: (hidapi's polled path) are faked at the library's device object
(tests/devices/fakes.py); ``replay:`` reads a real recording file.  Each test
holds the device still until the subscriber is in, has one read bring several
reports, and checks that the server wrote the orientations of that read to the
subscriber in one ``write`` (one send on the socket), that one recv holds the
whole read, and that every report moved the ball.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import io
import json
import shutil
import time

import hid
import pytest
from devices import ButtonMouse
from devices.fakes import (
    FakeEndpoint, FakeEvdevNode, FakeHid, FakeInterface, FakeUsbDevice, HidWorld, hid_class_descriptor, install_evdev,
    install_usb,
)
from helpers.daemon import short_dir
from helpers.sockets import LineClient

from arcball_hid.config import config_from_dict
from arcball_hid.hidspec.recording import RecordingWriter
from arcball_hid.reports import DeviceInfo, RawReport
from arcball_hid.service import server as server_module
from arcball_hid.service.daemon import Daemon
from arcball_hid.sources import hidraw as hidraw_module
from arcball_hid.sources.base import Source

N = 6  # reports in the one read
MOUSE = ButtonMouse()
HELD_MOTION = MOUSE.fake_report(buttons=(1,), dx=5, dy=-3)  # button 1 held: each report drags


@pytest.fixture
def writes(monkeypatch):
    """Every write the server makes to a client, as the bytes of that one ``transport.write``."""
    seen: list[bytes] = []
    write_now = server_module.ClientSession._write_now

    def recording(session, data):
        seen.append(bytes(data))
        write_now(session, data)

    monkeypatch.setattr(server_module.ClientSession, "_write_now", recording)
    monkeypatch.setattr(Source, "RECONNECT_DELAY_S", 0.02)
    return seen


@contextlib.asynccontextmanager
async def subscribed_daemon(url: str):
    """The daemon on ``url`` (profile mouse: button-held drags), and a subscriber that has
    its current state: yields (daemon, client, writes_before) once the device is connected."""
    work = short_dir()
    config = config_from_dict({"device": [{"name": "ball", "url": url, "profile": "mouse"}]}, path="test")
    config = dataclasses.replace(config, daemon=dataclasses.replace(
        config.daemon, socket=str(work / "d.sock"), state_file=str(work / "state.json")))
    daemon = Daemon(config)
    await daemon.start()
    client = None
    try:
        client, current = await LineClient.subscribed(work / "d.sock")
        assert current["seq"] == 0
        yield daemon, client
    finally:
        if client is not None:
            await client.close()
        await daemon.stop()
        shutil.rmtree(work, ignore_errors=True)


async def until(pred, what: str, timeout: float = 10.0) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not pred():
        assert loop.time() < deadline, f"timed out waiting for {what}"
        await asyncio.sleep(0.005)


async def one_read_arrives(client: LineClient, writes: list[bytes], before: int) -> tuple[list[bytes], list[bytes]]:
    """The N orientations of the read: (the server's writes since ``before`` that carry
    them, the lines of the first recv)."""
    chunk = await asyncio.wait_for(client.reader.read(1 << 20), 10)
    lines = chunk.splitlines()
    while len(lines) < N:  # only reached if the read was split: the asserts below then say so
        more = await asyncio.wait_for(client.reader.read(1 << 20), 10)
        assert more, "the daemon closed the connection"
        lines += more.splitlines()
        chunk += more
    carrying = [w for w in writes[before:] if b'"seq":1,' in w or b'"seq":%d,' % N in w]
    return carrying, chunk.splitlines()


def check_one_write(carrying: list[bytes], first_recv: list[bytes]) -> None:
    assert len(carrying) == 1, f"the read's orientations went out in {len(carrying)} writes"
    messages = [json.loads(line) for line in carrying[0].splitlines()]
    assert [m["seq"] for m in messages] == list(range(1, N + 1))
    assert all(m["type"] == "orientation" and m["dragging"] for m in messages)
    assert len({tuple(m["q"]) for m in messages}) == N  # every report moved the ball
    assert len(first_recv) == N  # and the subscriber got the read in one recv


def test_evdev_one_read_of_several_frames_is_one_write(monkeypatch, writes):
    node = FakeEvdevNode("/dev/input/event5", "Test Trackball", {1: [0x110, 0x111], 2: [0, 1]})
    install_evdev(monkeypatch, [node])

    async def body():
        async with subscribed_daemon("evdev:/dev/input/event5") as (daemon, client):
            await until(lambda: daemon.devices["ball"].state == "connected", "connected")
            before = len(writes)
            # One read: N SYN_REPORT frames, 1 ms apart, the button held from the first.
            node.push_frames(*[(1_000_000 + 1000 * i, ([(1, 0x110, 1)] if i == 0 else []) + [(2, 0, 5), (2, 1, -3)])
                               for i in range(N)])
            return await one_read_arrives(client, writes, before)

    check_one_write(*asyncio.run(asyncio.wait_for(body(), 30)))


def test_hidapi_polling_one_read_of_several_reports_is_one_write(monkeypatch, tmp_path, writes):
    mouse = FakeHid(b"/dev/hidraw4", 0x1234, 0x0001, ButtonMouse.descriptor(), product="Test Button Mouse")
    world = HidWorld([mouse])
    monkeypatch.setattr(hid, "enumerate", world.enumerate)
    monkeypatch.setattr(hid, "device", world.device)
    monkeypatch.setattr(hidraw_module, "SYSFS_HIDRAW", tmp_path / "no-sysfs")  # hidapi reads, polling

    async def body():
        async with subscribed_daemon("hid:1234:0001") as (daemon, client):
            runner = daemon.devices["ball"]
            await until(lambda: runner.state == "connected", "connected")
            assert runner.source._reader is None  # hidapi's polled path, not the node's reader
            before = len(writes)
            mouse.queue.extend([HELD_MOTION] * N)  # queued at once: the next poll drains them all
            return await one_read_arrives(client, writes, before)

    check_one_write(*asyncio.run(asyncio.wait_for(body(), 30)))


def test_usb_reports_queued_while_the_loop_was_busy_are_one_write(monkeypatch, writes):
    """The reader thread takes the transfers while the event loop is busy (blocked here
    on purpose, as a stall would); the next read hands all of them over as one list."""
    descriptor = ButtonMouse.descriptor()
    dev = FakeUsbDevice(0x1234, 0x0001, descriptor, [
        FakeInterface(0, 3, 2, hid_class_descriptor(len(descriptor)), [FakeEndpoint(0x81, 0x03, 3)])])
    install_usb(monkeypatch, [dev])

    async def body():
        async with subscribed_daemon("usb:1234:0001") as (daemon, client):
            await until(lambda: daemon.devices["ball"].state == "connected" and dev.reads > 0, "the reader thread")
            before = len(writes)
            started = dev.reads
            dev.queue.extend([HELD_MOTION] * N)
            # Block the loop until the thread has queued all N (it has begun the transfer
            # after the last one), so they wait together for the next read.
            deadline = time.monotonic() + 10
            while dev.reads < started + N + 1:
                assert time.monotonic() < deadline, "the reader thread did not take the transfers"
                time.sleep(0.001)
            return await one_read_arrives(client, writes, before)

    check_one_write(*asyncio.run(asyncio.wait_for(body(), 30)))


def test_replay_one_read_of_a_recording_is_one_write(monkeypatch, tmp_path, writes):
    """The file appears only once the subscriber is in (until then the source retries the
    open), so the whole recording, one read at speed=0, goes to the subscriber."""
    path = tmp_path / "mouse.hid"
    text = io.StringIO()
    writer = RecordingWriter(text, [DeviceInfo("Test Button Mouse", ButtonMouse.descriptor(), 3, 0x1234, 1)])
    for i in range(N):
        writer.write(RawReport(1000 * i, HELD_MOTION))

    async def body():
        async with subscribed_daemon(f"replay:{path}?speed=0") as (daemon, client):
            before = len(writes)
            (tmp_path / "part").write_text(text.getvalue())
            (tmp_path / "part").rename(path)
            return await one_read_arrives(client, writes, before)

    check_one_write(*asyncio.run(asyncio.wait_for(body(), 30)))
