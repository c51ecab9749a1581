"""Benchmark of piezo-diagnose: own-family cases, independent cases (physics-core real plants,
tuning and sealed seeds), run time vs length, the FSM real data.

    python -m piezo_ros.bench.diagnose [--cases N] [--independent 19,57] [--lengths 10000,50000]
      [--parts cases,independent,scaling,timing,fsm_timing,fsm] [--no-fsm]
      -> bench_output/diagnose.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from piezo_ros.data import FSM_DIR
from piezo_ros.diagnose import TimeSeries, case_kinds, diagnose, make_case
from piezo_ros.errors import DiagnosisError
from piezo_ros.memo import clear_all

__all__ = [
    "main",
    "parts_summary",
    "run_cases",
    "run_fsm_timing",
    "run_independent",
    "run_independent_parts",
    "run_timing",
    "summarise_rows",
    "wilson_interval",
    "write_bag",
]

FSM = FSM_DIR
OUT = Path("bench_output") / "diagnose.json"


def write_bag(
    path: str | Path,
    commands: Sequence[tuple[str, TimeSeries]],
    output_topic: str,
    t_stamp: np.ndarray,
    t_log: np.ndarray,
    positions: np.ndarray,
) -> Path:
    """A rosbag2 (MCAP) with Float64 command topics (log-timed) and a stamped JointState."""
    from piezo_ros.bag import BagWriter
    from piezo_ros.timebase import s_to_ns, split_ns

    path = Path(path)
    with BagWriter(path) as w:
        ts = w.typestore
        F64 = ts.types["std_msgs/msg/Float64"]
        JS = ts.types["sensor_msgs/msg/JointState"]
        Hdr = ts.types["std_msgs/msg/Header"]
        Time = ts.types["builtin_interfaces/msg/Time"]
        for topic, _ in commands:
            w.add_topic(topic, "std_msgs/msg/Float64")
        w.add_topic(output_topic, "sensor_msgs/msg/JointState")
        events: list[tuple[float, int, str, Any]] = []
        for topic, s in commands:
            t_cmd = s.t_log if s.t_log is not None else s.t
            events += [
                (float(tl), 0, topic, float(v)) for tl, v in zip(t_cmd, s.values, strict=False)
            ]
        pos2 = positions.reshape(positions.shape[0], -1)
        for i, (tl, tsv) in enumerate(zip(t_log, t_stamp, strict=False)):
            events.append((float(tl), 1, output_topic, (float(tsv), pos2[i])))
        events.sort(key=lambda e: (e[0], e[1]))
        empty = np.zeros(0)
        for tl, kind, topic, payload in events:
            if kind == 0:
                w.write(topic, s_to_ns(tl), F64(data=payload))
            else:
                sec, nsec = split_ns(s_to_ns(payload[0]))
                msg = JS(
                    header=Hdr(stamp=Time(sec=sec, nanosec=nsec), frame_id=""),
                    name=[],
                    position=np.asarray(payload[1], dtype=np.float64),
                    velocity=empty,
                    effort=empty,
                )
                w.write(topic, s_to_ns(tl), msg)
    return path


def write_case_bags(case, directory: str | Path) -> tuple[Path, Path]:
    """The case's sim and real runs as bags (``/stage/command``, ``/stage/joint_states``)."""
    d = Path(directory)
    out = []
    for name, ser in (("sim", case.sim_series), ("real", case.real_series)):
        p = ser["position"]
        out.append(
            write_bag(
                d / name,
                [("/stage/command", ser["command"])],
                "/stage/joint_states",
                p.t,
                p.t_log,
                p.values,
            )
        )
    return out[0], out[1]


