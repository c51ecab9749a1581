"""The stage graph (plant + controller + reference) started by `piezo-ros launch`, in lock-step.

One launch covers: one command per measurement and no timeouts while the controller runs;
tracking as good as the same loop run offline on the pure cores; the controller killed
(SIGKILL) -> the launcher reports it, the plant holds the last command after its timeout and
says so; a restarted controller resumes from the held command (no jump); SIGINT then stops
the rest.
"""

from __future__ import annotations

import math
import os
import re
import signal
import time
from typing import Any

import numpy as np
import pytest

from conftest import CONFIG
from nodes_support import (
    STAGE_PLANT_PARAMS,
    STAGE_READY,
    STAGE_SINE,
    Launcher,
    alive,
    assert_plant_holds_last_command,
    first_new_command,
    harness,
    kill_safe_transport,
    node_process,
    sample_index,
    stage_pid_loop,
    status_values,
)

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module", autouse=True)
def _kill_safe_transport():
    """This file SIGKILLs nodes: UDPv4 only (nodes_support.KILL_SAFE_TRANSPORT says why)."""
    with kill_safe_transport():
        yield


NS = "graph_test"
TIMEOUT = 0.5
T = 5e-4  # [s] ch4_stage sample time


def _t(m: Any) -> float:
    return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9


def _rms_offline(n: int, t_from: float, k_first_ref: int = 0) -> float:
    """RMS tracking error from ``t_from`` of the same closed loop on the pure cores
    (nodes_support.stage_pid_loop).

    Before sample ``k_first_ref`` the controller had no set-point yet (its subscription to the
    reference node was matched late, as DDS discovery on a loaded machine can be) and held: the
    core sees a NaN set-point there too.
    """
    from piezo_ros.control.references import make_reference

    ys, _ = stage_pid_loop(n, k_first_ref)
    ref = make_reference("sine", **STAGE_SINE)
    k = np.arange(n)
    keep = k * T >= t_from
    err = ys[keep] - np.array([ref(kk * T) for kk in k[keep]])
    return float(np.sqrt(np.mean(np.square(err))))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray

    from piezo_msgs.msg import Command, ControllerState
    from piezo_ros.nodes.qos import SAMPLE_QOS, STATUS_QOS

    tmp = tmp_path_factory.mktemp("graph")
    bringup = tmp / "bringup.yaml"
    text = (
        (CONFIG / "bringup_stage.yaml").read_text().replace("namespace: stage", f"namespace: {NS}")
    )
    assert STAGE_PLANT_PARAMS in text
    text = text.replace(
        STAGE_PLANT_PARAMS,
        f"parameters: {{lockstep_timeout: {TIMEOUT}, status_period: 0.1, "
        "wait_for_nodes: [controller_node, reference_node, observer], "
        # this test's controller_state subscription too: it sees the first set-point
        f"wait_for_topics: [reference, controller_state], wait_for_publishers: [{STAGE_READY}]}}",
    )
    assert f"lockstep_timeout: {TIMEOUT}" in text  # the plant also waits for this test
    bringup.write_text(text)
    rec: dict = {"states": [], "status": []}
    la = Launcher(bringup)
    try:
        with harness("observer", f"/{NS}") as h:

            def on_state(m: ControllerState) -> None:
                rec["states"].append(m)
                if "t_first_ref" not in rec and math.isfinite(m.reference):
                    rec["t_first_ref"] = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9

            h.node.create_subscription(ControllerState, "controller_state", on_state, SAMPLE_QOS)
            # the commands the plant applied: applied_command of sample k+1 is the one of sample k
            rec["efforts"], rec["commands"] = {}, []
            h.node.create_subscription(
                Command,
                "applied_command",
                lambda m: rec["efforts"].__setitem__(sample_index(m, T), m.data),
                SAMPLE_QOS,
            )
            h.node.create_subscription(
                Command,
                "command",
                lambda m: rec["commands"].append((sample_index(m, T), m.data)),
                SAMPLE_QOS,
            )
            h.node.create_subscription(
                DiagnosticArray,
                "plant_status",
                lambda m: rec["status"].append(status_values(m)),
                STATUS_QOS,
            )
            # Phase 1: run until 1.5 s of simulated time after the first set-point.
            assert h.spin_until(
                lambda: "t_first_ref" in rec and _t(rec["states"][-1]) >= rec["t_first_ref"] + 1.5,
                60.0,
            ), "\n".join(la.lines[-30:])
            h.spin_for(0.3)
            rec["phase1_status"] = dict(rec["status"][-1])
            rec["phase1_states"] = len(rec["states"])
            # Phase 2: SIGKILL the controller.
            pid = int(
                la.wait_for(r"\[launch\] started .*controller_node \(pid (\d+)\)", 1).group(1)
            )
            os.kill(pid, signal.SIGKILL)
            la.wait_for(r"\[launch\] ERROR: controller_node .* crashed: killed by SIGKILL", 10)
            h.spin_for(0.5)
            h.spin_until(lambda: int(rec["status"][-1]["timeouts"]) >= 3, 10.0)
            rec["killed_status"] = dict(rec["status"][-1])
            # Phase 3: restart the controller by hand, as an operator would.
            n_states = len(rec["states"])
            with node_process(
                "controller_node",
                {"plant": "ch4_stage", "use_sim_time": True},
                f"/{NS}",
                tmp / "ctrl2.log",
            ) as ctrl2:
                # resumed: its commands reach the plant (the command publisher can be matched
                # to the plant later than the controller_state one to this test)
                h.spin_until(
                    lambda: (
                        len(rec["states"]) > n_states + 20
                        and rec["status"][-1]["holding"] == "false"
                    ),
                    40.0,
                )
                h.spin_for(0.15)
                rec["resumed_status"] = dict(rec["status"][-1])
                h.spin_until(lambda: len(rec["states"]) > n_states + 1000, 40.0)
                rec["restart_states"] = rec["states"][n_states:]
                rec["ctrl2_log"] = ctrl2.text()
                h.spin_for(0.2)
                rec["restart_status"] = dict(rec["status"][-1])
                assert ctrl2.stop() == 0
        pids = la.child_pids()
        la.proc.send_signal(signal.SIGINT)
        rec["launch_exit"] = la.proc.wait(30)
        time.sleep(0.2)
        rec["alive_after"] = [p for p in pids if alive(p)]
        rec["lines"] = list(la.lines)
    finally:
        la.close()
    return rec


