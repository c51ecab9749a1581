"""`make bench-monitor` -> bench_output/monitor.json: the live model monitor, offline.

Cases: a stage (the ch4 preset's structure, drawn per seed: mode, damping, gain, Bouc-Wen
loop, sensor noise) at 2 kHz runs a lab-like command (a slow sweep over the range, steps and a
multisine); at a known time t0 one plant parameter changes (one of the 9 vocabulary effects,
sized to 10x the sensor-noise RMS over the 2 s after t0, built with ``physics.Plant`` in forms
the candidates do not parametrise where the physics has them: log-law creep on the actuator
voltage as five first-order terms, an extra mode in the modal sum, an asymmetric dead zone,
a contact that acts back on the tip).  The real output is the effect plant's run spliced in at
t0 (same noise draw; a drift starts from zero at t0).  The monitor sees the samples one by one;
a fit runs when the monitor asks, in simulated time on a worker that is busy for the fit's
measured CPU time (a request made while it is busy waits; a newer one replaces it).

Per case: ``named`` is the effect reported 2 s after t0, ``latency_s`` when the true effect
was first reported (fit data end + fit CPU time - t0; null if not within the 2 s).
``false_warn_10min``: WARN entries over 10 simulated minutes with nothing changed;
``cpu_share``: process CPU time of the monitor core over that run / simulated time.

Seeds: the TUNING part (0, 1, ...) was looked at while setting the monitor up; the SEALED part
(900 004 + i) was not, and is what the top-level ``cases`` and ``named_within_2s`` hold;
900 000-900 003 were run once by earlier versions and looked at (``sealed_seen``).
``visible_after_s``: when the effect first exceeds 3x the noise after t0 (an effect that acts
only in a region of the command shows when the command gets there).

Run: ``python -m piezo_ros.bench.monitor [--tuning N] [--sealed N] [--minutes M] [--out PATH]``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize

from piezo_ros.monitor import OK, WARN, FitRequest, ModelMonitor, run_fit
from piezo_ros.physics import (
    BoucWen,
    Contact,
    Creep,
    DeadZone,
    Delay,
    LinearDynamics,
    Mode,
    Plant,
    PlantDescription,
    load_preset,
)

__all__ = ["EFFECTS", "MonitorCase", "main", "make_case", "run_case", "run_clean"]

EFFECTS = (
    "hysteresis",
    "creep",
    "resonance",
    "time_delay",
    "sensor_drift",
    "saturation",
    "dead_zone",
    "gain_mismatch",
    "contact_stiffness",
)
SEALED_OFFSET = 900_000
# 900 000-900 003 were run once each by earlier versions (900 000-900 001: the fit data split
# in time; 900 002-900 003: no fit for an episode that ended before it); their results were
# looked at, so they are kept as "sealed_seen" and the sealed part starts after them
SEEN_SEEDS = 4
GOAL_S = 2.0  # named within this of the onset
TARGET_X_NOISE = 10.0  # effect RMS over the goal span / sensor-noise RMS


@dataclass(frozen=True, eq=False)
class MonitorCase:
    """One run: nominal plant, command, measured output, the onset and the truth."""

    seed: int
    effect: str
    nominal: PlantDescription
    real: PlantDescription
    u: np.ndarray
    y: np.ndarray
    t0: float
    size_x_noise: float
    visible_after: float  # [s] after t0: the effect first exceeds 3x the noise


def _stage(rng: np.random.Generator) -> PlantDescription:
    """The ch4 preset's chain with its mode, gain, loop and noise drawn (2 kHz)."""
    base = load_preset("ch4_stage")
    f0 = float(rng.uniform(250.0, 500.0))
    zeta = float(rng.uniform(0.02, 0.1))
    dc = float(rng.uniform(0.35e-6, 0.75e-6))  # m per actuator volt
    w = 2 * math.pi * f0
    dyn = LinearDynamics(num=(dc * w * w,), den=(1.0, 2 * zeta * w, w * w))
    bw = base.hysteresis
    assert isinstance(bw, BoucWen)
    hyst = replace(bw, alpha=float(bw.alpha * rng.uniform(0.6, 1.2)))
    sensor = replace(base.sensor, noise_std=float(rng.uniform(2e-9, 5e-9)))
    return replace(base, name="monitor_stage", dynamics=dyn, hysteresis=hyst, sensor=sensor)


