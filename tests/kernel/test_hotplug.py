"""USB unplug and replug under a real kernel (QMP device_del / device_add), in a fresh guest:
the daemon notices, subscribers stay, the device comes back by ``hid:VID:PID`` even on
another node, the orientation carries on, and ten replugs leak no descriptor."""

from __future__ import annotations

import time

from arcball_hid.arcball import quat_angle

from kernel_helpers import (
    MOUSE, SAME_ROTATION_RAD, VID_PID, WAIT_S, devices_by_name, hid_nodes, mouse_ball, mouse_drag, predict,
    wait_devices, wait_orientation, write_config,
)

# docs/hid.md, "Unplug and replug": the kernel fails the pending read as it removes the
# device, and the daemon reports it disconnected at once (no polling); this is the bound
# documented there for a loaded machine (50-100 ms is typical under QEMU's TCG).
NOTICE_BOUND_S = 2.0
IDENTITY = (1.0, 0.0, 0.0, 0.0)
REPLUGS = 10


def state_is(name: str, state: str):
    return lambda devs: devs[name]["state"] == state


def replug_mouse(g, client) -> tuple[float, float]:
    """device_del, wait for the daemon to see it, device_add, wait until it is back.
    Returns (seconds to notice, seconds to reconnect)."""
    t0 = time.monotonic()
    g.qmp.device_del("mouse0")
    wait_devices(client, state_is("m", "disconnected"), "disconnected")
    noticed = time.monotonic() - t0
    t1 = time.monotonic()
    g.device_add("usb-mouse", "mouse0")
    wait_devices(client, state_is("m", "connected"), "connected again")
    return noticed, time.monotonic() - t1


def held_fds(g, pid: int, timeout: float = WAIT_S) -> list[str]:
    """What the daemon holds for good: its descriptors once two listings 0.5 s apart agree
    and no state-file write is in flight (its temp file), not what a moment's work opened."""
    deadline = time.monotonic() + timeout
    last = None
    while True:
        now = sorted(g.fds(pid).values())
        if now == last and not any(path.endswith(".tmp") for path in now):
            return now
        assert time.monotonic() < deadline, f"the daemon's descriptors never settled: {now}"
        last = now
        time.sleep(0.5)


def stream_until(client, q, timeout: float = WAIT_S):
    """Read the subscription until a message carries ``q``."""
    deadline = time.monotonic() + timeout
    for msg in client.messages():
        if msg.device == "m" and quat_angle(msg.q, q) < SAME_ROTATION_RAD:
            return msg
        assert time.monotonic() < deadline, f"the stream never showed {q}; last {msg.q}"


def test_unplug_replug_on_another_node_and_no_leaks(fresh_guests, record_property):
    g = fresh_guests.boot([("usb-mouse", "mouse0"), ("usb-kbd", "kbd0")])
    node_before = hid_nodes(g)[MOUSE].hidraw
    # hid:VID:PID (no serial): the keyboard has the same ids, the pointer usage decides
    client = g.ensure_daemon(["--config", str(write_config(g, "hotplug.toml", {"m": (f"hid:{VID_PID}", "mouse")}))])
    wait_devices(client, state_is("m", "connected"), "connected")
    pid = g.daemon.pid
    client.subscribe(devices=["m"])

    x, y = mouse_drag(g.qmp, "mouse0", [(25, 0)] * 24)
    q1 = predict(IDENTITY, mouse_ball(0, 0), mouse_ball(x, y), wrap=True)
    stream_until(client, q1)

    # Unplug while streaming: motion in flight, the subscriber connected
    for _ in range(5):
        g.qmp.move("mouse0", 3, 0)
    t0 = time.monotonic()
    g.qmp.device_del("mouse0")
    devs = wait_devices(client, state_is("m", "disconnected"), "disconnected")
    noticed = time.monotonic() - t0
    assert noticed < NOTICE_BOUND_S
    # the read that failed, or (status polled after the first retry) the pointer it waits for
    assert "read failed" in devs["m"]["reason"] or "no pointer interface" in devs["m"]["reason"]
    assert quat_angle(client.get("m").q, q1) < SAME_ROTATION_RAD  # kept, on the same connection

    # A keyboard takes the free node first, so the mouse comes back on another number
    g.device_add("usb-kbd", "kbd1")
    wait_for_nodes = time.monotonic() + WAIT_S
    while g.run(["sh", "-c", "ls /sys/class/hidraw | wc -l"])[1].strip() != "2":
        assert time.monotonic() < wait_for_nodes, "the second keyboard did not appear"
        time.sleep(0.2)
    t1 = time.monotonic()
    g.device_add("usb-mouse", "mouse0")
    wait_devices(client, state_is("m", "connected"), "connected again")
    reconnect = time.monotonic() - t1
    node_after = hid_nodes(g)[MOUSE].hidraw
    assert node_after != node_before

    # The orientation carries on from where it was; a new drag starts at the center
    assert quat_angle(client.get("m").q, q1) < SAME_ROTATION_RAD
    x, y = mouse_drag(g.qmp, "mouse0", [(0, -25)] * 24)
    q2 = predict(q1, mouse_ball(0, 0), mouse_ball(x, y), wrap=True)
    stream_until(client, q2)  # and the subscriber that saw the unplug sees it

    fds_before = held_fds(g, pid)
    times = [replug_mouse(g, client) for _ in range(REPLUGS)]
    fds_after = held_fds(g, pid)
    assert fds_after == fds_before
    assert devices_by_name(client)["m"]["transport"]["connects"] == 2 + REPLUGS
    wait_orientation(client, "m", q2)
    for key, value in (("notice_s", noticed), ("reconnect_s", reconnect),
                       ("replug_notice_max_s", max(t[0] for t in times)),
                       ("replug_reconnect_max_s", max(t[1] for t in times)), ("boot_s", g.boot_s)):
        record_property(key, round(value, 3))
    print(f"hotplug: notice {noticed:.3f} s, reconnect {reconnect:.3f} s, nodes {node_before} -> {node_after}; "
          f"{REPLUGS} replugs: notice max {max(t[0] for t in times):.3f} s, "
          f"reconnect max {max(t[1] for t in times):.3f} s; boot {g.boot_s:.1f} s")
