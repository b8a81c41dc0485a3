"""What the kernel tests share: the guest's nodes, daemon configs, predictions, waiting.

Predictions use the project's Arcball alone (``arcball_hid.arcball``), fed the
positions the pipeline would reach from the counts QEMU was told to send, in
the frames ``docs/arcball.md`` gives (HID y grows downward, the ball's upward;
a relative cursor starts at the center after ``reset``; a tablet's position is
its value minus the middle of the logical range, over half the shorter side).
The daemon runs with the filter off, so the position is the exact sum.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from arcball_hid.arcball import Arcball, quat_angle
from arcball_hid.client import Client

VID_PID = "0627:0001"  # every QEMU USB HID device has these ids; the serial (HID_UNIQ) tells them apart
MOUSE_COUNTS_PER_RADIUS = 2000
TABLET_MID = 0x7FFF // 2  # the tracker's middle of the logical range 0..32767
TABLET_COUNTS_PER_RADIUS = 0x7FFF / 2  # half the shorter side (physical range = logical)
SAME_ROTATION_RAD = 1e-6  # the daemon publishes q to 12 decimals; the math is the same
IDENTITY_Q = (1.0, 0.0, 0.0, 0.0)
WAIT_S = 60.0  # generous: the guest shares two cores with other test runs


@dataclass(frozen=True)
class HidNode:
    """One HID device in the guest, from sysfs."""

    name: str  # HID_NAME
    hidraw: str  # /dev/hidrawN
    event: str  # /dev/input/eventN
    uniq: str  # HID_UNIQ: hidapi's serial number
    hid_id: str  # HID_ID: bus:vendor:product

    @property
    def hid_spec(self) -> str:
        return f"hid:{VID_PID}:{self.uniq}"


LIST_NODES = r"""
for d in /sys/class/hidraw/hidraw*; do
  echo "hidraw $(basename $d)"; cat $d/device/uevent
  for e in $d/device/input/input*/event*; do [ -e "$e" ] && echo "event $(basename $e)"; done
done
"""


def hid_nodes(guest) -> dict[str, HidNode]:
    """HID_NAME -> its hidraw and event nodes, read from the guest's sysfs now."""
    rc, out, err = guest.run(["sh", "-c", LIST_NODES])
    assert rc == 0, err
    found, cur = {}, {}
    for line in out.splitlines() + ["hidraw END"]:
        key, _, value = line.partition(" ") if line.startswith(("hidraw ", "event ")) else line.partition("=")
        if key == "hidraw":
            if cur:
                found[cur["HID_NAME"]] = HidNode(cur["HID_NAME"], f"/dev/{cur['hidraw']}",
                                                 f"/dev/input/{cur.get('event', '')}", cur.get("HID_UNIQ", ""),
                                                 cur.get("HID_ID", ""))
            cur = {"hidraw": value}
        elif key == "event":
            cur["event"] = value
        else:
            cur[key] = value
    return found


MOUSE, TABLET, KEYBOARD = "QEMU QEMU USB Mouse", "QEMU QEMU USB Tablet", "QEMU QEMU USB Keyboard"


def config_toml(devices: dict[str, tuple[str, str]]) -> str:
    """A daemon config: name -> (url, profile), with the filter off (the exact position)."""
    out = []
    for name, (url, profile) in devices.items():
        out += ["[[device]]", f'name = "{name}"', f'url = "{url}"', f'profile = "{profile}"']
        if profile == "mouse":
            out += [f"counts_per_radius = {MOUSE_COUNTS_PER_RADIUS}", "wrap = true"]
        out += ["[device.filter]", "enabled = false", "dead_band = 0", ""]
    return "\n".join(out)


def write_config(guest, name: str, devices: dict[str, tuple[str, str]]) -> Path:
    path = guest.share / name
    path.write_text(config_toml(devices))
    return path


# -- predictions -------------------------------------------------------------------

def mouse_ball(x_counts: int, y_counts: int) -> tuple[float, float]:
    return x_counts / MOUSE_COUNTS_PER_RADIUS, -y_counts / MOUSE_COUNTS_PER_RADIUS


def tablet_ball(x: int, y: int) -> tuple[float, float]:
    return (x - TABLET_MID) / TABLET_COUNTS_PER_RADIUS, -(y - TABLET_MID) / TABLET_COUNTS_PER_RADIUS


