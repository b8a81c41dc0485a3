"""Fault injection settings and the per-fault random streams.

Every fault has a rate (probability per input report, 0 = off) and draws from
its own random stream seeded from ``(Faults.seed, fault name)``, so turning
one fault on or changing its rate never changes where another one strikes.

Frame faults (at most one per frame; the first that fires in this order wins):

    drop        the frame is not sent
    duplicate   the frame is sent twice in a row
    reorder     the frame is sent after the next one (adjacent swap)
    corrupt     one stuffed byte is replaced by another non-zero byte
    insert      1..4 random non-zero bytes are inserted into the stuffed frame
    truncate    the frame is cut short (its delimiter still follows)
    garbage     a burst of 1..garbage_max random bytes (zeros included) goes first

Sensor and clock faults (change what is *measured*, not the framing):

    jitter            add a non-zero noise of at most jitter_counts to one axis
    quantize          the sensor reports in multiples of ``quantize`` counts (1 = off)
    timestamp_jitter  move the device timestamp by up to timestamp_jitter_us

Port faults (carried out by the pty runner; a capture file ignores them):

    stall   the port goes silent for stall_ms, then the backlog follows
    vanish  the port disappears for vanish_ms and comes back (same --link path)

The first and last ``guard`` input reports are never damaged, and no frame
fault is applied next to a port fault, so every loss stays detectable by its
sequence gap.  The firmware records what it did in ``Firmware.injected``.
"""

from __future__ import annotations

import random
from dataclasses import dataclass, fields

FRAME_FAULTS = ("drop", "duplicate", "reorder", "corrupt", "insert", "truncate", "garbage")
SENSOR_FAULTS = ("jitter", "timestamp_jitter")
PORT_FAULTS = ("stall", "vanish")


@dataclass(frozen=True, slots=True)
class Faults:
    """What to break, how often, from which seed.  All rates are per input report."""

    seed: int = 0
    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    insert: float = 0.0
    truncate: float = 0.0
    garbage: float = 0.0
    garbage_max: int = 32
    jitter: float = 0.0
    jitter_counts: int = 1
    quantize: int = 1
    timestamp_jitter: float = 0.0
    timestamp_jitter_us: int = 50
    stall: float = 0.0
    stall_ms: int = 50
    vanish: float = 0.0
    vanish_ms: int = 100
    guard: int = 2

    def __post_init__(self) -> None:
        for name in (*FRAME_FAULTS, *SENSOR_FAULTS, *PORT_FAULTS):
            rate = getattr(self, name)
            if not 0.0 <= rate <= 1.0:
                raise ValueError(f"fault rate {name}={rate} out of 0..1")
        if self.quantize < 1 or self.garbage_max < 1 or self.jitter_counts < 1 or self.guard < 0:
            raise ValueError("quantize, garbage_max and jitter_counts must be >= 1, guard >= 0")

    @classmethod
    def from_options(cls, options: dict[str, str]) -> Faults:
        """Build from string options (``drop=0.1&seed=3``), as URLs and the CLI give them."""
        kinds = {f.name: f.type for f in fields(cls)}
        values = {}
        for key, raw in options.items():
            if key not in kinds:
                raise ValueError(f"unknown fault {key!r} (known: {', '.join(kinds)})")
            values[key] = float(raw) if kinds[key] in ("float", float) else int(raw)
        return cls(**values)

    @property
    def any_frame_fault(self) -> bool:
        return any(getattr(self, name) for name in FRAME_FAULTS)


class FaultRolls:
    """One seeded ``random.Random`` per fault; every roll advances only that fault's stream."""

    def __init__(self, faults: Faults) -> None:
        self.faults = faults
        names = (*FRAME_FAULTS, *SENSOR_FAULTS, *PORT_FAULTS, "quantize")
        self.rng = {name: random.Random(f"{faults.seed}:{name}") for name in names}

    def fires(self, name: str) -> bool:
        """Roll fault ``name`` once (always consumes one draw, even at rate 0)."""
        return self.rng[name].random() < getattr(self.faults, name)

    def frame_fault(self, allowed: bool) -> str | None:
        """Roll every frame fault once; return the first that fired, or None (always None if not allowed)."""
        fired = [name for name in FRAME_FAULTS if self.fires(name)]
        return fired[0] if fired and allowed else None
