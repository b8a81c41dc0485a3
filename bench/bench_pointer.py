"""Pointer-stage benchmark: firmware_sim gestures with known ground truth, end to end.

    .venv/bin/python bench/bench_pointer.py            # the full set (a minute or two)
    .venv/bin/python bench/bench_pointer.py --quick    # a smaller set for a smoke run
    .venv/bin/python bench/bench_pointer.py --only cpu # one section (accuracy, rest, lag, flick, loops, cpu)

Each run builds a simulated trackball (``firmware_sim``: relative deltas or 16-bit
wrapping absolute counters) that plays a seeded gesture through a fault
injector; its wire bytes go through the real frame decoder
(``arcball_hid.framing.Decoder``), the real HID decoder
(``hidspec.decode.PointerDecoder``, built from the HELLO's report descriptor)
and the real ``Pipeline`` (mouse-style button drags, one radius = 2000 counts,
the default filter).  In process, no pty: the frame-level faults are the
same bytes a pty would carry.

Error = the angle (degrees) between the orientation the pipeline published
after each delivered report and the orientation a plain ``Arcball`` gives on
the *true* path (the gesture's true cumulative counts) at that report.  The
end error is taken after the gesture's final 200 ms of rest (button held).

Figures printed: per report rate, firmware kind and noise profile, RMS / max /
end error and losses counted vs injected; the rest-jitter case; filter lag at
1 Hz; the flick's 90 % time; closed loops; CPU per report at 8 kHz as a ratio
to a bare ``Arcball.drag`` per report and to ``feed_batch``, all in one run.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from arcball_hid import arcball  # noqa: E402
from arcball_hid.config import load_profile  # noqa: E402
from arcball_hid.framing import Decoder, Hello, InputReport  # noqa: E402
from arcball_hid.hidspec.decode import PointerDecoder  # noqa: E402
from arcball_hid.pointer.pipeline import Pipeline  # noqa: E402
from arcball_hid.reports import RawReport  # noqa: E402
from firmware_sim import Faults, Firmware, Trackball, gestures  # noqa: E402
from firmware_sim.gestures import Gesture  # noqa: E402
from firmware_sim.truth import true_orientations  # noqa: E402

CPR = 2000  # counts per radius, as the goals state
LEAD_S, TAIL_S = 0.1, 0.2  # rest before the press, rest with the button held at the end

# name -> (firmware_sim gesture, parameters); lengths in counts (2000 = one radius)
GESTURES = {
    "slow_drag": ("slow_drag", dict(dx=400, dy=200, duration_s=4.0)),
    "circle_0.25Hz": ("circle", dict(radius=800, hz=0.25)),
    "circle_1Hz": ("circle", dict(radius=800, hz=1.0)),
    "circle_4Hz": ("circle", dict(radius=800, hz=4.0)),
    "lissajous": ("lissajous", dict(radius=800, hz=0.5)),
    "flick": ("flick", dict(radius=2000, flick_ms=50, hold_s=0.25)),
    "rim_drag": ("rim_drag", dict(radius=2000, overshoot=1.5, duration_s=0.8)),
}
CLOSED = ("circle_0.25Hz", "circle_1Hz", "circle_4Hz", "lissajous")


def frame_error_rate(bit_error_rate: float, frame_bytes: int) -> float:
    """Probability that a frame of ``frame_bytes`` has at least one bit error."""
    return 1.0 - (1.0 - bit_error_rate) ** (8 * frame_bytes)


def profiles(frame_bytes: int) -> dict[str, dict]:
    """Noise models, each alone at the moderate rate, then the two combined profiles."""
    moderate = dict(drop=0.01, duplicate=0.005, reorder=0.001, corrupt=frame_error_rate(1e-4, frame_bytes))
    harsh = {k: v * 5 for k, v in moderate.items()}
    harsh["corrupt"] = frame_error_rate(5e-4, frame_bytes)
    single = {
        "clean": {},
        "drop 1%": dict(drop=0.01),
        "duplicate 0.5%": dict(duplicate=0.005),
        "reorder 0.1%": dict(reorder=0.001),
        "bit errors 1e-4": dict(corrupt=moderate["corrupt"]),
        "inserted bytes 0.1%": dict(insert=0.001),
        "truncated 0.1%": dict(truncate=0.001),
        "garbage bursts 0.1%": dict(garbage=0.001),
        "timestamp jitter 1% (50us)": dict(timestamp_jitter=0.01),
        "quantize 2": dict(quantize=2),
        "sensor jitter 1% (+-1, stays)": dict(jitter=0.01),
    }
    return {**single, "moderate": moderate, "harsh": harsh}


def framed(g: Gesture, rate_hz: int) -> Gesture:
    """The gesture with a rest before the press and a held rest after, at ``rate_hz``."""
    lead, tail = max(1, round(LEAD_S * rate_hz)), max(1, round(TAIL_S * rate_hz))
    pos = np.vstack([np.zeros((lead, 2)), g.position, np.repeat(g.position[-1:], tail, axis=0)])
    buttons = np.concatenate([np.zeros(lead, np.int64), np.ones(len(g.position) + tail, np.int64)])
    return Gesture(g.name, rate_hz, g.seed, pos, buttons, dict(g.params))


def make_gesture(name: str, rate_hz: int, seed: int) -> Gesture:
    """firmware_sim's gesture; below its 125 Hz floor, built at 1 kHz and sampled down."""
    kind, params = GESTURES[name]
    if rate_hz >= gestures.MIN_RATE_HZ:
        return framed(gestures.make(kind, rate_hz, seed, **params), rate_hz)
    fine = gestures.make(kind, 1000, seed, **params)
    step = 1000 // rate_hz
    coarse = Gesture(fine.name, rate_hz, seed, fine.position[step - 1::step].copy(),
                     fine.buttons[step - 1::step].copy(), dict(fine.params))
    return framed(coarse, rate_hz)


