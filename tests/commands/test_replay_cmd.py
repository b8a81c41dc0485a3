"""``arcball-hid replay`` and ``record``: real recordings through the real pipeline and CLI."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from devices import DATA
from hypothesis import given, settings
from hypothesis import strategies as st

from arcball_hid.cli import main
from arcball_hid.commands.jsonlines import Q_DECIMALS
from arcball_hid.commands.replay import CHUNK, replay
from arcball_hid.config import load_config
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.hidspec.recording import Recording, RecordingWriter
from arcball_hid.pointer.pipeline import Pipeline
from arcball_hid.reports import RawReport

RECORDINGS = sorted((DATA / "recordings").glob("*.hid"))
ARCBALL_HID = Path(sys.executable).parent / "arcball-hid"


def run_cli(capsys, *argv: str) -> tuple[int, list[str], str]:
    code = main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out.splitlines(), captured.err


@pytest.mark.parametrize("path", RECORDINGS, ids=lambda p: p.stem)
def test_every_recording_replays_to_unit_quaternions_one_per_pointer_report(path, capsys):
    code, lines, _ = run_cli(capsys, "replay", str(path))
    assert code == 0
    rec = Recording.parse(path)
    expected = 0
    for index, info in rec.infos.items():
        decoder = PointerDecoder(info.report_descriptor)
        expected += sum(decoder.decode(r) is not None for r in rec.packed_for(index).reports())
    assert len(lines) == expected
    for line in lines:
        obj = json.loads(line)
        assert set(obj) == {"t", "device", "q"}
        assert abs(math.fsum(c * c for c in obj["q"]) - 1.0) < 1e-9


@pytest.mark.parametrize("path", [p for p in RECORDINGS if p.stem.startswith("generated-")], ids=lambda p: p.stem)
def test_replay_q_equals_feeding_the_pipeline_report_by_report(path, capsys):
    code, lines, _ = run_cli(capsys, "replay", str(path))
    rec = Recording.parse(path)
    config = load_config(None)
    from arcball_hid.commands.replay import device_settings

    pipelines, decoders = {}, {}
    for index, info in rec.infos.items():
        decoders[index] = PointerDecoder(info.report_descriptor)
        name, settings = device_settings(config, info, path)
        pipelines[index] = Pipeline(name, decoders[index].axes, settings)
    expected = []
    for raw in rec.packed.reports():
        report = decoders[raw.device].decode(raw)
        if report is None:
            continue
        pipelines[raw.device].feed(report)
        expected.append((raw.t_us / 1e6, raw.device, list(pipelines[raw.device].orientation.q)))
    got = [(o["t"], o["device"], o["q"]) for o in map(json.loads, lines)]
    assert [(t, d) for t, d, _ in got] == [(t, d) for t, d, _ in expected]
    for (_, _, q), (_, _, want) in zip(got, expected):
        assert max(abs(a - b) for a, b in zip(q, want)) <= 0.5 * 10.0 ** -Q_DECIMALS + 1e-16
    assert len({tuple(q) for _, _, q in got}) > 1  # the recordings do turn the object


def test_final_prints_only_the_last_orientation(capsys):
    path = DATA / "recordings" / "generated-elecom-huge-trackball.hid"
    _, lines, _ = run_cli(capsys, "replay", str(path))
    code, final, _ = run_cli(capsys, "replay", str(path), "--final")
    assert code == 0 and final == lines[-1:]


def test_events_output_fields(capsys):
    code, lines, _ = run_cli(capsys, "replay", str(DATA / "recordings" / "generated-multi-slimblade-and-tablet.hid"), "--events")
    assert code == 0
    objs = [json.loads(line) for line in lines]
    trackball = [o for o in objs if o["device"] == 0]
    tablet = [o for o in objs if o["device"] == 1]
    assert len(trackball) == 150 and len(tablet) == 150
    assert set(trackball[0]) == {"t", "device", "buttons", "dx", "dy", "wheel"}
    assert set(tablet[0]) == {"t", "device", "buttons", "wheel", "x", "y"}
    assert all(o["buttons"] == sorted(o["buttons"]) for o in objs)
    assert any(o["buttons"] for o in objs)
    assert [o["t"] for o in objs] == sorted(o["t"] for o in objs)  # file order


def test_record_then_replay_gives_the_same_reports(tmp_path, capsys):
    """Round trip through the real CLI: record a replay: source, read it back."""
    source = DATA / "recordings" / "generated-microsoft-2.4ghz-transceiver-v9-mouse.hid"
    out = tmp_path / "again.hid"
    code, _, err = run_cli(capsys, "record", f"replay:{source}?speed=0", "-o", str(out))
    assert code == 0 and "400 report(s) recorded" in err
    original, again = Recording.parse(source), Recording.parse(out)
    assert again.infos == original.infos
    assert again.packed.reports() == original.packed.reports()
    _, events_a, _ = run_cli(capsys, "replay", str(source), "--events")
    _, events_b, _ = run_cli(capsys, "replay", str(out), "--events")
    assert events_a == events_b and len(events_a) == 400


def test_record_count_stops_early(tmp_path, capsys):
    out = tmp_path / "ten.hid"
    code, _, _ = run_cli(capsys, "record", f"replay:{DATA / 'recordings' / 'generated-qemu-usb-tablet.hid'}?speed=0",
                         "-o", str(out), "--count", "10")
    assert code == 0 and len(Recording.parse(out)) == 10


def test_config_settings_apply_and_bad_config_exits_2(tmp_path, capsys):
    path = DATA / "recordings" / "generated-elecom-huge-trackball.hid"
    config = tmp_path / "c.toml"
    config.write_text(f'[[device]]\nname = "ball"\nurl = "replay:{path}"\ninvert_x = true\nswap_xy = true\n')
    _, plain, _ = run_cli(capsys, "replay", str(path), "--final")
    code, tuned, _ = run_cli(capsys, "replay", str(path), "--final", "--config", str(config))
    assert code == 0 and tuned != plain
    config.write_text('[[device]]\nname = "ball"\nurl = "replay:x.hid"\ninvert_x = "yes"\n')
    code, _, err = run_cli(capsys, "replay", str(path), "--config", str(config))
    assert code == 2 and "invert_x" in err and str(config) in err


def test_malformed_recordings_exit_1_naming_the_line_torn_lines_are_counted(tmp_path, capsys):
    bad = tmp_path / "bad.hid"
    bad.write_text("R: 4 05 01 09\n")
    code, _, err = run_cli(capsys, "replay", str(bad))
    assert code == 1 and "line 1: R: says 4 bytes but has 3" in err
    good = (DATA / "recordings" / "generated-qemu-usb-tablet.hid").read_text()
    torn = tmp_path / "torn.hid"
    torn.write_text(good + "E: 000001.000000 6 01 ff\nE: 000001.0")
    code, lines, err = run_cli(capsys, "replay", str(torn), "--events")
    assert code == 0 and len(lines) == 300 and err.count("skipped") == 2
    garbage = tmp_path / "garbage.hid"
    garbage.write_text(good + "E: 000002.000000 1 07\n")  # a 1-byte report: too short for the tablet
    code, lines, err = run_cli(capsys, "replay", str(garbage), "--events")
    assert code == 0 and len(lines) == 300 and "1 report(s) skipped (short 1" in err
    code, _, err = run_cli(capsys, "replay", str(tmp_path / "missing.hid"))
    assert code == 1 and "no such recording" in err


def test_progress_bar_only_on_a_terminal(tmp_path):
    rec = Recording.parse(DATA / "recordings" / "generated-kensington-expert-mouse-pro-trackball.hid")
    big = tmp_path / "big.hid"
    with big.open("w") as f:
        writer = RecordingWriter(f, [rec.infos[0]])
        reports = rec.packed.reports()
        for i in range(CHUNK + 10):
            writer.write(RawReport(i * 1000, reports[i % len(reports)].data))
    master, slave = os.openpty()
    with open(slave, "w") as tty:
        replay(big, io.StringIO(), tty, final=True)
    # All of it: under load the bar redraws more often, and one read of 4 KiB may end
    # before the final "N/N" (the pty holds what was written, up to its buffer).
    os.set_blocking(master, False)
    chunks = []
    # Drained: EAGAIN, or EIO once the slave side is closed (Linux ptys) - the goal either way.
    with contextlib.suppress(OSError):
        while chunk := os.read(master, 65536):
            chunks.append(chunk)
    bar = b"".join(chunks).decode()
    os.close(master)
    assert f"{CHUNK + 10}/{CHUNK + 10}" in bar
    err = io.StringIO()
    replay(big, io.StringIO(), err, final=True)
    assert err.getvalue() == ""


def test_installed_entry_point_replays(tmp_path):
    result = subprocess.run([str(ARCBALL_HID), "replay", str(DATA / "recordings" / "generated-qemu-usb-tablet.hid"), "--final"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0
    assert set(json.loads(result.stdout)) == {"t", "device", "q"}


@pytest.mark.parametrize("descriptor", sorted((DATA / "descriptors").glob("*.hex")), ids=lambda p: p.stem)
def test_every_shared_descriptor_records_and_replays_through_the_pipeline(descriptor, tmp_path, capsys):
    """Reports packed from hid-tools' layout of each real descriptor, written, replayed (q and --events)."""
    from devices.generate import info_for, reports_for

    info = info_for(descriptor.stem)
    path = tmp_path / "r.hid"
    with path.open("w") as f:
        writer = RecordingWriter(f, [info])
        for report in reports_for(info, 120, descriptor.stem):
            writer.write(report)
    code, lines, err = run_cli(capsys, "replay", str(path))
    assert code == 0 and lines and "skipped" not in err
    assert all(abs(math.fsum(c * c for c in json.loads(line)["q"]) - 1) < 1e-9 for line in lines)
    code, events, _ = run_cli(capsys, "replay", str(path), "--events")
    assert code == 0 and len(events) == len(lines)