def _command(rng: np.random.Generator, n: int, T: float) -> np.ndarray:
    """A slow sweep over [-0.6, 8] V (every region visited each ~1 s), steps, a multisine."""
    t = np.arange(n) * T
    f1 = rng.uniform(0.7, 1.4)
    x = 0.5 - 0.5 * np.cos(2 * np.pi * f1 * t + rng.uniform(0, 0.5))
    for f in rng.uniform(4.0, 40.0, 3):
        x += 0.04 * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    edges = np.sort(rng.uniform(0.5, n * T, int(n * T / 0.7)))
    for e in edges:
        x[t >= e] += rng.uniform(-0.05, 0.05)
    x = (x - x.min()) / max(float(np.ptp(x)), 1e-12)
    fade = np.clip(t / 0.05, 0.0, 1.0)  # from rest
    return fade * (-0.6 + 8.6 * x)


def _with_effect(
    desc: PlantDescription, effect: str, s: float, t0: float, d: dict[str, float]
) -> PlantDescription:
    """The stage with effect strength ``s`` (its own scale per effect)."""
    if effect == "gain_mismatch":
        return replace(
            desc, amplifier=replace(desc.amplifier, gain=desc.amplifier.gain * (1 + d["sign"] * s))
        )
    if effect == "hysteresis":
        bw = desc.hysteresis
        assert isinstance(bw, BoucWen)
        beta = bw.beta * (1 + 2 * s)
        m = min(s, 1.0)  # the loop's shape moves towards another gamma / beta
        gamma = (1 - m) * bw.gamma + m * d["gamma_ratio"] * beta
        return replace(desc, hysteresis=BoucWen(bw.alpha * (1 + s), beta, gamma))
    if effect == "creep":
        dc = desc.dynamics.dc_gain()
        taus = tuple(float(x) for x in np.geomspace(0.01, 3.0, 5))
        return replace(desc, creep=Creep((s * dc / 5,) * 5, taus))
    if effect == "resonance":
        num, den = desc.dynamics.tfs()[0]
        extra = Mode(s * desc.dynamics.dc_gain(), d["f_extra"], d["z_extra"])
        nm, dm = extra.tf()
        new_num = np.polyadd(np.polymul((1 - s) * np.asarray(num), dm), np.polymul(nm, den))
        new_den = np.polymul(den, dm)
        return replace(desc, dynamics=LinearDynamics(num=tuple(new_num), den=tuple(new_den)))
    if effect == "time_delay":
        return replace(desc, delay=Delay(max(1, round(s)) * desc.sample_time))
    if effect == "sensor_drift":
        rate = d["sign"] * s
        return replace(desc, sensor=replace(desc.sensor, drift_rate=rate, offset=-rate * t0))
    if effect == "saturation":
        amp = desc.amplifier
        return replace(desc, amplifier=replace(amp, v_max=d["u_max"] - s))
    if effect == "dead_zone":
        return replace(desc, dead_zone=DeadZone(-s * d["asym"], s))
    if effect == "contact_stiffness":
        return replace(
            desc,
            contact=Contact(object_position=d["x_contact"], stiffness=s * 1e3, tip_stiffness=1e3),
        )
    raise KeyError(effect)


# first upper end of the strength search per effect (its own parameter scale)
_RANGES = {
    "gain_mismatch": 0.02,
    "hysteresis": 0.3,
    "creep": 0.01,
    "resonance": 0.5,
    "sensor_drift": 1e-6,
    "saturation": 1.0,
    "dead_zone": 0.3,
    "contact_stiffness": 0.2,
}