def reference(counts: np.ndarray, buttons: list[int]) -> list[tuple[float, float, float, float]]:
    """Orientation of a plain Arcball on the true path, per report."""
    return true_orientations(counts.tolist(), buttons, CPR)


def settings(**kw):
    return replace(load_profile("mouse"), counts_per_radius=float(CPR), **kw)


def run(name: str, rate_hz: int, absolute: bool, faults: dict, seed: int = 1, gesture: Gesture | None = None,
        pipe_settings=None, keep=False) -> dict:
    """One gesture through firmware -> framing -> HID decoder -> pipeline; errors vs the true path."""
    g = gesture if gesture is not None else make_gesture(name, rate_hz, seed)
    fw = Firmware(Trackball(cpi=800, absolute=absolute), g, Faults(seed=seed + 100, **faults))
    wire = fw.stream()
    dec = Decoder()
    dec.receive_data(wire)
    events = dec.events_received()
    truth = fw.truth
    ref = reference(np.array(truth.counts), truth.buttons)
    hid = pipe = None
    errors, idxs, qs, times = [], [], [], []
    for ev in events:
        if isinstance(ev, Hello):
            hid = PointerDecoder(ev.descriptor)
            pipe = Pipeline("bench", hid.axes, pipe_settings or settings())
            continue
        if not isinstance(ev, InputReport) or pipe is None:
            continue
        # Per frame, as the serial source passes them on: the gap before it (counted, and
        # estimated with fill_lost), or a late frame giving one back.
        report = hid.decode(RawReport(ev.t_us, ev.data, lost_before=ev.lost_before, late=ev.late))
        if report is None:
            continue
        pipe.feed(report)
        i = truth.index_of(ev.seq)
        q = pipe.orientation.q
        errors.append(math.degrees(arcball.quat_angle(q, ref[i])))
        idxs.append(i)
        if keep:
            qs.append(q)
            times.append(truth.t_us[i])
    err = np.array(errors)
    return {
        "rms": float(np.sqrt(np.mean(err ** 2))), "max": float(err.max()), "end": float(err[-1]),
        "lost_counted": pipe.status()["lost"], "dropped": fw.injected["dropped"],
        "lost_expected": fw.expected["lost"], "reports": fw.injected["reports"],
        "q_end": pipe.orientation.q, "ref": ref, "idx": idxs, "qs": qs, "t": times, "pipe": pipe, "truth": truth,
    }


def fmt(v: float) -> str:
    if v == 0:
        return "0"
    return f"{v:.2e}" if v < 1e-3 else f"{v:.3f}"


# ---------------------------------------------------------------- the sections


