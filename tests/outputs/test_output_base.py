"""The output base: URL options, the bounded conflated mailbox, reopen with backoff,
state logged once per change.  The backend here records what it is asked to send
(the I/O hooks are the boundary; the real backends have their own tests)."""

from __future__ import annotations

import asyncio
import logging

import pytest

from arcball_hid.errors import OutputError
from arcball_hid.outputs import open_output
from arcball_hid.outputs.base import Output, OutputUnavailable
from arcball_hid.reports import Orientation


class Recording(Output):
    SCHEME = "rec"
    GRAMMAR = "rec://HOST[?device=NAME&rate=HZ&n=INT]"
    OPTIONS = {"n": int}

    def __init__(self, url: str, **kw) -> None:
        super().__init__(url, **kw)
        self.sent: list[list[Orientation]] = []
        self.fail_opens = 0
        self.gate = asyncio.Event()
        self.gate.set()

    async def _open(self) -> None:
        if self.fail_opens:
            self.fail_opens -= 1
            raise OutputUnavailable("refused")

    async def _send(self, orientations: list[Orientation]) -> None:
        await self.gate.wait()
        self.sent.append(orientations)

    async def _close(self) -> None:
        self.sent.append([])


def o(device: str, t: int) -> Orientation:
    return Orientation(t_us=t, device=device, q=(1.0, 0.0, 0.0, 0.0))


def test_options_are_checked_against_the_grammar():
    out = Recording("rec://h?device=ball&rate=60&n=3")
    assert (out.device, out.rate, out.options) == ("ball", 60.0, {"n": 3})
    for url, why in [("rec://h?x=1", "unknown option 'x'"), ("rec://h?rate=-1", "rate"),
                     ("rec://h?n=z", "option n='z'"), ("other://h", "not a rec:// URL"),
                     ("rec://h:99999", "bad port")]:
        with pytest.raises(OutputError, match=why):
            Recording(url)


def test_unknown_scheme_names_the_known_ones():
    with pytest.raises(OutputError, match="unknown output scheme 'nope'"):
        open_output("nope://x")


def test_a_slow_destination_keeps_only_the_newest_per_device():
    async def body():
        out = Recording("rec://h")
        out.gate.clear()  # the destination hangs
        out.start()
        out.offer([o("a", 1)])
        await asyncio.sleep(0.01)  # the task is now stuck in _send
        for t in range(2, 1002):
            out.offer([o("a", t), o("b", t)])
        assert len(out.pending) == 2  # bounded, whatever comes
        out.gate.set()
        for _ in range(100):
            if len(out.sent) >= 2:
                break
            await asyncio.sleep(0.005)
        await out.stop()
        return out

    out = asyncio.run(body())
    assert [x.t_us for x in out.sent[0]] == [1]
    assert sorted((x.device, x.t_us) for x in out.sent[1]) == [("a", 1001), ("b", 1001)]
    assert out.counters["conflated"] == 2 * 1000 - 2 and out.counters["sent"] == 3


def test_device_filter_and_reopen_after_failures(caplog):
    async def body():
        out = Recording("rec://h?device=b")
        out.RECONNECT_MIN_S = 0.001
        out.fail_opens = 3
        out.start()
        for _ in range(200):
            if out.connected:
                break
            await asyncio.sleep(0.002)
        out.offer([o("a", 1), o("b", 2)])
        for _ in range(100):
            if out.sent:
                break
            await asyncio.sleep(0.002)
        status = out.status()
        await out.stop()
        return out, status

    with caplog.at_level(logging.INFO, logger="arcball_hid.outputs"):
        out, status = asyncio.run(body())
    assert [[x.device for x in batch] for batch in out.sent] == [["b"], []]  # [] = closed
    assert status["connected"] and status["counters"]["errors"] == 3
    # Three failed opens in a row are one state: logged once, not three times.
    assert [r.getMessage().split(" ", 2)[-1][:13] for r in caplog.records] == [
        "not connected", "connected", "stopped"]