def make_case(seed: int, effect: str) -> MonitorCase:
    """Deterministic per (seed, effect)."""
    rng = np.random.default_rng([seed, EFFECTS.index(effect)])
    nominal = _stage(rng)
    T = nominal.sample_time
    t0 = float(rng.uniform(2.5, 4.0))
    n = round((t0 + GOAL_S + 0.1) / T)
    u = _command(rng, n, T)
    t = np.arange(n) * T
    nom = Plant(nominal, seed=seed).simulate(u)
    x_nom = nom.position_true
    d = {
        "sign": float(rng.choice([-1.0, 1.0])),
        "gamma_ratio": float(rng.uniform(-0.6, 0.8)),
        "f_extra": float(min(rng.uniform(1.4, 1.9) * _mode_hz(nominal), 850.0)),
        "z_extra": float(rng.uniform(0.01, 0.05)),
        "u_max": float(np.max(u)),
        "asym": float(rng.uniform(0.4, 1.0)),
        "x_contact": float(np.quantile(x_nom, 0.8)),
    }
    span = (t >= t0) & (t < t0 + GOAL_S)
    noise = nominal.sensor.noise_std

    def size(s: float) -> float:
        real = _with_effect(nominal, effect, s, t0, d)
        res = Plant(real, seed=seed).simulate(u)
        y_true = real.sensor.measure(res.position_true, t, 0.0)
        y_nom = nominal.sensor.measure(x_nom, t, 0.0)
        return float(np.sqrt(np.mean((y_true - y_nom)[span] ** 2))) / noise

    if effect == "time_delay":
        s = 1.0  # whole samples only in the physics core: the smallest, its size is reported
    else:
        hi = _RANGES[effect]
        for _ in range(8):  # widen until the effect reaches the target size
            if size(hi) >= TARGET_X_NOISE:
                break
            hi *= 3.0
        s = float(
            optimize.brentq(lambda v: size(v) - TARGET_X_NOISE, 1e-9 * hi, hi, xtol=1e-6 * hi)
        )
    real = _with_effect(nominal, effect, s, t0, d)
    res = Plant(real, seed=seed).simulate(u)
    y = np.where(t < t0, nom.position, res.position)
    diff = real.sensor.measure(res.position_true, t, 0.0) - nominal.sensor.measure(x_nom, t, 0.0)
    shows = np.flatnonzero((t >= t0) & (np.abs(diff) > 3 * noise))
    visible = float(t[shows[0]] - t0) if shows.size else math.nan
    return MonitorCase(seed, effect, nominal, real, u, y, t0, size(s), visible)


def _mode_hz(desc: PlantDescription) -> float:
    den = desc.dynamics.tfs()[0][1]
    return math.sqrt(den[-1]) / (2 * math.pi)


def run_case(case: MonitorCase) -> dict[str, Any]:
    """The monitor over one case with a simulated worker; the case's row of the JSON."""
    mon = ModelMonitor(case.nominal)
    T = case.nominal.sample_time
    free_at = 0.0  # simulated time the worker is free
    waiting: FitRequest | None = None
    reports: list[tuple[float, str, float]] = []  # (time available, effect, fit cpu)
    warn_before = 0
    first_warn = math.nan
    prev = OK
    for k, (uk, yk) in enumerate(zip(case.u.tolist(), case.y.tolist(), strict=True)):
        w = mon.add(uk, yk)
        if w is not None:
            if w.level >= WARN and prev == OK:
                if w.t_end < case.t0:
                    warn_before += 1
                elif math.isnan(first_warn):
                    first_warn = w.t_end - case.t0
            prev = w.level
        req = mon.take_fit_request()
        if req is not None:
            waiting = req  # a newer request replaces one still waiting
        now = (k + 1) * T
        if waiting is not None and now >= free_at:
            res = run_fit(waiting, case.nominal)
            free_at = now + res.cpu_s
            mon.apply_fit(res)
            reports.append((free_at, res.effect, res.cpu_s))
            waiting = None
    deadline = case.t0 + GOAL_S
    shown = [r for r in reports if r[0] <= deadline]
    named = shown[-1][1] if shown else "none"
    right = [r[0] - case.t0 for r in shown if r[1] == case.effect]
    return {
        "effect": case.effect,
        "seed": case.seed,
        "named": named,
        "latency_s": round(right[0], 3) if right else None,
        "correct": named == case.effect,
        "detected_after_s": None if math.isnan(first_warn) else round(first_warn, 3),
        "warn_before_onset": warn_before,
        "size_x_noise": round(case.size_x_noise, 2),
        "visible_after_s": round(case.visible_after, 3),
        "fits": [
            {"available_s": round(a - case.t0, 3), "effect": e, "cpu_s": round(c, 3)}
            for a, e, c in reports
        ],
    }


