"""Benchmark: ``piezo-ident experiment`` on the real stage graph under each stage controller.

Each case runs the command as a user types it (composed, lock-step graph; multisine reference
designed on the preset; recorded bag identified with the reference as instrument) and compares
the identified DC gain and resonance with the preset's linear part (amplifier x dynamics x
sensor: ``physics.linear_model``).  Goal: K within 5 % and fn within 2 %, or a refusal that names
why.  Tuning cases: ch4_stage (its Bouc-Wen in place, and without it) under pid, dsmc, iodsmc,
mpoidsmc.  Sealed cases (never looked at while developing): other stage presets under pid.

    python -m piezo_ros.bench.ident_experiment [--seconds 8] [--controllers pid,dsmc]
                                               [--sealed | --no-sealed] [-o FILE]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import math
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = ["main", "run_case"]

OUTPUT = Path("bench_output") / "ident_experiment.json"
CONTROLLERS = ("pid", "dsmc", "iodsmc", "mpoidsmc")
SEALED = ("ch2_stage", "ch7_stage", "ch9_stage")
K_TOL = 0.05
FN_TOL = 0.02


def _linear_part(plant: str) -> tuple[float, float]:
    """(K [m/V], fn [Hz]) of the preset's linear part, dominant mode."""
    from piezo_ros.control import ControllerModel
    from piezo_ros.physics.description import plant_from_name

    model = ControllerModel.from_plant(plant_from_name(plant))
    _, den = model.second_order()
    return float(model.dc_gain), math.sqrt(den[2] / den[0]) / (2 * math.pi)


def _linear_copy(plant: str, folder: Path) -> str:
    """The preset without its hysteresis, as a plant YAML the graph can load."""
    from piezo_ros.physics.description import plant_from_name, save_plant

    desc = dataclasses.replace(plant_from_name(plant), hysteresis=None)
    path = folder / f"{plant}_linear.yaml"
    save_plant(desc, path)
    return str(path)


def run_case(
    plant: str, controller: str, seconds: float, folder: Path, linear: bool = False
) -> dict[str, Any]:
    """One ``piezo-ident experiment`` run; the figures against the preset's linear part."""
    from piezo_ros.cli.ident import main as ident_main
    from piezo_ros.control import load_controller_model

    k_ref, fn_ref = _linear_part(plant)
    name = f"{plant}{'_linear' if linear else ''}_{controller}"
    graph_plant = _linear_copy(plant, folder) if linear else plant
    bringup = folder / f"bringup_{name}.yaml"
    text = (Path(_bringup_path()).read_text(encoding="utf-8")).replace(
        "  plant: ch4_stage", f"  plant: {graph_plant}"
    )
    bringup.write_text(text, encoding="utf-8")
    model_path = folder / f"{name}.yaml"
    out, err = io.StringIO(), io.StringIO()
    t0 = time.monotonic()
    argv = ["experiment", str(bringup), "--controller", controller, "--seconds", str(seconds)]
    argv += ["--bag", str(folder / name), "-o", str(model_path)]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = ident_main(argv)
    row: dict[str, Any] = {
        "plant": plant,
        "hysteresis": not linear and _has_hysteresis(plant),
        "controller": controller,
        "exit": code,
        "wall_s": time.monotonic() - t0,
        "k_ref_m_per_v": k_ref,
        "fn_ref_hz": fn_ref,
    }
    refused = [ln for ln in err.getvalue().splitlines() if "refused:" in ln]
    if code == 0:
        m = load_controller_model(model_path)
        _, den = m.second_order()
        k, fn = float(m.dc_gain), math.sqrt(den[2] / den[0]) / (2 * math.pi)
        row.update(
            k_m_per_v=k,
            fn_hz=fn,
            k_err=k / k_ref - 1.0,
            fn_err=fn / fn_ref - 1.0,
            valid_band=[ln for ln in out.getvalue().splitlines() if "model valid in" in ln],
            warnings=[ln for ln in out.getvalue().splitlines() if ln.startswith("warning")],
        )
        row["goal"] = abs(row["k_err"]) <= K_TOL and abs(row["fn_err"]) <= FN_TOL
    else:
        row["refusal"] = refused[0] if refused else err.getvalue().strip()[-400:]
        row["goal"] = bool(refused)
    return row


def _has_hysteresis(plant: str) -> bool:
    from piezo_ros.physics.description import plant_from_name

    return plant_from_name(plant).hysteresis is not None


def _bringup_path() -> Path:
    from piezo_ros.bringup import find_bringup

    return find_bringup("bringup_stage.yaml")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the cases, print one line each, write the JSON."""
    p = argparse.ArgumentParser(prog="python -m piezo_ros.bench.ident_experiment")
    p.add_argument("--seconds", type=float, default=8.0)
    p.add_argument("--controllers", default=",".join(CONTROLLERS), help="tuning: '' for none")
    p.add_argument("--sealed-plants", default=",".join(SEALED))
    p.add_argument("--sealed", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--linear", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("-o", "--output", type=Path, default=OUTPUT)
    args = p.parse_args(argv)
    cases: list[tuple[str, str, bool, str]] = []
    for c in filter(None, args.controllers.split(",")):
        cases.append(("ch4_stage", c, False, "tuning"))
        if args.linear:
            cases.append(("ch4_stage", c, True, "tuning"))
    if args.sealed:
        plants = filter(None, args.sealed_plants.split(","))
        cases += [(plant, "pid", False, "sealed") for plant in plants]
    rows = []
    with tempfile.TemporaryDirectory(prefix="ident_experiment_") as tmp:
        for plant, ctrl, linear, part in cases:
            row = {"part": part, **run_case(plant, ctrl, args.seconds, Path(tmp), linear)}
            rows.append(row)
            figures = (
                f"K {100 * row['k_err']:+.1f} %, fn {100 * row['fn_err']:+.2f} %"
                if row["exit"] == 0
                else str(row.get("refusal", ""))[:160]
            )
            print(
                f"{part:6s} {plant}{' (linear)' if linear else ''} {ctrl}: {figures} "
                f"[goal {'met' if row['goal'] else 'MISSED'}, {row['wall_s']:.0f} s]",
                flush=True,
            )
    summary = {
        "seconds": args.seconds,
        "cases": rows,
        "goal_met": sum(bool(r["goal"]) for r in rows),
        "total": len(rows),
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    print(f"goal met in {summary['goal_met']} of {summary['total']}; wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