def run_cases(n: int, progress: bool = False, n_samples: int = 12_000) -> dict:
    """Diagnose ``n`` generated cases; accuracy, false alarms, reductions, after/noise ratios."""
    rows: list[dict[str, Any]] = []
    for i, (seed, kind) in enumerate(case_kinds(n)):
        case = make_case(seed, kind, n=n_samples)
        sim, real = case.recordings()
        t0, c0 = time.perf_counter(), time.process_time()
        res = diagnose(sim, real)
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        truth = list(case.truth)
        got = res.names
        s = res.summary
        red = (
            1 - (s.holdout_rmse_after / s.holdout_rmse_before) ** 2 if s.holdout_rmse_before else 0
        )
        row: dict[str, Any] = {
            "seed": seed,
            "kind": kind,
            "truth": truth,
            "found": got,
            "top1": (not truth and not got) or (bool(truth) and bool(got) and got[0] in truth),
            "top2": (not truth and not got)
            or (
                bool(truth) and set(truth) <= set(got[:2])
                if len(truth) > 1
                else bool(got) and truth[0] in got[:2]
            ),
            "exact": sorted(truth) == sorted(got),
            "noise_rms": case.noise_rms,
            "noise_floor": res.noise_floor,
            "holdout_before": s.holdout_rmse_before,
            "holdout_after": s.holdout_rmse_after,
            "holdout_reduction": red,
            "after_over_noise": s.holdout_rmse_after / case.noise_rms,
            "after_over_floor": s.holdout_rmse_after / res.noise_floor,
            "target_ratio": case.target_ratio,
            "closed_loop": case.closed_loop,
            "seconds": dt,
            "cpu_seconds": dc,
        }
        rows.append(row)
        if progress:
            print(
                f"[{i + 1}/{n}] {kind:32s} truth={truth} found={got} "
                f"{s.holdout_rmse_before * 1e9:.1f}->{s.holdout_rmse_after * 1e9:.1f} nm "
                f"({dt:.1f}s)",
                file=sys.stderr,
                flush=True,
            )
    eff = [r for r in rows if r["truth"]]
    none = [r for r in rows if not r["truth"]]
    return {
        "n_cases": len(rows),
        "top1_accuracy": float(np.mean([r["top1"] for r in eff])) if eff else None,
        "top2_accuracy": float(np.mean([r["top2"] for r in eff])) if eff else None,
        "exact_set_accuracy": float(np.mean([r["exact"] for r in rows])),
        "false_alarm_rate_none": float(np.mean([bool(r["found"]) for r in none])) if none else None,
        "median_holdout_reduction": float(np.median([r["holdout_reduction"] for r in eff])),
        "median_after_over_noise_floor": float(np.median([r["after_over_floor"] for r in eff])),
        "share_after_within_1p5_floor": float(np.mean([r["after_over_floor"] <= 1.5 for r in eff])),
        "median_seconds_per_case": float(np.median([r["seconds"] for r in rows])),
        "median_cpu_seconds_per_case": float(np.median([r["cpu_seconds"] for r in rows])),
        "samples_per_case": n_samples,
        "goals": {
            "top1": 0.95,
            "false_alarms": 0.05,
            "median_reduction": 0.8,
            "after_over_floor": 1.5,
        },
        "cases": rows,
    }


def _score_row(truth: Sequence[str], got: Sequence[str]) -> dict[str, bool]:
    """top-1: the first name is a true effect (none for none); top-2: all true in the first two."""
    truth, got = list(truth), list(got)
    if not truth:
        return {"top1": not got, "top2": not got, "exact": not got}
    top2 = set(truth) <= set(got[:2]) if len(truth) > 1 else truth[0] in got[:2]
    return {
        "top1": bool(got) and got[0] in truth,
        "top2": top2,
        "exact": sorted(truth) == sorted(got),
    }


def wilson_interval(hits: int, n: int, z: float = 1.96) -> tuple[float, float] | None:
    """Wilson score interval of a binomial proportion (95 % for z = 1.96), None for n = 0.

    Why Wilson: with tens of cases and rates near 0 or 1 the normal (Wald) interval collapses
    to a point (0/9 false alarms would claim [0, 0]); Wilson's stays honest at the edges."""
    if n <= 0:
        return None
    p = hits / n
    scale = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / scale
    half = z / scale * float(np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)))
    return max(0.0, centre - half), min(1.0, centre + half)


