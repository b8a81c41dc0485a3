"""The C client (clients/c/arcball_hid.h): strict C99, sanitizers, the real daemon, a fuzzed parser.

Compiled here with ``-std=c99 -Wall -Wextra -Werror -pedantic`` and again with
``-fsanitize=address,undefined``; the sanitized builds run against the real
daemon (``arcball-hid run`` in its own process on the simulator) and on the
garbage corpus of tests/data/corpus/wire/ (every file there, ours are
``c-*.txt``) plus lines generated from the strategies of
tests/service/test_wire.py.  Any sanitizer report fails the test.
"""

from __future__ import annotations

import json
import math
import shutil
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers.daemon import DaemonProcess, poll, short_dir
from helpers.native import compile_c, require_cc
from arcball_hid import wire
from arcball_hid.reports import Orientation
from service.test_wire import finite, point

ROOT = Path(__file__).resolve().parents[2]
HEADER_DIR = ROOT / "clients" / "c"
CORPUS = ROOT / "tests" / "data" / "corpus" / "wire"
FUZZ = ROOT / "tests" / "data" / "c" / "abh_fuzz.c"
LINE_MAX = 16384  # ABH_LINE_MAX
STRICT = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
SANITIZE = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-g", "-O1", "-fno-omit-frame-pointer",
            "-fsanitize=address,undefined", "-fno-sanitize-recover=undefined")
SAN_ENV = {"ASAN_OPTIONS": "abort_on_error=0:exitcode=99:detect_leaks=1",
           "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1:exitcode=98"}


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    require_cc()
    out = tmp_path_factory.mktemp("cclient")
    include = f"-I{HEADER_DIR}"
    strict = compile_c(HEADER_DIR / "example.c", out / "example", *STRICT, include)
    # The header without the implementation, as the other files of a program include it.
    decl = out / "decl.c"
    decl.write_text('#include "arcball_hid.h"\nint abh_user(void) { abh_message m; return (int)sizeof m; }\n')
    subprocess.run([require_cc(), *STRICT, include, "-c", str(decl), "-o", str(out / "decl.o")], check=True)
    sanitized = compile_c(HEADER_DIR / "example.c", out / "example-san", *SANITIZE, include)
    fuzz = compile_c(FUZZ, out / "abh_fuzz", *SANITIZE, include)
    return {"strict": strict, "san": sanitized, "fuzz": fuzz}


@pytest.fixture
def workdir():
    d = short_dir()
    yield d
    shutil.rmtree(d, ignore_errors=True)


def assert_clean(stderr: str) -> None:
    assert "runtime error" not in stderr and "Sanitizer" not in stderr, stderr


def run_example(binary: Path, sock: Path, *args: str, timeout: float = 30) -> subprocess.CompletedProcess:
    env = {"ARCBALL_HID_SOCKET": str(sock), "PATH": "/usr/bin:/bin", **SAN_ENV}
    return subprocess.run([str(binary), *args], capture_output=True, text=True, timeout=timeout, env=env)


def parse_orientation(line: str) -> tuple:
    device, seq, t, w, x, y, z, dragging = line.split()
    return device, int(seq), float(t), (float(w), float(x), float(y), float(z)), dragging == "1"


def test_the_socket_path_is_found_as_the_daemon_finds_it(built, workdir):
    cases = [{"ARCBALL_HID_SOCKET": str(workdir / "x.sock")},
             {"ARCBALL_HID_SOCKET": "", "XDG_RUNTIME_DIR": str(workdir)},
             {"TMPDIR": str(workdir)},
             {"TMPDIR": str(workdir / "missing")}]  # not a directory: the next candidate, /tmp
    for case in cases:
        env = {"PATH": "/usr/bin:/bin", **case}
        # The daemon's own rule (arcball_hid.paths), in a process with exactly this environment.
        expected = subprocess.run([sys.executable, "-c", "from arcball_hid.paths import default_socket_path; "
                                   "print(default_socket_path())"], capture_output=True, text=True, check=True,
                                  env={**env, "PYTHONPATH": str(ROOT)}).stdout.strip()
        # The example reports the path it could not connect to (its first 40 characters).
        done = subprocess.run([str(built["strict"]), "--get"], capture_output=True, text=True, env=env, timeout=10)
        assert done.returncode == 1
        assert f"connect {expected[:40]}" in done.stderr, (case, expected, done.stderr)


