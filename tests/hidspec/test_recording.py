"""hid-recorder files: read what both tools write, write what hid-tools reads, round trip.

Real files: tests/data/hid/recordings (the shared recording, copied, and
recordings generated from real descriptors by tests/devices/generate.py).
"""

from __future__ import annotations

import io
import subprocess
import sys
from pathlib import Path

import pytest
from devices import DATA, load_hex, shared_recordings
from devices.oracle import oracle_for
from hypothesis import given, settings
from hypothesis import strategies as st

from arcball_hid.errors import RecordingError
from arcball_hid.hidspec.decode import PointerDecoder
from arcball_hid.hidspec.recording import PackedReports, RecordedDevice, Recording, RecordingWriter
from arcball_hid.reports import DeviceInfo, RawReport

HID_DECODE = Path(sys.executable).parent / "hid-decode"
MOUSE = load_hex(DATA / "descriptors" / "qemu-usb-mouse-5button.hex")[0]


def test_shared_recording_header_matches_its_descriptor():
    (path,) = [p for p in shared_recordings() if not p.name.startswith("generated-")]
    rec = Recording.parse(path)
    info = rec.infos[0]
    assert info.report_descriptor == load_hex(DATA / "descriptors" / "microsoft-optical-mouse-tilt-wheel.hex")[0]
    assert (info.name, info.bus, info.vendor_id, info.product_id) == (
        "Microsoft Microsoft Optical Mouse with Tilt Wheel", 3, 0x045E, 0x00D1)
    assert len(rec) == 0 and rec.warnings == []


def test_rust_style_file_unpadded_ids_wrapped_r_b_lines_comments_and_crlf():
    hexes = MOUSE.hex(" ").split()
    text = (
        "# Current time: 10:11:12\r\n"
        f"R: {len(MOUSE)} {' '.join(hexes[:20])}\r\n"
        f"{' '.join(hexes[20:40])}\r\n"   # wrapped by a mail client
        f"  {' '.join(hexes[40:])}\r\n"
        "N: QEMU QEMU USB Mouse\r\n"
        "I: 3 627 1\r\n"                   # Rust writes %x, no padding
        "P: usb-0000:00:01.2-1/input0\r\n"
        "X: an unknown tag, ignored\r\n"
        "B: 000000.000000 4 01 00 00 00\r\n"
        "E: 000000.000000 4 01 00 00 00\r\n"
        "E: 000000.008000 4 00 05 fb 01\r\n"
    )
    rec = Recording.from_text(text)
    info = rec.infos[0]
    assert info.report_descriptor == MOUSE
    assert (info.vendor_id, info.product_id, info.phys) == (0x627, 0x1, "usb-0000:00:01.2-1/input0")
    assert [(r.t_us, r.data) for r in rec.packed.reports()] == [(0, b"\x01\x00\x00\x00"), (8000, b"\x00\x05\xfb\x01")]
    assert rec.bpf == [RawReport(0, b"\x01\x00\x00\x00")]


def test_multi_device_file_events_follow_the_last_d_line():
    rec = Recording.parse(DATA / "recordings" / "generated-multi-slimblade-and-tablet.hid")
    assert sorted(rec.infos) == [0, 1]
    assert rec.infos[1].name == "QEMU usb-tablet"
    devices = rec.devices
    assert [len(d.events) for d in devices] == [150, 150]
    assert all(len(e.data) == 5 for e in devices[0].events) and all(len(e.data) == 6 for e in devices[1].events)
    times = rec.packed.t_us.tolist()
    assert times == sorted(times)


@pytest.mark.parametrize(
    "text, message",
    [
        ("R: 3 05 01\n", "line 1: R: says 3 bytes but has 2"),
        ("R: x 05 01\n", "line 1: R: needs"),
        ("R: 2 05 01\nI: 3 zz 1\n", "line 2: I: needs"),
        ("D: one\n", "line 1: D: needs a device number"),
        ("E: 000000.000000 1 01\n", "no R: "),
        ("", "not a hid-recorder file"),
        ("just some text\n", "not a hid-recorder file"),
    ],
)
def test_bad_headers_raise_naming_the_line(text, message):
    with pytest.raises(RecordingError, match=message):
        Recording.from_text(text)


def test_bad_event_lines_are_skipped_and_listed():
    good = f"R: {len(MOUSE)} {MOUSE.hex(' ')}\nN: m\nI: 3 1 1\n"
    events = ["E: 000000.000000 4 01 00 00 00", "E: 000000.001000 4 01 00 zz 00", "E: 000000.002000 5 01 00 00 00",
              "E: 000000.003000 4 02 00 00 00", "E: 000000.00"]
    rec = Recording.from_text(good + "\n".join(events) + "\n")
    assert [r.data[0] for r in rec.packed.reports()] == [1, 2]
    assert [w.split(":")[0] for w in rec.warnings] == ["line 5", "line 6", "line 8"]


def test_record_writer_output_is_what_hid_tools_writes():
    info = DeviceInfo(name="QEMU QEMU USB Mouse", report_descriptor=MOUSE, vendor_id=0x627, product_id=1)
    out = io.StringIO()
    writer = RecordingWriter(out, [info])
    writer.write(RawReport(5_000_000, b"\x01\x00\x00\x00"))
    writer.write(RawReport(6_234_567, b"\x00\xff\x01\x00"))
    lines = [line for line in out.getvalue().splitlines() if not line.startswith("#")]
    assert lines == [
        f"R: {len(MOUSE)} {MOUSE.hex(' ')}",
        "N: QEMU QEMU USB Mouse",
        "I: 3 0627 0001",
        "E: 000000.000000 4 01 00 00 00",
        "E: 000001.234567 4 00 ff 01 00",
    ]


