"""Seeded, bounded fuzzing of every parser that takes outside input.

    .venv/bin/python bench/fuzz.py                         # every target, 1000000 inputs each, seed 1
    .venv/bin/python bench/fuzz.py framing --inputs 20000 --seed 7
    .venv/bin/python bench/fuzz.py --list
    .venv/bin/python bench/fuzz.py descriptor --reproduce FILE   # run one saved input
    .venv/bin/python bench/fuzz.py --write-seeds           # rebuild tests/data/corpus/*/seed-*
    .venv/bin/python bench/fuzz.py framing --engine atheris --inputs 100000 --max-time 600

Each target is a function taking ``bytes``.  Input ``i`` of a run is made by
``random.Random(f"{seed}:{target}:{i}")`` from the target's corpus (files
under ``tests/data/corpus/<dir>/``, kept in the repository) by one to four
mutations (bit flips, interesting bytes, insertions, deletions, repeats,
splices with another corpus entry, dictionary tokens), or from nothing at all;
so ``--seed S --only I`` rebuilds input I alone, and a failure is saved with
the command that reproduces it.

A run fails (exit 1) on

* an exception the target does not document (``Target.allowed``), or one of
  those with an empty message (an error is due, so it must say something);
* a broken invariant the target asserts (AssertionError);
* an input that takes more than ``--time-limit`` seconds of CPU (SIGPROF
  interrupts a hang; CPU time, not wall time, so a machine shared with other
  work gives no false alarms);
* memory: every ``--mem-every`` inputs one is run under tracemalloc and its
  peak must stay under ``--peak-mib``; the process RSS after warm-up (the first
  10 %) must not grow by more than ``--rss-growth-mib``.

``--engine atheris`` runs the same check functions coverage-guided instead:
atheris (libFuzzer) in a child process, only the target's own modules
instrumented (``Target.instrument``: the package, and websockets for the
WebSocket endpoint), the target's corpus directory as seeds (read only: what
libFuzzer adds goes to a new ``bench/fuzz-failures/atheris/<target>-*/``), the same
per-input CPU bound and documented exceptions (libFuzzer's wall-clock
``-timeout`` and ``-rss_limit_mb`` as backstops); a failing input is saved as
above, for ``--reproduce``.  The coverage (``cov``: edges, ``ft``: features)
is read from libFuzzer's output as it grows.

Rules: a target never touches the network or the disk outside a private temp
directory, and only documented exceptions escape it.  Adding one is a
decorated function here, plus a corpus directory::

    @target("name", allowed=(SomeError,), corpus="name", seeds=make_seeds)
    def fuzz_name(data: bytes) -> None:
        parse(data)

tests/test_fuzz.py runs every registered target for a bounded slice in the
default tier; new targets are picked up there by themselves.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import hashlib
import json
import logging
import os
import random
import resource
import signal
import struct
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from arcball_hid import client, framing, wire  # noqa: E402
from arcball_hid.config import load_config  # noqa: E402
from arcball_hid.errors import ConfigError, DescriptorError, OutputError, RecordingError, SourceError  # noqa: E402
from arcball_hid.hidspec.decode import PointerDecoder, buttons_from_mask  # noqa: E402
from arcball_hid.hidspec.descriptor import ReportDescriptor  # noqa: E402
from arcball_hid.hidspec.recording import Recording  # noqa: E402
from arcball_hid.outputs import open_output  # noqa: E402
from arcball_hid.outputs.base import Output  # noqa: E402
from arcball_hid.reports import Orientation, RawReport  # noqa: E402
from arcball_hid.sources import open_source  # noqa: E402
from arcball_hid.sources.base import split_url  # noqa: E402

CORPUS = ROOT / "tests" / "data" / "corpus"
FAILURES = ROOT / "bench" / "fuzz-failures"
MAX_INPUT = 65536


class Hang(Exception):
    """Raised by the SIGPROF handler: the input ran past its CPU-time limit."""


@dataclass
class Target:
    name: str
    run: Callable[[bytes], None]
    allowed: tuple[type[BaseException], ...]
    corpus: str
    dictionary: tuple[bytes, ...] = ()
    seeds: Callable[[], dict[str, bytes]] | None = None
    ci_inputs: int = 500  # the default tier's slice (tests/test_fuzz.py): about a second here
    instrument: tuple[str, ...] = ("arcball_hid",)  # what --engine atheris measures coverage of


TARGETS: dict[str, Target] = {}


def target(name: str, *, allowed: tuple[type[BaseException], ...] = (), corpus: str | None = None,
           dictionary: tuple[bytes, ...] = (), seeds: Callable[[], dict[str, bytes]] | None = None,
           ci_inputs: int = 500, instrument: tuple[str, ...] = ("arcball_hid",)):
    """Register ``fn(data: bytes)`` as fuzz target ``name`` (see the module docstring)."""
    def register(fn: Callable[[bytes], None]) -> Callable[[bytes], None]:
        TARGETS[name] = Target(name, fn, allowed, corpus or name, dictionary, seeds, ci_inputs, instrument)
        return fn
    return register


# ---------------------------------------------------------------------------
# Targets
# ---------------------------------------------------------------------------


def _framing_seeds() -> dict[str, bytes]:
    from firmware_sim import Encoders, Faults, Firmware, Tablet, Trackball, gestures

    out = {}
    for i, (model, faults) in enumerate([(Trackball(), Faults()), (Trackball(wheel=True, report_id=3), Faults(seed=3, corrupt=0.1, garbage=0.1)),
                                         (Encoders(3), Faults(seed=4, drop=0.1, reorder=0.1)), (Tablet(), Faults(seed=5, truncate=0.1, duplicate=0.1))]):
        fw = Firmware(model, gestures.make("random_walk", 500, seed=i, duration_s=0.03), faults, first_seq=(1 << 32) - 8)
        out[f"stream-{i}"] = fw.stream()[:700]
    enc = framing.Encoder()
    out["request-echo"] = enc.descriptor_request(0) + framing.encode_frame(0x7E, 1, 0, b"x")
    return out


@target("framing", corpus="framing", dictionary=(b"\x00", b"\x01\x02", b"\x01\x01", b"\xff", b"\x81"), seeds=_framing_seeds,
        ci_inputs=300)
def fuzz_framing(data: bytes) -> None:
    """The host's serial decoder: never raises; counts every byte; delivers only CRC-valid frames."""
    decoder = framing.Decoder(max_frame=1024)
    cut = data[0] % (len(data) + 1) if data else 0
    decoder.receive_data(data[:cut])
    decoder.receive_data(data[cut:])
    c = decoder.counters
    assert c["bytes"] == len(data)
    assert c["oversize"] <= c["corrupt"] and c["hellos"] <= c["frames_ok"]
    delivered = sum(1 for e in decoder.events_received() if not isinstance(e, framing.BadFrame))
    assert delivered == c["frames_ok"]
    device_side = framing.Decoder(track_sequence=False, direction="host_to_device")
    device_side.receive_data(data)
    device_side.events_received()


