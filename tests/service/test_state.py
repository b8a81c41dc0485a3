"""The state file: round trip, atomic replace, interval, and corrupt files never crash."""

from __future__ import annotations

import json
import logging
import os
import threading

import pytest

from arcball_hid.service.state import StateFile, decode_state, encode_state, write_atomic


def test_encode_decode_round_trip():
    data = {"left": (1.0, 0.0, 0.0, 0.0), "right": (0.5, 0.5, 0.5, 0.5)}
    assert decode_state(encode_state(data)) == data


def test_decode_normalizes_and_skips_bad_entries(caplog):
    raw = json.dumps(
        {"version": 1, "devices": {"a": {"q": [2, 0, 0, 0]}, "b": {"q": [0, 0, 0, 0]}, "c": 5, "d": {"q": "x"}}}
    ).encode()
    with caplog.at_level(logging.WARNING, logger="arcball_hid.service.state"):
        assert decode_state(raw) == {"a": (1.0, 0.0, 0.0, 0.0)}
    assert sum("ignored" in r.getMessage() for r in caplog.records) == 3


@pytest.mark.parametrize(
    "content",
    [b"", b"{", b"\xff\xff", b"[]", b'{"version": 2, "devices": {}}', b'{"version": 1}',
     b'{"version": 1, "devices": {"a": {"q": [NaN, 0, 0, 1]}}}'],
)
def test_corrupt_file_is_logged_and_ignored(tmp_path, caplog, content):
    path = tmp_path / "state.json"
    path.write_bytes(content)
    state = StateFile(path)
    with caplog.at_level(logging.WARNING, logger="arcball_hid.service.state"):
        assert state.load() == {}
    assert caplog.records, "a corrupt file must be logged"


def test_missing_file_and_unreadable_path(tmp_path):
    assert StateFile(tmp_path / "none.json").load() == {}
    (tmp_path / "dir.json").mkdir()
    assert StateFile(tmp_path / "dir.json").load() == {}


def test_write_atomic_replaces_and_leaves_no_temp(tmp_path):
    path = tmp_path / "sub" / "state.json"
    write_atomic(path, b"one")
    write_atomic(path, b"two")
    assert path.read_bytes() == b"two"
    assert sorted(p.name for p in path.parent.iterdir()) == ["state.json"]
    assert (path.stat().st_mode & 0o777) == 0o600


def test_interval_and_dirty_tracking(tmp_path):
    state = StateFile(tmp_path / "s.json", interval_ms=100)
    assert not state.due(0)
    state.update("sim", (1.0, 0.0, 0.0, 0.0))
    assert state.due(0)
    assert state.write(state.snapshot())
    state.written(0)
    assert not state.due(1_000_000)
    state.update("sim", (0.0, 1.0, 0.0, 0.0))
    assert not state.due(99_000_000)
    assert state.due(100_000_000)
    state.update("sim", (0.0, 1.0, 0.0, 0.0))  # unchanged value after snapshot: still due from before
    data = state.snapshot()
    assert not state.due(500_000_000)
    state.write(data)
    again = StateFile(tmp_path / "s.json")
    assert again.load() == {"sim": (0.0, 1.0, 0.0, 0.0)}
    assert state.counters["writes"] == 2


def test_flush_writes_only_when_dirty(tmp_path):
    path = tmp_path / "s.json"
    state = StateFile(path)
    assert state.flush(0) and not path.exists()
    state.update("d", (0.0, 0.0, 1.0, 0.0))
    assert state.flush(0)
    assert StateFile(path).load() == {"d": (0.0, 0.0, 1.0, 0.0)}


def test_write_error_is_counted_not_raised(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    state = StateFile(blocker / "state.json")  # parent is a regular file
    state.update("d", (1.0, 0.0, 0.0, 0.0))
    assert state.write(state.snapshot()) is False
    assert state.counters["write_errors"] == 1 and state.dirty


def test_leftover_temp_file_does_not_confuse_load(tmp_path):
    path = tmp_path / "state.json"
    write_atomic(path, encode_state({"a": (1.0, 0.0, 0.0, 0.0)}))
    (tmp_path / f".state.json.{os.getpid() + 1}.tmp").write_bytes(b'{"torn')
    assert StateFile(path).load() == {"a": (1.0, 0.0, 0.0, 0.0)}


def test_concurrent_writes_never_tear_the_file_nor_leave_temp_files(tmp_path):
    """The daemon's worker-thread write and the shutdown flush can overlap: each
    write has its own temp file, so the file is always one whole payload."""
    path = tmp_path / "state.json"
    payloads = [(f'{{"writer": {i}, "pad": "' + "x" * 20000 + '"}').encode() for i in range(4)]
    errors: list[BaseException] = []

    def writer(data: bytes) -> None:
        try:
            for _ in range(30):
                write_atomic(path, data)
        except BaseException as exc:  # collected for the assertion below
            errors.append(exc)

    threads = [threading.Thread(target=writer, args=(p,)) for p in payloads]
    for t in threads:
        t.start()
    seen = set()
    while any(t.is_alive() for t in threads):
        if path.exists():
            seen.add(path.read_bytes())
    for t in threads:
        t.join()
    assert errors == []
    assert seen <= set(payloads) and path.read_bytes() in payloads
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.json"]


def test_a_failed_write_leaves_no_temp_file(tmp_path):
    target = tmp_path / "state.json"
    target.mkdir()  # os.replace(file, directory) fails
    with pytest.raises(OSError):
        write_atomic(target, b"{}")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.json"]
