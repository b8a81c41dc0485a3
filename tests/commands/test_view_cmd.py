"""``arcball-hid view`` against the real daemon: prints the page's URL and opens it
with the user's browser (``$BROWSER``: here a script that records the URL it got)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import urllib.request

from helpers.daemon import ROOT, DaemonProcess, poll, short_dir


def view(d: DaemonProcess, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arcball_hid", "view", "--socket", str(d.socket), *args],
                          capture_output=True, text=True, timeout=60, cwd=str(ROOT),
                          env={**os.environ, **(env or {})})


def test_view_prints_the_url_and_opens_it_in_the_browser():
    workdir = short_dir()
    d = DaemonProcess(workdir, "--device", "sim?gesture=rest", "--web", "127.0.0.1:0").start()
    try:
        url = d.status()["web"]["url"]
        browser = workdir / "browser.sh"
        browser.write_text(f'#!/bin/sh\necho "$1" > {workdir}/opened\n')
        browser.chmod(0o755)
        out = view(d, env={"BROWSER": str(browser)})
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == url
        assert poll(lambda: (workdir / "opened").exists() and (workdir / "opened").read_text().strip(),
                    what="the browser script") == url
        with urllib.request.urlopen(url, timeout=10) as r:  # and it is the page
            assert b"viewer.js" in r.read()
    finally:
        d.stop()
        shutil.rmtree(workdir, ignore_errors=True)


def test_view_without_the_endpoint_says_how_to_turn_it_on():
    workdir = short_dir()
    d = DaemonProcess(workdir, "--device", "sim?gesture=rest").start()
    try:
        out = view(d, "--no-open")
        assert out.returncode == 1 and "--web" in out.stderr
    finally:
        d.stop()
        shutil.rmtree(workdir, ignore_errors=True)