def _descriptor_seeds() -> dict[str, bytes]:
    out = {}
    for path in sorted((ROOT / "tests" / "data" / "hid" / "descriptors").glob("*.hex")):
        lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
        out[path.stem] = bytes.fromhex(" ".join(lines))
    return out


_DESCRIPTOR_TOKENS = (b"\x05\x01", b"\x09\x02", b"\xa1\x01", b"\xc0", b"\x81\x02", b"\x81\x06", b"\x75\x08", b"\x95\x03",
                      b"\x85\x01", b"\x15\x81", b"\x25\x7f", b"\xa4", b"\xb4", b"\x09\x30", b"\x09\x31", b"\x09\x38",
                      b"\x05\x09", b"\x19\x01", b"\x29\x03", b"\xfe\x02\x00", b"\xa9\x01", b"\xa9\x00", b"\x26\xff\x7f")


@target("descriptor", allowed=(DescriptorError,), dictionary=_DESCRIPTOR_TOKENS, seeds=_descriptor_seeds, ci_inputs=150)
def fuzz_descriptor(data: bytes) -> None:
    """Report descriptor parser, then the pointer decoder built from it, then reports made from the input."""
    desc = ReportDescriptor.from_bytes(data)
    if data[-1] % 8 == 0:  # the round trip on one input in eight: it doubles the cost
        assert ReportDescriptor.from_bytes(desc.to_bytes()).to_bytes() == desc.to_bytes()
    decoder = PointerDecoder(data)
    reports = [data[i:i + 9] for i in range(0, min(len(data), 90), 9)]
    one = [decoder.decode(RawReport(i, r)) for i, r in enumerate(reports)]
    assert len(one) == len(reports)


_REAL_DESCRIPTORS: list[bytes] = []
_REPORT_DECODERS: dict[int, tuple[PointerDecoder, PointerDecoder]] = {}


def _report_seeds() -> dict[str, bytes]:
    return {f"{name}": bytes([i]) + bytes(range(i, i + 16)) for i, name in enumerate(_descriptor_seeds())}


@target("report", seeds=_report_seeds, ci_inputs=300)
def fuzz_report(data: bytes) -> None:
    """Report decoder on real descriptors: byte 0 picks one, the rest are reports; the per-report
    and batch decoders must agree (differential), and neither may raise."""
    if not _REAL_DESCRIPTORS:
        _REAL_DESCRIPTORS.extend(_descriptor_seeds().values())
    if not data:
        return
    # One pair of decoders per descriptor for the whole run, advanced in lockstep: compiling one
    # costs milliseconds, and the held state (absolute axes, buttons) then carries across inputs.
    which = data[0] % len(_REAL_DESCRIPTORS)
    if which not in _REPORT_DECODERS:
        desc = _REAL_DESCRIPTORS[which]
        _REPORT_DECODERS[which] = (PointerDecoder(desc), PointerDecoder(desc))
    one, many = _REPORT_DECODERS[which]
    body = data[1:]
    size = 1 + (data[0] >> 4)
    reports = [body[i:i + size] for i in range(0, len(body), size)][:64]
    rows = [one.decode_bytes(r, i) for i, r in enumerate(reports)]
    cols = many.decode_batch(reports)
    assert one.counters == many.counters
    for i, row in enumerate(rows):
        assert bool(cols["valid"][i]) == (row is not None)
        if row is None:
            continue
        assert buttons_from_mask(cols["buttons"][i]) == row.buttons
        for name in one.axes:
            value = row.dials[int(name[4:])] if name.startswith("dial") else getattr(row, name)
            assert cols[name][i] == value, name


def _recording_seeds() -> dict[str, bytes]:
    out = {}
    for path in sorted((ROOT / "tests" / "data" / "hid" / "recordings").glob("*.hid")):
        out[path.stem] = path.read_bytes()[:1200]
    return out


@target("recording", allowed=(RecordingError,), dictionary=(b"\nR: ", b"\nN: ", b"\nI: ", b"\nD: ", b"\nE: ",
                                                            b"\nB: ", b"# ", b"0003 046d c52b", b" 00", b" ff"),
        seeds=_recording_seeds)
def fuzz_recording(data: bytes) -> None:
    """The hid-recorder (.hid) reader; what it accepts writes back and reads again to the same reports."""
    rec = Recording.from_bytes(data)
    again = Recording.from_text(rec.to_text())
    assert [r.data for r in again.packed.reports()] == [r.data for r in rec.packed.reports()]


# /dev/shm when there is one: a million config files need not reach a disk.
_CONFIG_DIR = Path(tempfile.mkdtemp(prefix="arcball-fuzz-", dir="/dev/shm" if os.path.isdir("/dev/shm") else None))


def _config_seeds() -> dict[str, bytes]:
    out = {"default": (ROOT / "configs" / "default.toml").read_bytes()}
    for p in sorted((ROOT / "configs" / "profiles").glob("*.toml")):
        out[f"profile-{p.stem}"] = p.read_bytes()
    out["devices"] = (b'[daemon]\nstate_interval_ms = 100\ncontrol = "owner"\n[[device]]\nname = "ball"\n'
                      b'url = "serial:/dev/ttyACM0?baud=115200"\nprofile = "trackball"\ncpi = 1200\n'
                      b'[device.constraint]\nbody_button = 2\ndetent_deg = 15\n')
    return out


@target("config", allowed=(ConfigError,), dictionary=(b"[[device]]\n", b"[daemon]\n", b'url = "sim"\n', b" = ", b'"',
                                                       b"1e999", b"nan", b"-0", b"true", b"[device.constraint]\n",
                                                       b'profile = "', b"\n"), seeds=_config_seeds, ci_inputs=200)
def fuzz_config(data: bytes) -> None:
    """``load_config`` on a real file (a private temp directory): ConfigError or a Config, nothing else."""
    path = _CONFIG_DIR / "fuzz.toml"
    path.write_bytes(data)
    config = load_config(path)
    assert config.path == str(path)


def _url_seeds() -> dict[str, bytes]:
    urls = ["serial:/dev/ttyACM0?baud=115200&hello_timeout=5", "hid:046d:c52b", "hidraw:/dev/hidraw3", "usb:047d:2041",
            "evdev:/dev/input/event5", "replay:/tmp/x.hid?speed=2", "sim?device=encoders&encoders=3&gesture=circle",
            "sim", "serial:///dev/ttyUSB1", "hid:046d:c52b?serial=abc&interface=1"]
    return {f"url-{i}": u.encode() for i, u in enumerate(urls)}


@target("device_url", allowed=(SourceError,), dictionary=(b"?", b"&", b"=", b":", b"//", b"%00", b"%", b"serial:", b"sim?",
                                                           b"hid:", b"baud=", b"rate=", b"gesture="), seeds=_url_seeds)