# the smallest effect of the independent design (1.5-40x the sensor noise RMS)
MIN_EFFECT_OVER_NOISE = 1.5


def summarise_rows(rows: list[dict]) -> dict:
    """Point figures of scored rows with counts and Wilson intervals (goals need both)."""
    eff = [r for r in rows if r["truth"]]
    none = [r for r in rows if not r["truth"]]

    def mean(key: str, sel: list[dict]) -> float | None:
        return float(np.mean([r[key] for r in sel])) if sel else None

    hits = sum(bool(r["top1"]) for r in eff)
    alarms = sum(bool(r["found"]) for r in none)
    # an effect the generator could not make as large as the design's smallest (1.5x the
    # noise; its strength at the cap) stays counted; listed, and top-1 without them beside
    small = [r for r in eff if r.get("effect_over_noise", np.inf) < MIN_EFFECT_OVER_NOISE]
    sized = [r for r in eff if r.get("effect_over_noise", np.inf) >= MIN_EFFECT_OVER_NOISE]
    return {
        "n_cases": len(rows),
        "n_effect_cases": len(eff),
        "n_none_cases": len(none),
        "top1_accuracy": mean("top1", eff),
        "top1_hits": hits,
        "top1_wilson95": wilson_interval(hits, len(eff)),
        "top2_accuracy": mean("top2", eff),
        "exact_set_accuracy": mean("exact", rows),
        "false_alarm_rate_none": alarms / len(none) if none else None,
        "false_alarms": alarms,
        "false_alarm_wilson95": wilson_interval(alarms, len(none)),
        "median_holdout_reduction": float(np.median([r["holdout_reduction"] for r in eff]))
        if eff
        else None,
        "below_min_effect": [r["seed"] for r in small if "seed" in r],
        "top1_accuracy_min_effect": mean("top1", sized),
    }


def _independent_row(seed: int, family: str, part: str) -> tuple[str, dict[str, Any]]:
    """One independent case diagnosed: ("row", scores) or ("excluded", why)."""
    from piezo_ros.bench.diagnose_independent import make_independent_case
    from piezo_ros.diagnose._blas import single_thread_blas

    single_thread_blas()
    case = make_independent_case(seed, family, part)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        res = diagnose(case.sim, case.real, unit=case.unit)
    except DiagnosisError as exc:  # an unusable pair (e.g. a diverged simulation): listed
        return "excluded", {"seed": seed, "family": family, "reason": str(exc)}
    dt, dc = time.perf_counter() - t0, time.process_time() - c0
    s = res.summary
    red = 1 - (s.holdout_rmse_after / s.holdout_rmse_before) ** 2 if s.holdout_rmse_before else 0
    return "row", {
        "seed": seed,
        "family": family,
        "truth": list(case.truth),
        "found": res.names,
        **_score_row(case.truth, res.names),
        "controller": case.controller,
        "unit": case.unit,
        "noise_rms": case.noise_rms,
        "noise_floor": res.noise_floor,
        "floor_over_noise": res.noise_floor / case.noise_rms,
        "target_ratio": case.target_ratio,
        "effect_over_noise": case.effect_rms,
        "holdout_before": s.holdout_rmse_before,
        "holdout_after": s.holdout_rmse_after,
        "holdout_reduction": red,
        "seconds": dt,
        "cpu_seconds": dc,
        **case.info,
    }


