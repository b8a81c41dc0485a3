"""Shared test configuration.

Tiers (see pyproject's markers): the default run is pure and fast; ``-m hw``
needs real HID hardware; ``-m soak`` runs long fuzz and soak loops.
"""

import asyncio
import os
from pathlib import Path

import pytest
from hypothesis import settings

# Two cores shared with the daemon subprocesses of other tests: a per-example
# deadline would turn load into failures, so none.  In CI (CI=true) examples are
# derandomized, so a CI run is repeatable; locally they stay random to find more.
settings.register_profile("default", deadline=None)
settings.register_profile("ci", deadline=None, derandomize=True, print_blob=True)
settings.load_profile("ci" if os.environ.get("CI") else "default")

DATA = Path(__file__).parent / "data"

# pyproject's timeout (120 s) guards the default tier's tests, each a few seconds.  A soak test
# is long by design (a pipeline soak is 40 s of CPU, which a nice-19 run on this shared 2-core
# machine got in 220 s; the kill soak is a hundred daemon restarts), so its hang guard is this
# one, unless the test sets its own.
SOAK_TIMEOUT_S = 1200


def pytest_collection_modifyitems(items):
    for item in items:
        if item.get_closest_marker("soak") and not item.get_closest_marker("timeout"):
            item.add_marker(pytest.mark.timeout(SOAK_TIMEOUT_S))

# The daemon runs on the standard loop or uvloop (arcball_hid/service/loop.py).  The tests
# run on the standard one; ARCBALL_HID_TEST_LOOP=uvloop runs them on uvloop instead: the
# in-process daemons and servers through the policy, the daemon subprocesses of
# helpers.daemon through --event-loop.  .ci/run runs tests/service both ways.
TEST_LOOP = os.environ.get("ARCBALL_HID_TEST_LOOP", "asyncio")
if TEST_LOOP == "uvloop":
    import uvloop

    asyncio.set_event_loop_policy(uvloop.EventLoopPolicy())
elif TEST_LOOP != "asyncio":
    raise pytest.UsageError(f"ARCBALL_HID_TEST_LOOP={TEST_LOOP!r}: expected asyncio or uvloop")


@pytest.fixture
def data_dir() -> Path:
    return DATA