def fuzz_device_url(data: bytes) -> None:
    """``split_url`` and ``open_source`` (builds the backend, opens nothing)."""
    url = data.decode("utf-8", errors="surrogateescape")
    try:
        scheme, _path, options = split_url(url)
    except SourceError:
        return
    assert scheme == scheme.lower() and isinstance(options, dict)
    open_source(url)


class _FuzzOutput(Output):
    """An output scheme for the fuzzer only: exercises ``Output``'s URL parsing (no I/O is ever started)."""

    SCHEME = "fuzz"
    GRAMMAR = "fuzz://HOST:PORT[/PATH][?device=NAME&rate=HZ&n=INT]"
    OPTIONS = {"n": int}

    async def _open(self) -> None:
        raise OutputError("the fuzz output never connects")

    async def _send(self, orientations) -> None:
        raise OutputError("the fuzz output never sends")

    async def _close(self) -> None:
        return None


@target("output_url", allowed=(OutputError,), dictionary=(b"fuzz://", b"osc://", b"127.0.0.1", b":9000", b"[::1]",
                                                           b"?rate=", b"&device=", b"n=", b"%", b"#", b"@"),
        seeds=lambda: {f"url-{i}": u.encode() for i, u in enumerate([
            "fuzz://127.0.0.1:9000/arcball?rate=60&device=ball", "osc://127.0.0.1:9000/arcball",
            "fuzz://[::1]:1?n=3", "mqtt://localhost:1883/topic?rate=30"])})
def fuzz_output_url(data: bytes) -> None:
    """``open_output`` and ``outputs.base.Output``'s URL, port and option parsing."""
    url = data.decode("utf-8", errors="surrogateescape")
    # Most schemes are not registered (yet): an OutputError there is expected, and the base
    # parser below is then the target.
    with contextlib.suppress(OutputError):
        open_output(url)
    _FuzzOutput(url)


def _wire_seeds() -> dict[str, bytes]:
    lines = [b'{"cmd":"subscribe","rate":60,"id":1}\n{"cmd":"get","device":"sim"}\n',
             b'{"cmd":"set","q":[1,0,0,0],"id":"x"}\n{"cmd":"reset"}\n{"cmd":"status"}\n{"cmd":"ping","id":5}\n',
             b'{"cmd":"set","q":[1e999,0,0,0]}\n{"cmd":"set","q":[0,0,0,0]}\n[1,2]\n"x"\n{"cmd":"nope"}\n',
             b'{"type":"hello","protocol":1,"server":"arcball-hid","version":"0.1.0","devices":["sim"]}\n',
             b'{"type":"orientation","device":"sim","seq":1234,"t":12.345678,"q":[0.995,0.0998,0.0,0.0]}\n',
             b'{"type":"ok","cmd":"subscribe","devices":["left","right"],"id":1}\n'
             b'{"type":"error","error":"bad_request","message":"set: q must not be zero","id":7}\n',
             b'{"type":"status","id":3,"protocol":1,"version":"0.1.0","uptime":2.2,"clients":1,"subscribers":0}\n']
    return {f"seed-{i}": line for i, line in enumerate(lines)}


_WIRE_TOKENS = (b"\n", b'{"cmd":"', b'{"type":"', b'"id":', b'"q":[', b"]", b"}", b"1e999", b"NaN", b"-0", b'"\\ud800"',
                b"[" * 50, b"9" * 400, b'"device":', b"null", b"true", b"\xff")


@target("wire_server", corpus="wire", dictionary=_WIRE_TOKENS, seeds=_wire_seeds)
def fuzz_wire_server(data: bytes) -> None:
    """``wire.ServerConnection``: never raises; one event per non-blank line; every reply encodes to JSON."""
    conn = wire.ServerConnection(max_line_bytes=4096)
    cut = data[0] % (len(data) + 1) if data else 0
    conn.receive_data(data[:cut])
    conn.receive_data(data[cut:])
    for event in conn.events_received():
        if isinstance(event, wire.BadRequest):
            conn.send(event.to_error())
        elif isinstance(event, wire.LineTooLong):
            assert conn.closed
        else:
            conn.send(wire.Ok(type(event).__name__.lower(), id=getattr(event, "id", None)))
    for line in conn.data_to_send().splitlines():
        assert isinstance(json.loads(line), dict)


@target("wire_client", corpus="wire", allowed=(ConnectionError,), dictionary=_WIRE_TOKENS, seeds=_wire_seeds)
def fuzz_wire_client(data: bytes) -> None:
    """What client.py runs on every read: ``ClientConnection`` and the reply sorting of its shared core.
    ConnectionError is documented there for a line over the limit."""
    core = client._Core(4096)
    cut = data[0] % (len(data) + 1) if data else 0
    core.conn.receive_data(data[:cut])
    core.take_reply(1)
    core.conn.receive_data(data[cut:])
    reply = core.take_reply(3)
    if reply is not None:
        try:
            core.check(reply)
        except client.RequestFailed as exc:
            assert str(exc)


# -- the WebSocket endpoint: arcball_hid/outputs/web.py, driven as the daemon runs it, without sockets

_WEB_HOST, _WEB_PORT = "127.0.0.1", 8765
_WEB_ORIGIN = f"http://{_WEB_HOST}:{_WEB_PORT}"
# What Chromium 120 sends for ``new WebSocket("ws://127.0.0.1:8765/ws")`` from the endpoint's own
# page (its header order and values), with RFC 6455's example key.
_CHROMIUM_UPGRADE = (
    f"GET /ws HTTP/1.1\r\nHost: {_WEB_HOST}:{_WEB_PORT}\r\nConnection: Upgrade\r\nPragma: no-cache\r\n"
    "Cache-Control: no-cache\r\nUser-Agent: Mozilla/5.0 (X11; Linux x86_64) AppleWebKit/537.36 (KHTML, like Gecko) "
    f"Chrome/120.0.0.0 Safari/537.36\r\nUpgrade: websocket\r\nOrigin: {_WEB_ORIGIN}\r\n"
    "Sec-WebSocket-Version: 13\r\nAccept-Encoding: gzip, deflate, br\r\nAccept-Language: en-US,en;q=0.9\r\n"
    "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
    "Sec-WebSocket-Extensions: permessage-deflate; client_max_window_bits\r\n\r\n"
).encode()
# RFC 6455 section 1.2's example request, as printed there (another Origin: refused with 403).
_RFC6455_UPGRADE = (b"GET /chat HTTP/1.1\r\nHost: server.example.com\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                    b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nOrigin: http://example.com\r\n"
                    b"Sec-WebSocket-Protocol: chat, superchat\r\nSec-WebSocket-Version: 13\r\n\r\n")


def _client_frame(opcode, data: bytes, fin: bool = True) -> bytes:
    """A client's (masked) frame.  A fixed mask, where a browser draws one per frame: the seed
    files then stay the same on every rebuild."""
    mask = b"\x37\xfa\x21\x3d"
    header = bytearray([(0x80 if fin else 0) | opcode, 0x80 | len(data)] if len(data) < 126 else
                       [(0x80 if fin else 0) | opcode, 0x80 | 126, len(data) >> 8, len(data) & 0xFF])
    return bytes(header) + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data))