def run_independent(n: int, part: str, progress: bool = False, jobs: int = 1) -> dict:
    """Diagnose ``n`` independent cases (physics-core real plants) of one seed ``part``, in
    ``jobs`` processes (each case is independent; the rows keep the case order)."""
    from piezo_ros.bench.diagnose_independent import case_list

    todo = case_list(n, part)
    rows: list[dict[str, Any]] = []
    excluded: list[dict[str, Any]] = []

    def report(i: int, kind: str, row: dict[str, Any]) -> None:
        if progress and kind == "row":
            print(
                f"[{part} {i + 1}/{n}] seed {row['seed']} {row['family']:24s} "
                f"{row['controller']:6s} x{row['effect_over_noise']:5.1f} truth={row['truth']} "
                f"found={row['found']} floor/noise={row['floor_over_noise']:.2f} "
                f"red={row['holdout_reduction']:.0%} ({row['seconds']:.1f}s)",
                file=sys.stderr,
                flush=True,
            )

    done: list[tuple[str, dict[str, Any]] | None] = [None] * len(todo)
    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # the slowest cases first (the gripper's switched contact is simulated sample by
        # sample), so they do not finish last alone; rows are reported as they finish and
        # kept in the case order
        order = sorted(range(len(todo)), key=lambda i: not todo[i][1].startswith("gripper"))
        with ProcessPoolExecutor(jobs) as pool:
            futures = {pool.submit(_independent_row, *todo[i], part): i for i in order}
            for fut in as_completed(futures):
                i = futures[fut]
                res = fut.result()
                done[i] = res
                report(i, *res)
    else:
        for i, (seed, family) in enumerate(todo):
            res = _independent_row(seed, family, part)
            done[i] = res
            report(i, *res)
    for item in done:
        assert item is not None
        kind, row = item
        (excluded if kind == "excluded" else rows).append(row)
    fams: dict[str, list[dict]] = {}
    for r in rows:
        fams.setdefault(r["family"], []).append(r)
    out = summarise_rows(rows)
    out["per_family"] = {
        f: {
            "n": len(rs),
            "top1": float(np.mean([r["top1"] for r in rs])),
            "top1_hits": sum(bool(r["top1"]) for r in rs),
            "found": [r["found"] for r in rs],
            "effect_over_noise": [round(r["effect_over_noise"], 2) for r in rs],
            "controller": [r["controller"] for r in rs],
            "median_holdout_reduction": float(np.median([r["holdout_reduction"] for r in rs])),
        }
        for f, rs in fams.items()
    }
    out["median_floor_over_noise"] = float(np.median([r["floor_over_noise"] for r in rows]))
    out["median_seconds_per_case"] = float(np.median([r["seconds"] for r in rows]))
    out["cases"] = rows
    out["excluded"] = excluded
    return out


def run_scaling(lengths: Sequence[int]) -> list[dict]:
    """Run time of one diagnosis (creep case, 5 kHz) against the record length."""
    out = []
    for n in lengths:
        case = make_case(4242, "open:creep", n=n, messy=False)
        sim, real = case.recordings()
        t0, c0 = time.perf_counter(), time.process_time()
        res = diagnose(sim, real)
        out.append(
            {
                "samples": n,
                "seconds": time.perf_counter() - t0,
                "cpu_seconds": time.process_time() - c0,
                "found": res.names,
                "record_seconds": n * 2e-4,
            }
        )
        print(
            f"scaling: {n} samples {out[-1]['seconds']:.1f} s wall, "
            f"{out[-1]['cpu_seconds']:.1f} s cpu, found {res.names}",
            file=sys.stderr,
            flush=True,
        )
    return out


def _reference_workload(n: int) -> tuple[float, float]:
    """(wall, CPU) seconds of a fixed numerical workload of the diagnosis's kind (40 free-run
    simulations of a 4th-order model over n samples and 10 least-squares solves of n x 20):
    the baseline the timing case is divided by, so its ratio does not move with the
    machine's speed.  Both clocks: on a loaded machine the wall time also holds the waits for
    a core, the CPU time only the work."""
    from scipy import signal

    rng = np.random.default_rng(0)
    u = rng.standard_normal(n)
    b, a = signal.butter(4, 0.1)
    phi = rng.standard_normal((n, 20))
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(40):
        signal.lfilter(b, a, u)
    for _ in range(10):
        np.linalg.lstsq(phi, u, rcond=None)
    return time.perf_counter() - t0, time.process_time() - c0


