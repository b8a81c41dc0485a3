"""Generate ``.hid`` recordings with E: lines from real descriptors (tests/data/hid/recordings/generated-*).

Reports are packed field by field from **hid-tools'** view of the descriptor
(its HidField start bits and sizes), not from ours, so the recordings are an
independent input for the totals test.  Motion is a seeded random walk of
small steps, buttons are pressed and released now and then.

Regenerate with ``.venv/bin/python tests/devices/generate.py`` (deterministic).
"""

from __future__ import annotations

import io
import random
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from devices import DATA, load_hex  # noqa: E402
from devices.oracle import oracle_descriptor  # noqa: E402

from arcball_hid.hidspec.fields import insert  # noqa: E402
from arcball_hid.hidspec.recording import RecordingWriter  # noqa: E402
from arcball_hid.reports import DeviceInfo, RawReport  # noqa: E402

GENERATED = {
    # file stem -> (descriptor file stem, number of events)
    "generated-microsoft-optical-mouse-tilt-wheel": ("microsoft-optical-mouse-tilt-wheel", 400),
    "generated-microsoft-2.4ghz-transceiver-v9-mouse": ("microsoft-2.4ghz-transceiver-v9-mouse", 400),
    "generated-elecom-huge-trackball": ("elecom-huge-trackball", 400),
    "generated-kensington-expert-mouse-pro-trackball": ("kensington-expert-mouse-pro-trackball", 300),
    "generated-qemu-usb-tablet": ("qemu-usb-tablet", 300),
    "generated-3dconnexion-spacemouse-compact": ("3dconnexion-spacemouse-compact", 300),
}


def info_for(stem: str) -> DeviceInfo:
    data, meta = load_hex(DATA / "descriptors" / f"{stem}.hex")
    device = meta.get("device", stem)
    match = re.search(r"USB ([0-9a-fA-F]{4}):([0-9a-fA-F]{4})", device)
    vid, pid = (match.group(1), match.group(2)) if match else ("0", "0")
    return DeviceInfo(name=device.split(" (")[0], report_descriptor=data, vendor_id=int(vid, 16), product_id=int(pid, 16))


def reports_for(info: DeviceInfo, count: int, seed: str, device: int = 0, t0: int = 0) -> list[RawReport]:
    rdesc = oracle_descriptor(info.report_descriptor)
    rng = random.Random(seed)
    reports = list(rdesc.input_reports.values())
    pressed: dict[int, int] = {}
    out = []
    t = t0
    for _ in range(count):
        report = rng.choice(reports)
        buf = bytearray(report.size)
        if report.numbered:
            buf[0] = report.report_ID
        for f in report.fields:
            if f.type & 0x1 or not f.type & 0x2 or f.size == 0:
                continue
            key = (report.report_ID, f.start)
            if f.logical_min == 0 and f.logical_max == 1:  # a button-like bit
                if rng.random() < 0.08:
                    pressed[key] = 1 - pressed.get(key, 0)
                value = pressed.get(key, 0)
            elif f.type & 0x4:  # relative: a small step
                value = max(f.logical_min, min(f.logical_max, rng.randint(-20, 20)))
            else:
                value = rng.randint(f.logical_min, max(f.logical_min, min(f.logical_max, f.logical_min + 5000)))
            insert(buf, f.start, f.size, value)
        t += rng.choice((1000, 1000, 2000, 8000))
        out.append(RawReport(t, bytes(buf), device))
    return out


def generate(directory: Path) -> list[Path]:
    written = []
    for stem, (descriptor, count) in GENERATED.items():
        info = info_for(descriptor)
        out = io.StringIO()
        writer = RecordingWriter(out, [info])
        for report in reports_for(info, count, stem):
            writer.write(report)
        path = directory / f"{stem}.hid"
        path.write_text(f"# source: written by tests/devices/generate.py from descriptors/{descriptor}.hex\n" + out.getvalue())
        written.append(path)
    # one multi-device file: a trackball and a tablet interleaved
    infos = [info_for("kensington-slimblade-trackball"), info_for("qemu-usb-tablet")]
    events = reports_for(infos[0], 150, "multi-0", 0) + reports_for(infos[1], 150, "multi-1", 1, t0=500)
    events.sort(key=lambda r: r.t_us)
    out = io.StringIO()
    writer = RecordingWriter(out, infos)
    for report in events:
        writer.write(report)
    path = directory / "generated-multi-slimblade-and-tablet.hid"
    path.write_text("# source: written by tests/devices/generate.py (two devices, D: lines)\n" + out.getvalue())
    written.append(path)
    return written


if __name__ == "__main__":
    for p in generate(DATA / "recordings"):
        print(p)
