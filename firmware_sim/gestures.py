"""Scripted gestures with ground truth: the path a hand moves the device along.

A gesture is a precomputed, seeded script: for each report ``i`` (sampled at
``t_us[i] = round((i + 1) * 1e6 / rate_hz)``) it gives the true position in
sensor **counts** (float, 2 axes, starting from (0, 0) before the first report)
and the buttons held.  Positions are counts because that is what the sensor
measures; a model's CPI only scales what the descriptor states.

    from firmware_sim import gestures
    g = gestures.make("circle", rate_hz=1000, seed=1, radius=400, hz=2.0)
    g.t_us          # (N,) int64: report times, microseconds from the gesture start
    g.position      # (N, 2) float64: true position after each report
    g.counts()      # (N, 2) int64: true cumulative counts an ideal sensor has sent
    g.deltas()      # (N, 2) int64: per-report differences of counts()
    g.buttons       # (N,) int64: button bitmask (bit 0 = button 1)
    gestures.NAMES  # every name make() knows

Gestures (all parameters optional; lengths in counts, times in seconds):

    rest         duration_s=0.5                         nothing moves, no button
    drag         dx=800 dy=0 duration_s=0.5 button=1    straight, eased start/stop
    slow_drag    dx=200 dy=100 duration_s=4.0           a slow straight drag (a few counts/s at 125 Hz)
    circle       radius=400 hz=1.0 turns=1              closed: ends where it began
    loop         side=600 duration_s=2.0                a closed rounded square
    lissajous    radius=400 a=3 b=2 hz=0.5 periods=1    closed Lissajous figure
    random_walk  step=4.0 duration_s=1.0                seeded Gaussian steps, button held
    flick        radius=400 flick_ms=50 hold_s=0.25     a full radius in 50 ms, then stop
    rim_drag     radius=400 overshoot=1.5 duration_s=0.8 angle_deg=30   drag past the rim
    demo         (circle, rest, lissajous, rest, flick back) the sim's default, loops well

``concat(g1, g2, ...)`` chains gestures (each continuing from where the last
ended) at one rate.  Every gesture is a pure function of (name, rate, seed,
params): the same call gives the same arrays.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

MIN_RATE_HZ, MAX_RATE_HZ = 125, 8000


@dataclass(frozen=True, eq=False)
class Gesture:
    """One scripted gesture; see the module docstring.  Arrays are read-only."""

    name: str
    rate_hz: int
    seed: int
    position: np.ndarray
    buttons: np.ndarray
    params: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.position.setflags(write=False)
        self.buttons.setflags(write=False)

    def __len__(self) -> int:
        return len(self.position)

    @property
    def t_us(self) -> np.ndarray:
        return report_times(len(self), self.rate_hz)

    @property
    def duration_s(self) -> float:
        return len(self) / self.rate_hz

    def counts(self) -> np.ndarray:
        """True cumulative counts: the position rounded half-up, as a sensor carrying its residue sends."""
        return np.floor(self.position + 0.5).astype(np.int64)

    def deltas(self) -> np.ndarray:
        counts = self.counts()
        return np.diff(counts, axis=0, prepend=np.zeros((1, 2), np.int64))


def report_times(n: int, rate_hz: int, first: int = 0) -> np.ndarray:
    """Times of reports first..first+n-1, microseconds, rounded (no drift over long runs)."""
    index = np.arange(first + 1, first + n + 1, dtype=np.int64)
    return (index * 1_000_000 + rate_hz // 2) // rate_hz


def _samples(duration_s: float, rate_hz: int) -> np.ndarray:
    n = max(1, int(round(duration_s * rate_hz)))
    return np.arange(1, n + 1) / n  # progress 0 < s <= 1 at each report


def _ease(s: np.ndarray) -> np.ndarray:
    return s * s * (3.0 - 2.0 * s)  # smoothstep: velocity 0 at both ends, like a hand


def _held(n: int, button: int) -> np.ndarray:
    return np.full(n, (1 << (button - 1)) if button else 0, np.int64)


def _rest(rate_hz, rng, duration_s=0.5):
    n = len(_samples(duration_s, rate_hz))
    return np.zeros((n, 2)), _held(n, 0)


def _drag(rate_hz, rng, dx=800.0, dy=0.0, duration_s=0.5, button=1):
    s = _ease(_samples(duration_s, rate_hz))
    return np.column_stack([dx * s, dy * s]), _held(len(s), button)


def _slow_drag(rate_hz, rng, dx=200.0, dy=100.0, duration_s=4.0, button=1):
    s = _samples(duration_s, rate_hz)  # constant speed: the slow-motion case for filters
    return np.column_stack([dx * s, dy * s]), _held(len(s), button)


def _circle(rate_hz, rng, radius=400.0, hz=1.0, turns=1.0, button=1):
    s = _samples(turns / hz, rate_hz)
    phase = 2 * np.pi * turns * s
    return np.column_stack([radius * (np.cos(phase) - 1.0), radius * np.sin(phase)]), _held(len(s), button)


def _loop(rate_hz, rng, side=600.0, duration_s=2.0, button=1):
    # A superellipse |x|^4 + |y|^4 = r^4: a closed, rounded square, traced once.
    s = _samples(duration_s, rate_hz)
    phase = 2 * np.pi * s
    c, n = np.cos(phase), np.sin(phase)
    r = side / 2
    x = r * np.sign(c) * np.sqrt(np.abs(c))
    y = r * np.sign(n) * np.sqrt(np.abs(n))
    return np.column_stack([x - r, y]), _held(len(s), button)


def _lissajous(rate_hz, rng, radius=400.0, a=3, b=2, hz=0.5, periods=1, button=1):
    s = _samples(periods / hz, rate_hz)
    phase = 2 * np.pi * periods * s
    return np.column_stack([radius * np.sin(a * phase), radius * np.sin(b * phase)]), _held(len(s), button)


def _random_walk(rate_hz, rng, step=4.0, duration_s=1.0, button=1):
    n = len(_samples(duration_s, rate_hz))
    return np.cumsum(rng.normal(0.0, step, size=(n, 2)), axis=0), _held(n, button)


def _flick(rate_hz, rng, radius=400.0, flick_ms=50.0, hold_s=0.25, angle_deg=0.0, button=1):
    move = _ease(_samples(flick_ms / 1000.0, rate_hz))
    n_hold = len(_samples(hold_s, rate_hz))
    s = np.concatenate([move, np.ones(n_hold)])
    a = np.radians(angle_deg)
    return np.column_stack([radius * np.cos(a) * s, radius * np.sin(a) * s]), _held(len(s), button)


def _rim_drag(rate_hz, rng, radius=400.0, overshoot=1.5, duration_s=0.8, angle_deg=30.0, button=1):
    s = _ease(_samples(duration_s, rate_hz)) * radius * overshoot
    a = np.radians(angle_deg)
    return np.column_stack([np.cos(a) * s, np.sin(a) * s]), _held(len(s), button)


_SCRIPTS: dict[str, Callable] = {
    "rest": _rest,
    "drag": _drag,
    "slow_drag": _slow_drag,
    "circle": _circle,
    "loop": _loop,
    "lissajous": _lissajous,
    "random_walk": _random_walk,
    "flick": _flick,
    "rim_drag": _rim_drag,
}
NAMES: tuple[str, ...] = (*_SCRIPTS, "demo")


def _check_rate(rate_hz: int) -> int:
    if not MIN_RATE_HZ <= int(rate_hz) <= MAX_RATE_HZ:
        raise ValueError(f"rate {rate_hz} Hz out of {MIN_RATE_HZ}..{MAX_RATE_HZ}")
    return int(rate_hz)


def make(name: str, rate_hz: int = 1000, seed: int = 0, **params) -> Gesture:
    """Build gesture ``name`` at ``rate_hz`` reports/s.  Raises ValueError for an unknown name/param."""
    rate_hz = _check_rate(rate_hz)
    if name == "demo":
        if params:
            raise ValueError(f"gesture 'demo' takes no parameters (got {', '.join(params)})")
        parts = [
            make("circle", rate_hz, seed, radius=300, hz=0.5),
            make("rest", rate_hz, seed, duration_s=0.3),
            make("lissajous", rate_hz, seed, radius=250, hz=0.25),
            make("rest", rate_hz, seed, duration_s=0.3),
            make("flick", rate_hz, seed, radius=300, angle_deg=180),
            make("drag", rate_hz, seed, dx=300, dy=0, duration_s=0.7),  # back to the start
        ]
        g = concat(*parts)
        return Gesture("demo", rate_hz, seed, g.position.copy(), g.buttons.copy(), {})
    script = _SCRIPTS.get(name)
    if script is None:
        raise ValueError(f"unknown gesture {name!r} (known: {', '.join(NAMES)})")
    rng = np.random.default_rng(seed)
    try:
        position, buttons = script(rate_hz, rng, **params)
    except TypeError as exc:
        raise ValueError(f"gesture {name!r}: {exc}") from None
    return Gesture(name, rate_hz, seed, np.asarray(position, np.float64), buttons, dict(params))


def concat(*parts: Gesture) -> Gesture:
    """One gesture made of ``parts`` in order, each offset to start where the previous ended."""
    if not parts:
        raise ValueError("concat needs at least one gesture")
    rate = parts[0].rate_hz
    if any(p.rate_hz != rate for p in parts):
        raise ValueError("concat: all parts must have the same rate")
    offset = np.zeros(2)
    positions = []
    for part in parts:
        positions.append(part.position + offset)
        offset = positions[-1][-1].copy()
    name = "+".join(p.name for p in parts)
    return Gesture(name, rate, parts[0].seed, np.concatenate(positions),
                   np.concatenate([p.buttons for p in parts]), {})