def predict(q0, start: tuple[float, float], end: tuple[float, float], *, wrap: bool):
    """The orientation after one drag from ``start`` to ``end`` (ball units), from ``q0``."""
    ball = Arcball(orientation=q0, wrap=wrap)
    ball.begin(*start)
    ball.drag(*end)
    return ball.end()


# -- driving and waiting ------------------------------------------------------------

def mouse_drag(qmp, qom_id: str, steps: list[tuple[int, int]]) -> tuple[int, int]:
    """Hold the left button, move by each step, release.  Returns the counts moved."""
    qmp.press(qom_id)
    for dx, dy in steps:
        qmp.move(qom_id, dx, dy)
    qmp.release(qom_id)
    return sum(s[0] for s in steps), sum(s[1] for s in steps)


def tablet_drag(qmp, qom_id: str, path: list[tuple[int, int]]) -> None:
    """Pen to the first position, down, along the path, up at the last position."""
    qmp.move_abs(qom_id, *path[0])
    qmp.press(qom_id)
    for x, y in path[1:]:
        qmp.move_abs(qom_id, x, y)
    qmp.release(qom_id)


def devices_by_name(client: Client) -> dict[str, dict]:
    return {d["name"]: d for d in client.status()["devices"]}


def wait_devices(client: Client, pred, what: str, timeout: float = WAIT_S) -> dict[str, dict]:
    """Poll ``status`` until ``pred(devices_by_name)``; fail with the last status."""
    deadline = time.monotonic() + timeout
    while True:
        devs = devices_by_name(client)
        if pred(devs):
            return devs
        if time.monotonic() > deadline:
            summary = {n: (d["state"], d.get("reason", "")) for n, d in devs.items()}
            raise AssertionError(f"not {what} within {timeout:.0f} s: {summary}")
        time.sleep(0.2)


def wait_connected(client: Client, names, timeout: float = WAIT_S) -> dict[str, dict]:
    names = list(names)
    return wait_devices(client, lambda d: all(d[n]["state"] == "connected" for n in names),
                        f"connected: {names}", timeout)


def same_rotation(*qs) -> bool:
    """All within SAME_ROTATION_RAD of the first (readers of one device may take the daemon's
    row or batch path, equal to the last bits only when no backlog built up)."""
    return all(quat_angle(qs[0], q) < SAME_ROTATION_RAD for q in qs[1:])


def wait_orientation(client: Client, device: str, q, timeout: float = WAIT_S) -> tuple:
    """Poll ``get`` until the device's orientation is ``q``; fail with how far it is."""
    deadline = time.monotonic() + timeout
    while True:
        got = tuple(client.get(device).q)
        if quat_angle(got, q) < SAME_ROTATION_RAD:
            return got
        if time.monotonic() > deadline:
            raise AssertionError(f"{device}: orientation {got}, expected {tuple(q)} "
                                 f"({quat_angle(got, q):.3g} rad apart) after {timeout:.0f} s")
        time.sleep(0.1)


MOUSE_READERS, TABLET_READERS = ("mh", "mi", "me"), ("th", "ti", "te")


def pointer_daemon(guest, nodes: dict[str, HidNode], mouse_grab: int, tablet_grab: int) -> Client:
    """A client of the shared guest's daemon that reads the mouse and the tablet three ways
    each (hidraw node, hid: through hidapi, evdev node) and the keyboard two ways."""
    m, t, k = nodes[MOUSE], nodes[TABLET], nodes[KEYBOARD]
    config = write_config(guest, f"pointers-{mouse_grab}{tablet_grab}.toml", {
        "mh": (f"hidraw:{m.hidraw}", "mouse"), "mi": (m.hid_spec, "mouse"),
        "me": (f"evdev:{m.event}?grab={mouse_grab}", "mouse"),
        "th": (f"hidraw:{t.hidraw}", "tablet"), "ti": (t.hid_spec, "tablet"),
        "te": (f"evdev:{t.event}?grab={tablet_grab}", "tablet"),
        "kh": (f"hidraw:{k.hidraw}", "mouse"), "ke": (f"evdev:{k.event}?grab=0", "mouse"),
    })
    client = guest.ensure_daemon(["--config", str(config)])
    wait_connected(client, MOUSE_READERS + TABLET_READERS)
    return client