def _timed_runs(sim: Any, real: Any, repeats: int) -> tuple[Any, list, list, list, list, list]:
    """``repeats`` diagnoses with defaults: the last result, wall and CPU seconds per run, the
    reference workload timed before and after each (wall and CPU), the 1-min load average
    around them."""
    wall, cpu, base, base_cpu, load = [], [], [], [], [os.getloadavg()[0]]

    def baseline() -> None:
        t_wall, t_cpu = _reference_workload(real.n)
        base.append(t_wall)
        base_cpu.append(t_cpu)

    res = None
    for _ in range(repeats):
        clear_all()  # each run cold: the memos would hand a repeat the last run's fits
        baseline()
        t0, c0 = time.perf_counter(), time.process_time()
        res = diagnose(sim, real)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        baseline()
        load.append(os.getloadavg()[0])
    return res, wall, cpu, base, base_cpu, load


def _timing_summary(n: int, repeats: int, res: Any, wall: list, cpu: list, base: list,
                    base_cpu: list) -> dict:  # fmt: skip
    """The figures both timing cases report: medians, ratios to the reference workload, the
    effects found and the 60 s goal."""
    return {
        "samples": n,
        "repeats": repeats,
        "median_seconds": float(np.median(wall)),
        "median_cpu_seconds": float(np.median(cpu)),
        "baseline_median_seconds": float(np.median(base)),
        "ratio_to_baseline": float(np.median(wall) / np.median(base)),
        "cpu_ratio_to_baseline": float(np.median(cpu) / np.median(base_cpu)),
        "found": res.names,
        "goal_seconds": 60.0,
        # CPU seconds: the pair's own cost; wall time on a shared machine adds the waits for a
        # core (about 800 s wall for 42 s CPU at load 20)
        "goal_met": bool(np.median(cpu) < 60.0),
    }


def run_timing(n: int = 50_000, repeats: int = 3) -> dict:
    """The speed goal as a benchmark case: a SISO pair of ``n`` samples (open-loop creep,
    5 kHz), diagnosed ``repeats`` times; medians, and the ratio to the reference workload timed
    around each run in the same process."""
    case = make_case(4242, "open:creep", n=n, messy=False)
    sim, real = case.recordings()
    res, wall, cpu, base, base_cpu, _ = _timed_runs(sim, real, repeats)
    out = _timing_summary(n, repeats, res, wall, cpu, base, base_cpu)
    out["baseline_median_cpu_seconds"] = float(np.median(base_cpu))
    print(
        f"timing: {n} samples median {out['median_seconds']:.1f} s wall "
        f"({out['median_cpu_seconds']:.1f} s cpu, {out['ratio_to_baseline']:.0f}x the baseline)",
        file=sys.stderr,
        flush=True,
    )
    return out


def run_fsm_timing(repeats: int = 3, realisations: int = 2, warmup: int = 1) -> dict:
    """The speed goal on real data: the single mirror pair (sim = the 100 mV linear model
    driven by the 200 mV inputs, real = the 200 mV recording; ``realisations`` with ``warmup``
    periods each: 49 152 samples per side by default) diagnosed with defaults ``repeats``
    times; medians, the reference-workload ratio and the load average around the runs.

    Why beside ``run_timing``: the generated SISO pair leaves out what makes a real record
    slow (three inputs, a high-order nominal model, the nominal-stage block search)."""
    from piezo_ros.bench.diagnose_fsm import _nrmse, fsm_pairs, fsm_simulator
    from piezo_ros.data import load_fsm
    from piezo_ros.ident import frequency as fq

    sim_model, _ = fsm_simulator(0)
    noise = float(fq.period_noise_std(load_fsm("100mV", "train").y[:, 0])[0])
    ((sim, real),) = fsm_pairs(("200mV",), sim_model, realisations, 0, noise, 11, warmup)
    n = real.n
    res, wall, cpu, base, base_cpu, load = _timed_runs(sim, real, repeats)
    hold = np.arange(n) >= round(res.split_time / res.sample_time)
    out = {
        **_timing_summary(n, repeats, res, wall, cpu, base, base_cpu),
        "seconds": wall,
        "cpu_seconds": cpu,
        "load_average_1min": load,
        "baseline_cpu_seconds": base_cpu,
        "nominal_source": res.nominal_source,
        "nrmse_200_before_pct": _nrmse(real, res.nominal.simulate(real.u), hold),
        "nrmse_200_after_pct": _nrmse(real, res.patched.simulate(real.u), hold),
    }
    print(
        f"fsm_timing: {n} samples median {out['median_seconds']:.1f} s wall "
        f"({out['median_cpu_seconds']:.1f} s cpu, {out['ratio_to_baseline']:.0f}x the baseline, "
        f"cpu {out['cpu_ratio_to_baseline']:.0f}x the baseline's cpu, "
        f"load {min(load):.1f}-{max(load):.1f}), found {res.names}",
        file=sys.stderr,
        flush=True,
    )
    return out


