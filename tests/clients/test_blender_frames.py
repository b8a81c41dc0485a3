"""The add-on's pure parts without Blender: the frame conversion and the non-blocking stream.

``frames.py`` and ``stream.py`` import no bpy, so they run here on plain Python
(the add-on itself in real Blender is ``test_blender_addon.py``, ``-m blender``).
"""

from __future__ import annotations

import importlib.util
import math
import shutil
import sys
from pathlib import Path

import pytest

from helpers.daemon import DaemonProcess, poll, short_dir

ADDON = Path(__file__).resolve().parents[2] / "clients" / "blender" / "arcball_hid_blender"


def load(name):
    spec = importlib.util.spec_from_file_location(f"abh_blender_{name}", ADDON / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


frames = load("frames")
stream = load("stream")


def about(axis, deg):
    h = math.radians(deg) / 2
    return (math.cos(h), *(a * math.sin(h) for a in axis))


def rotate(q, v):
    p = frames.mul(frames.mul(q, (0.0, *v)), frames.conj(q))
    return p[1:]


@pytest.mark.parametrize("ours, blenders", [((1, 0, 0), (1, 0, 0)), ((0, 1, 0), (0, 0, 1)), ((0, 0, 1), (0, -1, 0))])
def test_a_turn_about_each_of_our_axes_is_a_turn_about_the_blender_axis_it_shows_as_in_front_view(ours, blenders):
    """Front view: screen right = +X, up = +Z, toward the viewer = -Y."""
    assert frames.to_world(about(ours, 30)) == pytest.approx(about(blenders, 30), abs=1e-12)
    assert rotate(frames.FRONT, ours) == pytest.approx(blenders, abs=1e-12)


def test_absolute_is_the_device_times_the_engage_offset_and_relative_turns_in_body_axes():
    q0, rot0 = about((0, 1, 0), 20), about((0, 0, 1), 45)
    assert frames.object_rotation(q0, q0, rot0, "ABSOLUTE") == pytest.approx(rot0)  # no jump at engage
    q = frames.mul(about((1, 0, 0), 10), q0)
    # The device turned 10 degrees about our x (the screen's): the object turns about Blender's X.
    got = frames.object_rotation(q, q0, rot0, "ABSOLUTE")
    assert frames.mul(got, frames.conj(rot0)) == pytest.approx(about((1, 0, 0), 10), abs=1e-12)
    rel = frames.object_rotation(q, q0, rot0, "RELATIVE")
    assert rel == pytest.approx(frames.mul(rot0, frames.mul(frames.conj(q0), q)), abs=1e-12)


def test_the_view_turns_so_the_scene_turns_as_the_device_does_on_screen():
    v0 = about((0.3 / 0.7071067811865476, 0.4 / 0.7071067811865476, 0.5 / 0.7071067811865476), 70)  # a view (view -> world)
    q0, q = about((0, 1, 0), 5), about((0, 1, 0), 35)
    v = frames.view_rotation(q, q0, v0)
    point_world = (0.2, -0.7, 1.1)
    before = rotate(frames.conj(v0), point_world)  # the point in view coordinates
    after = rotate(frames.conj(v), point_world)
    assert after == pytest.approx(rotate(about((0, 1, 0), 30), before), abs=1e-12)


def test_the_stream_follows_the_real_daemon_and_notices_when_it_goes():
    workdir = short_dir()
    daemon = DaemonProcess(workdir, "--device", "ball=sim?gesture=rest").start()
    try:
        s = stream.Stream(str(daemon.socket))
        s.connect()
        poll(lambda: s.poll() and "ball" in s.latest, what="the first state")
        assert s.devices == ["ball"]
        with daemon.client() as c:
            seq = c.set((0.0, 1.0, 0.0, 0.0), device="ball").seq
        poll(lambda: s.poll() and s.latest["ball"].seq >= seq, what="the set")
        assert s.latest["ball"].q == (0.0, 1.0, 0.0, 0.0)
        s._feed(b'not json\n{"type":"orientation","device":"x","seq":1,"t":0,"q":[1,0]}\n[1]\n')
        assert s.bad_lines == 3
        daemon.stop()
        poll(lambda: not s.poll(), what="the end of the connection")
        assert not s.connected
    finally:
        daemon.stop()
        shutil.rmtree(workdir, ignore_errors=True)


def test_the_socket_path_is_the_daemons():
    from arcball_hid.paths import default_socket_path

    for env in ({"ARCBALL_HID_SOCKET": "/x/y.sock"}, {"XDG_RUNTIME_DIR": "/run/user/7"}, {}):
        assert stream.default_socket_path(env) == str(default_socket_path(env))