def _websocket_seeds() -> dict[str, bytes]:
    from websockets.frames import Opcode

    text = lambda obj: _client_frame(Opcode.TEXT, json.dumps(obj, separators=(",", ":")).encode())  # noqa: E731
    page = [text({"cmd": "subscribe", "id": 1}), text({"cmd": "status", "id": 2}), text({"cmd": "get", "id": 3}),
            text({"cmd": "drag", "phase": "begin", "x": 0.1, "y": -0.2, "buttons": 1}),
            text({"cmd": "drag", "phase": "move", "x": 0.3, "y": -0.1, "buttons": 1}),
            text({"cmd": "drag", "phase": "end", "x": 0.3, "y": -0.1, "buttons": 0}),
            text({"cmd": "set", "q": [1, 0, 0, 0], "id": 4}), text({"cmd": "reset", "id": 5}),
            text({"cmd": "ping", "id": 6})]
    return {
        "chromium-session": _CHROMIUM_UPGRADE + b"".join(page) + _client_frame(Opcode.PING, b"hi")
        + _client_frame(Opcode.CLOSE, b"\x03\xe8"),
        "chromium-fragmented-binary": _CHROMIUM_UPGRADE + _client_frame(Opcode.TEXT, b'{"cmd":"pi', fin=False)
        + _client_frame(Opcode.CONT, b'ng","id":7}') + _client_frame(Opcode.BINARY, b"\x00\x01"),
        "chromium-bad-json": _CHROMIUM_UPGRADE + _client_frame(Opcode.TEXT, b'{"cmd":"set","q":[1e999,0,0,0]}')
        + _client_frame(Opcode.TEXT, b"[1,2]\n{\"cmd\":\"nope\"}") + _client_frame(Opcode.TEXT, b"x" * 300),
        "rfc6455-example": _RFC6455_UPGRADE + text({"cmd": "ping"}),
        "page-files": (f"GET / HTTP/1.1\r\nHost: {_WEB_HOST}:{_WEB_PORT}\r\nAccept: text/html\r\n\r\n"
                       f"GET /favicon.ico HTTP/1.1\r\nHost: {_WEB_HOST}\r\n\r\n").encode(),
        "not-found": f"GET /../pyproject.toml HTTP/1.1\r\nHost: {_WEB_HOST}:{_WEB_PORT}\r\n\r\n".encode(),
    }


class _WebController:
    """The smallest real ``service.server.Controller`` (a table of orientations, as
    tests/helpers/sockets.py has): what the daemon's sessions need behind them."""

    def __init__(self) -> None:
        self.table = {n: Orientation(t_us=0, device=n, q=(1.0, 0.0, 0.0, 0.0)) for n in ("web", "ball")}

    def device_names(self) -> list[str]:
        return list(self.table)

    def orientation(self, device: str):
        return self.table[device]

    def set_orientation(self, device: str, q):
        o = Orientation(t_us=self.table[device].t_us, device=device, q=tuple(q))
        self.table[device] = o
        return o

    def reset(self, device: str):
        return self.set_orientation(device, (1.0, 0.0, 0.0, 0.0))

    def status(self) -> dict:
        return {"devices": [{"name": n, "connected": True} for n in self.table]}

    def drag(self, device, x: float, y: float, buttons: int) -> str:
        name = device if device is not None else "web"
        if name != "web":
            raise ValueError(f"{name} is not a web device")
        return name


class _MemoryTransport(asyncio.Transport):
    """The TCP transport under ``WebConnection``, in memory: what the daemon writes is kept."""

    def __init__(self) -> None:
        super().__init__()
        self.out = bytearray()
        self.closed = False
        self.reading = True

    def write(self, data) -> None:
        if not self.closed:
            self.out += data

    def close(self) -> None:
        self.closed = True

    def abort(self) -> None:
        self.closed = True

    def is_closing(self) -> bool:
        return self.closed

    def get_extra_info(self, name, default=None):
        return ("127.0.0.1", 40000) if name == "peername" else default

    def set_write_buffer_limits(self, high=None, low=None) -> None:
        return None

    def get_write_buffer_size(self) -> int:
        return 0

    def pause_reading(self) -> None:
        self.reading = False

    def resume_reading(self) -> None:
        self.reading = True

    def is_reading(self) -> bool:
        return self.reading


class _Web:
    """One daemon-side set-up for the whole run (building a Server per input would dominate)."""

    def __init__(self) -> None:
        from arcball_hid.outputs.web import WebEndpoint, default_origins
        from arcball_hid.service.server import ClientSession, Limits, Server

        self.loop = asyncio.new_event_loop()
        self.loop_errors: list[dict] = []
        self.loop.set_exception_handler(lambda _loop, context: self.loop_errors.append(context))
        # A clock that stands still and buckets no input empties: no reply waits for real time.
        self.server = Server(_WebController(), max_line_bytes=4096, clock_ns=lambda: 0,
                             limits=Limits(command_burst=1 << 30, subscribe_burst=1 << 30))
        self.endpoints = []
        for control in (False, True):  # [web] allow_control off (the default) and on
            sessions = self.server.endpoint(f"web-{control}", lambda _t, c=control: c)
            ep = WebEndpoint(_WEB_HOST, _WEB_PORT, lambda s=sessions: ClientSession(self.server, s),
                             max_message_bytes=4096)
            ep.origins = [*default_origins(_WEB_HOST, _WEB_PORT), None]  # what start() sets after binding
            self.endpoints.append(ep)


_WEB: list[_Web] = []


async def _web_drive(conn, tcp: _MemoryTransport, chunks: list[bytes]) -> None:
    conn.connection_made(tcp)
    try:
        for chunk in chunks:
            if tcp.closed:
                break
            conn.data_received(chunk)
            for _ in range(8):  # the sessions serve their commands from call_soon: let them run
                await asyncio.sleep(0)
        if not tcp.closed:
            conn.eof_received()
    finally:
        conn.connection_lost(None)  # as asyncio does after a protocol's exception too
    for _ in range(4):
        await asyncio.sleep(0)


def _server_frames(data: bytes) -> list:
    """Parse what the daemon sent after its 101 as server frames (unmasked)."""
    from websockets.frames import Frame
    from websockets.streams import StreamReader

    reader = StreamReader()
    reader.feed_data(data)
    reader.feed_eof()
    frames = []
    while reader.buffer:
        parser = Frame.parse(reader.read_exact, mask=False)
        try:
            next(parser)
        except StopIteration as done:
            frames.append(done.value)
            continue
        raise AssertionError(f"the daemon sent a truncated frame after {len(frames)} whole ones")
    return frames


