"""The system Chromium, driven by Playwright, for the viewer page's tests (not collected).

Debian's ``chromium`` (/usr/bin/chromium, installed by scripts/install-test-deps.sh)
is the browser; Playwright's own browser download is never used.  WebGL runs on
SwiftShader (software GL): the machine has no GPU.  In CI (``CI`` set) a browser
that cannot start fails the test, naming the package; elsewhere the test is
skipped with that reason.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

CHROMIUM = os.environ.get("ARCBALL_HID_CHROMIUM", "/usr/bin/chromium")
ARGS = [
    "--no-sandbox",  # tests run as root in containers, where Chromium's sandbox cannot start
    "--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--no-first-run", "--disable-quic",
    # A page whose tab is in the background still draws: the tests read its frames.
    "--disable-background-timer-throttling", "--disable-renderer-backgrounding",
    "--disable-backgrounding-occluded-windows",
]


def unavailable(reason: str):
    """Fail in CI, skip elsewhere, naming what is missing."""
    message = f"{reason} (the Debian package 'chromium': sh scripts/install-test-deps.sh)"
    if os.environ.get("CI"):
        pytest.fail(message)
    pytest.skip(f"{message}; skipped outside CI only")


def launch():
    """(playwright, browser) for the system Chromium, or fail/skip as above."""
    if not Path(CHROMIUM).exists():
        unavailable(f"{CHROMIUM} not found")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        unavailable("the playwright package is not installed (pip install -e '.[dev]')")
    pw = sync_playwright().start()
    try:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
    except Exception as exc:  # Playwright raises its own Error for a browser that will not start
        pw.stop()
        unavailable(f"Chromium would not start: {exc}")
    return pw, browser


def wait_for_js(page, expression: str, arg=None, timeout: float = 30000) -> None:
    """Until ``page.evaluate(expression, arg)`` is truthy (``timeout`` in ms, as Playwright's).

    Not ``page.wait_for_function``: its polling turns the string into code inside
    the page, which the viewer page's Content-Security-Policy (no 'unsafe-eval')
    forbids, as it should.  ``evaluate`` goes through the DevTools protocol, which
    the policy does not govern, so the page runs under its real policy here."""
    deadline = time.monotonic() + timeout / 1000
    while not page.evaluate(expression, arg):
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} ms waiting for: {expression}")
        time.sleep(0.02)
