"""Shared test configuration.

Tiers (see pyproject's markers): the default run is pure and fast; ``-m hw``
needs real HID hardware; ``-m soak`` runs long fuzz and soak loops.
"""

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


@pytest.fixture
def data_dir() -> Path:
    return DATA