_WEB_TOKENS = (b"\r\n", b"\r\n\r\n", b"GET /ws HTTP/1.1\r\n", b"Origin: ", b"Origin: null\r\n", b"http://localhost:8765",
               b"Upgrade: websocket\r\n", b"Connection: Upgrade\r\n", b"Sec-WebSocket-Version: 13\r\n",
               b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n", b"Host: ", b"\x81\x85", b"\x81\xfe\x10\x00",
               b"\x82\x80", b"\x88\x82", b"\x89\x80", b"\x01\x80", b"\x80\x80", b"\xff\xff\xff\xff",
               b'{"cmd":"', b'"id":', b"drag", b"subscribe")


_WEB_STATUSES = (200, 204, 400, 403, 404, 405, 414, 426, 431, 505)


# websockets too: its HTTP and frame parsers are most of what this input reaches.
@target("websocket", dictionary=_WEB_TOKENS, seeds=_websocket_seeds, instrument=("arcball_hid", "websockets"))
def fuzz_websocket(data: bytes) -> None:
    """The daemon's WebSocket endpoint (``outputs.web.WebConnection`` over websockets' sans-I/O
    ``ServerProtocol``, each session the socket server's real ``ClientSession``) fed what a
    client sends, in two reads: nothing escapes; a refused request is a 4xx and a close, never a
    500 (a 4xx, or websockets' 505 for an HTTP version it does not speak); after a 101 the daemon sends only whole frames, every text one a JSON object; every
    session is detached again and nothing is left scheduled."""
    from arcball_hid.outputs.web import WebConnection

    if not _WEB:
        _WEB.append(_Web())
    web = _WEB[0]
    endpoint = web.endpoints[data[0] & 1 if data else 0]
    cut = data[0] % (len(data) + 1) if data else 0
    conn, tcp = WebConnection(endpoint), _MemoryTransport()
    # web.py logs each refusal (a warning): a million of them would be the run's output.
    was = logging.root.manager.disable
    logging.disable(logging.CRITICAL)
    try:
        web.loop.run_until_complete(_web_drive(conn, tcp, [data[:cut], data[cut:]]))
    finally:
        logging.disable(was)
    assert not web.loop_errors, web.loop_errors.pop()
    assert not web.server.sessions and not endpoint.connections, "a session outlived its connection"
    # (a cancelled timer stays in the loop's heap until its time comes: only live ones count)
    assert not [h for h in web.loop._scheduled if not h.cancelled()], "a timer outlived its connection"  # noqa: SLF001
    out = bytes(tcp.out)
    if not out:
        return
    assert out.startswith(b"HTTP/1.1 "), out[:40]
    head, _, rest = out.partition(b"\r\n\r\n")
    status = int(head[9:12])
    assert status != 500, head.decode("latin-1")
    if status != 101:
        # An HTTP answer (a page file, or a request refused by web.py or websockets: bad
        # request, origin, method, URI or headers too long, no upgrade, HTTP version), and
        # the connection closes after it.
        assert tcp.closed and status in _WEB_STATUSES, head.decode("latin-1")
        return
    frames = _server_frames(rest)
    from websockets.frames import Opcode

    for frame in frames:
        if frame.opcode is Opcode.TEXT:
            assert isinstance(json.loads(frame.data), dict)
        else:
            assert frame.opcode in (Opcode.CLOSE, Opcode.PONG), frame.opcode


# -- the spnav endpoint: arcball_hid/spnav_protocol.py's server side

def _spnav_seeds() -> dict[str, bytes]:
    """Protocol 0 and 1 requests built by the module's own encoders (the libspnav captures,
    bench/capture_spnav_requests.py, are in the corpus beside these)."""
    from arcball_hid import spnav_protocol as sp

    magic = struct.pack("=i", sp.REQ_TAG | sp.REQ_CHANGE_PROTO | 1)
    req = lambda r, *d: sp.encode_unit(sp.REQ_TAG | r, *d)  # noqa: E731
    name = sp.encode_string(sp.REQ_TAG | sp.Req.SET_NAME, "blender (arcball-hid seed)")
    return {
        "v0-floats": struct.pack("=3f", 1.0, 2.5, float("nan")),
        "v1-queries": magic + name + b"".join(req(r) for r in (sp.Req.DEV_NAME, sp.Req.DEV_PATH, sp.Req.DEV_NAXES,
                                                               sp.Req.DEV_NBUTTONS, sp.Req.DEV_USBID, sp.Req.DEV_TYPE,
                                                               sp.Req.GET_SENS, sp.Req.GET_EVMASK)),
        "v1-config": magic + req(sp.Req.SET_SENS, sp.float_bits(2.0)) + req(sp.Req.SET_EVMASK, 0x3f)
        + req(sp.Req.SCFG_SENS_AXIS, *(sp.float_bits(0.5) for _ in range(6)))
        + req(sp.Req.SCFG_AXISMAP, 3, 5) + req(sp.Req.SCFG_BNMAP, 70, 1) + req(sp.Req.GCFG_AXISMAP, -1)
        + req(sp.Req.SCFG_SWAPYZ, 1) + req(sp.Req.CFG_RESET) + req(0x7FFF, 1, 2, 3),
        "v1-higher": struct.pack("=i", sp.REQ_TAG | sp.REQ_CHANGE_PROTO | 9) + req(sp.Req.GET_EVMASK),
    }


@target("spnav", corpus="spnav", dictionary=(b"\x01\x55\xaa\x7f", b"\x00\x00\xaa\x7f", b"\x00\x10\xaa\x7f",
                                             b"\x03\x10\xaa\x7f", b"\x00\x20\xaa\x7f", b"\x08\x30\xaa\x7f",
                                             b"\x0a\x30\xaa\x7f", b"\x00\x40\xaa\x7f", b"\x00\x00\xc0\x7f",
                                             b"\xff\xff\xff\xff", b"\x00\x00\x01\x00", b"\x00" * 32),
        seeds=_spnav_seeds)
