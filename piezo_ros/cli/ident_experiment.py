"""``piezo-ident experiment``: run the identification experiment on the stage graph and identify.

    piezo-ident experiment [BRINGUP.yaml] [--controller ALGO] [--seconds 8] [--settle 0.5]
                           [--span M] [--offset M] [--resonance HZ] --bag DIR [-o model.yaml]

The adapter between the pure parts (:func:`piezo_ros.ident.experiment.design_experiment`,
``piezo-ident``'s identification and trust report) and a running graph: the bringup's nodes
composed in one container process (lock-step plant: the same samples every run), with the
reference node on the designed multisine from sample 0 and a recorder on the command, the
output and the reference.  The plant stops after settle + seconds of sample time, the
container then ends by itself and the recorder closes the bag; ``piezo-ident BAG
--reference ...`` identifies it.  No ``ros2`` CLI and no rclpy in this process.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from piezo_ros.bringup import NodeSpec, find_bringup, load_bringup, yaml_scalar
from piezo_ros.cli._common import non_negative_int, positive_float
from piezo_ros.errors import ConfigError
from piezo_ros.ident.experiment import Experiment, StageSelectors, design_experiment
from piezo_ros.ident.experiment import stage_selectors as _selectors

__all__ = [
    "DEFAULT_BRINGUP",
    "ExperimentError",
    "build_experiment_parser",
    "experiment_overrides",
    "record_experiment",
    "run_experiment",
]

DEFAULT_BRINGUP = "bringup_stage.yaml"
RECORDER = "ident_recorder"
# [s] wall time for the graph to come up (discovery, the recorder's ready) before sample 0
START_TIMEOUT = 120.0


class ExperimentError(ConfigError):
    """The experiment could not run: bad bringup, the graph did not come up or finish."""


def build_experiment_parser() -> argparse.ArgumentParser:
    """Parser of ``piezo-ident experiment``."""
    p = argparse.ArgumentParser(
        prog="piezo-ident experiment",
        description="Run the identification experiment on the stage graph (composed, "
        "lock-step): the controller tracks a multisine reference designed on the prior "
        "model's resonance, the command, position and reference are recorded into a bag, "
        "which is then identified with the reference as instrument (the trust report of "
        "piezo-ident: valid band, refusal or model).  SI units.",
    )
    p.add_argument(
        "bringup",
        nargs="?",
        default=DEFAULT_BRINGUP,
        help=f"bringup YAML of the stage graph (a path or a name in config/; default "
        f"{DEFAULT_BRINGUP})",
    )
    p.add_argument("--bag", required=True, type=Path, help="bag directory to create (not existing)")
    p.add_argument("-o", "--output", type=Path, default=None, help="controller-model YAML to write")
    p.add_argument("--plot", type=Path, default=None, help="Bode plot PNG to write")
    p.add_argument(
        "--controller",
        default=None,
        metavar="ALGO",
        help="controller node algorithm during the experiment (pid, dsmc, iodsmc, mpoidsmc, "
        "...; default: the bringup's)",
    )
    p.add_argument(
        "--seconds",
        type=positive_float,
        default=8.0,
        help="sample time [s] recorded for the identification (default 8: 8 periods)",
    )
    p.add_argument(
        "--settle",
        type=float,
        default=0.5,
        help="sample time [s] at the start left out (the loop's transient; default 0.5)",
    )
    p.add_argument(
        "--span",
        type=positive_float,
        default=None,
        help="reference span [m] (RMS about span / 4; default 0.4 x the prior's stroke)",
    )
    p.add_argument(
        "--offset",
        type=float,
        default=None,
        help="reference offset [m] (default: mid-stroke of the prior)",
    )
    p.add_argument(
        "--resonance",
        type=positive_float,
        default=None,
        help="prior resonance [Hz] the multisine is designed on (default: the prior model's)",
    )
    p.add_argument(
        "--prior",
        default=None,
        help="plant preset or YAML the experiment is designed on (default: the bringup's "
        "`plant` parameter of the controller node)",
    )
    p.add_argument("--seed", type=non_negative_int, default=None, help="plant noise seed")
    p.add_argument(
        "--timeout",
        type=positive_float,
        default=None,
        help="wall time [s] the run may take once sample 0 is out (default 30 + 60 x "
        "the sample time to run)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="fit even when the checks refuse; the refusal is printed as a warning",
    )
    return p


def _stage_spec(specs: list[NodeSpec], executable: str) -> NodeSpec | None:
    return next((s for s in specs if s.executable == executable), None)


def experiment_overrides(
    specs: list[NodeSpec],
    exp: Experiment,
    sel: StageSelectors,
    bag: Path,
    samples: int,
    controller: str | None,
    seed: int | None,
) -> tuple[list[NodeSpec], dict[str, dict[str, Any]]]:
    """The bringup's specs plus the recorder, and the per-executable overrides of the run."""
    plant = _stage_spec(specs, "plant_node")
    if plant is None:
        msg = "the bringup has no plant_node (the experiment needs the lock-step plant)"
        raise ExperimentError(msg)
    ns = plant.namespace
    recorder = NodeSpec(
        executable="recorder_node",
        name=RECORDER,
        namespace=ns,
        parameters={"output": str(bag), "discovery_period": 0.1, "topics": list(sel.topics)},
    )
    specs = [dataclasses.replace(plant, required=True) if s is plant else s for s in specs]
    waits = [*plant.parameters.get("wait_for_nodes", ()), RECORDER]
    pubs = [*plant.parameters.get("wait_for_publishers", ()), f"{RECORDER}/ready"]
    plant_o: dict[str, Any] = {
        "mode": "lockstep",
        "max_samples": samples,
        # deterministic: the plant waits for every command, however loaded the machine
        "lockstep_timeout": 60.0,
        "wait_for_nodes": waits,
        "wait_for_publishers": pubs,
    }
    if seed is not None:
        plant_o["seed"] = seed
    ref_o = {"kind": exp.kind, "params": yaml_scalar(exp.params), "duration": 0.0}
    overrides: dict[str, dict[str, Any]] = {"plant_node": plant_o, "reference_node": ref_o}
    if controller is not None:
        overrides["controller_node"] = {"algorithm": controller}
    return [*specs, recorder], overrides


