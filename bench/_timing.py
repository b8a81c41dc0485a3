"""The one timer the benchmarks share: best of N wall-clock runs.

The minimum, not the mean: on a shared machine every disturbance only adds time,
so the fastest run is the closest to the code's own cost.
"""

from __future__ import annotations

import time
from collections.abc import Callable


def best_of(fn: Callable[[], object], repeat: int = 3) -> float:
    """Seconds of the fastest of ``repeat`` calls of ``fn``."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best