def fuzz_spnav(data: bytes) -> None:
    """``SpnavConnection`` (one libspnav client) fed in three reads, motion and buttons pushed
    between them, as outputs/spnav.py runs it: nothing raises; what it sends is whole 32-byte
    units after at most one 4-byte handshake answer; replies stay bounded (or ``overflowed``
    tells the adapter to close); the name stays within MAX_STRING; events within max_events."""
    from arcball_hid import spnav_protocol as sp

    answers = sp.DeviceAnswers("ball (fuzz)", "sim", 6, 3, (0x1209, 0xAB01), 0) if not data or data[0] & 1 \
        else sp.DeviceAnswers(None, None, None, None, None, None)
    late = bool(data) and data[0] & 2  # the handshake arriving after libspnav's deadline
    conn = sp.SpnavConnection(lambda: answers, sp.SharedConfig(), max_events=8, connected_at=0.0)
    n = len(data)
    a = data[0] % (n + 1) if data else 0
    b = a + (data[-1] % (n - a + 1) if data else 0)
    magic = (sp.REQ_TAG | sp.REQ_CHANGE_PROTO) & 0xFFFFFF00
    t_us = 0
    for i, chunk in enumerate((data[:a], data[a:b], data[b:])):
        now = (0.5 if late else 0.0) + 0.01 * i  # host seconds since the accept
        proto = conn.proto
        conn.receive_data(chunk, now)
        replies = conn.data_to_send(max_events=0)
        assert conn.overflowed or len(replies) <= sp.MAX_REPLY_BYTES, len(replies)
        if conn.overflowed:
            break  # the adapter closes it
        # In protocol 0 each handshake word is answered with one 4-byte word (spacenavd
        # takes the magic in any word of protocol 0); everything else is 32-byte units.
        # The answer's low byte is the protocol from then on.
        k = 0
        while proto == 0 and len(replies) - k >= 4 and struct.unpack_from("=i", replies, k)[0] & 0xFFFFFF00 == magic:
            proto = replies[k] if sys.byteorder == "little" else replies[k + 3]
            k += 4
        assert (len(replies) - k) % sp.EVENT_SIZE == 0, (proto, len(replies), k)
        conn.release(now)
        for step in range(3):
            conn.push_motion((0.5 * step, -1.0, 2.0, 0.25, 0.0, -3.5), t_us, t_us + 700)
            t_us += 700
        conn.push_button(i, True)
        conn.push_stop(t_us)
        assert conn.pending_events() <= conn.max_events + 1
        events = conn.data_to_send()
        assert len(events) % sp.EVENT_SIZE == 0, len(events)
    assert len(conn.client_name.encode("utf-8", "surrogatepass")) <= sp.MAX_STRING


# ---------------------------------------------------------------------------
# The engine
# ---------------------------------------------------------------------------

INTERESTING = (0x00, 0x01, 0x7F, 0x80, 0xFE, 0xFF, 0x20, 0x0A, 0x22, 0x5B, 0x7B)


def load_corpus(t: Target) -> list[bytes]:
    d = CORPUS / t.corpus
    files = sorted(p for p in d.glob("*") if p.is_file()) if d.is_dir() else []
    corpus = [p.read_bytes()[:MAX_INPUT] for p in files]
    if not corpus and t.seeds is not None:
        corpus = list(t.seeds().values())
    return corpus or [b""]


def mutate(rng: random.Random, data: bytes, corpus: list[bytes], dictionary: tuple[bytes, ...]) -> bytes:
    buf = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.randrange(9)
        n = len(buf)
        if op == 0 and n:
            buf[rng.randrange(n)] ^= 1 << rng.randrange(8)
        elif op == 1 and n:
            buf[rng.randrange(n)] = rng.choice(INTERESTING)
        elif op == 2:
            pos = rng.randrange(n + 1)
            buf[pos:pos] = rng.randbytes(rng.randint(1, 8))
        elif op == 3 and n:
            a = rng.randrange(n)
            del buf[a:a + rng.randint(1, 16)]
        elif op == 4 and n:
            a = rng.randrange(n)
            piece = buf[a:a + rng.randint(1, 32)]
            pos = rng.randrange(n + 1)
            buf[pos:pos] = piece * rng.randint(1, 4)
        elif op == 5:
            other = rng.choice(corpus)
            if other:
                a = rng.randrange(len(other))
                pos = rng.randrange(n + 1)
                buf[pos:] = other[a:a + rng.randint(1, 256)] + buf[pos:]
        elif op == 6 and dictionary:
            pos = rng.randrange(n + 1)
            buf[pos:pos] = rng.choice(dictionary)
        elif op == 7 and n:
            del buf[rng.randrange(n):]
        elif op == 8 and n:
            a = rng.randrange(n)
            buf[a] = (buf[a] + rng.choice((-1, 1, 16, -16))) % 256
    return bytes(buf[:MAX_INPUT])


def make_input(t: Target, corpus: list[bytes], seed: int, index: int) -> bytes:
    rng = random.Random(f"{seed}:{t.name}:{index}")
    roll = rng.random()
    if roll < 0.03:
        return rng.randbytes(rng.randrange(256))
    if roll < 0.08:
        return rng.choice(corpus)
    return mutate(rng, rng.choice(corpus), corpus, t.dictionary)


@dataclass
class Result:
    target: str
    seed: int
    inputs: int = 0
    seconds: float = 0.0
    cpu_seconds: float = 0.0  # the process's CPU time: the rate that does not depend on the machine's load
    failures: list[str] = field(default_factory=list)
    stopped: bool = False  # ended early (SIGTERM/Ctrl-C): ``inputs`` says how far it got
    slowest_ms: float = 0.0
    slowest_index: int = -1  # rebuilt alone by --seed S --only I
    peak_kib: float = 0.0
    rss_start_mib: float = 0.0
    rss_end_mib: float = 0.0

    @property
    def rate(self) -> float:
        return self.inputs / self.seconds if self.seconds else 0.0

    def line(self) -> str:
        verdict = "ok" if not self.failures else f"FAILED ({len(self.failures)})"
        if self.stopped:
            verdict += ", stopped early"
        cpu_rate = self.inputs / self.cpu_seconds if self.cpu_seconds else 0.0
        return (f"{self.target:12s} {self.inputs:>9d} inputs  {self.rate:>8.0f}/s ({cpu_rate:.0f}/CPU-s)  slowest {self.slowest_ms:7.2f} ms  "
                f"peak {self.peak_kib:8.0f} KiB  rss {self.rss_start_mib:.0f}->{self.rss_end_mib:.0f} MiB  {verdict}")


def _rss_mib() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * resource.getpagesize() / 2**20


def _on_alarm(_signum, _frame) -> None:
    raise Hang("the input ran past its CPU-time limit")


class Stopped(Exception):
    """SIGTERM or Ctrl-C: the run ends early and reports how far it got."""


def _on_term(_signum, _frame) -> None:
    raise Stopped()


def _call(t: Target, data: bytes, time_limit: float) -> BaseException | None:
    """Run one input; return the exception that counts as a failure, else None (documented ones are fine)."""
    signal.setitimer(signal.ITIMER_PROF, time_limit)
    try:
        t.run(data)
    except Hang as exc:
        return exc
    except t.allowed as exc:
        if not str(exc).strip():
            return AssertionError(f"{type(exc).__name__} without a message")
        return None
    except BaseException as exc:  # noqa: BLE001 - everything else is the finding
        if isinstance(exc, (KeyboardInterrupt, Stopped)):
            raise
        return exc
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
    return None


def save_failure(t: Target, seed: int | None, index: int, data: bytes, exc: BaseException) -> str:
    FAILURES.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha1(data).hexdigest()[:12]
    path = FAILURES / f"{t.name}-{digest}.bin"
    path.write_bytes(data)
    shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
    rebuild = f" (or --seed {seed} --only {index})" if seed is not None else ""
    made = f"seed {seed}" if seed is not None else "atheris"
    return (f"{t.name} input {index} ({made}): {type(exc).__name__}: {exc!s:.200}; saved {shown}; "
            f"reproduce: bench/fuzz.py {t.name} --reproduce {shown}{rebuild}")


