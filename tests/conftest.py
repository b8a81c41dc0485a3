"""Shared test configuration.

Tiers (see pyproject's markers): the default run is pure and fast; ``-m hw``
needs real HID hardware; ``-m soak`` runs long fuzz and soak loops.
"""

from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"


@pytest.fixture
def data_dir() -> Path:
    return DATA