def accuracy(rates: list[int], all_profiles: dict, quick: bool) -> list[str]:
    lines = ["| rate | firmware | profile | RMS err (deg) | max err (deg) | worst end err (deg) | "
             "lost in pipeline status / dropped by the firmware (framing's exact expectation, drops + rejected frames) |",
             "|---|---|---|---|---|---|---|"]
    results = {}
    for rate in rates:
        names = all_profiles if rate != 8000 else {k: all_profiles[k] for k in ("clean", "moderate", "harsh")}
        if quick:
            names = {k: all_profiles[k] for k in ("clean", "moderate", "harsh")}
        for absolute in (True, False):
            for pname, faults in names.items():
                rows = [run(g, rate, absolute, faults) for g in GESTURES]
                rms = math.sqrt(sum(r["rms"] ** 2 for r in rows) / len(rows))
                mx = max(r["max"] for r in rows)
                end = max(r["end"] for r in rows)
                counted = sum(r["lost_counted"] for r in rows)
                expected = sum(r["lost_expected"] for r in rows)
                dropped = sum(r["dropped"] for r in rows)
                fwname = "absolute counters" if absolute else "relative deltas"
                results[(rate, absolute, pname)] = (rms, mx, end, counted, expected, dropped)
                mark = "exact" if counted == expected else "MISMATCH"
                lines.append(f"| {rate} Hz | {fwname} | {pname} | {fmt(rms)} | {fmt(mx)} | {fmt(end)} | "
                             f"{counted} / {dropped} ({expected}: {mark}) |")
                print(lines[-1], flush=True)
                if not absolute and pname in ("drop 1%", "moderate"):
                    st = settings(fill_lost=True)
                    rows = [run(g, rate, absolute, faults, pipe_settings=st) for g in GESTURES]
                    rms = math.sqrt(sum(r["rms"] ** 2 for r in rows) / len(rows))
                    lines.append(f"| {rate} Hz | relative deltas, `fill_lost = true` | {pname} | {fmt(rms)} | "
                                 f"{fmt(max(r['max'] for r in rows))} | {fmt(max(r['end'] for r in rows))} | "
                                 f"{sum(r['lost_counted'] for r in rows)} / {sum(r['dropped'] for r in rows)} |")
                    print(lines[-1], flush=True)
    return lines, results


def rest_jitter(seconds: float) -> list[str]:
    """A device at rest with +-1 count of (bounded) sensor jitter, button held, 1 kHz."""
    rate = 1000
    n = int(seconds * rate)
    rng = np.random.default_rng(5)
    lead = round(LEAD_S * rate)
    pos = np.vstack([np.zeros((lead, 2)), rng.integers(-1, 2, size=(n, 2)).astype(float)])
    buttons = np.concatenate([np.zeros(lead, np.int64), np.ones(n, np.int64)])
    g = Gesture("rest_jitter", rate, 5, pos, buttons, {})
    out = []
    for absolute in (True, False):
        r = run("rest", rate, absolute, {}, gesture=g, keep=True)
        qs = np.array(r["qs"])
        start = qs[lead]
        ang = np.array([math.degrees(arcball.quat_angle(q, start)) for q in qs[lead:]])
        drift = math.degrees(arcball.quat_angle(qs[-1], (1.0, 0.0, 0.0, 0.0)))
        # What the raw counts alone would do (no dead band, no filter): the jitter to remove.
        raw = run("rest", rate, absolute, {}, gesture=g, keep=True,
                  pipe_settings=settings(filter=replace(settings().filter, enabled=False, dead_band=0)))
        rq = np.array(raw["qs"])[lead:]
        raw_rms = math.sqrt(np.mean([math.degrees(arcball.quat_angle(q, (1.0, 0.0, 0.0, 0.0))) ** 2 for q in rq]))
        kind = "absolute counters" if absolute else "relative deltas"
        out.append(f"| {kind} | {seconds:g} s | {fmt(raw_rms)} | {fmt(math.sqrt(np.mean(ang ** 2)))} | {fmt(drift)} |")
        print(out[-1], flush=True)
    return ["| firmware | duration | raw jitter RMS (deg) | output jitter RMS (deg) | drift (deg) |",
            "|---|---|---|---|---|"] + out