GOALS = {"top1": 0.95, "false_alarms": 0.05, "median_reduction": 0.8}


SEED_NOTE = (
    "sealed: seeds 1300000+, run whole only, never tuned on; sealed_seen_1200k: seeds "
    "1200000+, sealed_seen_1100k: seeds 1100000+, sealed_seen_1000k: seeds 1000000+, "
    "sealed_seen: seeds 900000+ and "
    "sealed_seen_old: seeds 800000+, each run whole once by an earlier version of the method "
    "(no longer blind); tuning: seeds 0+"
)
# the part the SEEN count of --independent runs: the latest range run whole before "sealed"
SEEN_PART = "sealed_seen_1200k"


def run_independent_parts(
    n_tuning: int, n_sealed: int, progress: bool = True, n_seen: int = 0, jobs: int = 1
) -> dict:
    """The sealed part's figures at the top level (the claim), the tuning part and the
    earlier, already seen sealed range beside them."""
    sealed = run_independent(n_sealed, "sealed", progress, jobs) if n_sealed else {}
    tuning = run_independent(n_tuning, "tuning", progress, jobs) if n_tuning else {}
    seen = run_independent(n_seen, SEEN_PART, progress, jobs) if n_seen else {}
    return parts_summary(sealed, tuning, seen)


def parts_summary(sealed: dict, tuning: dict, seen: dict) -> dict:
    """The ``independent`` JSON section from the parts' ``run_independent`` results."""
    out = {k: v for k, v in sealed.items()}
    out["part"] = "sealed"
    out["seeds"] = SEED_NOTE
    out["goals"] = dict(GOALS)
    if sealed:
        out["goals_met"] = {
            "top1": (sealed["top1_accuracy"] or 0.0) >= GOALS["top1"],
            "false_alarms": (sealed["false_alarm_rate_none"] or 0.0) <= GOALS["false_alarms"],
            "median_reduction": (sealed["median_holdout_reduction"] or 0.0)
            >= GOALS["median_reduction"],
        }
    out["tuning"] = tuning
    if seen:
        out[SEEN_PART] = seen
    return out


