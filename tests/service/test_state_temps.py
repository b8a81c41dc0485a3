"""Temp files of writes a crash interrupted are removed at the next start, not piled up.

Found by the 100-kill soak (tests/service/test_daemon_crash.py): every kill -9
that lands inside a write leaves its ``.state.json.XXXX.tmp``, and nothing
ever removed them.
"""

from __future__ import annotations

import logging

from arcball_hid.service.state import StateFile, encode_state, write_atomic


def test_load_removes_the_temp_files_of_interrupted_writes(tmp_path, caplog):
    path = tmp_path / "state.json"
    write_atomic(path, encode_state({"a": (1.0, 0.0, 0.0, 0.0)}))
    for name in (".state.json.abc123.tmp", ".state.json.zz9.tmp"):
        (tmp_path / name).write_bytes(b'{"torn')
    (tmp_path / ".other.json.q.tmp").write_bytes(b"not ours")  # another file's: left alone
    (tmp_path / "notes.tmp").write_bytes(b"not ours either")
    with caplog.at_level(logging.INFO, logger="arcball_hid.service.state"):
        assert StateFile(path).load() == {"a": (1.0, 0.0, 0.0, 0.0)}
    assert sorted(p.name for p in tmp_path.iterdir()) == [".other.json.q.tmp", "notes.tmp", "state.json"]
    assert sum("interrupted write" in r.getMessage() for r in caplog.records) == 2


def test_load_without_a_directory_still_never_raises(tmp_path):
    assert StateFile(tmp_path / "missing" / "state.json").load() == {}