def test_stream_get_and_set_against_the_real_daemon(built, workdir):
    daemon = DaemonProcess(workdir, "--device", "ball=sim?gesture=rest", "--device", "live=sim").start()
    try:
        for binary in (built["strict"], built["san"]):
            done = run_example(binary, daemon.socket, "--device", "live", "--count", "40")
            assert done.returncode == 0, done.stderr
            assert_clean(done.stderr)
            lines = done.stdout.splitlines()
            assert lines[0] == "connected"
            msgs = [parse_orientation(line) for line in lines[1:]]
            assert len(msgs) == 40 and {m[0] for m in msgs} == {"live"}
            assert all(b[1] > a[1] for a, b in zip(msgs, msgs[1:]))  # seq increases
            assert all(abs(math.sqrt(sum(c * c for c in m[3])) - 1) < 1e-12 for m in msgs)
            assert any(m[4] for m in msgs)  # the demo drags

            q = (0.5, -0.5, 0.5, 0.5)
            done = run_example(binary, daemon.socket, "--device", "ball", "--set", *map(str, q))
            assert done.returncode == 0, done.stderr
            assert_clean(done.stderr)
            assert parse_orientation(done.stdout.splitlines()[1])[3] == q
            with daemon.client() as c:
                assert c.get("ball").q == pytest.approx(q, abs=1e-15)
                c.set((0.9, 0.1, -0.3, 0.2), device="ball")
                want = c.get("ball").q
            done = run_example(binary, daemon.socket, "--device", "ball", "--get")
            assert done.returncode == 0, done.stderr
            assert parse_orientation(done.stdout.splitlines()[1])[3] == pytest.approx(want, abs=1e-15)

            done = run_example(binary, daemon.socket, "--device", "nope", "--get")
            assert done.returncode == 1 and "unknown_device" in done.stderr
            assert_clean(done.stderr)
    finally:
        daemon.stop()


