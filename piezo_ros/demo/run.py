"""`make demo`: start the gripper graph, drive the grasps through the Grasp action, analyse the
bag, write the summary (the bag's Table 11.3 figures beside those of each action result)."""

from __future__ import annotations

import json
import math
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from piezo_ros.bringup import find_bringup, load_bringup
from piezo_ros.demo.analysis import SCHEMES, analyse_bag, load_record
from piezo_ros.demo.driver import (
    FIRST_START,
    GAP,
    NS,
    SHORT_TIMINGS,
    DemoError,
    GraspDriver,
    result_dict,
)
from piezo_ros.demo.plots import plot_runs
from piezo_ros.nodes.composition import ComposedNodeGraph
from piezo_ros.process import NodeGraph

__all__ = ["DEFAULT_BRINGUP", "DEFAULT_OUTPUT", "run_demo"]

DEFAULT_OUTPUT = "demo_output"
DEFAULT_BRINGUP = "bringup_gripper.yaml"


def _plant_waits_for(bringup: Path) -> list[str]:
    """The bringup's own ``wait_for_publishers`` of its plant_node (inline parameters)."""
    specs = [s for s in load_bringup(bringup).nodes if s.executable == "plant_node"]
    if not specs:
        raise DemoError(f"{bringup}: no plant_node in the bringup")
    return [str(t) for t in specs[0].parameters.get("wait_for_publishers", None) or []]


def run_demo(
    output: Path,
    *,
    short: bool = False,
    schemes: tuple[str, ...] = SCHEMES,
    bringup: str = DEFAULT_BRINGUP,
    timeout: float = 180.0,
    echo: bool = True,
    namespace: str = NS,
    composed: bool = False,
) -> dict[str, Any]:
    """Run the graph, drive the grasps, analyse the bag; return the summary (also on disk).

    ``composed``: every node in one container process (``make demo``'s default), else one
    process per node; both give the same bag."""
    output.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S")
    bag = (output / f"grasp_{stamp}").resolve()
    goal_options: dict[str, float] = dict(SHORT_TIMINGS) if short else {}
    path = find_bringup(bringup)
    driver_name = "grasp_demo_driver"
    overrides: dict[str, dict[str, Any]] = {
        "recorder_node": {"output": str(bag)},
        # sample 0 waits for the driver too (its ready topic), not only for the recorder
        "plant_node": {
            "wait_for_publishers": [*_plant_waits_for(path), f"/{namespace}/{driver_name}/ready"]
        },
    }
    graph = (ComposedNodeGraph if composed else NodeGraph)(
        path,
        overrides,
        output / "logs",
        echo=echo,
        namespace=None if namespace == NS else namespace,
    )
    t0 = time.monotonic()
    driver: GraspDriver | None = None
    results: dict[str, Any] = {}
    try:
        # the driver first: its discovery runs while the graph starts
        driver = GraspDriver(namespace, driver_name)
        graph.start()
        # grasp_status comes with the samples, which wait for the driver's ready
        driver.spin_until(lambda: driver.wired(status=False), 60.0, "the graph to connect", graph)
        driver.advertise_ready()
        driver.spin_until(driver.wired, 60.0, "the first samples", graph)
        # each goal starts at a sample time, so a run takes the same samples as the last
        start = FIRST_START
        for scheme in schemes:
            t_req = time.monotonic()
            last = {"phase": ""}

            def echo_phase(scheme: str = scheme, last: dict[str, str] = last) -> None:
                assert driver is not None
                s = driver.status
                if s is None or driver.scheme_of(s) != scheme:
                    return
                phase = driver.phase_of(s)
                if echo and phase != last["phase"]:
                    print(f"    [{phase}] {s.event}", flush=True)
                last["phase"] = phase

            now = driver.sim_time
            if math.isfinite(now) and now + 0.05 > start:  # the graph got there first
                planned, start = start, math.ceil((now + 0.1) / GAP) * GAP
                print(
                    f"  {scheme}: start moved from {planned:g} s to {start:g} s (the graph was "
                    f"at {now:.3f} s): this run's samples differ from a reproducible one",
                    flush=True,
                )
            handle = driver.send_grasp(scheme, graph, 30.0, start_time=start, **goal_options)
            _, result = driver.wait_result(
                handle, graph, timeout, f"the {scheme} grasp to finish", echo_phase
            )
            results[scheme] = result_dict(result)
            if echo:
                print(
                    f"  {scheme}: {'success' if result.success else 'FAILED'} "
                    f"({result.reason}) in {time.monotonic() - t_req:.1f} s wall",
                    flush=True,
                )
            if not result.success:
                msg = f"the {scheme} grasp did not succeed: {result.reason}"
                raise DemoError(msg)
            start = result.end_time + GAP
        # let the last samples reach the recorder before stopping it
        end = time.monotonic() + 0.5
        driver.spin_until(lambda: time.monotonic() > end, 5.0, "the tail", graph)
    finally:
        rtf = float("nan")
        if driver is not None:
            rtf = driver.realtime_factor()
            driver.close()
        problems = graph.stop()
    wall = time.monotonic() - t0
    if problems and echo:
        print("  stop: " + "; ".join(problems), flush=True)
    rec = load_record(bag, namespace)
    summary = analyse_bag(bag, schemes, namespace, rec)
    summary["wall_time_s"] = wall
    summary["composed"] = composed
    summary["realtime_factor"] = rtf
    summary["short"] = short
    summary["stop_problems"] = problems
    summary["action_results"] = results
    (output / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    try:
        plot_runs(bag, output, schemes, namespace, rec)
    except Exception as exc:  # plots are a convenience; the summary is the result
        print(f"  plots failed: {exc}", file=sys.stderr)
    return summary