def _fsm_section() -> dict:
    """The FSM real-data proof (``bench.diagnose_fsm``)."""
    from piezo_ros.bench.diagnose_fsm import fsm_proof

    return fsm_proof()


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m piezo_ros.bench.diagnose", description=__doc__)
    p.add_argument("--cases", type=int, default=45, help="number of generated cases (default 45)")
    p.add_argument(
        "--samples",
        type=int,
        default=8000,
        help="samples per generated case (default 8000: 1.6 s at 5 kHz)",
    )
    p.add_argument(
        "--independent",
        default="19,57",
        help="independent cases (physics-core real plants): TUNING,SEALED[,SEEN] "
        "counts (default 19,57: one tuning case per family, three sealed cases per family, "
        "so 48 sealed cases with effects and 9 `none`; SEEN cases of the earlier, already "
        "run sealed range)",
    )
    p.add_argument(
        "--lengths",
        default="10000,50000,200000,500000",
        help="record lengths for the timing table (comma separated)",
    )
    p.add_argument("--no-fsm", action="store_true", help="skip the FSM real-data run")
    p.add_argument(
        "--jobs",
        type=int,
        default=os.cpu_count() or 1,
        help="processes for the independent cases (default: one per core)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="a short run: 10 cases, 19 sealed independent cases, lengths 10000,50000",
    )
    p.add_argument(
        "--parts",
        default="cases,independent,scaling,timing,fsm",
        help="comma-separated parts to run: cases, independent, scaling, timing, fsm_timing "
        "(the single mirror pair, median of 3), fsm (default all but fsm_timing)",
    )
    p.add_argument("--output", default=str(OUT), help=f"JSON path (default {OUT})")
    args = p.parse_args(argv)
    if args.cases < 1 or args.samples < 2000:
        p.error("--cases must be >= 1 and --samples >= 2000")
    try:
        counts = [int(x) for x in args.independent.split(",")]
        n_tune, n_sealed = counts[:2]
        n_seen = counts[2] if len(counts) == 3 else 0
        if len(counts) > 3:
            raise ValueError
    except ValueError:
        p.error(f"--independent: expected TUNING,SEALED[,SEEN] counts, got {args.independent!r}")
    if args.quick:
        args.cases, args.lengths = min(args.cases, 10), "10000,50000"
        n_tune, n_sealed, n_seen = 0, min(n_sealed, 19), 0
    from piezo_ros.diagnose._blas import single_thread_blas

    single_thread_blas()
    parts = {x.strip() for x in args.parts.split(",") if x.strip()}
    known = {"cases", "independent", "scaling", "timing", "fsm_timing", "fsm"}
    if not parts <= known:
        p.error(f"--parts: unknown part in {args.parts!r} ({', '.join(sorted(known))})")
    t0 = time.perf_counter()
    out = Path(args.output)
    result: dict = json.loads(out.read_text(encoding="utf-8")) if out.exists() else {}
    if "cases" in parts:
        result["cases"] = run_cases(args.cases, progress=True, n_samples=args.samples)
    if "independent" in parts:
        result["independent"] = run_independent_parts(
            n_tune, n_sealed, n_seen=n_seen, jobs=args.jobs
        )
    lengths = [int(x) for x in args.lengths.split(",") if x.strip()]
    if "scaling" in parts:
        result["scaling"] = run_scaling(lengths)
    if "timing" in parts:
        result["timing"] = run_timing()
    if "fsm_timing" in parts and FSM.exists():
        result["fsm_timing"] = run_fsm_timing()
    if "fsm" in parts and not args.no_fsm and FSM.exists():
        result["fsm"] = _fsm_section()
    result["total_seconds"] = time.perf_counter() - t0
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2, default=float), encoding="utf-8")
    c = result.get("cases")
    if c and "cases" in parts:
        print(
            f"own family: top1 {c['top1_accuracy']:.2%} top2 {c['top2_accuracy']:.2%} false "
            f"alarms {c['false_alarm_rate_none']:.2%} median reduction "
            f"{c['median_holdout_reduction']:.2%}"
        )
    ind = result.get("independent")
    if ind and "independent" in parts and ind.get("n_cases"):
        lo1, hi1 = ind["top1_wilson95"] or (0.0, 0.0)
        lo0, hi0 = ind["false_alarm_wilson95"] or (0.0, 0.0)
        print(
            f"independent (sealed, {ind['n_cases']} cases): top1 {ind['top1_accuracy']:.2%} "
            f"({ind['top1_hits']}/{ind['n_effect_cases']}, 95 % {lo1:.0%}-{hi1:.0%}) "
            f"false alarms {ind['false_alarm_rate_none']:.2%} ({ind['false_alarms']}/"
            f"{ind['n_none_cases']}, 95 % {lo0:.0%}-{hi0:.0%}) median reduction "
            f"{ind['median_holdout_reduction']:.2%}"
        )
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