def test_the_client_reconnects_when_the_daemon_restarts(built, workdir):
    daemon = DaemonProcess(workdir, "--device", "ball=sim?gesture=rest").start()
    env = {"ARCBALL_HID_SOCKET": str(daemon.socket), "PATH": "/usr/bin:/bin", **SAN_ENV}
    proc = subprocess.Popen([str(built["san"]), "--device", "ball", "--reconnect"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(line.rstrip("\n") for line in proc.stdout), daemon=True)
    reader.start()
    try:
        poll(lambda: len(lines) >= 2, what="the first state")
        assert lines[0] == "connected" and lines[1].startswith("ball ")
        with daemon.client() as c:
            c.set((0.0, 0.0, 1.0, 0.0), device="ball")
        poll(lambda: any(parse_orientation(x)[3] == (0.0, 0.0, 1.0, 0.0) for x in lines[2:]), what="the set")
        assert daemon.stop() == 0
        poll(lambda: "disconnected" in lines, what="the client noticing")
        daemon = DaemonProcess(workdir, "--device", "ball=sim?gesture=rest", state=daemon.state,
                               socket_path=daemon.socket).start()
        poll(lambda: lines.count("connected") == 2 and lines[-1].startswith("ball "), what="the reconnection")
        # The state survived the restart, and the client got it from the new daemon.
        assert parse_orientation(lines[-1])[3] == pytest.approx((0.0, 0.0, 1.0, 0.0), abs=1e-12)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
        daemon.stop()
    assert_clean(proc.stderr.read())


def corpus_lines(data: bytes) -> list[bytes]:
    """The lines of a corpus file as the harness splits them (a final newline ends the last)."""
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    return lines


def run_fuzz(built, path: Path, seed: int) -> list[str]:
    done = subprocess.run([str(built["fuzz"]), str(path), str(seed)], capture_output=True, text=True,
                          timeout=60, env={"PATH": "/usr/bin:/bin", **SAN_ENV})
    assert done.returncode == 0, done.stderr[-3000:]
    assert_clean(done.stderr)
    out = done.stdout.splitlines()
    lines = corpus_lines(path.read_bytes())
    results, final = out[:-1], out[-1].split()
    assert len(results) == len(lines)
    queued = bad = skipped = 0
    for line, result in zip(lines, results):
        if len(line) > LINE_MAX:
            skipped += 1
        elif line.strip(b" \t\r") == b"":
            continue
        elif result == "X":
            bad += 1
        elif result.startswith("O ") and result.endswith(" 0"):
            queued += 1
    # However the bytes were cut, every line counts once: as queued, bad or skipped.
    assert final == ["F", str(queued), str(bad), str(skipped), "0"], (path.name, final)
    return results


def test_the_corpus_files_parse_without_a_sanitizer_report(built):
    files = sorted(p for p in CORPUS.iterdir() if p.is_file())
    assert {p.name for p in files} >= {"c-valid.txt", "c-garbage.txt", "c-long-line.txt"}
    for path in files:
        for seed in (1, 2, 3):
            results = run_fuzz(built, path, seed)
        if path.name == "c-valid.txt":
            assert results[:6] == ["H 1", "O 73696d 1234 12.345677999999999 0.995 0.0998 0 0 1 0",
                                   results[2], "K 1", "E bad_request 7", results[5]]
            assert results[2].startswith("O " + "left knob \u00e9\U0001F600".encode().hex() + " 1 ")
            assert results[6:8] == ["U", "U"]  # status and an unknown type: read, not used
        if path.name == "c-long-line.txt":
            assert results[0].startswith("O ") and results[2].startswith("O ")


orientations = st.builds(
    lambda device, seq, t_us, q, dragging, arc, axis: wire.encode_orientation(
        Orientation(t_us=t_us, device=device, q=q, dragging=dragging, arc=arc, axis=axis), seq),
    st.text(max_size=12), st.integers(0, 2**40), st.integers(-(2**53), 2**53),
    st.tuples(finite, finite, finite, finite), st.booleans(), st.none() | st.tuples(point, point),
    st.none() | point,
)


@st.composite
def mutated(draw):
    line = bytearray(draw(orientations).rstrip(b"\n"))
    edits = draw(st.lists(st.tuples(st.sampled_from(["flip", "cut", "dup"]), st.integers(0, 1 << 16),
                                    st.integers(0, 255)), min_size=1, max_size=4))
    for op, where, value in edits:
        if not line:
            break
        i = where % len(line)
        if op == "flip":
            line[i] = value
        elif op == "cut":
            del line[i:]
        else:
            line[i:i] = line[i:i + 1 + value % 8]
    return bytes(line).replace(b"\n", b" ")


@settings(max_examples=25, database=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.lists(orientations, min_size=1, max_size=20),
       st.lists(mutated() | st.binary(max_size=200).map(lambda b: b.replace(b"\n", b"")), max_size=30),
       st.randoms(use_true_random=False))
def test_generated_lines_parse_as_python_does_and_garbage_never_trips_a_sanitizer(
        built, tmp_path_factory, valid, garbage, rnd):
    lines = [v.rstrip(b"\n") for v in valid] + garbage
    rnd.shuffle(lines)
    path = tmp_path_factory.mktemp("fuzz") / "lines.txt"
    path.write_bytes(b"\n".join(lines) + b"\n")
    results = run_fuzz(built, path, rnd.randrange(1 << 30))
    for line, result in zip(lines, results):
        try:
            msg = json.loads(line)
        except (ValueError, UnicodeDecodeError):
            continue  # garbage: only the absence of sanitizer reports (checked) matters
        if not (isinstance(msg, dict) and msg.get("type") == "orientation") or line not in [
                v.rstrip(b"\n") for v in valid]:
            continue
        device = msg["device"].encode()
        if b"\0" in device:
            assert result == "X"  # a NUL cannot be in a C string: skipped, never cut short
            continue
        fields = result.split()
        assert fields[0] == "O", (line, result)
        assert fields[1] == (device.hex() or "-")
        assert int(fields[2]) == msg["seq"] and float(fields[3]) == msg["t"]
        assert [float(v) for v in fields[4:8]] == msg["q"]  # strtod and Python both round correctly
        assert fields[8] == ("1" if msg["dragging"] else "0")