def run_target(t: Target, inputs: int, seed: int, *, time_limit: float = 1.0, mem_every: int = 5000,
               peak_mib: float = 64.0, rss_growth_mib: float = 64.0, max_failures: int = 5,
               progress: bool = False, only: int | None = None) -> Result:
    corpus = load_corpus(t)
    result = Result(t.name, seed)
    old_handler = signal.signal(signal.SIGPROF, _on_alarm)
    old_term = signal.signal(signal.SIGTERM, _on_term) if progress else None
    warm = max(1, inputs // 10)
    start, cpu_start = time.perf_counter(), time.process_time()
    indices = range(inputs) if only is None else (only,)
    try:
        for i in indices:
            data = make_input(t, corpus, seed, i)
            traced = mem_every and i % mem_every == mem_every - 1
            if traced:
                tracemalloc.start()
            t0 = time.process_time()
            exc = _call(t, data, time_limit)
            ms = (time.process_time() - t0) * 1000  # CPU time, as the limit
            if traced:
                _, peak = tracemalloc.get_traced_memory()
                tracemalloc.stop()
                result.peak_kib = max(result.peak_kib, peak / 1024)
                if peak > peak_mib * 2**20 and exc is None:
                    exc = MemoryError(f"peak {peak / 2**20:.1f} MiB over {peak_mib} MiB")
            if ms > result.slowest_ms:
                result.slowest_ms, result.slowest_index = ms, i
            if exc is not None:
                result.failures.append(save_failure(t, seed, i, data, exc))
                if len(result.failures) >= max_failures:
                    break
            result.inputs += 1
            if i + 1 == warm:
                result.rss_start_mib = _rss_mib()
            if progress and (i + 1) % 100000 == 0:
                print(f"  {t.name}: {i + 1} inputs, {(i + 1) / (time.perf_counter() - start):.0f}/s", flush=True)
    except (KeyboardInterrupt, Stopped):
        result.stopped = True
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        signal.signal(signal.SIGPROF, old_handler)
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
    result.seconds = time.perf_counter() - start
    result.cpu_seconds = time.process_time() - cpu_start
    result.rss_end_mib = _rss_mib()
    if not result.rss_start_mib:
        result.rss_start_mib = result.rss_end_mib
    if result.rss_end_mib - result.rss_start_mib > rss_growth_mib:
        result.failures.append(f"{t.name}: RSS grew {result.rss_end_mib - result.rss_start_mib:.0f} MiB after warm-up "
                               f"(bound {rss_growth_mib} MiB)")
    return result


# ---------------------------------------------------------------------------
# The coverage-guided engine: atheris (libFuzzer), optional
# ---------------------------------------------------------------------------

ATHERIS_WORK = FAILURES / "atheris"  # what libFuzzer adds to the corpus: kept out of the repository


def _atheris_worker(name: str, libfuzzer_args: list[str], time_limit: float) -> None:
    """Runs in its own process (libFuzzer exits the process when done): the target's check under
    atheris, its modules instrumented for coverage, the corpus directory as seeds."""
    import importlib.util

    import atheris

    t0 = time.process_time()
    instrument = TARGETS[name].instrument
    # A fresh copy of this file and of the package, imported under instrumentation: only the
    # target's own modules (all 6726 functions of everything loaded never finished starting).
    for mod in [m for m in sys.modules if m.split(".")[0] in instrument]:
        del sys.modules[mod]
    with atheris.instrument_imports(include=list(instrument)):
        spec = importlib.util.spec_from_file_location("bench_fuzz_atheris", __file__)
        fresh = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = fresh
        spec.loader.exec_module(fresh)
        t = fresh.TARGETS[name]
        signal.signal(signal.SIGPROF, fresh._on_alarm)  # its Hang is the one fresh._call catches
        for data in fresh.load_corpus(t):  # the modules a target imports when first called
            fresh._call(t, data, time_limit)
    print(f"atheris: {name}: instrumented {', '.join(instrument)} in {time.process_time() - t0:.1f} CPU s",
          file=sys.stderr, flush=True)
    count = [0]

    def test_one_input(data: bytes) -> None:
        count[0] += 1
        exc = fresh._call(t, data, time_limit)  # the same rules as the own engine
        if exc is not None:
            print("  " + save_failure(t, None, count[0], data, exc), file=sys.stderr, flush=True)
            raise exc

    atheris.Setup([sys.argv[0], *libfuzzer_args], test_one_input)
    atheris.Fuzz()


@dataclass
class AtherisResult:
    target: str
    inputs: int = 0
    seconds: float = 0.0
    cpu_seconds: float = 0.0
    setup_cpu_seconds: float = 0.0
    growth: list[tuple[int, int, int, int]] = field(default_factory=list)  # (inputs, cov, ft, corpus)
    failures: list[str] = field(default_factory=list)
    peak_rss_mib: int = 0
    exit_status: int = 0
    work: str = ""  # libFuzzer's additions to the corpus

    def line(self) -> str:
        cov, ft = (self.growth[-1][1], self.growth[-1][2]) if self.growth else (0, 0)
        first = self.growth[0] if self.growth else (0, 0, 0, 0)
        run_cpu = self.cpu_seconds - self.setup_cpu_seconds
        rate = self.inputs / run_cpu if run_cpu > 0 else 0.0
        verdict = "ok" if not self.failures else f"FAILED ({len(self.failures)})"
        return (f"{self.target:12s} atheris {self.inputs:>9d} inputs  {rate:.0f}/CPU-s (set-up {self.setup_cpu_seconds:.1f} "
                f"CPU s)  cov {first[1]}->{cov}  ft {first[2]}->{ft}  rss {self.peak_rss_mib} MiB  {verdict}")


def run_atheris(t: Target, inputs: int, *, max_time: int = 0, time_limit: float = 1.0,
                rss_limit_mib: int = 2048, work: Path | None = None) -> AtherisResult:
    """``bench/fuzz.py TARGET --engine atheris``: the worker in a child process, its libFuzzer
    output read for coverage (``cov``: edges, ``ft``: features) as it grows.  Each run starts
    from the repository's corpus alone, its additions in a new directory (``work``), so runs
    compare and two of them never share one."""
    import re
    import subprocess

    FAILURES.mkdir(parents=True, exist_ok=True)
    if work is None:
        ATHERIS_WORK.mkdir(parents=True, exist_ok=True)
        work = Path(tempfile.mkdtemp(prefix=f"{t.name}-", dir=ATHERIS_WORK))
    work.mkdir(parents=True, exist_ok=True)
    corpus = CORPUS / t.corpus
    # New inputs go to the first directory (work), the repository's corpus is read only.
    # libFuzzer's -timeout is wall time: a backstop on a loaded machine for the CPU bound.
    args = [str(work), str(corpus), f"-runs={inputs}", f"-timeout={max(10, int(time_limit * 10))}",
            f"-rss_limit_mb={rss_limit_mib}", f"-artifact_prefix={FAILURES}/atheris-{t.name}-",
            "-print_final_stats=1", f"-max_len={MAX_INPUT}"]
    if max_time:
        args.append(f"-max_total_time={max_time}")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--atheris-worker", t.name,
           "--time-limit", str(time_limit), "--", *args]
    result = AtherisResult(t.name, work=str(work))
    pulse = re.compile(r"^#(\d+)\s+(?:INITED|NEW|REDUCE|pulse|DONE)\s+cov: (\d+) ft: (\d+) corp: (\d+)")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, errors="replace")
    assert proc.stderr is not None
    for line in proc.stderr:
        if m := pulse.match(line):
            point = tuple(int(g) for g in m.groups())
            if not result.growth or point[1:] != result.growth[-1][1:] or "DONE" in line:
                result.growth.append(point)  # type: ignore[arg-type]
            result.inputs = point[0]
        elif line.startswith("atheris: ") and "instrumented" in line:
            result.setup_cpu_seconds = float(line.rsplit(" in ", 1)[1].split()[0])
        elif line.startswith("stat::number_of_executed_units:"):
            result.inputs = int(line.split(":")[-1])
        elif line.startswith("stat::peak_rss_mb:"):
            result.peak_rss_mib = int(line.split(":")[-1])
        elif line.startswith(f"  {t.name} input ") or "ERROR: libFuzzer" in line or "==ERROR" in line:
            result.failures.append(line.strip())
        if "pulse" in line or "DONE" in line or line.startswith(("atheris:", "  ", "INFO: seed", "ERROR")):
            print(f"  {line.rstrip()}", flush=True)
    result.exit_status = proc.wait()
    result.seconds = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    result.cpu_seconds = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    if result.exit_status != 0 and not result.failures:
        result.failures.append(f"{t.name}: atheris exited with status {result.exit_status}")
    return result


