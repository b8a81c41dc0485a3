"""The two serial-reader defects of issue 11, over a real pty read by the real serial source.

The far end is this test writing to the pty's master: a device whose counter
is past 2**31, whose link echoes every byte the host writes (a tty left in
echo mode), and which restarts its counter announcing it with a HELLO, as
docs/serial-protocol.md 1.5.5 tells it to.
"""

from __future__ import annotations

import asyncio
import os
import pty
import tty

from helpers.serial_pty import FAST_RECONNECT_S, collect

from arcball_hid.framing import Encoder
from arcball_hid.sources.serial import SerialSource
from firmware_sim import Trackball

REPORT = b"\x00\x01\x00\xff\xff"  # no buttons, X +1, Y -1


def test_an_echoing_link_and_a_restarting_counter_cost_no_loss_and_no_resync():
    model = Trackball()
    master, slave = pty.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    os.set_blocking(master, False)
    echoed = 0
    old = Encoder(first_seq=3_000_000_000)  # past 2**31: a jump to 0 looks like a jump ahead
    new = Encoder(first_seq=0)

    async def device(run) -> None:
        nonlocal echoed
        phase, sent = 0, 0
        while True:
            try:
                host = os.read(master, 4096)
            except BlockingIOError:
                host = b""
            if host:
                os.write(master, host)  # the echo: the host's own GET_DESCRIPTOR comes back
                echoed += host.count(b"\x00")
                if phase == 0:
                    os.write(master, b"\x00" + old.hello(0, model.descriptor, model.name))
                    phase = 1
            if phase == 1 and run.connected:
                os.write(master, b"".join(old.input_report(1000 * i, REPORT) for i in range(1, 21)))
                # The device restarts: a HELLO first, numbered from 0, then its reports.
                os.write(master, new.hello(0, model.descriptor, model.name)
                         + b"".join(new.input_report(1000 * i, REPORT) for i in range(1, 21)))
                phase, sent = 2, 40
            if phase == 2 and len(run.reports) >= sent:
                return
            await asyncio.sleep(0.002)

    async def main():
        source = SerialSource(f"serial:{os.ttyname(slave)}")
        source.RECONNECT_DELAY_S = FAST_RECONNECT_S
        done = asyncio.Event()
        run_box = {}

        def finished(run) -> bool:
            run_box.setdefault("run", run)
            return done.is_set()

        async def drive():
            while "run" not in run_box:
                await asyncio.sleep(0.001)
            await device(run_box["run"])
            done.set()

        driver = asyncio.create_task(drive())
        run = await collect(source, finished, timeout=10)
        driver.cancel()
        await asyncio.gather(driver, return_exceptions=True)
        return run

    try:
        run = asyncio.run(main())
    finally:
        os.close(master)
        os.close(slave)
    c = run.counters
    assert run.finished and len(run.reports) == 40
    assert len(run.connected) == 1 and not run.disconnected[:-1]
    assert echoed >= 1
    assert c["unsupported"] == echoed  # every echoed request: unsupported, skipped
    assert (c["lost"], c["resyncs"], c["duplicated"], c["reordered"]) == (0, 0, 0, 0)
    assert c["hellos"] == 2 and c["frames_ok"] == 42