def filter_lag() -> list[str]:
    """Lag the filter adds on the 1 Hz circle (1 kHz, clean): |filtered - exact| / speed."""
    g = make_gesture("circle_1Hz", 1000, 1)
    fw = Firmware(Trackball(absolute=True), g)
    dec = Decoder()
    dec.receive_data(fw.stream())
    hid = pipe = None
    lags = []
    speed = 2 * math.pi * 1.0 * 800 / CPR  # radii per second
    lead = round(LEAD_S * 1000)
    n_move = 1000
    for k, ev in enumerate(e for e in dec.events_received() if isinstance(e, (Hello, InputReport))):
        if isinstance(ev, Hello):
            hid = PointerDecoder(ev.descriptor)
            pipe = Pipeline("lag", hid.axes, settings())
            continue
        pipe.feed(hid.decode_bytes(ev.data, ev.t_us))
        i = fw.truth.index_of(ev.seq)
        if lead + 100 <= i < lead + n_move - 100:  # steady motion (past the dead band's first step)
            exact = pipe.frame.to_cursor(pipe.tracker.counts())
            out = pipe.filter.out
            lags.append(math.hypot(out.x - exact.x, out.y - exact.y) / speed * 1000)
    lags = np.array(lags)
    line = f"| 1 Hz circle, 0.4 radius, 1 kHz | {lags.mean():.3f} ms | {lags.max():.3f} ms |"
    print(line, flush=True)
    return ["| motion | mean lag | max lag |", "|---|---|---|", line]


def flick() -> list[str]:
    """A full radius in 50 ms, then stop: when does the output reach 90 % of the final angle?"""
    out = ["| rate | truth reaches 90 % | published reaches 90 % | delay | settled to (deg) |", "|---|---|---|---|---|"]
    for rate in (1000, 8000):
        r = run("flick", rate, True, {}, keep=True)
        ref, idx, qs, times = r["ref"], r["idx"], r["qs"], r["t"]
        final = arcball.quat_angle(ref[-1], (1.0, 0.0, 0.0, 0.0))
        t0 = r["truth"].t_us[round(LEAD_S * rate)]
        t_ref = next(r["truth"].t_us[i] for i, q in enumerate(ref) if arcball.quat_angle(q, (1, 0, 0, 0)) >= 0.9 * final)
        t_pub = next(t for t, q in zip(times, qs) if arcball.quat_angle(q, (1, 0, 0, 0)) >= 0.9 * final)
        out.append(f"| {rate} Hz | {(t_ref - t0) / 1000:.2f} ms | {(t_pub - t0) / 1000:.2f} ms | "
                   f"{(t_pub - t_ref) / 1000:.2f} ms | {fmt(r['end'])} |")
        print(out[-1], flush=True)
    return out


def closed_loops(all_profiles: dict) -> list[str]:
    """Closed gestures: the end orientation vs the start (identity), clean and under losses."""
    out = ["| firmware | profile | worst angle end vs start (deg), 4 closed gestures | one count at the center turns (deg) |",
           "|---|---|---|---|"]
    one_count = math.degrees(2 * math.asin(1 / CPR))
    cases = [(False, "clean", {}), (True, "clean", {}), (True, "drop 10%", dict(drop=0.10)),
             (True, "drop 30%", dict(drop=0.30)), (True, "harsh", all_profiles["harsh"])]
    for absolute, pname, faults in cases:
        worst = 0.0
        for g in CLOSED:
            r = run(g, 1000, absolute, faults)
            worst = max(worst, math.degrees(arcball.quat_angle(r["q_end"], (1.0, 0.0, 0.0, 0.0))))
        kind = "absolute counters" if absolute else "relative deltas"
        out.append(f"| {kind} | {pname} | {fmt(worst)} | {fmt(one_count)} |")
        print(out[-1], flush=True)
    return out


