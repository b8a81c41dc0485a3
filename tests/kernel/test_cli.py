"""The command line inside the guest: ``devices``, ``record`` (descriptor, ids, kernel times),
``record`` then ``replay`` on the host, and a daemon with a read-only /tmp."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from arcball_hid.arcball import quat_angle

from guest import VENV_BIN
from kernel_helpers import (
    KEYBOARD, MOUSE, MOUSE_COUNTS_PER_RADIUS, TABLET, WAIT_S, config_toml, mouse_ball, mouse_drag, pointer_daemon,
    predict, tablet_ball, wait_orientation,
)

DESCRIPTORS = Path(__file__).resolve().parent.parent / "data" / "hid" / "descriptors"
IDENTITY = (1.0, 0.0, 0.0, 0.0)


def json_lines(out: str) -> dict[str, dict]:
    """``devices --json`` output (stdout and stderr together) by spec."""
    return {e["spec"]: e for e in (json.loads(line) for line in out.splitlines() if line.startswith("{"))}


def hex_file(name: str) -> bytes:
    lines = (DESCRIPTORS / name).read_text().splitlines()
    return bytes.fromhex("".join(line for line in lines if not line.startswith("#")))


def header(recording: str) -> dict[str, str]:
    """The N:, I: and R: lines of a hid-recorder file."""
    return {line[0]: line[3:] for line in recording.splitlines() if line[:3] in ("N: ", "I: ", "R: ")}


def event_times(text: str) -> list[float]:
    return [float(line.split()[1]) for line in text.splitlines() if line.startswith("E: ")]


def wait_for(what: str, cond, timeout: float = WAIT_S):
    deadline = time.monotonic() + timeout
    while not (value := cond()):
        if time.monotonic() > deadline:
            raise AssertionError(f"not {what} within {timeout:.0f} s")
        time.sleep(0.1)
    return value


def start_recorder(guest, url: str, name: str) -> tuple[int, Path, Path]:
    out, log = guest.share / f"{name}.hid", guest.share / f"{name}.log"
    log.unlink(missing_ok=True)
    pid = guest.cli_spawn(["record", url, "-o", str(out)], log)
    # record says so on stderr once the device is open: from then on every report is kept
    wait_for(f"recording {url}", lambda: log.exists() and "recording" in log.read_text(errors="replace"))
    return pid, out, log


def test_devices_lists_exactly_the_emulated_pointers_with_the_specs_to_pass(shared_guest, nodes):
    rc, out = shared_guest.cli(["devices", "--json"])
    assert rc == 0, out
    shown = json_lines(out)
    m, t = nodes[MOUSE], nodes[TABLET]
    assert set(shown) == {m.hid_spec, t.hid_spec, f"evdev:{m.event}", f"evdev:{t.event}"}
    assert shown[m.hid_spec]["name"] == MOUSE and shown[t.hid_spec]["name"] == TABLET
    assert shown[m.hid_spec]["alternatives"][0] == f"hidraw:{m.hidraw}"
    assert shown[t.hid_spec]["alternatives"][0] == f"hidraw:{t.hidraw}"
    assert shown[m.hid_spec]["pointer"] == "5 buttons, dx, dy, wheel"
    assert shown[t.hid_spec]["pointer"].startswith("3 buttons, x [0..32767]") or "x [0..32767]" in shown[t.hid_spec]["pointer"]
    assert (shown[f"evdev:{m.event}"]["usage"], shown[f"evdev:{t.event}"]["usage"]) == ("mouse", "tablet")
    assert all(e["openable"] for e in shown.values())
    # the keyboard is listed only with --all, and as what it is
    rc, out = shared_guest.cli(["devices", "--all", "--json"])
    assert rc == 0, out
    every = json_lines(out)
    k = nodes[KEYBOARD]
    assert every[k.hid_spec]["usage"] == "keyboard" and every[k.hid_spec]["pointer"] == ""
    assert "no pointer fields" in every[k.hid_spec]["reason"]
    assert every[f"evdev:{k.event}"]["usage"] == "other"


def test_the_descriptor_read_from_sysfs_is_qemus(shared_guest, nodes):
    m, t = nodes[MOUSE], nodes[TABLET]
    for url, node, hexname in ((f"hidraw:{m.hidraw}", m, "qemu-usb-mouse-5button.hex"),
                               (t.hid_spec, t, "qemu-usb-tablet.hex")):
        pid, recording, _ = start_recorder(shared_guest, url, "descriptor")  # the header is written on connect
        shared_guest.kill(pid, signal.SIGINT)
        head = header(recording.read_text())
        size, *octets = head["R"].split()
        assert bytes.fromhex("".join(octets)) == hex_file(hexname) and int(size) == len(hex_file(hexname)), url
        assert head["N"] == node.name
        bus, vendor, product = (int(p, 16) for p in node.hid_id.split(":"))
        assert [int(p, 16) for p in head["I"].split()] == [bus, vendor, product]
        # and sysfs itself says the same (the file the source reads)
        desc = shared_guest.run(["od", "-An", "-v", "-tx1", f"/sys/class/hidraw/{Path(node.hidraw).name}/device/report_descriptor"])[1]
        assert bytes.fromhex("".join(desc.split())) == hex_file(hexname)


def test_a_recorded_drag_replays_on_the_host_to_the_daemons_orientation(shared_guest, nodes, tmp_path):
    client = pointer_daemon(shared_guest, nodes, 1, 0)
    m = nodes[MOUSE]
    client.reset("mh")
    pid, recording, _ = start_recorder(shared_guest, f"hidraw:{m.hidraw}", "drag")
    x, y = mouse_drag(shared_guest.qmp, "mouse0", [(15, -10)] * 30 + [(-5, -20)] * 10)
    daemon_q = wait_orientation(client, "mh", predict(IDENTITY, mouse_ball(0, 0), mouse_ball(x, y), wrap=True))
    wait_for("the release recorded", lambda: recording.read_text().rstrip().endswith(" 00 00 00 00"))
    shared_guest.kill(pid, signal.SIGINT)
    config = tmp_path / "replay.toml"
    config.write_text(config_toml({"drag": (f"replay:{recording}", "mouse")}))
    done = subprocess.run([str(VENV_BIN / "arcball-hid"), "replay", str(recording), "--final", "--config", str(config)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    replayed = json.loads(done.stdout.splitlines()[-1])["q"]
    assert quat_angle(replayed, daemon_q) < 1e-9
    assert sum(1 for line in recording.read_text().splitlines() if line.startswith("E: ")) >= 40
    assert MOUSE_COUNTS_PER_RADIUS == 2000  # the replay config and the daemon's are the same text


def test_evdev_report_times_are_the_kernels_event_times(shared_guest, nodes):
    # The recorder reads one frame, is stopped, the tablet drags, and it runs again only
    # GAP_S later: reports stamped when read would all sit after the gap; the kernel's
    # times sit where the moves were.  Each move is waited for through the daemon's hidraw
    # reader (the same URB feeds evdev), so QEMU never merges two of them into one report.
    gap_s = 2.0
    client = pointer_daemon(shared_guest, nodes, 1, 0)  # the tablet's evdev node is not grabbed here
    t = nodes[TABLET]
    pid, recording, _ = start_recorder(shared_guest, f"evdev:{t.event}?grab=0", "evtimes")
    qmp = shared_guest.qmp
    client.reset("th")
    path = [(1000 + 500 * i, 1000) for i in range(6)]
    qmp.move_abs("tablet0", *path[0])
    t0 = time.monotonic()
    wait_for("the first frame recorded", lambda: len(event_times(recording.read_text())) >= 1)
    shared_guest.agent("signal", pid=pid, sig=int(signal.SIGSTOP))
    qmp.press("tablet0")
    for x, y in path[1:]:
        qmp.move_abs("tablet0", x, y)
        wait_orientation(client, "th", predict(IDENTITY, tablet_ball(*path[0]), tablet_ball(x, y), wrap=False))
    qmp.release("tablet0")
    t_moved = time.monotonic()
    time.sleep(gap_s)  # the gap the timestamps must not contain (not a wait for a condition)
    shared_guest.agent("signal", pid=pid, sig=int(signal.SIGCONT))
    frames = 1 + 1 + 5 + 1  # first position, press, five moves, release
    times = wait_for(f"{frames} frames recorded",
                     lambda: (e := event_times(recording.read_text())) and len(e) >= frames and e)
    shared_guest.kill(pid, signal.SIGINT)
    assert times == sorted(times) and len(set(times)) == len(times)
    span = times[frames - 1] - times[0]
    assert span < (t_moved - t0) + gap_s / 2, (times, t_moved - t0)


def test_a_read_only_tmp_without_tmpdir(shared_guest, nodes):
    # The guest's /tmp is the host's, shared read-only; every daemon here runs without TMPDIR.
    rc, _, err = shared_guest.run(["touch", "/tmp/arcball-hid-probe"])
    assert rc != 0 and "Read-only file system" in err
    # Started the same way, without TMPDIR (the refusal below shows that took), with --socket: it serves
    client = pointer_daemon(shared_guest, nodes, 1, 0)
    assert client.status()["listening"] == ["unix:/run/ab/ab.sock"]
    # No socket path at all: a message, not a traceback
    # (tempfile's last resort is the working directory: / is the read-only share too)
    rc, out = shared_guest.cli(["run", "--device", f"hidraw:{nodes[MOUSE].hidraw}", "--state", "/run/ab/x.json",
                                "--duration", "1"], unset=["TMPDIR", "XDG_RUNTIME_DIR", "ARCBALL_HID_SOCKET"], cwd="/")
    assert rc == 1 and "arcball-hid: no socket path" in out and "--socket" in out, out
    assert "Traceback" not in out
