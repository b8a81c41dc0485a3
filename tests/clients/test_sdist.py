"""The sdist ships clients/ (the Blender add-on, the C header and example) and their docs (MANIFEST.in)."""

from __future__ import annotations

import subprocess
import sys
import tarfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_sdist_carries_the_clients_and_their_docs(tmp_path):
    # The setuptools backend in-process (what `python -m build --sdist` calls), without a network.
    code = f"from setuptools import build_meta as b; print(b.build_sdist({str(tmp_path)!r}))"
    done = subprocess.run([sys.executable, "-c", code], cwd=str(ROOT), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    name = done.stdout.split()[-1]
    with tarfile.open(tmp_path / name) as tar:
        members = {m.split("/", 1)[1] for m in tar.getnames() if "/" in m}
    for path in ("clients/blender/arcball_hid_blender/__init__.py", "clients/blender/arcball_hid_blender/frames.py",
                 "clients/blender/arcball_hid_blender/stream.py", "clients/c/arcball_hid.h", "clients/c/example.c",
                 "docs/blender.md", "docs/spnav.md", "docs/c-client.md"):
        assert path in members, path
    assert not any("__pycache__" in m or m.endswith(".pyc") for m in members)
