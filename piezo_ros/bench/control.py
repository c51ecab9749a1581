"""make bench-control: every controller on the book's plants and trajectories, beside the book.

    python -m piezo_ros.bench.control [--out bench_output/control.json] [--quick]

Chapters 2, 3, 9 and 10 (hysteresis feed-forward, MRACPE, ADSMGIC) come from
piezo_ros.bench.control_book: they identify their models from a training recording first.

Reads config/controller_ch4.yaml, _ch5, _ch6 and _ch7.yaml (model, gains,
variants, experiment), runs each listed controller in closed loop on the physics core's Plant
(preset named in the experiment, hysteresis and sensor noise included), and writes

    {"cases": [{"chapter", "trajectory", "controller", "rmse_m", "max_error_m",
                "book_rmse_m", "step_time_s", "sample_period_s"}, ...],
     "hysteresis": {...}, "timing": {...}}

``rmse_m`` / ``max_error_m`` are of the measured error (sensor reading - reference) after the
start-up span, as the book's experiments report; ``step_time_s`` is the median wall time of one
``update`` call.  "hysteresis" is the ch. 4 loop width test (open loop 0.5 Hz 0-10 V; closed
loop MPDTSMC on a 0.5 Hz 0-40 um sine, see hysteresis_case); "timing" gives the per-sample
medians as ratios to PID run in the same process and as a fraction of a 10 kHz period.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from piezo_ros.control import (
    ControllerKind,
    load_controller_config,
    make_controller,
    make_reference,
    max_abs_error,
    peak_to_peak_error,
    rmse,
)
from piezo_ros.control.closed_loop import run_closed_loop
from piezo_ros.control.metrics import hysteresis_width

__all__ = ["CONFIG_FILES", "main", "run_bench"]

REPO = Path(__file__).resolve().parents[2]
CONFIG_FILES = (
    "controller_ch4.yaml",
    "controller_ch5.yaml",
    "controller_ch6.yaml",
    "controller_ch7.yaml",
)
SM_KINDS = ("dsmc", "iodsmc", "mpoidsmc", "oidsmc", "mpdtsmc", "dtsmc", "dsmpc")
PERIOD_10KHZ = 1e-4


def _load_experiment(path: Path) -> dict[str, Any]:
    import yaml

    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    return {"experiment": data.get("experiment", {}), "variants": data.get("variants", {}) or {}}


def _plant_desc(exp: dict[str, Any]) -> Any:
    from piezo_ros.physics import load_preset

    desc = load_preset(exp["plant"])
    if "sample_time" in exp:
        desc = dataclasses.replace(desc, sample_time=float(exp["sample_time"]))
    return desc


def _controller(
    name: str, gains: dict[str, dict[str, Any]], variants: dict[str, Any], model: Any
) -> Any:
    if name in variants:
        spec = dict(variants[name])
        algo = spec.pop("algorithm")
        params = {**gains.get(algo, {}), **spec}
        return make_controller(algo, model, params)
    return make_controller(ControllerKind.parse(name), model, gains.get(name, {}))


def run_case(path: Path, quick: bool = False, seed: int = 1) -> list[dict[str, Any]]:
    """All controllers of one chapter config; rows with the JSON keys plus extras (_ppe ...)."""
    from piezo_ros.physics import Plant

    model, gains = load_controller_config(path)
    extra = _load_experiment(path)
    exp, variants = extra["experiment"], extra["variants"]
    desc = _plant_desc(exp)
    traj = dict(exp["trajectory"])
    ref = make_reference(traj.pop("kind"), **traj)
    duration = float(exp["duration"]) * (0.5 if quick else 1.0)
    settle = float(exp.get("settle", 0.0))
    book = exp.get("book_rmse_m", {}) or {}
    book_ppe = exp.get("book_ppe_m", {}) or {}
    book_max = exp.get("book_max_error_m", {}) or {}
    rows = []
    for name in exp["run"]:
        ctrl = _controller(name, gains, variants, model)
        plant = Plant(desc, seed=seed)
        res = run_closed_loop(plant, ctrl, ref, duration)
        k0 = round(settle / desc.sample_time)
        e = res.error[k0:]
        rows.append(
            {
                "chapter": int(exp["chapter"]),
                "trajectory": str(exp.get("label", "")),
                "controller": name,
                "rmse_m": rmse(e),
                "max_error_m": max_abs_error(e),
                "book_rmse_m": book.get(name),
                "step_time_s": float(np.median(res.compute_time_s)),
                "sample_period_s": float(desc.sample_time),
                "_ppe_m": peak_to_peak_error(e),
                "_book_ppe_m": book_ppe.get(name),
                "_book_max_m": book_max.get(name),
                "_saturated": int(res.saturated.sum()),
            }
        )
    return rows


HYST_RANGE_M = 40e-6


def hysteresis_case(quick: bool = False, seed: int = 1) -> dict[str, Any]:
    """Ch. 4 hysteresis: open loop (0.5 Hz, 0-10 V) vs closed loop MPDTSMC (0.5 Hz sine).

    The book tracks 0-80 um, about the whole open-loop travel of its stage (78.4 um at 10 V).
    The ch4_stage preset travels only ~46 um at 0-10 V, so 80 um would sit on the 10 V limit;
    the closed-loop test uses 0-40 um (the same ~90 % of the reachable travel).
    """
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset("ch4_stage")
    dt = desc.sample_time
    periods = 1 if quick else 2
    n = round(periods * 2.0 / dt)
    t = np.arange(n) * dt
    u = 5.0 - 5.0 * np.cos(2 * math.pi * 0.5 * t)
    sim = Plant(desc, seed=seed).simulate(u)
    last = slice(n - round(2.0 / dt), n)
    open_w = hysteresis_width(u[last], sim.position_true[last])
    model, gains = load_controller_config(REPO / "config" / "controller_ch4.yaml")
    ctrl = make_controller("mpdtsmc", model, gains.get("mpdtsmc", {}))
    ref = make_reference("book_sine", range_m=HYST_RANGE_M, frequency=0.5)
    res = run_closed_loop(Plant(desc, seed=seed), ctrl, ref, periods * 2.0)
    closed_w = hysteresis_width(res.reference[last], res.position[last])
    e = res.error[last]
    return {
        "plant": "ch4_stage",
        "controller": "mpdtsmc",
        "open_loop_travel_m": float(np.ptp(sim.position_true[last])),
        "closed_loop_range_m": HYST_RANGE_M,
        "closed_loop_saturated_samples": int(res.saturated[last].sum()),
        "open_loop_width": open_w,
        "closed_loop_width": closed_w,
        "book_open_loop_width": 0.144,
        "book_closed_loop_width": 0.0056,
        "closed_loop_rmse_m": rmse(e),
        "closed_loop_max_error_m": max_abs_error(e),
    }


def run_bench(quick: bool = False) -> dict[str, Any]:
    """All cases, the hysteresis test and the timing summary."""
    rows: list[dict[str, Any]] = []
    for name in CONFIG_FILES:
        rows.extend(run_case(REPO / "config" / name, quick=quick))
    pid_time = float(np.median([r["step_time_s"] for r in rows if r["controller"] == "pid"]))
    timing = {}
    for name in sorted({r["controller"] for r in rows}):
        t = float(np.median([r["step_time_s"] for r in rows if r["controller"] == name]))
        timing[name] = {
            "median_step_time_s": t,
            "ratio_to_pid": t / pid_time,
            "fraction_of_10khz_period": t / PERIOD_10KHZ,
        }
    from piezo_ros.bench.control_book import book_cases

    rows.extend(book_cases(quick=quick))
    return {
        "cases": rows,
        "hysteresis": hysteresis_case(quick=quick),
        "timing": {"baseline": "pid", "period_s": PERIOD_10KHZ, "controllers": timing},
    }


def _fmt(v: float | None, scale: float = 1e6, digits: int = 4) -> str:
    return "-" if v is None else f"{v * scale:.{digits}f}"


def print_table(result: dict[str, Any]) -> None:
    """The table beside the book's numbers, and the goals."""
    from piezo_ros.bench.control_book import print_book_table

    book_rows = [r for r in result["cases"] if r["chapter"] in (2, 3, 9, 10)]
    rows = [r for r in result["cases"] if r["chapter"] not in (2, 3, 9, 10)]
    head = (
        f"{'ch':>2} {'trajectory':<20} {'controller':<9} {'RMSE um':>9} {'book':>7} "
        f"{'max um':>8} {'PPE um':>8} {'book PPE':>8} {'xPID':>6} {'goal':>6} "
        f"{'us/step':>7} {'%T':>5} {'%10kHz':>6}"
    )
    print(head)
    print("-" * len(head))
    goals_ok = True
    for r in rows:
        pid = next(x for x in rows if x["chapter"] == r["chapter"] and x["controller"] == "pid")
        factor = pid["rmse_m"] / r["rmse_m"]
        book_pid = next(
            (
                x["book_rmse_m"]
                for x in rows
                if x["chapter"] == r["chapter"] and x["controller"] == "pid"
            ),
            None,
        )
        book_sm = max(
            (
                x["book_rmse_m"]
                for x in rows
                if x["chapter"] == r["chapter"] and x["controller"] != "pid" and x["book_rmse_m"]
            ),
            default=None,
        )
        need = book_pid / book_sm if (book_pid and book_sm) else 1.0
        status = ""
        if r["controller"] in SM_KINDS:
            ok = factor >= need
            if r["book_rmse_m"]:
                ok = ok and r["rmse_m"] <= 2.0 * r["book_rmse_m"]
            status = "ok" if ok else "MISS"
            goals_ok &= ok
        print(
            f"{r['chapter']:>2} {r['trajectory']:<20} {r['controller']:<9} "
            f"{_fmt(r['rmse_m']):>9} {_fmt(r['book_rmse_m'], digits=3):>7} "
            f"{_fmt(r['max_error_m']):>8} {_fmt(r['_ppe_m']):>8} "
            f"{_fmt(r['_book_ppe_m'], digits=3):>8} {factor:6.1f} {status:>6} "
            f"{r['step_time_s'] * 1e6:7.2f} {100 * r['step_time_s'] / r['sample_period_s']:5.2f} "
            f"{100 * r['step_time_s'] / PERIOD_10KHZ:6.2f}"
        )
    h = result["hysteresis"]
    print(
        f"\nhysteresis on ch4_stage: open loop {100 * h['open_loop_width']:.2f} % "
        f"(book 14.4 %) over {h['open_loop_travel_m'] * 1e6:.1f} um (book 78.4 um); closed "
        f"loop MPDTSMC, 0.5 Hz 0-{h['closed_loop_range_m'] * 1e6:.0f} um: "
        f"{100 * h['closed_loop_width']:.3f} % (book 0.56 %), RMSE "
        f"{h['closed_loop_rmse_m'] * 1e6:.3f} um, {h['closed_loop_saturated_samples']} "
        "saturated samples"
    )
    print(
        "goal: every sliding-mode controller beats PID by the book's factor (ch. 6: "
        "0.319/0.049 = 6.5x, ch. 7: 5.882/0.802 = 7.3x; 1x where the book has no PID) and "
        "stays within 2x of the book's "
        f"RMSE: {'met' if goals_ok else 'NOT met'}"
    )
    print_book_table(book_rows)


def main(argv: list[str] | None = None) -> int:
    """Entry point: run, write JSON, print the table."""
    parser = argparse.ArgumentParser(
        prog="python -m piezo_ros.bench.control", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=REPO / "bench_output" / "control.json",
        help="JSON output (default bench_output/control.json)",
    )
    parser.add_argument("--quick", action="store_true", help="half-length runs (development)")
    args = parser.parse_args(argv)
    result = run_bench(quick=args.quick)
    print_table(result)
    clean = {
        "cases": [{k: v for k, v in r.items() if not k.startswith("_")} for r in result["cases"]],
        "hysteresis": result["hysteresis"],
        "timing": result["timing"],
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(clean, indent=2), encoding="utf-8")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
