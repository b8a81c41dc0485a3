"""The viewer page in a real browser against the real daemon on the simulator.

Everything is real: ``arcball-hid run`` in its own process on firmware_sim over
a pty, the page served by the daemon's web endpoint, Debian's Chromium driven
by Playwright (tests/helpers/browser.py), pixels read from its screenshots.
One browser and one daemon for the module, so the whole module stays well under
a minute.  Nothing is faked.
"""

from __future__ import annotations

import io
import json
import math
import shutil
import subprocess
import sys
import threading
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest
from helpers.browser import launch, wait_for_js
from helpers.daemon import ROOT, DaemonProcess, poll, short_dir
from PIL import Image

from arcball_hid import arcball, wire

VIEWPORT = {"width": 640, "height": 480}


@pytest.fixture(scope="module")
def daemon():
    workdir = short_dir()
    d = DaemonProcess(workdir, "--device", "sim", "--web", "127.0.0.1:0").start()
    try:
        poll(lambda: all(x["state"] == "connected" for x in d.status()["devices"]), what="devices connected")
        yield d
    finally:
        d.stop()
        shutil.rmtree(workdir, ignore_errors=True)


@pytest.fixture(scope="module")
def browser():
    pw, b = launch()
    try:
        yield b
    finally:
        b.close()
        pw.stop()


@pytest.fixture(scope="module")
def page(daemon, browser):
    p = browser.new_page(viewport=VIEWPORT)
    errors: list[str] = []
    p.on("pageerror", lambda exc: errors.append(str(exc)))
    # The page runs under its own Content-Security-Policy: a violation is a console error.
    p.on("console", lambda msg: errors.append(msg.text) if "Content Security Policy" in msg.text else None)
    p.goto(daemon.status()["web"]["url"])
    wait_for_js(p, "window.arcballView && arcballView.applied && arcballView.status && arcballView.webDevice")
    yield p
    assert errors == []
    p.close()


def show(page, device: str) -> None:
    page.evaluate("d => { arcballView.selected = d; arcballView.applied = null; }", device)
    wait_for_js(page, "d => arcballView.applied && arcballView.applied.device === d", arg=device)


def drag(daemon, phase: str, x: float, y: float, buttons: int = 0) -> None:
    with daemon.client() as c:
        c.request(wire.Drag, phase=phase, x=x, y=y, buttons=buttons, device="web")


def wait_drawn(page, seq: int) -> dict:
    """Until the page has drawn the web device's message ``seq`` (or a later one): that message."""
    wait_for_js(page, "s => arcballView.applied && arcballView.applied.device === 'web' && "
                           "arcballView.drawnSeq >= s", arg=seq)
    return page.evaluate("arcballView.applied")


def screenshot(page) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)


def rgb(hex_colour: str) -> np.ndarray:
    return np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])


def near_colour(img: np.ndarray, xy, colour: str, radius: int = 3, tol: int = 40) -> bool:
    """Is there a pixel within ``tol`` of ``colour`` within ``radius`` pixels of ``xy``?"""
    x, y = round(xy[0]), round(xy[1])
    patch = img[max(0, y - radius):y + radius + 1, max(0, x - radius):x + radius + 1]
    return bool((np.abs(patch - rgb(colour)).max(axis=2) <= tol).any())


def projected(page, points):
    g = page.evaluate("arcballView.geometry")
    return [(g["cx"] + p[0] * g["r"], g["cy"] - p[1] * g["r"]) for p in points]


def away_from(points, others, gap: float = 8.0):
    """The points of ``points`` farther than ``gap`` pixels from every point of ``others``."""
    return [p for p in points if all(math.dist(p, o) > gap for o in others)]


def test_the_corner_shows_each_device_its_state_and_losses_with_a_picker(page):
    rows = page.locator("#devices .dev")
    poll(lambda: rows.count() == 2, what="two device rows")
    text = " ".join(rows.all_inner_texts())
    assert "sim connected" in text and "web connected" in text and "lost 0" in text
    assert page.locator("#picker").is_visible()
    assert sorted(page.evaluate("[...document.querySelectorAll('#picker option')].map(o => o.value)")) == ["sim", "web"]


def test_the_simulated_gesture_turns_the_object(page):
    show(page, "sim")
    before, q0 = screenshot(page), page.evaluate("arcballView.q")
    # The demo gesture drags the ball: wait until the object has turned by 10 degrees.
    wait_for_js(page, "q0 => { const q = arcballView.q; const d = Math.abs(q[0]*q0[0] + q[1]*q0[1] + "
                           "q[2]*q0[2] + q[3]*q0[3]); return 2 * Math.acos(Math.min(1, d)) > 0.17; }", arg=q0,
                           timeout=20000)
    after = screenshot(page)
    g = page.evaluate("arcballView.geometry")
    ys, xs = np.mgrid[0:after.shape[0], 0:after.shape[1]]
    inside = (xs - g["cx"]) ** 2 + (ys - g["cy"]) ** 2 < (0.8 * g["r"]) ** 2
    changed = (np.abs(after - before).max(axis=2) > 40) & inside
    assert changed.sum() > 1500, changed.sum()


