"""The OpenTrack output: known rotations about each axis -> opentrack's yaw/pitch/roll,
and the real daemon's 48-byte datagrams decoded by a UDP receiver on loopback."""

from __future__ import annotations

import math
import socket
import struct

import pytest

from arcball_hid.errors import OutputError
from arcball_hid.outputs import open_output
from arcball_hid.outputs.opentrack import datagram_for, pose_degrees
from arcball_hid.quaternion import quat_to_matrix
from arcball_hid.reports import Orientation
from helpers.daemon import DaemonProcess, short_dir


def about(axis, deg):
    h = math.radians(deg) / 2
    return (math.cos(h), *(c * math.sin(h) for c in axis))


@pytest.mark.parametrize("deg", [-150, -60, -10, 10, 45, 80, 170])
def test_known_rotations_about_each_axis(deg):
    # The head looks along -z (an OpenVR headset in the same x-right, y-up frame): turning it
    # right is a rotation about -y, looking up one about +x, rolling counter-clockwise (seen
    # from behind) one about +z.
    assert pose_degrees(about((0, -1, 0), deg)) == pytest.approx((deg, 0, 0), abs=1e-9)
    if abs(deg) < 90:  # pitch is atan2: all of -180..180 about x; asin for roll: -90..90
        assert pose_degrees(about((0, 0, 1), deg)) == pytest.approx((0, 0, deg), abs=1e-9)
    assert pose_degrees(about((1, 0, 0), deg)) == pytest.approx((0, deg, 0), abs=1e-9)


def test_the_angles_rebuild_the_rotation_as_opentrack_composes_them():
    # opentrack (compat/euler.cpp) composes yaw, then pitch, then roll about the head's axes:
    # R = Ry(-yaw) Rx(pitch) Rz(roll) in our frame.  Check a mixed rotation round-trips.
    q = (0.8, 0.2, -0.4, 0.1)
    n = math.sqrt(sum(c * c for c in q))
    q = tuple(c / n for c in q)
    yaw, pitch, roll = (math.radians(a) for a in pose_degrees(q))

    def mul(a, b):
        return [[sum(a[i][k] * b[k][j] for k in range(3)) for j in range(3)] for i in range(3)]

    ry = quat_to_matrix(about((0, -1, 0), math.degrees(yaw)))
    rx = quat_to_matrix(about((1, 0, 0), math.degrees(pitch)))
    rz = quat_to_matrix(about((0, 0, 1), math.degrees(roll)))
    got = mul(mul(ry, rx), rz)
    want = quat_to_matrix(q)
    assert [v for row in got for v in row] == pytest.approx([v for row in want for v in row], abs=1e-9)


def test_the_datagram_is_six_little_endian_doubles():
    data = datagram_for(Orientation(t_us=0, device="d", q=about((1, 0, 0), 30)))
    assert len(data) == 48
    assert struct.unpack("<6d", data) == pytest.approx((0, 0, 0, 0, 30, 0), abs=1e-9)


def test_url_checks():
    assert open_output("opentrack://127.0.0.1").parts.port is None  # 4242 when opened
    for url, why in [("opentrack://", "needs a host"), ("opentrack://h/x", "takes no path"),
                     ("opentrack://h:70000", "bad port")]:
        with pytest.raises(OutputError, match=why):
            open_output(url)


def test_the_daemon_sends_poses_a_udp_receiver_decodes():
    rx_moving = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx_still = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with rx_moving, rx_still:
        for rx in (rx_moving, rx_still):
            rx.bind(("127.0.0.1", 0))
            rx.settimeout(10)
        w = short_dir()
        # Device "a" lies still (publishes nothing by itself), "b" circles.  The first output
        # names "a"; the second takes the first device that publishes: "b".
        d = DaemonProcess(w, "--device", "a=sim?gesture=rest&rate=125", "--device", "b=sim?gesture=circle&rate=250",
                          "--output", f"opentrack://127.0.0.1:{rx_still.getsockname()[1]}?device=a&rate=100",
                          "--output", f"opentrack://127.0.0.1:{rx_moving.getsockname()[1]}?rate=100").start()
        try:
            poses = []
            for _ in range(30):
                data = rx_moving.recv(1024)
                assert len(data) == 48
                poses.append(struct.unpack("<6d", data))
            with d.client() as c:
                c.set(about((0, -1, 0), 25), device="a")  # 25 degrees to the right
            assert struct.unpack("<6d", rx_still.recv(1024)) == pytest.approx((0, 0, 0, 25, 0, 0), abs=1e-6)
            still, moving = d.status()["outputs"]
            assert (still["device"], moving["device"]) == ("a", "b")
            assert moving["connected"] and moving["counters"]["sent"] >= 30
        finally:
            d.stop()
    assert all(p[:3] == (0.0, 0.0, 0.0) for p in poses)
    assert all(-180 <= v <= 180 for p in poses for v in p[3:])
    assert len(set(poses)) > 1  # the circle moves