@pytest.mark.parametrize("path", sorted((DATA / "recordings").glob("*.hid")), ids=lambda p: p.stem)
def test_hid_decode_of_hid_tools_reads_what_we_write(path, tmp_path):
    rec = Recording.parse(path)
    ours = tmp_path / "ours.hid"
    ours.write_text(rec.to_text())
    result = subprocess.run([str(HID_DECODE), str(ours)], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "Traceback" not in result.stderr
    # one dump per R: line, each starting with its "# device d:r" banner and the Usage Page item
    assert result.stdout.count("# device 0:") == len(rec.infos)
    assert "Usage Page (Generic Desktop)" in result.stdout
    assert Recording.parse(ours).packed.reports() == rec.packed.reports()


def test_hid_tools_parse_hid_decodes_every_event_we_write(tmp_path):
    from hidtools.cli.parse_hid import parse_hid

    rec = Recording.parse(DATA / "recordings" / "generated-microsoft-optical-mouse-tilt-wheel.hid")
    out = io.StringIO()
    parse_hid(io.StringIO(rec.to_text()), out)
    assert out.getvalue().count("ReportID: 17") + out.getvalue().count("ReportID: 19") == len(rec)


def read_events_independently(path: Path) -> dict[int, list[bytes]]:
    """The simplest reader of the format (strip, D:, E:), for the totals test."""
    device, events = 0, {}
    for line in path.read_text().splitlines():
        line = line.strip()
        if line.startswith("D: "):
            device = int(line[3:])
        elif line.startswith("E: "):
            _, _, length, *hexes = line.split()
            assert len(hexes) == int(length)
            events.setdefault(device, []).append(bytes(int(h, 16) for h in hexes))
    return events


def totals(reports: list[dict], names) -> dict:
    out = {name: 0 for name in names}
    presses, before = {}, set()
    for r in reports:
        for name in names:
            out[name] += r[name]
        for b in set(r["buttons"]) - before:
            presses[b] = presses.get(b, 0) + 1
        before = set(r["buttons"])
    out["presses"] = presses
    return out


@pytest.mark.parametrize("path", sorted((DATA / "recordings").glob("*.hid")), ids=lambda p: p.stem)
def test_recording_totals_match_hid_tools(path):
    rec = Recording.parse(path)
    independent = read_events_independently(path)
    for index, info in rec.infos.items():
        decoder = PointerDecoder(info.report_descriptor)
        oracle = oracle_for(decoder)
        relative = [n for n, a in decoder.axes.items() if a.relative]
        has_button_page = any(c.button and c.usage >> 16 == 0x9 for cs in decoder.controls.values() for c in cs)
        dial_names = [n for n in decoder.axes if n.startswith("dial")]
        ours, theirs = [], []
        for data in rec.packed_for(index).to_list():
            report = decoder.decode(RawReport(0, data))
            if report is None:
                continue
            row = {"buttons": report.buttons, **{n: (report.dials[int(n[4:])] if n.startswith("dial") else getattr(report, n)) for n in relative}}
            ours.append(row)
        for data in independent.get(index, []):
            expected = oracle.decode(data, dial_names, has_button_page)
            if not decoder.controls.get(data[0] if decoder.descriptor.uses_report_ids else 0):
                continue
            theirs.append(expected)
        assert len(ours) == len(theirs)
        assert totals(ours, relative) == totals(theirs, relative)
        if ours:
            assert any(totals(ours, relative)[n] for n in relative) or totals(ours, relative)["presses"]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 10**9), st.binary(min_size=1, max_size=9), st.integers(0, 2)), max_size=40))
def test_round_trip_any_reports(events):
    infos = [DeviceInfo(name=f"dev {i}", report_descriptor=MOUSE, vendor_id=i, product_id=0x10 + i) for i in range(3)]
    devices = [RecordedDevice(i, infos[i], sorted((RawReport(t, d, i) for t, d, dev in events if dev == i), key=lambda r: r.t_us))
               for i in range(3)]
    rec = Recording.from_devices(devices)
    again = Recording.from_text(rec.to_text())
    assert again.infos == rec.infos
    assert again.packed.reports() == rec.packed.reports()
    assert [d.events for d in again.devices] == [d.events for d in devices]


def test_fast_and_line_by_line_readers_agree():
    path = DATA / "recordings" / "generated-elecom-huge-trackball.hid"
    text = path.read_text()
    # a leading space on every E: line sends each one through the line-by-line reader
    slow = Recording.from_text(text.replace("\nE: ", "\n E: "))
    fast = Recording.from_text(text)
    assert slow.packed.reports() == fast.packed.reports() and len(fast) == 400


def test_packed_reports_round_trip():
    reports = [RawReport(1, b"\x01\x02"), RawReport(2, b""), RawReport(3, b"\x03", 1)]
    packed = PackedReports.from_reports(reports)
    assert packed.reports() == reports and packed.data(2) == b"\x03" and len(packed) == 3
