"""`make demo`: start the gripper graph, drive the grasps, analyse the bag, write the summary."""

from __future__ import annotations

import json
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from piezo_ros.bringup import find_bringup
from piezo_ros.demo.analysis import SCHEMES, analyse_bag, load_record
from piezo_ros.demo.driver import NS, SHORT_TIMINGS, GraspDriver
from piezo_ros.demo.plots import plot_runs
from piezo_ros.nodes.composition import ComposedNodeGraph
from piezo_ros.process import NodeGraph

__all__ = ["DEFAULT_BRINGUP", "DEFAULT_OUTPUT", "run_demo"]

DEFAULT_OUTPUT = "demo_output"
DEFAULT_BRINGUP = "bringup_gripper.yaml"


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
    sup: dict[str, Any] = dict(SHORT_TIMINGS) if short else {}
    # the supervisor starts the grasps one after the other by sample time (a service call
    # would take effect at whichever sample it arrived at: a different bag on every run)
    sup["grasp_sequence"] = ", ".join(schemes)
    overrides = {"recorder_node": {"output": str(bag)}, "supervisor_node": sup}
    graph = (ComposedNodeGraph if composed else NodeGraph)(
        find_bringup(bringup),
        overrides,
        output / "logs",
        echo=echo,
        namespace=None if namespace == NS else namespace,
    )
    t0 = time.monotonic()
    driver: GraspDriver | None = None
    try:
        graph.start()
        driver = GraspDriver(namespace, "grasp_demo_driver")
        driver.spin_until(driver.wired, 60.0, "the graph to connect", graph)
        t_req = time.monotonic()
        for i, scheme in enumerate(schemes):
            last = {"phase": ""}

            def done(i: int = i, scheme: str = scheme, last: dict[str, str] = last) -> bool:
                assert driver is not None
                s = driver.status
                if echo and s is not None and s.scheme == scheme and s.phase != last["phase"]:
                    print(f"    [{s.phase}] {s.event}", flush=True)
                    last["phase"] = s.phase
                return driver.finished(i, schemes)

            driver.spin_until(done, timeout, f"the {scheme} grasp to finish", graph)
            if echo:
                print(f"  {scheme}: done in {time.monotonic() - t_req:.1f} s wall", flush=True)
            t_req = time.monotonic()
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
    (output / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    try:
        plot_runs(bag, output, schemes, namespace, rec)
    except Exception as exc:  # plots are a convenience; the summary is the result
        print(f"  plots failed: {exc}", file=sys.stderr)
    return summary
