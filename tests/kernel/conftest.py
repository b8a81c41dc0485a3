"""The kernel tier's fixtures: the guest image (once a session), the shared guest, fresh guests.

Every test here is marked ``kernel`` (excluded from the default run; ``-m kernel``
runs them, and so does ``.ci/run``).  Without QEMU or the kernel package the
tier fails, naming the packages, when ``CI`` is set; elsewhere it skips with
that reason.  A failed test gets the guest's console, agent, bridge and daemon
logs attached to its report.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

import image
from guest import ROOT, Guest

# QEMU device ids used by the tests: the QOM ids QMP input and hotplug name.
TEST_TIMEOUT_S = 600
SHARED_DEVICES = [("usb-mouse", "mouse0"), ("usb-tablet", "tablet0"), ("usb-kbd", "kbd0")]


def pytest_collection_modifyitems(items):
    here = Path(__file__).parent
    for item in items:
        if Path(str(item.fspath)).is_relative_to(here):
            item.add_marker(pytest.mark.kernel)
            # pytest-timeout counts fixture set-up: a boot on a loaded machine comes first
            item.add_marker(pytest.mark.timeout(TEST_TIMEOUT_S))


@pytest.fixture(scope="session")
def kernel_image():
    missing = image.missing_packages()
    if missing:
        why = (f"the kernel tier needs the Debian packages {', '.join(missing)} "
               "(sh scripts/install-test-deps.sh installs them)")
        if os.environ.get("CI"):
            pytest.fail(why, pytrace=False)
        pytest.skip(why + "; skipped because CI is not set")
    # The guest sees the project through a read-only share and cannot write .pyc files:
    # compile in place now (not with a pycache prefix: that would recompile the stdlib too).
    subprocess.run([sys.executable, "-m", "compileall", "-q", "arcball_hid", "firmware_sim", "tests/kernel"],
                   cwd=ROOT, check=True)
    out = Path(tempfile.mkdtemp(prefix="abk-img-"))
    try:
        yield image.build(out)
    finally:
        shutil.rmtree(out, ignore_errors=True)


class GuestFactory:
    """Boots guests in short temp dirs (QEMU's Unix socket paths must stay under 108 bytes)."""

    def __init__(self, img: image.Image) -> None:
        self.img = img
        self.guests: list[tuple[Guest, Path]] = []

    def boot(self, devices: list[tuple[str, str]]) -> Guest:
        run = Path(tempfile.mkdtemp(prefix="abk-"))
        run.chmod(0o755)  # the share is inside: a daemon run as another user reads its config there
        g = Guest(self.img, run, devices)
        self.guests.append((g, run))
        return g.start()

    def close(self) -> None:
        for g, run in self.guests:
            g.stop()
            shutil.rmtree(run, ignore_errors=True)
        self.guests.clear()


@pytest.fixture(scope="session")
def shared_guest(kernel_image):
    """One guest with a usb-mouse, a usb-tablet and a usb-kbd, for every test that leaves
    the kernel as it found it."""
    factory = GuestFactory(kernel_image)
    try:
        yield factory.boot(SHARED_DEVICES)
    finally:
        factory.close()


@pytest.fixture(scope="session")
def nodes(shared_guest):
    """The shared guest's HID devices by HID_NAME (its hidraw and event nodes, serial, ids)."""
    from kernel_helpers import hid_nodes

    return hid_nodes(shared_guest)


@pytest.fixture
def fresh_guests(kernel_image):
    """Boots guests of this test only (``fresh_guests.boot(devices)``): for a clean kernel."""
    factory = GuestFactory(kernel_image)
    try:
        yield factory
    finally:
        factory.close()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.when not in ("setup", "call") or not report.failed:
        return
    guests = [v for v in item.funcargs.values() if isinstance(v, Guest)]
    for value in item.funcargs.values():
        if isinstance(value, GuestFactory):
            guests += [g for g, _ in value.guests]
    for n, g in enumerate(guests):
        for name, text in g.logs().items():
            report.sections.append((f"guest {n} {name}", text))
