"""The serial source's own counters, as docs/serial-protocol.md 1.7 defines them, over a real pty.

``reports``, ``dropped_queue``, ``connects`` and ``disconnects``: a consumer
that stops reading while the device sends more than the queue holds, then the
device unplugged (pty closed, the link removed) and plugged back in.
"""

from __future__ import annotations

import asyncio
import os
import pty
import tty

from arcball_hid.framing import Encoder
from arcball_hid.reports import RawReport
from arcball_hid.sources.base import Connected, Disconnected
from arcball_hid.sources.serial import SerialSource
from firmware_sim import Trackball

REPORT = b"\x00\x01\x00\x01\x00"
QUEUE = 50
DEADLINE_S = 10.0


class ManualDevice:
    """A pty behind a symlink that this test writes frames to, unplugged and replugged at will."""

    def __init__(self, link: str) -> None:
        self.link = link
        self.encoder = Encoder()
        self.model = Trackball()
        self.master = self.slave = -1
        self.plug()

    def plug(self) -> None:
        self.master, self.slave = pty.openpty()
        tty.setraw(self.master)
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        tmp = self.link + ".tmp"
        os.symlink(os.ttyname(self.slave), tmp)
        os.replace(tmp, self.link)

    def unplug(self) -> None:
        os.unlink(self.link)
        os.close(self.master)
        os.close(self.slave)
        self.master = self.slave = -1

    def requested(self) -> bool:
        try:
            return b"\x00" in os.read(self.master, 4096)
        except (BlockingIOError, OSError):
            return False

    def hello(self) -> None:
        os.write(self.master, b"\x00" + self.encoder.hello(0, self.model.descriptor, self.model.name))

    def reports(self, n: int) -> None:
        os.write(self.master, b"".join(self.encoder.input_report(i, REPORT) for i in range(n)))


async def until(pred, what: str) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + DEADLINE_S
    while not pred():
        assert loop.time() < deadline, f"timed out waiting for {what}"
        await asyncio.sleep(0.002)


def test_reports_dropped_queue_connects_and_disconnects(tmp_path):
    device = ManualDevice(str(tmp_path / "ttyACM0"))
    source = SerialSource(f"serial:{device.link}")
    source.RECONNECT_DELAY_S = 0.05
    source.MAX_QUEUE = QUEUE
    events: list = []

    async def main() -> dict:
        it = source.events()

        async def take() -> object:
            event = await it.__anext__()
            events.append(event)
            return event

        async def take_reports(n: int) -> list:
            got: list = []
            while len(got) < n:
                event = await take()
                assert isinstance(event, list), event
                got += event
            return got

        consumer = asyncio.ensure_future(take())
        await until(device.requested, "the first GET_DESCRIPTOR")
        device.hello()
        assert isinstance(await consumer, Connected)
        assert (source.counters["connects"], source.counters["disconnects"]) == (1, 0)
        # The consumer stops reading: 120 reports arrive, the queue keeps the newest 50.
        device.reports(120)
        await until(lambda: source.counters["frames_ok"] == 121, "the reader to decode every frame")
        assert source.counters["dropped_queue"] == 120 - QUEUE
        assert source.counters["reports"] == 0  # none taken yet
        taken = await take_reports(QUEUE)  # events() yields each read's reports as one list
        assert len(taken) == QUEUE and all(isinstance(r, RawReport) for r in taken)
        assert source.counters["reports"] == QUEUE
        # Unplugged: the connection ends (disconnects), and a replug connects again (connects).
        consumer = asyncio.ensure_future(take())
        device.unplug()
        assert isinstance(await consumer, Disconnected)
        assert (source.counters["connects"], source.counters["disconnects"]) == (1, 1)
        for _ in range(3):  # a missing port is retried without counting anything
            event = await take()
            assert isinstance(event, Disconnected) and "cannot open" in event.reason
        assert (source.counters["connects"], source.counters["disconnects"]) == (1, 1)
        device.plug()

        async def reconnect() -> object:
            while not isinstance(event := await take(), Connected):
                assert "cannot open" in event.reason
            return event

        consumer = asyncio.ensure_future(reconnect())
        await until(device.requested, "the GET_DESCRIPTOR after the replug")
        device.hello()
        assert isinstance(await consumer, Connected)
        assert (source.counters["connects"], source.counters["disconnects"]) == (2, 1)
        device.reports(3)
        assert all(isinstance(r, RawReport) for r in await take_reports(3))
        await source.close()
        await it.aclose()
        return dict(source.counters)

    try:
        c = asyncio.run(main())
    finally:
        if device.master >= 0:
            device.unplug()
    assert c["reports"] == QUEUE + 3
    # Every valid input report is either taken (reports) or dropped unread (dropped_queue).
    assert c["frames_ok"] - c["hellos"] == c["reports"] + c["dropped_queue"]
    assert c["hellos"] == 2