def _prior_name(specs: list[NodeSpec], given: str | None) -> str:
    if given is not None:
        return given
    for exe in ("controller_node", "plant_node"):
        spec = _stage_spec(specs, exe)
        if spec is not None and isinstance(spec.parameters.get("plant"), str):
            return str(spec.parameters["plant"])
    return "ch4_stage"


def record_experiment(args: argparse.Namespace) -> tuple[Experiment, StageSelectors, float]:
    """Design the experiment, run the composed graph until the plant's last sample, return
    (experiment, selectors, sample time).  ExperimentError names what went wrong."""
    from piezo_ros.control import ControllerKind, ControllerModel
    from piezo_ros.nodes.composition import ComposedNodeGraph, write_bringup
    from piezo_ros.physics.description import plant_from_name

    bag: Path = args.bag.resolve()
    controller = None if args.controller is None else ControllerKind.parse(args.controller).value
    if bag.exists():
        msg = f"{args.bag}: exists already (the recorder never overwrites a bag)"
        raise ExperimentError(msg)
    try:
        path = find_bringup(args.bringup)
        specs = list(load_bringup(path).nodes)
    except ConfigError as exc:
        raise ExperimentError(str(exc)) from None
    prior_desc = plant_from_name(_prior_name(specs, args.prior))
    prior = ControllerModel.from_plant(prior_desc)
    exp = design_experiment(prior, span=args.span, offset=args.offset, resonance_hz=args.resonance)
    plant = _stage_spec(specs, "plant_node")
    sel = _selectors(plant.namespace if plant is not None else "stage")
    dt = float(prior_desc.sample_time)
    samples = math.ceil((max(args.settle, 0.0) + args.seconds) / dt)
    specs, overrides = experiment_overrides(specs, exp, sel, bag, samples, controller, args.seed)
    work = bag.parent / f".{bag.name}.graph"
    work.mkdir(parents=True, exist_ok=True)
    bringup = write_bringup(specs, work / "bringup_experiment.yaml")
    print(
        f"experiment: {exp.kind} of {len(exp.frequencies)} lines "
        f"to {max(exp.frequencies):g} Hz (prior {prior_desc.name}: K = "
        f"{exp.prior_gain * 1e6:.4g} um/V, fn = {exp.prior_fn_hz:.1f} Hz), span "
        f"{exp.span * 1e6:.3g} um about {exp.offset * 1e6:.3g} um; {samples} samples "
        f"({samples * dt:g} s) under {controller or 'the bringup controller'}",
        flush=True,
    )
    graph = ComposedNodeGraph(bringup, overrides, work / "logs")
    limit = args.timeout if args.timeout is not None else 30.0 + 60.0 * samples * dt
    t0 = time.monotonic()
    try:
        graph.start()
        popen = graph.all[0][1]
        log = work / "logs" / "container.log"
        started: float | None = None
        while popen.poll() is None:
            now = time.monotonic()
            if started is None and _recorder_ready(log):
                started = now
            if started is None and now - t0 > START_TIMEOUT:
                msg = (
                    f"the graph did not come up in {START_TIMEOUT:g} s: the recorder never "
                    f"saw {', '.join(sel.topics)} published (log: {log})"
                )
                raise ExperimentError(msg)
            if started is not None and now - started > limit:
                msg = f"the graph did not run its {samples} samples in {limit:g} s (log: {log})"
                raise ExperimentError(msg)
            time.sleep(0.1)
    finally:
        problems = graph.stop()
    if popen.returncode != 0:
        tail = _log_tail(log)
        msg = f"the graph failed (exit {popen.returncode}): {tail}"
        raise ExperimentError(msg)
    if problems:
        print("experiment: stop: " + "; ".join(problems), file=sys.stderr)
    else:
        shutil.rmtree(work, ignore_errors=True)  # the logs stay only when something went wrong
    print(f"experiment: recorded {args.bag} in {time.monotonic() - t0:.1f} s wall", flush=True)
    return exp, sel, dt