def test_device_option_and_record_duration(tmp_path, capsys):
    multi = DATA / "recordings" / "generated-multi-slimblade-and-tablet.hid"
    code, lines, _ = run_cli(capsys, "replay", str(multi), "--device", "1", "--events")
    assert code == 0 and len(lines) == 150 and all(json.loads(line)["device"] == 1 for line in lines)
    code, _, err = run_cli(capsys, "replay", str(multi), "--device", "5")
    assert code == 1 and "no device 5" in err
    out = tmp_path / "short.hid"
    code, _, _ = run_cli(capsys, "record", f"replay:{DATA / 'recordings' / 'generated-qemu-usb-tablet.hid'}?loop=-1",
                         "-o", str(out), "--duration", "0.3")
    assert code == 0
    rec = Recording.parse(out)  # stopped by the clock mid-stream: still a complete, readable file
    assert rec.infos[0].name == "QEMU usb-tablet" and rec.warnings == []


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 10**9), st.binary(min_size=1, max_size=9)),
                min_size=1, max_size=120), st.booleans())
def test_fast_reader_equals_the_line_parser_in_runs_and_interleaved(rows, crlf):
    """E: lines of one length in consecutive runs (read as a strided view of the file) and
    interleaved with other lengths, comments and torn lines (read with an index matrix): the
    same events as parsing every line on its own."""
    from arcball_hid.hidspec.recording import _parse_event

    lines, want = ["R: 3 05 01 09", "N: x", "I: 3 1 2"], []
    for kind, t, data in rows:
        if kind == 3:
            lines.append("# a comment between events")
            continue
        width = 6 if kind else 4  # hid-recorder's %06d, and a shorter time some tools write
        text = f"E: {t // 10**6:0{width}d}.{t % 10**6:06d} {len(data)} {data.hex(' ')}"
        if kind == 2 and len(data) > 1:
            lines.append(text[:-1])  # torn: skipped with a warning
            continue
        lines.append(text)
        want.append((t, data))
    text = ("\r\n" if crlf else "\n").join(lines) + "\n"
    rec = Recording.from_text(text)
    got = [(r.t_us, r.data) for r in rec.packed.reports()]
    assert got == want
    assert got == [_parse_event(line[3:].strip()) for line in lines if line.startswith("E:")
                   and not isinstance(_parse_event(line[3:].strip()), str)]