def write_seeds() -> None:
    for t in TARGETS.values():
        if t.seeds is None:
            continue
        d = CORPUS / t.corpus
        d.mkdir(parents=True, exist_ok=True)
        suffix = ".txt" if t.corpus == "wire" else ".bin"
        for name, data in t.seeds().items():
            (d / f"seed-{name}{suffix}").write_bytes(data)
        print(f"{d.relative_to(ROOT)}: {len(list(d.iterdir()))} files")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("targets", nargs="*", help=f"default: all ({', '.join(TARGETS)})")
    parser.add_argument("--inputs", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--time-limit", type=float, default=1.0, help="CPU seconds per input (default 1)")
    parser.add_argument("--mem-every", type=int, default=5000, help="trace one input's memory in N (0: never)")
    parser.add_argument("--peak-mib", type=float, default=64.0)
    parser.add_argument("--rss-growth-mib", type=float, default=64.0)
    parser.add_argument("--only", type=int, help="run input number ONLY of the seed's sequence alone")
    parser.add_argument("--reproduce", metavar="FILE", help="run one saved input and show its traceback")
    parser.add_argument("--list", action="store_true")
    parser.add_argument("--write-seeds", action="store_true")
    parser.add_argument("--json", metavar="FILE", help="append each target's result as a JSON line")
    parser.add_argument("--engine", choices=("own", "atheris"), default="own",
                        help="own: the seeded mutator (default); atheris: coverage-guided (pip install atheris)")
    parser.add_argument("--max-time", type=int, default=0, help="atheris: stop after this many seconds (0: no limit)")
    parser.add_argument("--rss-limit-mib", type=int, default=2048, help="atheris: libFuzzer's -rss_limit_mb")
    parser.add_argument("--atheris-worker", metavar="TARGET", help=argparse.SUPPRESS)
    argv = sys.argv[1:] if argv is None else argv
    if "--atheris-worker" in argv:  # the child of --engine atheris; libFuzzer's flags after "--"
        cut = argv.index("--")
        ours = parser.parse_args(argv[:cut])
        _atheris_worker(ours.atheris_worker, argv[cut + 1:], ours.time_limit)
        return 0
    args = parser.parse_args(argv)
    if args.list:
        for t in TARGETS.values():
            print(f"{t.name:12s} corpus tests/data/corpus/{t.corpus}/  allowed: "
                  f"{', '.join(e.__name__ for e in t.allowed) or 'nothing'}")
        return 0
    if args.write_seeds:
        write_seeds()
        return 0
    names = args.targets or list(TARGETS)
    unknown = [n for n in names if n not in TARGETS]
    if unknown:
        parser.error(f"unknown target(s) {', '.join(unknown)} (known: {', '.join(TARGETS)})")
    if args.reproduce:
        (name,) = names
        TARGETS[name].run(Path(args.reproduce).read_bytes())  # the traceback is the report
        print("no failure")
        return 0
    failed = False
    if args.engine == "atheris":
        try:
            import atheris  # noqa: F401
        except ImportError:
            parser.error("--engine atheris needs atheris: .venv/bin/pip install atheris")
        for name in names:
            ares = run_atheris(TARGETS[name], args.inputs, max_time=args.max_time, time_limit=args.time_limit,
                               rss_limit_mib=args.rss_limit_mib)
            print(ares.line(), flush=True)
            failed |= bool(ares.failures)
            if args.json:
                with open(args.json, "a") as fh:
                    fh.write(json.dumps({"target": name, "engine": "atheris", "inputs": ares.inputs,
                                         "seconds": round(ares.seconds, 1), "cpu_seconds": round(ares.cpu_seconds, 1),
                                         "setup_cpu_seconds": ares.setup_cpu_seconds,
                                         "growth": ares.growth, "peak_rss_mib": ares.peak_rss_mib,
                                         "exit_status": ares.exit_status, "work": ares.work,
                                         "failures": ares.failures}) + "\n")
        return 1 if failed else 0
    for name in names:
        result = run_target(TARGETS[name], args.inputs, args.seed, time_limit=args.time_limit,
                            mem_every=args.mem_every, peak_mib=args.peak_mib,
                            rss_growth_mib=args.rss_growth_mib, progress=True, only=args.only)
        print(result.line(), flush=True)
        for failure in result.failures:
            print("  " + failure)
        failed |= bool(result.failures)
        if args.json:
            with open(args.json, "a") as fh:
                fh.write(json.dumps({"target": name, "seed": args.seed, "inputs": result.inputs,
                                     "stopped": result.stopped,
                                     "seconds": round(result.seconds, 1), "rate": round(result.rate),
                                     "cpu_seconds": round(result.cpu_seconds, 1),
                                     "cpu_rate": round(result.inputs / result.cpu_seconds) if result.cpu_seconds else 0,
                                     "slowest_ms": round(result.slowest_ms, 2), "slowest_index": result.slowest_index,
                                     "peak_kib": round(result.peak_kib),
                                     "rss_mib": [round(result.rss_start_mib), round(result.rss_end_mib)],
                                     "failures": result.failures}) + "\n")
        if result.stopped:
            break
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