def _recorder_ready(log: Path) -> bool:
    """The recorder logged its ``ready`` (every topic matched): the plant starts next."""
    try:
        text = log.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return False
    return f"{RECORDER}]: ready:" in text


def _log_tail(log: Path, lines: int = 5) -> str:
    try:
        text = log.read_text(encoding="utf-8", errors="replace").strip().splitlines()
    except OSError:
        return f"no log at {log}"
    if not text:
        return f"empty log {log}"
    errors = [ln for ln in text if "[ERROR]" in ln or "Traceback" in ln]
    return " | ".join((errors or text)[-lines:]) + f" (log: {log})"


def run_experiment(args: argparse.Namespace) -> int:
    """``piezo-ident experiment``: record, identify the bag after the settling time with the
    reference as instrument (piezo-ident's checks and report), then the linear part under
    hysteresis from the whole record (it starts at rest)."""
    from piezo_ros.cli.ident import (
        build_parser,
        fit_recording,
        load_recording,
        print_refusal,
        report,
    )
    from piezo_ros.ident.experiment import linear_part
    from piezo_ros.ident.identify import zoh_arx_fit
    from piezo_ros.ident.trust import IdentificationRefused

    _, sel, _ = record_experiment(args)
    argv = [
        str(args.bag),
        "--command",
        sel.command,
        "--position",
        sel.position,
        "--reference",
        sel.reference,
        "--start",
        str(max(args.settle, 0.0)),
        "--name",
        "experiment",
    ]
    if args.output is not None:
        argv += ["-o", str(args.output)]
    if args.plot is not None:
        argv += ["--plot", str(args.plot)]
    if args.force:
        argv.append("--force")
    ident_args = build_parser().parse_args(argv)
    try:
        result, n, skip, dt = fit_recording(ident_args)
    except IdentificationRefused as exc:
        print_refusal(exc)
        return 1
    u, y, _ = load_recording(ident_args)
    lp = linear_part(u, y, dt, result.second_order, result.delay_steps)
    if not lp.determined:
        if not args.force:
            print(f"piezo-ident: refused: {lp.refusal()}", file=sys.stderr)
            return 1
        return report(ident_args, result, n, skip, dt, (f"warning: {lp.refusal()}",))
    if lp.hysteresis:
        so = lp.apply(result.second_order)
        result = dataclasses.replace(result, second_order=so, arx=zoh_arx_fit(so, dt))
    return report(ident_args, result, n, skip, dt, (lp.summary(),))
