"""The replay command's NDJSON writers (``commands/jsonlines.py``) against ``json.loads``
and against plain per-row formatting."""

from __future__ import annotations

import json

import numpy as np
from devices import ALL_DEVICES, DATA, load_hex
from hypothesis import given, settings
from hypothesis import strategies as st

from arcball_hid.commands.jsonlines import Q_DECIMALS, event_lines, q_lines
from arcball_hid.hidspec.decode import PointerDecoder


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 10**13), st.lists(st.floats(-1, 1), min_size=4, max_size=4)), min_size=1, max_size=30))
def test_q_lines_are_json_with_exact_times_and_rounded_q(rows):
    t_us = np.array([t for t, _ in rows], dtype=np.int64)
    q = np.array([q for _, q in rows])
    lines = q_lines(t_us, 3, q).splitlines()
    assert len(lines) == len(rows)
    for line, (t, want) in zip(lines, rows):
        obj = json.loads(line)
        assert obj["device"] == 3 and round(obj["t"] * 1e6) == t
        assert all(abs(a - b) <= 0.5e-12 + 1e-15 for a, b in zip(obj["q"], want))


def reference_q_lines(t_us, device, q) -> str:
    """q_lines' text, one row at a time in plain Python: exact time, q as rint(q * 1e12) fixed decimals."""
    out = []
    for t, row in zip(np.asarray(t_us).tolist(), np.asarray(q).tolist()):
        parts = []
        for c in row:
            s = int(np.rint(c * 10.0 ** Q_DECIMALS))
            parts.append(f"{'-' if s < 0 else ''}{abs(s) // 10 ** Q_DECIMALS}.{abs(s) % 10 ** Q_DECIMALS:0{Q_DECIMALS}d}")
        out.append(f'{{"t":{t // 10**6}.{t % 10**6:06d},"device":{device},"q":[{",".join(parts)}]}}\n')
    return "".join(out)


EDGE_Q = st.sampled_from([0.0, -0.0, 1.0, -1.0, 1e-14, -1e-14, 5e-13, -5e-13, 4.9999e-13, 0.9999999999995,
                          -0.9999999999995, 0.12345678901249999, 1e-300])


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.one_of(st.integers(0, 10**13), st.integers(0, 2**62), st.sampled_from([0, 999_999, 10**6])),
                          st.lists(st.one_of(st.floats(-1, 1), EDGE_Q), min_size=4, max_size=4)), min_size=1, max_size=40),
       st.integers(0, 12))
def test_q_lines_text_is_exactly_the_reference(rows, device):
    """Every byte as the plain per-row formatting gives it: signs (no "-0"), padding, widths that vary by row."""
    t_us = np.array([t for t, _ in rows], dtype=np.int64)
    q = np.array([q for _, q in rows])
    assert q_lines(t_us, device, q) == reference_q_lines(t_us, device, q)


def test_event_lines_match_the_decoded_reports():
    decoder = PointerDecoder(load_hex(DATA / "descriptors" / "3dconnexion-spacemouse-compact.hex")[0])
    data = [b"\x03\x03\x00", b"\x01\x10\x00\xf0\xff\x85\xfe", b"\x02\x01\x00\x02\x00\xff\xff", b"\x77"]
    columns = decoder.decode_batch(data)
    lines = event_lines(columns, np.array([0, 1_000_000, 2_000_001, 3]), 0, decoder).splitlines()
    assert [json.loads(line) for line in lines] == [
        {"t": 0.0, "device": 0, "buttons": [1, 2], "dx": 0, "dy": 0, "dials": [0, 0, 0, 0]},
        {"t": 1.0, "device": 0, "buttons": [1, 2], "dx": 16, "dy": -16, "dials": [-379, 0, 0, 0]},
        {"t": 2.000001, "device": 0, "buttons": [1, 2], "dx": 0, "dy": 0, "dials": [0, 1, 2, -1]},
    ]


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(ALL_DEVICES), st.data())
def test_event_lines_round_trip_through_json_loads(device, data):
    """Random reports of every declared device: each --events line parses back with
    json.loads to exactly the decoded report (time, buttons, every axis, dials)."""
    decoder = PointerDecoder(device.descriptor())
    reports = list(decoder.descriptor.input_reports.values())
    n = data.draw(st.integers(1, 20))
    raw = []
    for _ in range(n):
        r = data.draw(st.sampled_from(reports))
        body = data.draw(st.binary(min_size=r.size - r.numbered, max_size=r.size - r.numbered))
        raw.append((bytes([r.report_id]) if r.numbered else b"") + body)
    t_us = np.array(sorted(data.draw(st.lists(st.integers(0, 10**12), min_size=n, max_size=n))), dtype=np.int64)
    one_by_one = PointerDecoder(device.descriptor())
    columns = decoder.decode_batch(raw)
    lines = event_lines(columns, t_us, 4, decoder).splitlines()
    expected = []
    for t, report in zip(t_us.tolist(), (one_by_one.decode_bytes(b, 0) for b in raw)):
        if report is None:
            continue
        want = {"t": t / 1e6, "device": 4, "buttons": list(report.buttons)}
        want.update({name: getattr(report, name) for name in ("dx", "dy", "wheel", "hwheel", "x", "y")
                     if name in decoder.axes})
        if report.dials:
            want["dials"] = list(report.dials)
        expected.append(want)
    assert [json.loads(line) for line in lines] == expected
