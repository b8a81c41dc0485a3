"""The orientation an ideal Arcball gives on a gesture's true path.

Benchmarks and tests score the whole pipeline against this: the firmware's
``truth.counts`` (true cumulative counts per report, HID y down) fed to a plain
``Arcball`` with no filter, loss or quantization, under the mouse profile's drag
rule (motion reported with button 1 down belongs to the drag).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from arcball_hid import arcball


def true_orientations(counts: Iterable[Sequence[float]], buttons: Iterable[int],
                      counts_per_radius: float) -> list[tuple[float, float, float, float]]:
    """One orientation per report, as ``Arcball(wrap=True)`` computes it on the true path."""
    ball = arcball.Arcball(wrap=True)
    out = []
    prev = (0.0, 0.0)
    for (cx, cy), b in zip(counts, buttons):
        cur = (cx / counts_per_radius, -cy / counts_per_radius)  # HID y down, sphere y up
        if b & 1:
            if not ball.dragging:
                ball.begin(*prev)
            ball.drag(*cur)
        elif ball.dragging:
            ball.drag(*prev)
            ball.end()
        out.append(ball.orientation)
        prev = cur
    return out
