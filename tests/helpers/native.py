"""Compile the C programs the tests drive (libspnav clients, the C client header).

A missing compiler or library FAILS in CI (``CI`` set), naming the Debian
package that ``scripts/install-test-deps.sh`` installs; elsewhere the test is
skipped and says so, rather than pretending to pass.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

CC = shutil.which("cc") or shutil.which("gcc")
SPNAV_HEADER = Path("/usr/include/spnav.h")


def missing(what: str, package: str) -> None:
    """Fail in CI, skip elsewhere, naming what is missing and the package that provides it."""
    message = f"{what} is missing: install the Debian package {package} (scripts/install-test-deps.sh)"
    if os.environ.get("CI"):
        pytest.fail(message)
    pytest.skip(message + " [skipped outside CI only]")


def require_cc() -> str:
    if CC is None:
        missing("a C compiler (cc)", "gcc")
    return CC


def require_libspnav() -> None:
    require_cc()
    if not SPNAV_HEADER.is_file():
        missing("libspnav (spnav.h)", "libspnav-dev")


def compile_c(source: Path, binary: Path, *flags: str, libs: tuple[str, ...] = ()) -> Path:
    """``cc flags source -o binary libs``; the compiler's messages in the failure if it fails."""
    cmd = [require_cc(), *flags, str(source), "-o", str(binary), *libs]
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, f"{' '.join(cmd)} failed:\n{done.stderr}"
    return binary
