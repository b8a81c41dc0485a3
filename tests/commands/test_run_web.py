"""The README's first command, ``arcball-hid run --show --duration N``, serves the viewer
page too and prints its URL (port 8765, or any free one when 8765 is taken)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import urllib.request

from helpers.daemon import ROOT, short_dir


def test_run_show_serves_the_page_and_prints_its_url():
    workdir = short_dir()
    env = dict(os.environ, XDG_RUNTIME_DIR=str(workdir), XDG_STATE_HOME=str(workdir / "state"),
               XDG_CONFIG_HOME=str(workdir / "cfg"), PYTHONPATH=str(ROOT))
    env.pop("ARCBALL_HID_SOCKET", None)
    proc = subprocess.Popen([sys.executable, "-m", "arcball_hid", "run", "--show", "--duration", "20"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env, cwd=str(ROOT))
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("arcball-hid: viewer page at http://127.0.0.1:"), line
        url = line.split(" at ", 1)[1].strip()
        with urllib.request.urlopen(url, timeout=10) as r:
            assert r.status == 200 and b"viewer.js" in r.read()
        assert proc.stdout.readline().startswith("sim ")  # and the stream is printed as before
    finally:
        proc.terminate()
        proc.wait(20)
        shutil.rmtree(workdir, ignore_errors=True)