def test_the_rubber_band_is_drawn_where_the_message_says(daemon, page):
    show(page, "web")
    drag(daemon, "begin", -0.4, -0.3)
    drag(daemon, "move", 0.5, 0.35)
    with daemon.client() as c:
        state = c.get("web")
    assert state.dragging and state.arc is not None
    msg = wait_drawn(page, state.seq)
    assert msg["arc"] == [list(state.arc[0]), list(state.arc[1])]
    img = screenshot(page)
    colours = page.evaluate("arcballView.colors")
    points = projected(page, arcball.arc_points(*state.arc, 12))
    assert all(near_colour(img, p, colours["rubber"]) for p in points)
    # The same arc mirrored left-right is not drawn in that colour.
    mirrored = projected(page, [(-x, y, z) for x, y, z in arcball.arc_points(*state.arc, 12)[2:-2]])
    assert not any(near_colour(img, p, colours["rubber"]) for p in away_from(mirrored, points, 12))
    drag(daemon, "end", 0.5, 0.35)


def test_the_highlighted_arc_is_the_one_nearest_picks_and_alone_during_the_drag(daemon, page):
    show(page, "web")
    x, y = 0.35, 0.55
    drag(daemon, "hover", x, y, buttons=2)  # button 2 (Shift on the page) arms the view axes
    with daemon.client() as c:
        state = c.get("web")
    assert state.axes == arcball.VIEW_AXES
    picked = arcball.nearest_axis(arcball.map_to_sphere(x, y, (0.0, 0.0), 1.0), arcball.VIEW_AXES)
    assert state.hover == arcball.VIEW_AXES[picked]
    wait_drawn(page, state.seq)
    img = screenshot(page)
    colours = page.evaluate("arcballView.colors")
    arcs = {i: projected(page, arcball.constraint_arc(a, 16)) for i, a in enumerate(arcball.VIEW_AXES)}
    others = [p for i, pts in arcs.items() if i != picked for p in pts]
    mine = away_from(arcs[picked], others)
    assert len(mine) > 10
    assert all(near_colour(img, p, colours["nearest"]) for p in mine)
    for i, pts in arcs.items():
        if i != picked:
            theirs = away_from(pts, arcs[picked])
            assert all(near_colour(img, p, colours["constraint"]) for p in theirs)
            assert not any(near_colour(img, p, colours["nearest"]) for p in theirs)
    # A constrained drag from there: only the chosen arc is left.
    drag(daemon, "begin", x, y, buttons=2)
    drag(daemon, "move", x, y - 0.3, buttons=2)
    with daemon.client() as c:
        state = c.get("web")
    assert state.dragging and state.axis == arcball.VIEW_AXES[picked]
    wait_drawn(page, state.seq)
    img = screenshot(page)
    band = projected(page, arcball.arc_points(*state.arc, 12))  # the rubber band lies on the chosen arc
    for i, pts in arcs.items():
        if i != picked:
            assert not any(near_colour(img, p, colours["constraint"]) for p in away_from(pts, arcs[picked] + band))
    assert all(near_colour(img, p, colours["nearest"]) for p in away_from(mine, band))
    drag(daemon, "end", x, y - 0.3, buttons=2)
    drag(daemon, "hover", x, y, buttons=0)


def test_after_the_drag_the_page_holds_the_daemons_orientation(daemon, page):
    show(page, "web")
    drag(daemon, "begin", 0.1, 0.1)
    drag(daemon, "move", -0.45, 0.5)
    drag(daemon, "end", -0.45, 0.5)
    out = subprocess.run([sys.executable, "-m", "arcball_hid", "ctl", "--socket", str(daemon.socket), "get",
                          "--device", "web"], capture_output=True, text=True, timeout=30, cwd=str(ROOT))
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    wait_drawn(page, got["seq"])
    q = page.evaluate("arcballView.q")  # read back from the three.js object
    assert max(abs(a - b) for a, b in zip(q, got["q"])) < 1e-6
    assert abs(got["q"][0]) < 0.99  # it did turn


def test_a_drag_with_the_pages_mouse_reaches_the_daemon(daemon, page):
    with daemon.client() as c:
        c.reset("web")
        before = c.get("web")
    g = page.evaluate("arcballView.geometry")
    page.mouse.move(g["cx"], g["cy"])
    page.mouse.down()
    page.mouse.move(g["cx"] + 0.6 * g["r"], g["cy"], steps=8)
    page.mouse.up()

    def turned():
        with daemon.client() as c:
            o = c.get("web")
        return o if o.seq > before.seq and not o.dragging else None

    after = poll(turned, what="the page's drag in the daemon")
    assert after.q[2] > 0.2 and abs(after.q[1]) < 1e-9  # a drag to the right turns about +y only
    wait_drawn(page, after.seq)
    assert max(abs(a - b) for a, b in zip(page.evaluate("arcballView.q"), after.q)) < 1e-6


