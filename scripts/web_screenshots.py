"""Regenerate the viewer page's screenshots in docs/img/ (the README and docs/web.md show them).

    .venv/bin/python scripts/web_screenshots.py

Runs the real daemon (simulator + the page's web device) and the system
Chromium as the browser tests do (tests/helpers), puts the web device into
each state by ``drag`` commands on the Unix socket, and saves one PNG per state.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from arcball_hid import wire  # noqa: E402
from helpers.browser import launch, wait_for_js  # noqa: E402
from helpers.daemon import DaemonProcess, poll, short_dir  # noqa: E402

OUT = ROOT / "docs" / "img"
VIEWPORT = {"width": 480, "height": 360}


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    workdir = short_dir()
    daemon = DaemonProcess(workdir, "--device", "sim", "--web", "127.0.0.1:0").start()
    pw = browser = None
    try:
        poll(lambda: all(x["state"] == "connected" for x in daemon.status()["devices"]), what="devices")
        pw, browser = launch()
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(daemon.status()["web"]["url"])
        wait_for_js(page, "window.arcballView && arcballView.applied && arcballView.status")

        def drag(phase: str, x: float, y: float, buttons: int = 0) -> None:
            with daemon.client() as c:
                c.request(wire.Drag, phase=phase, x=x, y=y, buttons=buttons, device="web")

        def shot(name: str) -> None:
            with daemon.client() as c:
                seq = c.get("web").seq
            wait_for_js(page, "s => arcballView.applied && arcballView.applied.device === 'web' && "
                                   "arcballView.drawnSeq >= s", arg=seq)
            page.screenshot(path=str(OUT / name))
            print(OUT / name)

        page.evaluate("arcballView.selected = 'web'")
        # 1. a free drag: the rubber band (orange) and the orientation arc (purple)
        drag("begin", -0.35, -0.25)
        drag("move", 0.45, 0.3)
        shot("web-drag.png")
        drag("end", 0.45, 0.3)
        # 2. the view axes armed (Shift): the nearest arc highlighted before the press
        drag("hover", 0.35, 0.55, buttons=2)
        shot("web-constraint-armed.png")
        # 3. the constrained drag: only the chosen arc is left
        drag("begin", 0.35, 0.55, buttons=2)
        drag("move", 0.3, 0.1, buttons=2)
        shot("web-constraint-drag.png")
        drag("end", 0.3, 0.1, buttons=2)
        drag("hover", 0.0, 0.0)
        # 4. the simulator's trackball playing its gesture, with the device corner
        page.evaluate("arcballView.selected = 'sim'; arcballView.applied = null")
        wait_for_js(page, "arcballView.applied && arcballView.applied.device === 'sim' && "
                               "arcballView.applied.dragging")
        page.screenshot(path=str(OUT / "web-sim.png"))
        print(OUT / "web-sim.png")
    finally:
        if browser is not None:
            browser.close()
        if pw is not None:
            pw.stop()
        daemon.stop()
        shutil.rmtree(workdir, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
