"""Benchmark: a controller re-designed on the diagnosed plant tracks the real stage better.

For each case the *real* plant is a nominal stage plus one concealed effect (hysteresis, creep,
delay, gain, resonance), built with the physics core (``physics.Plant``), never with the
diagnosis's own chain blocks.  Then, as a user would:

1. an open-loop identification run (slow triangle + steps + band-limited noise) is recorded on
   the real plant and simulated on the nominal one; ``piezo-diagnose``'s pipeline compares them
   and its ``--patch`` plant (``diagnose.patch.chain_to_plant`` on the nominal) is taken;
2. the controller is designed with ``control.redesign`` on the nominal plant and on the
   patched plant (same procedure: model, feed-forward, delay compensation);
3. both track a reference the identification never saw (sines and smoothed plateaus) on the
   real plant; the RMSE of the true position (no sensor noise in the score) after a settling
   time is compared.

Goal: median RMSE reduction >= 30 %, no case worse by more than 5 %.  Seeds: ``tuning`` cases
(0, 1, ...) were looked at while developing; ``sealed`` cases (500 000 + i) are run whole, by
this benchmark only, and are what the top-level figures report.

    python -m piezo_ros.bench.redesign [--tuning N] [--sealed N] [--algorithm pid] [--quick]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

from piezo_ros.physics import (
    Amplifier,
    BoucWen,
    Creep,
    Delay,
    LinearDynamics,
    Mode,
    Plant,
    PlantDescription,
    Sensor,
)

__all__ = ["EFFECTS", "RedesignCase", "main", "make_case", "run_case", "run_cases"]

EFFECTS = ("hysteresis", "creep", "time_delay", "gain_mismatch", "resonance")
SEALED_OFFSET = 500_000
OUTPUT = Path("bench_output") / "redesign.json"
SETTLE_S = 0.15  # tracking error counted after this time [s]


@dataclass(frozen=True)
class RedesignCase:
    """Nominal and real plant, the identification command, and the tracking reference."""

    seed: int
    part: str
    effect: str
    nominal: PlantDescription
    real: PlantDescription
    command: np.ndarray  # identification run [V]
    reference: Callable[[Any], Any]
    duration: float  # of the tracking run [s]


def _stage(rng: np.random.Generator) -> PlantDescription:
    """A one-mode stage (the book's ch. 4 kind) at 2-5 kHz with an amplifier of gain 10."""
    T = 1.0 / float(rng.choice([2000.0, 2500.0, 4000.0, 5000.0]))
    fn = float(rng.uniform(300.0, min(1200.0, 0.3 / T)))
    zeta = float(rng.uniform(0.02, 0.12))
    dc = float(rng.uniform(0.3e-6, 0.9e-6))  # m per actuator volt
    return PlantDescription(
        name=f"stage_{fn:.0f}hz",
        sample_time=T,
        amplifier=Amplifier(v_min=-2.0, v_max=10.0, gain=10.0),
        dynamics=LinearDynamics(modes=(Mode(dc, fn, zeta),)),
        sensor=Sensor(
            noise_std=float(rng.uniform(2e-9, 8e-9)),
            quantisation=float(rng.choice([0.0, 1.5e-9])),
        ),
    )


def _bouc_wen(rng: np.random.Generator) -> BoucWen:
    """A loop of 8-18 % of the range over 0-100 V at the actuator (ch4_stage: 14 %)."""
    beta = float(rng.uniform(0.015, 0.05))
    return BoucWen(float(rng.uniform(0.15, 0.4)), beta, float(rng.uniform(-0.5, 0.8)) * beta)


def _with_effect(
    rng: np.random.Generator, nominal: PlantDescription, effect: str
) -> PlantDescription:
    mode = nominal.dynamics.modes[0]
    if effect == "hysteresis":
        return replace(nominal, hysteresis=_bouc_wen(rng))
    if effect == "creep":
        n = int(rng.integers(1, 3))
        share = float(rng.uniform(0.04, 0.12))  # of the fast DC gain
        w = rng.dirichlet(np.ones(n))
        taus = np.sort(rng.uniform(0.05, 0.8, n))
        return replace(
            nominal,
            creep=Creep(
                gains=tuple(float(v) for v in share * mode.dc_gain * w),
                time_constants=tuple(float(v) for v in taus),
            ),
        )
    if effect == "time_delay":
        steps = int(rng.integers(1, 5))
        return replace(nominal, delay=Delay(time=steps * nominal.sample_time))
    if effect == "gain_mismatch":
        ratio = float(rng.choice([rng.uniform(0.7, 0.88), rng.uniform(1.12, 1.4)]))
        amp = nominal.amplifier
        return replace(nominal, amplifier=replace(amp, gain=amp.gain * ratio))
    if effect == "resonance":
        # a second structural mode above the first (modal sum, ZOH by the physics core)
        f2 = float(rng.uniform(1.5, 3.0)) * mode.natural_frequency
        f2 = min(f2, 0.35 / nominal.sample_time)
        extra = Mode(
            float(rng.uniform(0.06, 0.2)) * mode.dc_gain, f2, float(rng.uniform(0.01, 0.05))
        )
        return replace(nominal, dynamics=LinearDynamics(modes=(mode, extra)))
    msg = f"unknown effect {effect!r}; expected one of {', '.join(EFFECTS)}"
    raise ValueError(msg)


def _identification_command(rng: np.random.Generator, desc: PlantDescription) -> np.ndarray:
    """Slow triangle (loops), plateaus (creep), band-limited noise (dynamics, delay) [V]."""
    T = desc.sample_time
    n = round(float(rng.uniform(2.5, 3.5)) / T)
    t = np.arange(n) * T
    vmax = desc.amplifier.v_max
    f_tri = float(rng.uniform(1.0, 2.5))
    tri = (2 / np.pi) * np.arcsin(np.sin(2 * np.pi * f_tri * t - np.pi / 2))
    steps = np.zeros(n)
    for e in np.sort(rng.choice(np.arange(n // 10, n - n // 10), 5, replace=False)):
        steps[e:] = float(rng.uniform(-0.15, 0.15))
    b, a = signal.butter(2, float(rng.uniform(0.15, 0.35)))
    w = signal.lfilter(b, a, rng.standard_normal(n))
    w = 0.06 * w / max(float(np.std(w)), 1e-12)
    ramp = np.clip(t / 0.1, 0.0, 1.0)
    return ramp * vmax * (0.45 + 0.3 * tri + steps + w)


def _reference(rng: np.random.Generator, desc: PlantDescription) -> Callable[[Any], Any]:
    """Sines (1-30 Hz) or smoothed plateaus with a sine, from rest, inside the stage's range."""
    span = float(desc.dynamics.dc_gain()) * desc.amplifier.gain * desc.amplifier.v_max
    f1, f2 = float(rng.uniform(1.0, 5.0)), float(rng.uniform(8.0, 30.0))
    a1, a2 = span * float(rng.uniform(0.1, 0.25)), span * float(rng.uniform(0.02, 0.06))
    ph = float(rng.uniform(0, 2 * np.pi))
    plateaus = bool(rng.integers(0, 2))
    levels = span * rng.uniform(-0.15, 0.15, 4)

    def ref(t: Any) -> Any:
        t = np.asarray(t, dtype=float)
        ramp = 0.5 - 0.5 * np.cos(np.pi * np.clip(t / 0.1, 0.0, 1.0))
        r = 0.4 * span + a1 * np.sin(2 * np.pi * f1 * t) + a2 * np.sin(2 * np.pi * f2 * t + ph)
        if plateaus:
            r = 0.4 * span + a2 * np.sin(2 * np.pi * f2 * t + ph)
            for i, lev in enumerate(levels):  # raised-cosine moves every 0.4 s
                r = r + lev * (
                    0.5 - 0.5 * np.cos(np.pi * np.clip((t - 0.3 - 0.4 * i) / 0.03, 0, 1))
                )
        return ramp * r

    return ref


def make_case(seed: int, effect: str, part: str = "tuning") -> RedesignCase:
    """Case ``seed`` of ``effect``; the seed fixes plant, effect, commands and noise."""
    rng = np.random.default_rng(seed)
    nominal = _stage(rng)
    if effect != "hysteresis" and rng.random() < 0.5:
        nominal = replace(nominal, hysteresis=_bouc_wen(rng))  # modelled: in both plants
    real = _with_effect(rng, nominal, effect)
    return RedesignCase(
        seed,
        part,
        effect,
        nominal,
        real,
        _identification_command(rng, nominal),
        _reference(rng, nominal),
        2.0,
    )


def case_list(n: int, part: str) -> list[tuple[int, str]]:
    """``n`` (seed, effect) rows cycling through the effects; seeds disjoint per part."""
    base = {"tuning": 0, "sealed": SEALED_OFFSET}[part]
    return [(base + i, EFFECTS[i % len(EFFECTS)]) for i in range(n)]


def diagnose_case(case: RedesignCase) -> tuple[PlantDescription, list[str], float]:
    """(patched plant, effect names, seconds): the tool on the identification run."""
    from piezo_ros.diagnose import Diagnoser
    from piezo_ros.diagnose.align import Recording
    from piezo_ros.diagnose.patch import chain_to_plant, plant_to_chain

    u = case.command
    T = case.nominal.sample_time
    t = np.arange(u.size) * T
    ok = np.ones(u.size, dtype=bool)
    y_sim = Plant(case.nominal, seed=case.seed + 1).simulate(u).position
    y_real = Plant(case.real, seed=case.seed + 2).simulate(u).position
    sim = Recording(t, u[:, None], y_sim, ok, T, name="sim")
    real = Recording(t, u[:, None], y_real, ok.copy(), T, name="real")
    t0 = time.perf_counter()
    res = Diagnoser().fit(sim, real, plant_to_chain(case.nominal)).result_
    patched = chain_to_plant(res.patched, base=case.nominal, effects=res.names)
    return patched, res.names, time.perf_counter() - t0


def track(case: RedesignCase, design_on: PlantDescription, algorithm: str) -> float:
    """RMSE [m] of the true position on the real plant, controller designed on ``design_on``."""
    from piezo_ros.control.closed_loop import run_closed_loop
    from piezo_ros.control.metrics import rmse
    from piezo_ros.control.redesign import design_controller

    ctrl, _, _ = design_controller(design_on, algorithm)
    plant = Plant(case.real, seed=case.seed + 3)
    res = run_closed_loop(plant, ctrl, case.reference, case.duration)
    skip = round(SETTLE_S / case.real.sample_time)
    e = res.error_true[skip:]
    return rmse(e) if np.all(np.isfinite(e)) else math.inf


def run_case(seed: int, effect: str, part: str, algorithm: str = "pid") -> dict[str, Any]:
    """One row of the JSON."""
    case = make_case(seed, effect, part)
    patched, names, secs = diagnose_case(case)
    nominal = track(case, case.nominal, algorithm)
    redesigned = track(case, patched, algorithm)
    oracle = track(case, case.real, algorithm)
    return {
        "seed": seed,
        "part": part,
        "effect": effect,
        "diagnosed": names,
        "rmse_nominal_m": nominal,
        "rmse_redesigned_m": redesigned,
        "rmse_true_plant_m": oracle,
        "reduction": 1.0 - redesigned / nominal if nominal > 0 else 0.0,
        "diagnosis_s": secs,
    }


def summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Median reduction, worst case, and per effect."""
    if not rows:
        return {"n": 0}
    red = np.array([r["reduction"] for r in rows])
    per = {
        e: float(np.median([r["reduction"] for r in rows if r["effect"] == e]))
        for e in EFFECTS
        if any(r["effect"] == e for r in rows)
    }
    return {
        "n": len(rows),
        "median_reduction": float(np.median(red)),
        "worst_reduction": float(np.min(red)),
        "worse_than_5pct": int(np.sum(red < -0.05)),
        "per_effect_median": per,
        "goal_met": bool(np.median(red) >= 0.30 and np.min(red) >= -0.05),
    }


def run_cases(
    rows: Sequence[tuple[int, str]], part: str, algorithm: str, progress: bool
) -> list[dict[str, Any]]:
    out = []
    for seed, effect in rows:
        row = run_case(seed, effect, part, algorithm)
        out.append(row)
        if progress:
            print(
                f"{part} {seed} {effect:14s} diagnosed {','.join(row['diagnosed']) or 'none':24s}"
                f" nominal {row['rmse_nominal_m'] * 1e9:9.1f} nm  redesigned "
                f"{row['rmse_redesigned_m'] * 1e9:9.1f} nm  ({row['reduction']:+.0%})",
                file=sys.stderr,
                flush=True,
            )
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m piezo_ros.bench.redesign", description=__doc__)
    p.add_argument("--tuning", type=int, default=10, help="tuning cases (default 10)")
    p.add_argument("--sealed", type=int, default=15, help="sealed cases (default 15)")
    p.add_argument("--algorithm", default="pid", help="controller algorithm (default pid)")
    p.add_argument("--quick", action="store_true", help="5 tuning + 5 sealed cases")
    p.add_argument("-o", "--output", type=Path, default=OUTPUT)
    args = p.parse_args(argv)
    n_tune, n_seal = (5, 5) if args.quick else (args.tuning, args.sealed)
    t0 = time.perf_counter()
    tuning = run_cases(case_list(n_tune, "tuning"), "tuning", args.algorithm, True)
    sealed = run_cases(case_list(n_seal, "sealed"), "sealed", args.algorithm, True)
    s_sealed = summary(sealed)
    doc = {
        "algorithm": args.algorithm,
        "cases": sealed,
        "median_reduction": s_sealed.get("median_reduction"),
        "sealed": s_sealed,
        "tuning": {**summary(tuning), "cases": tuning},
        "elapsed_s": time.perf_counter() - t0,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(doc, indent=2), encoding="utf-8")
    print(json.dumps({k: doc[k] for k in ("median_reduction", "sealed")}, indent=2))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
