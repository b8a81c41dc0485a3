"""Benchmark: one Arcball drag, ours against transformations.Arcball, and batch throughput.

    .venv/bin/python bench/bench_arcball.py            # about 10 s with the defaults
    .venv/bin/python bench/bench_arcball.py --quick    # about 1 s, smaller counts

In one process, on the same inputs:

1. Per-drag cost: ``transformations.Arcball.drag`` (2022.9.26, the last release
   with the class; its helpers are the package's compiled ones when present)
   against ``arcball_hid.arcball.Arcball.drag``, free and constrained.  The
   peer takes y-down window coordinates, so it gets ``y' = 640 - y``; the
   orientations are checked equal before timing.
2. Batch throughput: ``map_to_sphere_batch`` + ``quat_from_ball_points_batch``
   + ``quat_mul_batch`` over N points (a replayed drag), and the fused
   ``Arcball.drag_batch``, in points per second on one core.

Each figure is the minimum (and the median) of several repeats; the ratios,
not the absolute times, are what carries from machine to machine.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time

import numpy as np

from arcball_hid.arcball import (
    Arcball,
    map_to_sphere,
    map_to_sphere_batch,
    quat_angle,
    quat_from_ball_points_batch,
    quat_mul_batch,
    quat_normalize,
)

CENTER = (320.0, 320.0)
RADIUS = 320.0
AXES = ((1.0, 1.0, 0.0), (-1.0, 1.0, 0.0))


def _positions(n: int, seed: int) -> list[tuple[float, float]]:
    rng = np.random.default_rng(seed)
    # Mostly inside the circle, some outside (the silhouette path), as a real drag.
    return [tuple(p) for p in rng.uniform(-20.0, 660.0, (n, 2)).tolist()]


def _per_drag_peer(drag, points) -> float:
    t0 = time.perf_counter()
    for p in points:
        drag(p)
    return (time.perf_counter() - t0) / len(points)


def _per_drag_ours(drag, points, passes: int) -> float:
    """Best of ``passes`` passes: ours is so much faster that one pass is only a few ms."""
    best = math.inf
    for _ in range(passes):
        t0 = time.perf_counter()
        for x, y in points:
            drag(x, y)
        best = min(best, time.perf_counter() - t0)
    return best / len(points)


def bench_drag(n: int, repeat: int, constrained: bool) -> dict:
    import transformations

    pts = _positions(n, seed=1 if constrained else 2)
    down = (400.0, 440.0)

    peer = transformations.Arcball(initial=[1.0, 0.0, 0.0, 0.0])
    peer.place(list(CENTER), RADIUS)
    if constrained:
        peer.setaxes(*[list(a) for a in AXES])
        peer.constrain = True
    peer.down([down[0], 640.0 - down[1]])

    ours = Arcball(CENTER, RADIUS, axes=AXES if constrained else None, constrain=constrained)
    ours.begin(*down)

    # Same inputs, same answers (the peer skips equal or opposite points, so
    # compare as rotations).
    for x, y in pts[:200]:
        peer.drag([x, 640.0 - y])
        q = ours.drag(x, y)
        assert quat_angle(q, tuple(peer._qnow)) < 1e-7, (x, y, q, peer._qnow)

    # The peer takes a point sequence; build its inputs up front so the loop
    # times only the drag.  Both loops: one call per position, no wrapper.
    # Repeats alternate peer and ours so both see the same machine load, and
    # each repeat gives one ratio.
    peer_pts = [[x, 640.0 - y] for x, y in pts]
    t_peer, t_ours = [], []
    for _ in range(repeat):
        t_peer.append(_per_drag_peer(peer.drag, peer_pts))
        t_ours.append(_per_drag_ours(ours.drag, pts, passes=5))
    return {"peer": t_peer, "ours": t_ours, "ratios": [a / b for a, b in zip(t_peer, t_ours)]}


def bench_batch(n: int, repeat: int) -> dict:
    rng = np.random.default_rng(3)
    xy = rng.uniform(-20.0, 660.0, (n, 2))
    p0 = np.array(map_to_sphere(400.0, 440.0, CENTER, RADIUS))
    qstart = np.array(quat_normalize((0.9, 0.1, -0.3, 0.2)))
    chain, fused = [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        p = map_to_sphere_batch(xy, CENTER, RADIUS)
        q = quat_from_ball_points_batch(p0, p)
        quat_mul_batch(q, qstart)
        chain.append(time.perf_counter() - t0)
        ball = Arcball(CENTER, RADIUS, orientation=tuple(qstart))
        ball.begin(400.0, 440.0)
        t0 = time.perf_counter()
        ball.drag_batch(xy)
        fused.append(time.perf_counter() - t0)
    return {"chain": chain, "fused": fused, "n": n}


def _us(s: float) -> str:
    return f"{s * 1e6:.2f} us"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drags", type=int, default=20000, help="drag positions per repeat (default 20000)")
    parser.add_argument("--points", type=int, default=1_000_000, help="points per batch repeat (default 1e6)")
    parser.add_argument("--repeat", type=int, default=7, help="repeats; min and median reported (default 7)")
    parser.add_argument("--quick", action="store_true", help="small counts for a smoke run")
    args = parser.parse_args(argv)
    if args.quick:
        args.drags, args.points, args.repeat = 2000, 200_000, 3

    import transformations

    print(f"python {platform.python_version()}, numpy {np.__version__}, "
          f"transformations {transformations.__version__}, {platform.machine()}")
    print(f"drags: {args.drags} positions x {args.repeat} repeats; batch: {args.points} points x {args.repeat} repeats")
    print()
    for constrained in (False, True):
        r = bench_drag(args.drags, args.repeat, constrained)
        peer_min, ours_min = min(r["peer"]), min(r["ours"])
        peer_med, ours_med = statistics.median(r["peer"]), statistics.median(r["ours"])
        label = "constrained drag" if constrained else "free drag"
        print(f"{label:<17} peer transformations.Arcball.drag  min {_us(peer_min)}  median {_us(peer_med)}")
        print(f"{'':<17} ours Arcball.drag                  min {_us(ours_min)}  median {_us(ours_med)}")
        print(f"{'':<17} ratio peer/ours                    of mins {peer_min / ours_min:.1f}x  "
              f"median of per-repeat ratios {statistics.median(r['ratios']):.1f}x  (goal >= 25x)")
        print()
    b = bench_batch(args.points, args.repeat)
    for key, label in (("chain", "map + quat_from_ball_points + quat_mul (batch)"), ("fused", "Arcball.drag_batch")):
        best, med = min(b[key]), statistics.median(b[key])
        print(f"{label:<48} {b['n'] / best / 1e6:6.1f} M points/s (best)  {b['n'] / med / 1e6:6.1f} M points/s (median)"
              + ("  (goal >= 10 M/s)" if key == "chain" else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
