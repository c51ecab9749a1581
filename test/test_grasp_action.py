"""The Grasp action over the real gripper graph (every node in one container process, the
lock-step plant, no recorder): a second goal while one runs is rejected with its reason on
/diagnostics; a goal held until cancelled releases on cancel with no command jump (the largest
command step after the cancel is within the largest in-phase step before it) and ends CANCELED
at OPEN; the result carries that grasp's Table 11.3 figures.  (A grasp through the action that
succeeds, with its figures against the bag's: test_demo_graph.py.)"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytestmark = pytest.mark.ros


def test_second_goal_rejected_and_cancel_in_hold_releases_without_a_jump(tmp_path: Path) -> None:
    from action_msgs.msg import GoalStatus
    from diagnostic_msgs.msg import DiagnosticArray

    from piezo_msgs.msg import ControllerState
    from piezo_ros.bringup import find_bringup
    from piezo_ros.demo.driver import DemoError, GraspDriver
    from piezo_ros.nodes.composition import ComposedNodeGraph
    from piezo_ros.nodes.diagnostics import DIAGNOSTICS_QOS
    from piezo_ros.nodes.grasp_codes import Named
    from piezo_ros.nodes.qos import SAMPLE_QOS

    ns = f"gripper_a{os.getpid()}"
    graph = ComposedNodeGraph(
        find_bringup("bringup_gripper.yaml"),
        # no recorder here: the plant does not wait for its ready
        {"supervisor_node": {"approach_speed": 2e-4}, "plant_node": {"wait_for_publishers": None}},
        tmp_path / "logs",
        exclude=("recorder_node",),
        namespace=ns,
    )
    driver = None
    states: list[tuple[int, float]] = []  # (stamp, command) of every controller_state
    diagnostics: list[Any] = []
    try:
        driver = GraspDriver(ns, "action_test_driver")
        n = driver.node
        n.create_subscription(
            ControllerState,
            f"/{ns}/controller_state",
            lambda m: states.append(
                (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.command)
            ),
            SAMPLE_QOS,
        )
        n.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, DIAGNOSTICS_QOS)
        graph.start()
        try:
            driver.spin_until(lambda: driver.wired(recorder=False), 90.0, "the graph", graph)
            first = driver.send_grasp("switching", graph, 30.0, hold_time=0.0)
            with pytest.raises(DemoError, match="rejected"):
                driver.send_grasp("monitoring", graph, 30.0)
            driver.spin_until(
                lambda: any(
                    "goal rejected: a grasp goal is running" in kv.value
                    for arr in diagnostics
                    for st in arr.status
                    if st.hardware_id == ns and st.name.endswith("supervisor_node")
                    for kv in st.values
                ),
                30.0,
                "the rejection on /diagnostics",
                graph,
            )
            driver.spin_until(
                lambda: any(Named(f).phase == "hold" for f in driver.feedback),
                120.0,
                "HOLD in the action feedback",
                graph,
            )
            driver.spin(1.0)  # well inside the hold
            t_cancel = driver.sim_time
            driver.cancel(first, graph, 30.0)
            status, result = driver.wait_result(first, graph, 120.0, "the cancelled grasp")
            # this node takes one message per spin: let it catch up with the grasp's commands
            end_ns = round(result.end_time * 1e9)
            driver.spin_until(
                lambda: bool(states) and states[-1][0] >= end_ns,
                60.0,
                "the commands up to the end of the grasp",
                graph,
            )
        except DemoError as exc:
            pytest.fail(f"{exc}; logs in {tmp_path / 'logs'}")
    finally:
        if driver is not None:
            driver.close()
        graph.stop()
    assert status == GoalStatus.STATUS_CANCELED, result.reason
    r = Named(result)
    assert not result.success and r.final_phase == "open", result.reason
    assert result.reason.startswith("cancelled: release requested"), result.reason
    # the figures of this grasp (position controlled phases, the hold, the switches)
    for name in ("position_rmse", "force_rmse", "overall_time", "max_in_phase_step"):
        assert math.isfinite(getattr(result, name)) and getattr(result, name) > 0, name
    assert result.hold_force_mean == pytest.approx(20e-3, abs=2e-3)
    assert result.max_command_jump <= result.max_in_phase_step
    # the same from the commands this test saw: no step after the cancel beyond the largest
    # step inside a phase before it (the closing ramp and the hold)
    # one command per stamp, the last one sent (a controller watchdog report repeats a stamp;
    # the bag analysis and the supervisor's record keep the last as well)
    last = dict(states)
    stamps = sorted(last)
    t = np.array(stamps, dtype=np.int64) / 1e9
    u = np.array([last[s] for s in stamps])
    # per-sample steps only: this node's reader may miss messages of a fast graph
    consecutive = np.diff(np.array(stamps, dtype=np.int64)) == 500_000
    du = np.where(consecutive, np.abs(np.diff(u)), 0.0)
    start, end = result.start_time, result.end_time
    before = du[consecutive & (t[1:] > start) & (t[1:] < t_cancel - 0.05)]
    after = du[consecutive & (t[1:] >= t_cancel - 0.05) & (t[1:] <= end)]
    assert before.size > 100 and after.size > 100, (
        before.size,
        after.size,
        (start, t_cancel, end),
        (t[0], t[-1], t.size),
        result.reason,
    )
    i = int(np.argmax(np.where((t[1:] >= t_cancel - 0.05) & (t[1:] <= end), du, 0.0)))
    assert after.max() <= before.max(), (
        after.max(),
        before.max(),
        [(round(t[j], 4), round(u[j], 4)) for j in range(max(0, i - 4), i + 5)],
        (start, t_cancel, end),
    )
    # the result's in-phase step is one of the steps this test saw
    assert result.max_in_phase_step <= max(before.max(), after.max()) * (1 + 1e-9)