def test_one_command_per_measurement_and_no_timeouts(run):
    """While the controller runs, every plant sample got its command in time."""
    st = run["phase1_status"]
    assert st["timeouts"] == "0"
    assert st["rejected_commands"] == "0"
    # the answers to samples: a wall-clock watchdog report (the machine stalled the lock-step
    # loop; hold_last sends no command) repeats the last answered stamp and is not an answer
    stamps = [
        s.header.stamp.sec * 10**9 + s.header.stamp.nanosec
        for s in run["states"][: run["phase1_states"]]
        if not s.status.startswith("watchdog: no measurement")
    ]
    d = np.diff(stamps)
    # in order, never two controller samples for one plant sample (the observer itself may
    # drop a few states on a loaded machine, so gaps are allowed, duplicates are not)
    assert np.all(d > 0) and np.all(d % 500_000 == 0)
    assert np.count_nonzero(d == 500_000) >= 0.5 * len(d)


def test_tracking_matches_the_offline_loop(run):
    """RMS error over 0.5..1.5 s after the first set-point within 20 % (+2 nm) of the pure-core
    loop."""
    t0 = run["t_first_ref"]
    states = [s for s in run["states"][: run["phase1_states"]] if t0 + 0.5 <= _t(s) < t0 + 1.5]
    err = np.array([s.measurement - s.reference for s in states])
    why = ({s.status for s in states}, [ln for ln in run["lines"] if "reference" in ln][-10:])
    assert len(err) >= 1000 and np.all(np.isfinite(err)), why  # of 2000 (observer may drop some)
    rms = float(np.sqrt(np.mean(err**2)))
    k0 = round(t0 / T)
    ref = _rms_offline(k0 + 3000, t0 + 0.5, k0)
    assert rms <= 1.2 * ref + 2e-9, (rms, ref, t0)
    assert rms >= 0.8 * ref - 2e-9, (rms, ref)


def test_killed_controller_is_reported_and_plant_holds(run):
    """SIGKILL: the launcher names it; the plant times out, holds the last command, reports."""
    u = np.array([s.command for s in run["states"][: run["phase1_states"]]])
    assert_plant_holds_last_command(
        run["killed_status"],
        run["efforts"],
        run["commands"],
        step=np.max(np.abs(np.diff(u[-500:]))),
    )
    assert any(
        "crashed: killed by SIGKILL" in ln and "controller_node" in ln for ln in run["lines"]
    )


def test_restarted_controller_resumes_without_jump(run):
    """The new controller starts from the held command; the plant stops timing out."""
    states = run["restart_states"]
    u = np.array([s.command for s in states])
    held = float(run["killed_status"]["u_applied"])
    assert "starting from it" in run["ctrl2_log"]
    # the plant's view (its joint_states were subscribed long before): the first command that
    # differs from the held one (the restarted controller's first controller_state messages can
    # go out before this test's subscription to it is matched)
    first = first_new_command(run["efforts"], int(run["killed_status"]["sample"]), held)
    assert abs(first - held) < 0.05, (first, held, run["ctrl2_log"][-1500:])  # from 0 V: volts
    # afterwards only the integral action on the error built up during the outage (< 0.2 V per
    # sample), over consecutive samples (the observer may have dropped some on a loaded machine)
    t = np.array([s.header.stamp.sec * 10**9 + s.header.stamp.nanosec for s in states])
    consecutive = np.diff(t) == 500_000
    assert consecutive.sum() > 100
    assert np.max(np.abs(np.diff(u))[consecutive]) < 0.2
    t1 = int(run["resumed_status"]["timeouts"])
    t2 = int(run["restart_status"]["timeouts"])
    assert t2 <= t1 + 1 and run["restart_status"]["holding"] == "false"


def test_sigint_stops_the_rest_and_reports_the_crash(run):
    """After the crash, SIGINT stops plant and reference; exit code 1 (a node crashed)."""
    assert run["launch_exit"] == 1
    assert run["alive_after"] == []
    crash = [ln for ln in run["lines"] if re.search(r"crashed", ln)]
    assert len(crash) == 1 and "controller_node" in crash[0]