def run_clean(seed: int, minutes: float) -> dict[str, Any]:
    """Nothing changed for ``minutes`` simulated minutes: WARN entries and CPU share."""
    rng = np.random.default_rng([seed, 99])
    desc = _stage(rng)
    T = desc.sample_time
    n = round(minutes * 60.0 / T)
    u = _command(rng, n, T)
    y = Plant(desc, seed=seed).simulate(u).position
    mon = ModelMonitor(desc)
    c0 = time.process_time()
    windows = mon.feed(u, y)
    cpu = time.process_time() - c0
    entries = sum(1 for a, b in itertools.pairwise(windows) if a.level == OK < b.level) + int(
        bool(windows) and windows[0].level > OK
    )
    ratios = np.array([w.ratio for w in windows])
    return {
        "seed": seed,
        "minutes": minutes,
        "warn_entries": entries,
        "windows": len(windows),
        "max_ratio": float(np.max(ratios)) if ratios.size else None,
        "median_ratio": float(np.median(ratios)) if ratios.size else None,
        "cpu_s": cpu,
        "cpu_share": cpu / (n * T),
    }


def _part(seeds: Sequence[int]) -> list[dict[str, Any]]:
    rows = []
    for seed in seeds:
        for eff in EFFECTS:
            row = run_case(make_case(seed, eff))
            print(
                f"seed {seed} {eff:18s} -> {row['named']:18s} latency {row['latency_s']} "
                f"size {row['size_x_noise']}x",
                file=sys.stderr,
                flush=True,
            )
            rows.append(row)
    return rows


def _count(rows: list[dict[str, Any]]) -> list[int]:
    """Effects named within the goal, per seed (rows come in blocks of the 9 effects)."""
    n = len(EFFECTS)
    return [sum(r["correct"] for r in rows[i : i + n]) for i in range(0, len(rows), n)]


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m piezo_ros.bench.monitor", description=__doc__)
    p.add_argument("--tuning", type=int, default=1, help="tuning seeds (0..N-1)")
    p.add_argument("--sealed", type=int, default=2, help="sealed seeds (900004 + i)")
    p.add_argument(
        "--seen", type=int, default=4, help="seeds of the seen sealed range (900000 + i)"
    )
    p.add_argument("--minutes", type=float, default=10.0, help="length of the clean run")
    p.add_argument("--out", default="bench_output/monitor.json")
    args = p.parse_args(argv)
    t_wall = time.perf_counter()
    sealed = _part([SEALED_OFFSET + SEEN_SEEDS + i for i in range(args.sealed)])
    seen = _part([SEALED_OFFSET + i for i in range(min(args.seen, SEEN_SEEDS))])
    tuning = _part(list(range(args.tuning)))
    clean = run_clean(SEALED_OFFSET + 500, args.minutes)
    per_seed = _count(sealed)
    out = {
        "cases": sealed,
        "named_within_2s": per_seed,
        "goal": f">= 6 of {len(EFFECTS)} effects named within {GOAL_S} s of the onset",
        "false_warn_10min": clean["warn_entries"],
        "cpu_share": clean["cpu_share"],
        "clean_run": clean,
        "sealed_seen": {"cases": seen, "named_within_2s": _count(seen)},
        "tuning": {"cases": tuning, "named_within_2s": _count(tuning)},
        "wall_s": time.perf_counter() - t_wall,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2), encoding="utf-8")
    print(
        f"monitor: named within {GOAL_S} s (sealed, per seed) {per_seed} of {len(EFFECTS)}; "
        f"false WARN in {args.minutes:g} min: {clean['warn_entries']}; "
        f"CPU {100 * clean['cpu_share']:.1f} % of a core -> {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
