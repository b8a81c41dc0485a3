"""hidraw:, hid: and evdev: on QEMU's usb-mouse and usb-tablet under a real kernel.

One daemon in the shared guest reads each device three ways at once (the
hidraw node, the same node found through hidapi's enumeration, and the evdev
node), and the keyboard two ways; a QMP drag must turn all three readers of a
device by what the Arcball predicts.  The daemon runs twice: once with the
mouse's evdev node grabbed and the tablet's not, once the other way round.
"""

from __future__ import annotations

import pytest

from kernel_helpers import (
    MOUSE, MOUSE_READERS, TABLET, TABLET_READERS, devices_by_name, mouse_ball, mouse_drag,
    pointer_daemon, predict, same_rotation, tablet_ball, tablet_drag, wait_orientation,
)

IDENTITY = (1.0, 0.0, 0.0, 0.0)


@pytest.fixture(scope="module", params=[(1, 0), (0, 1)], ids=["mouse-grabbed", "tablet-grabbed"])
def pointers(request, shared_guest, nodes):
    return pointer_daemon(shared_guest, nodes, *request.param)


def test_a_mouse_drag_turns_every_reader_as_the_arcball_predicts(shared_guest, pointers):
    for name in MOUSE_READERS:
        pointers.reset(name)  # identity, cursor at the center
    steps = [(20, 5)] * 30 + [(10, -15)] * 10  # within one radius (2000 counts): no wrap
    x, y = mouse_drag(shared_guest.qmp, "mouse0", steps)
    expected = predict(IDENTITY, mouse_ball(0, 0), mouse_ball(x, y), wrap=True)
    got = {name: wait_orientation(pointers, name, expected) for name in MOUSE_READERS}
    assert got["mh"][2] > 0.2  # a real turn about +y (dragged right), not a no-op that matched
    # hidraw, hidapi and evdev read one device: the same orientation
    assert same_rotation(got["mh"], got["mi"], got["me"])


def test_a_tablet_drag_turns_every_reader_as_the_arcball_predicts(shared_guest, pointers):
    for name in TABLET_READERS:
        pointers.reset(name)
    path = [(16000 + 300 * i, 17000 - 200 * i) for i in range(21)]
    tablet_drag(shared_guest.qmp, "tablet0", path)
    expected = predict(IDENTITY, tablet_ball(*path[0]), tablet_ball(*path[-1]), wrap=False)
    got = {name: wait_orientation(pointers, name, expected) for name in TABLET_READERS}
    assert got["th"][2] > 0.1 and got["th"][1] < -0.05  # right about +y, up about -x
    assert same_rotation(got["th"], got["ti"], got["te"])


def test_hid_reads_the_hidraw_node_that_hidapi_enumerates(shared_guest, pointers, nodes):
    # hidapi's hidraw backend names the node; the source then reads it itself: the daemon
    # holds each pointer's node twice (hidraw: and hid:), and no libusb device file.
    held = list(shared_guest.fds(shared_guest.daemon.pid).values())
    for node in (nodes[MOUSE], nodes[TABLET]):
        assert held.count(node.hidraw) == 2, held
    assert not [path for path in held if path.startswith("/dev/bus/usb")]


def test_ids_and_names_are_the_uevents(pointers, nodes):
    devices = devices_by_name(pointers)
    for node, names in ((nodes[MOUSE], MOUSE_READERS), (nodes[TABLET], TABLET_READERS)):
        bus, vendor, product = (int(p, 16) for p in node.hid_id.split(":"))
        for name in names:
            info = devices[name]["info"]
            assert (info["name"], info["bus"], info["vendor_id"], info["product_id"]) == \
                (node.name, bus, vendor, product), name


def test_the_keyboard_is_refused_clearly(pointers):
    devices = devices_by_name(pointers)
    # hidraw: the kernel's keyboard descriptor has no pointer usage; the daemon names what it found
    assert devices["kh"]["state"] == "unusable"
    assert "no usable pointer fields" in devices["kh"]["reason"]
    assert "Keyboard" in devices["kh"]["reason"] or "0x7" in devices["kh"]["reason"] or "report" in devices["kh"]["reason"]
    # evdev: the node has keys only
    assert devices["ke"]["state"] == "disconnected"
    assert "no relative or absolute axes" in devices["ke"]["reason"]
