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


class Datagrams(Recording):
    """A datagram backend whose sends fail as a connected UDP socket's do: every other one."""

    SCHEME = "rec"
    DATAGRAM = True

    def __init__(self, url: str, **kw) -> None:
        super().__init__(url, **kw)
        self.refusing = True
        self.calls = 0

    async def _send(self, orientations: list[Orientation]) -> None:
        self.calls += 1
        if self.refusing and self.calls % 2 == 0:
            raise OutputUnavailable("refused")
        self.sent.append(orientations)


def test_a_refusing_datagram_destination_is_one_state_not_one_per_message(caplog):
    async def body():
        out = Datagrams("rec://h")
        out.start()
        for t in range(40):
            out.offer([o("a", t)])
            await asyncio.sleep(0.001)  # let the output's task send each one
        refused = out.status()
        out.refusing = False
        for t in range(40, 60):
            out.offer([o("a", t)])
            await asyncio.sleep(0.001)
        healthy = out.status()
        await out.stop()
        return out, refused, healthy

    with caplog.at_level(logging.INFO, logger="arcball_hid.outputs"):
        out, refused, healthy = asyncio.run(body())
    assert not refused["connected"] and refused["counters"]["errors"] >= 10
    assert healthy["connected"]
    states = [r.getMessage().split(" ", 2)[-1][:13] for r in caplog.records]
    assert states == ["not connected", "connected", "stopped"]
    assert out.sent[-1] == []  # a datagram output is never closed and reopened: one close, at stop
    assert out.sent.count([]) == 1


class Stream(Recording):
    """A stream backend whose connection drops once: closed, then reopened."""

    def __init__(self, url: str, **kw) -> None:
        super().__init__(url, **kw)
        self.opens = 0
        self.drop_next = True

    async def _open(self) -> None:
        self.opens += 1

    async def _send(self, orientations: list[Orientation]) -> None:
        if self.drop_next:
            self.drop_next = False
            raise OutputUnavailable("connection lost")
        self.sent.append(orientations)


def test_a_stream_output_is_closed_before_it_is_reopened():
    async def body():
        out = Stream("rec://h")
        out.RECONNECT_MIN_S = 0.001
        out.start()
        out.offer([o("a", 1)])
        for _ in range(200):
            if out.opens == 2:
                break
            await asyncio.sleep(0.002)
        out.offer([o("a", 2)])
        for _ in range(200):
            if any(out.sent):
                break
            await asyncio.sleep(0.002)
        await out.stop()
        return out

    out = asyncio.run(body())
    assert out.opens == 2 and out.sent == [[], [o("a", 2)], []]  # close, resend after reopen, close at stop


def test_passwords_never_show():
    out = Recording("rec://me:s3cret@h/x?n=1")
    assert "s3cret" not in out.url and "s3cret" not in str(out.status())
    assert out.parts.password == "s3cret"


class Buggy(Recording):
    async def _open(self) -> None:
        raise ZeroDivisionError("a bug")


def test_a_bug_in_open_is_counted_and_shown_not_a_silently_dead_task(caplog):
    async def body():
        out = Buggy("rec://h")
        out.start()
        for _ in range(200):
            if out.counters["errors"]:
                break
            await asyncio.sleep(0.002)
        status = out.status()
        await out.stop()
        return status

    with caplog.at_level(logging.INFO, logger="arcball_hid.outputs"):
        status = asyncio.run(body())
    assert status["counters"]["errors"] == 1 and not status["connected"]
    assert "internal error" in status["reason"] and "ZeroDivisionError" in status["reason"]
    assert any("open failed" in r.getMessage() for r in caplog.records)


class Swallowing(Recording):
    """A backend whose send swallows the cancellation it is in, as Python 3.11's
    ``asyncio.wait_for`` (aiomqtt's publish waits in it) does when its inner future
    completes at the moment of the cancel: the send returns as if nothing happened."""

    async def _send(self, orientations: list[Orientation]) -> None:
        try:
            await self.gate.wait()
        except asyncio.CancelledError:
            asyncio.current_task().uncancel()  # what wait_for's race leaves: no cancel pending
        self.sent.append(orientations)


def test_stop_ends_the_task_even_when_a_send_swallowed_the_cancel():
    async def body():
        out = Swallowing("rec://h")
        out.gate.clear()  # the send waits: the stop's cancel lands in it
        out.start()
        out.offer([o("a", 1)])
        await asyncio.sleep(0.01)
        task = out._task
        await asyncio.wait_for(out.stop(), 5)  # before the fix: waited for the task forever
        return out, task

    out, task = asyncio.run(body())
    assert task.done() and task.cancelled()
    assert out.sent[0] == [o("a", 1)] and out.sent[-1] == []  # the send returned, then the close ran
