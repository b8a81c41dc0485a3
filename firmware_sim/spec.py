"""Build a Firmware from plain string options, as a URL query or the command line gives them.

``make_firmware({"device": "encoders", "encoders": "3", "gesture": "circle", "drop": "0.1"})``

Options (all optional):

    device     trackball | encoders | tablet          (default trackball)
    gesture    a name from firmware_sim.gestures.NAMES (default demo)
    rate       reports per second, 125..8000          (default 1000)
    seed       gesture seed                            (default 0)
    loop       1/0: repeat the gesture forever         (default 0 here; the sim: source sets 1)
    absolute   1/0: wrapping 16-bit counters instead of deltas (trackball, encoders)
    cpi        trackball sensor CPI                    (default 800)
    wheel      1/0: trackball has a wheel
    encoders   number of encoders, 1..3                (default 2)
    cpr        encoder counts per revolution           (default 96)
    report_id  add a Report ID (1..255)
    first_seq, start_t_us   initial sequence number / device clock (to exercise wrapping)
    any field of firmware_sim.faults.Faults: drop=0.1, fault_seed=N (the Faults seed), ...
    gesture parameters prefixed "g_": g_radius=300, g_hz=2 (numbers)
"""

from __future__ import annotations

from dataclasses import fields

from firmware_sim import gestures
from firmware_sim.faults import Faults
from firmware_sim.firmware import Firmware
from firmware_sim.models import Encoders, Tablet, Trackball

_FAULT_FIELDS = {f.name for f in fields(Faults)} - {"seed"}
BASE_OPTIONS = ("device", "gesture", "rate", "seed", "loop", "absolute", "cpi", "wheel",
                "encoders", "cpr", "report_id", "fault_seed", "first_seq", "start_t_us")
OPTION_NAMES = (*BASE_OPTIONS, *sorted(_FAULT_FIELDS))


def parse_bool(value: str) -> bool:
    lowered = str(value).strip().lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off", ""):
        return False
    raise ValueError(f"expected 1/0/true/false, got {value!r}")


def _number(value: str) -> float | int:
    text = str(value)
    return int(text) if text.lstrip("+-").isdigit() else float(text)


def make_firmware(options: dict[str, str], *, record: bool = True, loop_default: bool = False) -> Firmware:
    """Raises ValueError naming the option when one is unknown or malformed."""
    opts = {k: str(v) for k, v in options.items()}
    gesture_params = {k[2:]: _number(v) for k, v in opts.items() if k.startswith("g_")}
    unknown = [k for k in opts if not k.startswith("g_") and k not in OPTION_NAMES]
    if unknown:
        raise ValueError(f"unknown option {unknown[0]!r} (known: {', '.join(OPTION_NAMES)}, g_<param>)")
    device = opts.get("device", "trackball")
    report_id = int(opts["report_id"]) if "report_id" in opts else None
    absolute = parse_bool(opts.get("absolute", "0"))
    if device == "trackball":
        model = Trackball(cpi=int(opts.get("cpi", 800)), wheel=parse_bool(opts.get("wheel", "0")),
                          absolute=absolute, report_id=report_id)
    elif device == "encoders":
        model = Encoders(count=int(opts.get("encoders", 2)), counts_per_rev=int(opts.get("cpr", 96)),
                         absolute=absolute, report_id=report_id)
    elif device == "tablet":
        model = Tablet(report_id=report_id)
    else:
        raise ValueError(f"device: unknown {device!r} (expected trackball, encoders or tablet)")
    gesture = gestures.make(opts.get("gesture", "demo"), int(opts.get("rate", 1000)),
                            int(opts.get("seed", 0)), **gesture_params)
    fault_values = {k: opts[k] for k in _FAULT_FIELDS if k in opts}
    if "fault_seed" in opts:
        fault_values["seed"] = opts["fault_seed"]
    faults = Faults.from_options(fault_values)
    loop = parse_bool(opts.get("loop", "1" if loop_default else "0"))
    return Firmware(model, gesture, faults, loop=loop, record=record and not loop,
                    first_seq=int(opts.get("first_seq", 0)), start_t_us=int(opts.get("start_t_us", 0)))
