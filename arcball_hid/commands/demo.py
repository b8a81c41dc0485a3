"""``arcball-hid demo``: the Arcball on scripted drags, printing orientations.

No device, no daemon: a circle of radius 100 centred at the origin (y up) and a
few drags that show the paper's behaviour one after another on one
controller, so the orientation carries over from drag to drag:

* ``right``: centre to the right rim, 180 degrees about y (half-length arcs);
* ``loop``: a closed loop inside the circle, back to the start orientation
  exactly (no hysteresis: "net deg" returns to 0);
* ``constrained``: a diagonal drag constrained to the nearest view axis;
* ``detent``: a drag with 15-degree detents;
* ``wrap``: a drag that leaves the circle and re-enters opposite (wrap-around),
  turning smoothly past 360 degrees ("turned" sums the steps: 540 degrees
  for a straight drag of three radii).

Output: a readable table (default) or one JSON object per line (``--format json``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Iterator

from arcball_hid.arcball import IDENTITY, Arcball, Quat, quat_angle

NAME = "demo"
HELP = "run the Arcball on scripted drags and print the orientations"

RADIUS = 100.0


def _lerp(a: tuple[float, float], b: tuple[float, float], steps: int) -> list[tuple[float, float]]:
    return [(a[0] + (b[0] - a[0]) * i / steps, a[1] + (b[1] - a[1]) * i / steps) for i in range(steps + 1)]


def _drags(steps: int) -> Iterator[tuple[str, dict, list[tuple[float, float]]]]:
    """(name, Arcball settings for this drag, cursor path) for each scripted drag."""
    r = RADIUS
    yield "right", {}, _lerp((0.0, 0.0), (r, 0.0), steps)
    # A circle through the start point (0, 0): the last position is the first again.
    loop = [
        (0.4 * r * (math.cos(2 * math.pi * i / steps) - 1.0), 0.4 * r * math.sin(2 * math.pi * i / steps))
        for i in range(steps)
    ]
    yield "loop", {}, loop + [(0.0, 0.0)]
    yield "constrained", {"axes": "view", "constrain": True}, _lerp((-0.2 * r, -0.6 * r), (0.5 * r, 0.3 * r), steps)
    yield "detent", {"detent": math.radians(15.0)}, _lerp((0.0, 0.0), (0.0, 0.8 * r), steps)
    yield "wrap", {"wrap": True}, _lerp((0.0, 0.0), (0.0, -3.0 * r), 3 * steps)


def _rows(steps: int, only: str | None) -> Iterator[dict]:
    ball = Arcball(center=(0.0, 0.0), radius=RADIUS)
    for name, settings, path in _drags(steps):
        if only and name != only:
            continue
        ball.axes = settings.get("axes")
        ball.constrain = settings.get("constrain", False)
        ball.detent = settings.get("detent")
        ball.wrap = settings.get("wrap", False)
        q: Quat = ball.begin(*path[0])
        start = prev = q
        turned = 0.0
        for i, (x, y) in enumerate(path):
            q = ball.drag(x, y)
            # Summing small steps shows rotations past 180 degrees (wrap-around),
            # which the net angle between start and now cannot.
            turned += quat_angle(prev, q)
            prev = q
            yield {
                "drag": name,
                "step": i,
                "x": round(x, 6),
                "y": round(y, 6),
                "q": [round(c, 9) for c in q],
                "net_deg": round(math.degrees(quat_angle(start, q)), 6),
                "turned_deg": round(math.degrees(turned), 6),
                "axis": None if ball.axis is None else [round(c, 9) for c in ball.axis],
            }
        ball.end()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--format", choices=("table", "json"), default="table",
                        help="table (default) or JSON lines")
    parser.add_argument("--steps", type=int, default=8, help="cursor positions per drag (default 8)")
    parser.add_argument("--drag", choices=("right", "loop", "constrained", "detent", "wrap"),
                        help="run only this drag")


def run(args: argparse.Namespace) -> int:
    if args.steps < 1:
        print("arcball-hid demo: --steps must be >= 1", file=sys.stderr)
        return 2
    out = sys.stdout
    if args.format == "json":
        for row in _rows(args.steps, args.drag):
            out.write(json.dumps(row) + "\n")
        return 0
    out.write(f"Arcball demo: circle radius {RADIUS:g} at (0, 0), y up; q = (w, x, y, z)\n")
    head = f"{'drag':<12}{'step':>4}  {'cursor x':>9}{'cursor y':>9}   {'w':>9}{'x':>9}{'y':>9}{'z':>9}  {'net deg':>9}{'turned':>9}  axis"
    out.write(head + "\n")
    for row in _rows(args.steps, args.drag):
        w, x, y, z = row["q"]
        axis = "-" if row["axis"] is None else "(" + ", ".join(f"{c:g}" for c in row["axis"]) + ")"
        out.write(
            f"{row['drag']:<12}{row['step']:>4}  {row['x']:>9.2f}{row['y']:>9.2f}   "
            f"{w:>9.5f}{x:>9.5f}{y:>9.5f}{z:>9.5f}  {row['net_deg']:>9.3f}{row['turned_deg']:>9.3f}  {axis}\n"
        )
    return 0