def cpu() -> list[str]:
    """CPU per report at 8 kHz: pipeline.feed, pipeline.feed_batch, HID decode, frame decode,
    against a bare Arcball.drag on the same cursor positions, all in this run."""
    reports, raws = [], []
    for name in GESTURES:
        g = make_gesture(name, 8000, 1)
        fw = Firmware(Trackball(absolute=True), g)
        dec = Decoder()
        wire = fw.stream()
        t0 = time.perf_counter()
        dec.receive_data(wire)
        evs = dec.events_received()
        t_frame = time.perf_counter() - t0
        hello = next(e for e in evs if isinstance(e, Hello))
        hid = PointerDecoder(hello.descriptor)
        ins = [e for e in evs if isinstance(e, InputReport)]
        t0 = time.perf_counter()
        decoded = [hid.decode_bytes(e.data, e.t_us) for e in ins]
        t_hid = time.perf_counter() - t0
        true_xy = [(cx / CPR, -cy / CPR) for cx, cy in fw.truth.counts]
        reports.append((hid, decoded, ins, t_frame, t_hid, true_xy))
    n = sum(len(r[1]) for r in reports)
    best = {}
    for _ in range(3):  # best of three: the machine is shared
        t_feed = t_batch = t_drag = 0.0
        for hid, decoded, ins, _, _, xy in reports:
            pipe = Pipeline("cpu", hid.axes, settings())
            t0 = time.perf_counter()
            for rep in decoded:
                pipe.feed(rep)
            t_feed += time.perf_counter() - t0
            cols = hid.decode_batch([e.data for e in ins])
            tus = np.array([e.t_us for e in ins], dtype=np.int64)
            pipe2 = Pipeline("cpu", hid.axes, settings())
            t0 = time.perf_counter()
            pipe2.feed_batch(cols, tus)
            t_batch += time.perf_counter() - t0
            # The peer: a bare Arcball.drag per report on the true cursor positions.
            ball = arcball.Arcball(wrap=True)
            ball.begin(0.0, 0.0)
            drag = ball.drag
            t0 = time.perf_counter()
            for x, y in xy:
                drag(x, y)
            t_drag += time.perf_counter() - t0
        for k, v in (("feed", t_feed), ("batch", t_batch), ("drag", t_drag)):
            best[k] = min(best.get(k, math.inf), v)
    t_frame = sum(r[3] for r in reports)
    t_hid = sum(r[4] for r in reports)
    us = {k: v / n * 1e6 for k, v in best.items()}
    lines = ["| stage (8 kHz gesture set, %d reports) | us per report | vs bare Arcball.drag |" % n,
             "|---|---|---|",
             f"| bare `Arcball.drag` (peer) | {us['drag']:.2f} | 1.0 |",
             f"| `Pipeline.feed` (tracker, dead band, 1-euro, clutch, Arcball) | {us['feed']:.2f} | "
             f"{us['feed'] / us['drag']:.1f} |",
             f"| `Pipeline.feed_batch` (same result, bit for bit) | {us['batch']:.2f} | {us['batch'] / us['drag']:.1f} |",
             f"| HID decode (`decode_bytes`) | {t_hid / n * 1e6:.2f} | {t_hid / n * 1e6 / us['drag']:.1f} |",
             f"| frame decode (`framing.Decoder`) | {t_frame / n * 1e6:.2f} | {t_frame / n * 1e6 / us['drag']:.1f} |",
             f"| feed at 8 kHz = share of one core | {us['feed'] * 8000 / 1e4:.2f} % | |",
             f"| feed_batch throughput | {1e6 / us['batch']:,.0f} reports/s | |"]
    for line in lines:
        print(line, flush=True)
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rates and profiles (smoke run)")
    parser.add_argument("--rest-seconds", type=float, default=60.0, help="duration of the rest-jitter case")
    parser.add_argument("--markdown", metavar="FILE", help="also write the tables to FILE")
    parser.add_argument("--only", metavar="SECTIONS", default="",
                        help="comma-separated sections to run (accuracy, rest, lag, flick, loops, cpu); default all")
    args = parser.parse_args(argv)
    only = {x.strip() for x in args.only.split(",") if x.strip()}
    unknown = only - {"accuracy", "rest", "lag", "flick", "loops", "cpu"}
    if unknown:
        parser.error(f"unknown section(s) {sorted(unknown)}")
    wanted = lambda name: not only or name in only  # noqa: E731
    sample = Firmware(Trackball(absolute=True), gestures.make("rest", 1000, duration_s=0.01)).stream()
    frame_bytes = max(len(c) for c in sample.split(b"\x00")[2:] if c) + 1
    all_profiles = profiles(frame_bytes)
    rates = [1000, 20] if args.quick else [125, 1000, 8000, 20]
    started = time.perf_counter()
    sections = {}
    print(f"# frame {frame_bytes} bytes: bit error rate 1e-4 -> {all_profiles['moderate']['corrupt']:.4f} of frames",
          flush=True)
    steps = (("accuracy", "accuracy", lambda: accuracy(rates, all_profiles, args.quick)[0]),
             ("rest", "rest jitter", lambda: rest_jitter(10.0 if args.quick else args.rest_seconds)),
             ("lag", "filter lag", filter_lag), ("flick", "flick", flick),
             ("loops", "closed loops", lambda: closed_loops(all_profiles)), ("cpu", "cpu", cpu))
    for name, title, step in steps:
        if wanted(name):
            print(f"## {title}", flush=True)
            sections[name] = step()
    print(f"# total {time.perf_counter() - started:.0f} s", flush=True)
    if args.markdown:
        Path(args.markdown).write_text("\n\n".join("\n".join(v) for v in sections.values()) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