def test_set_from_the_page_is_forbidden_by_default(daemon, page):
    with daemon.client() as c:
        before = c.get("sim").q
    code = page.evaluate("arcballView.client.send({cmd: 'set', q: [0, 1, 0, 0], device: 'sim'})"
                         ".then(() => 'accepted', e => e.code)")
    assert code == "forbidden"
    code = page.evaluate("arcballView.client.send({cmd: 'reset', device: 'sim'}).then(() => 'accepted', e => e.code)")
    assert code == "forbidden"
    with daemon.client() as c:
        assert c.get("sim").q != (0.0, 1.0, 0.0, 0.0) or before == (0.0, 1.0, 0.0, 0.0)
        assert c.status()["server"]["forbidden"] >= 2


OTHER_PAGE = """<!doctype html><script>
const ws = new WebSocket(%s);
ws.onopen = () => { window.result = "open"; };
ws.onclose = () => { window.result = window.result || "refused"; };
</script>"""


def test_a_page_from_another_origin_is_refused(daemon, browser, tmp_path):
    ws_url = daemon.status()["web"]["ws"]
    (tmp_path / "index.html").write_text(OTHER_PAGE % json.dumps(ws_url))
    handler = partial(SimpleHTTPRequestHandler, directory=str(tmp_path))
    other = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=other.serve_forever, daemon=True)
    thread.start()
    refused_before = daemon.status()["web"]["counters"]["refused"]
    p = browser.new_page()
    try:
        p.goto(f"http://127.0.0.1:{other.server_address[1]}/index.html")
        wait_for_js(p, "window.result !== undefined")
        assert p.evaluate("window.result") == "refused"
    finally:
        p.close()
        other.shutdown()
        other.server_close()
    assert daemon.status()["web"]["counters"]["refused"] == refused_before + 1


def test_a_touch_drag_reaches_the_daemon(daemon, page):
    cdp = page.context.new_cdp_session(page)
    cdp.send("Emulation.setTouchEmulationEnabled", {"enabled": True, "maxTouchPoints": 1})
    try:
        with daemon.client() as c:
            c.reset("web")
            before = c.get("web")
        g = page.evaluate("arcballView.geometry")
        x0, y0 = g["cx"], g["cy"]
        # A finger lands at the centre (no hover before it, unlike a mouse) and moves up half a radius.
        cdp.send("Input.dispatchTouchEvent", {"type": "touchStart", "touchPoints": [{"x": x0, "y": y0}]})
        for k in range(1, 9):
            cdp.send("Input.dispatchTouchEvent", {"type": "touchMove",
                                                  "touchPoints": [{"x": x0, "y": y0 - k * 0.5 * g["r"] / 8}]})
        cdp.send("Input.dispatchTouchEvent", {"type": "touchEnd", "touchPoints": []})

        def turned():
            with daemon.client() as c:
                o = c.get("web")
            return o if o.seq > before.seq and not o.dragging else None

        after = poll(turned, what="the touch drag in the daemon")
        assert after.q[1] < -0.1 and abs(after.q[2]) < 1e-9  # up turns the front up: about -x only
    finally:
        cdp.send("Emulation.setTouchEmulationEnabled", {"enabled": False})
        cdp.detach()


def test_the_page_reconnects_when_the_daemon_comes_back(browser):
    workdir = short_dir()
    first = DaemonProcess(workdir, "--device", "sim?gesture=rest", "--web", "127.0.0.1:0").start()
    url = first.status()["web"]["url"]
    port = url.rsplit(":", 1)[1].rstrip("/")
    p = browser.new_page(viewport=VIEWPORT)
    second = None
    try:
        p.goto(url)
        wait_for_js(p, "window.arcballView && arcballView.connected")
        first.stop()
        wait_for_js(p, "!arcballView.connected")
        # The same port again, a new daemon: the page's client finds it by itself (backoff).
        second = DaemonProcess(workdir, "--device", "sim?gesture=rest", "--web", f"127.0.0.1:{port}").start()
        wait_for_js(p, "arcballView.connected && arcballView.client.hello !== null", timeout=30000)
        with second.client() as c:
            c.request(wire.Drag, phase="hover", x=0.1, y=0.1, device="web")
        assert p.evaluate("arcballView.devices") == ["sim", "web"]
    finally:
        p.close()
        first.stop()
        if second is not None:
            second.stop()
        shutil.rmtree(workdir, ignore_errors=True)
