"""Fault injection into the running gripper graph, started with `piezo-ros launch`.

One launch of config/bringup_gripper.yaml (plant in lock-step, controller, force observer,
supervisor; in namespace /rel_gripper, the plant's ``force`` routed through this test so it can
corrupt the sensor) and, in order:

1. a switching grasp reaches ``hold`` (hold until release);
2. force sensor NaN, then stuck, while holding: the observer flags the sensor (``nan``, ``stuck``),
   keeps publishing a finite model-based estimate and trusts the sensor again afterwards;
3. controller SIGKILL while holding: the launcher reports the crash, the plant times out, holds
   the last command and says so in ``plant_status``; the supervisor aborts to ``opening``; the
   controller restarted by hand (its bringup command line) starts from the held command (no jump)
   and the abort completes at home (``aborted``);
4. a new grasp reaches ``hold``; supervisor SIGKILL: the controller keeps force mode and holds
   (watchdog), the plant holds; the restarted supervisor reconstructs ``hold`` from the status
   topics (not ``idle``/``closing``) and a release then opens the gripper.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import CONFIG
from nodes_support import (
    Launcher,
    assert_plant_holds_last_command,
    harness,
    kill_safe_transport,
    probe_qos,
    sample_index,
    status_values,
)

pytestmark = pytest.mark.ros

NS = "rel_gripper"
LOCKSTEP_TIMEOUT = 0.3  # [s] plant: hold the last command after this long without one
LIVENESS = 0.02  # [s] supervisor: abort once the samples went 40 past the newest controller_state
# (at a supervisor restart the samples' arrival was seen to run 10 ahead of controller_state's)
T = 5e-4  # [s] ch11 gripper sample time (2 kHz)
# [s] plant: while the controller restarts, it waits this long for each command: the new
# process's first answers come late on a loaded machine, and each the plant timed out was held
# instead of applied while the controller's law went on from it (7 in a row were seen)
RESTART_TIMEOUT = 10.0
# [s] wall: no new sample for this long means the graph is stuck (a step's own limit is in
# simulated time: lock-step, so it does not depend on how loaded the machine is)
STALL = 60.0


def _bringup(tmp: Path) -> Path:
    text = (CONFIG / "bringup_gripper.yaml").read_text()
    text = text.replace("namespace: gripper", f"namespace: {NS}")
    assert f"namespace: {NS}" in text
    # no recorder here (test_reliability_recorder.py); the plant's force goes through this test
    head, _, _ = text.partition("  - executable: recorder_node")
    head = head.replace(
        "    parameters: {frame_id: gripper, joint_name: tip, seed: 1, lockstep_timeout: 10.0,\n"
        "                 wait_for_topics: [reference, joint_states_sync, applied_command, force,\n"
        "                                   force_estimate],\n"
        "                 # sample 0 once the recorder records it and the controller receives it\n"
        "                 # (its samples come through the supervisor's relay)\n"
        "                 wait_for_publishers: [recorder_node/ready, controller_node/ready]}",
        "    parameters: {frame_id: gripper, joint_name: tip, seed: 1, "
        "wait_for_topics: [reference, joint_states_sync, applied_command, force, force_estimate], "
        f"lockstep_timeout: {LOCKSTEP_TIMEOUT}, status_period: 0.1, "
        "wait_for_publishers: [controller_node/ready], "
        "wait_for_nodes: [controller_node, force_observer_node, supervisor_node, injector]}\n"
        "    remappings: {force: force_raw}",
    )
    head = head.replace(
        "    parameters: {relay_topic: joint_states_sync}",
        "    parameters: {relay_topic: joint_states_sync, hold_time: 0.0, "
        f"approach_speed: 1.0e-4, liveness_timeout: {LIVENESS}}}",
    )
    assert "force_raw" in head and "hold_time: 0.0" in head and "injector" in head
    path = tmp / "bringup_rel_gripper.yaml"
    path.write_text(head)
    return path


def _start_by_hand(bringup: Path, exe: str, log: Path) -> subprocess.Popen[bytes]:
    """Restart a node exactly as the launcher started it (same command line)."""
    from piezo_ros.bringup import load_bringup
    from piezo_ros.process import start_node

    spec = next(n for n in load_bringup(bringup).nodes if n.executable == exe)
    return start_node(spec, stdout=log.open("wb"))


class _World:
    """What the test node sees, and the force-sensor relay it can corrupt."""

    def __init__(self, h: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState

        from piezo_msgs.msg import Command, ControllerState, ForceEstimate, GraspStatus, Reference
        from piezo_msgs.srv import Grasp
        from piezo_ros.nodes.grasp_codes import Named
        from piezo_ros.nodes.qos import SAMPLE_QOS, STATUS_QOS

        self.h = h
        n = h.node
        self.states: list[Any] = []
        self.commands: list[tuple[int, float]] = []  # (sample, command) the controller sent [V]
        self.efforts: dict[int, float] = {}  # sample -> command the plant applied before it
        self.newest = -1  # the newest sample the plant published (its applied_command)
        self.obs: list[Any] = []
        self.status: list[Any] = []
        self.plant: list[dict[str, str]] = []
        self.mode = "pass"
        self.modes: dict[int, str] = {}  # sample stamp -> what the relay did with its force
        self._stuck: float | None = None
        self.Grasp = Grasp
        self._pub_force = n.create_publisher(WrenchStamped, "force", SAMPLE_QOS)
        n.create_subscription(WrenchStamped, "force_raw", self._relay, SAMPLE_QOS)
        n.create_subscription(ControllerState, "controller_state", self.states.append, SAMPLE_QOS)
        n.create_subscription(
            Command,
            "command",
            lambda m: self.commands.append((sample_index(m, T), m.data)),
            SAMPLE_QOS,
        )
        n.create_subscription(Command, "applied_command", self._on_applied, SAMPLE_QOS)
        # what the controller computes from, by sample (a restarted controller's commands are
        # replayed on the pure law): the measurement and the supervisor's set-points
        self.positions: dict[int, float] = {}
        self.setpoints: dict[int, float] = {}
        n.create_subscription(
            JointState,
            "joint_states",
            lambda m: self.positions.setdefault(sample_index(m, T), m.position[0]),
            probe_qos(),
        )
        n.create_subscription(
            Reference,
            "reference",
            lambda m: self.setpoints.setdefault(
                sample_index(m, T), m.position[0] if len(m.position) else math.nan
            ),
            probe_qos(),
        )
        # enumerations read as names (obs.sensor_fault == "stuck", status.phase == "hold")
        n.create_subscription(
            ForceEstimate, "force_observer_state", lambda m: self.obs.append(Named(m)), SAMPLE_QOS
        )
        n.create_subscription(
            GraspStatus, "grasp_status", lambda m: self.status.append(Named(m)), STATUS_QOS
        )
        n.create_subscription(
            DiagnosticArray,
            "plant_status",
            lambda m: self.plant.append(status_values(m)),
            STATUS_QOS,
        )
        self.client = n.create_client(Grasp, "grasp")

    def _on_applied(self, msg: Any) -> None:
        k = sample_index(msg, T)
        self.efforts[k] = msg.data
        self.newest = max(self.newest, k)

    def until(self, pred: Any, sim_s: float) -> bool:
        """Spin until ``pred()``; give up once the plant has gone ``sim_s`` of simulated time on
        (sample stamps), or when no sample came for STALL wall seconds."""
        start = last = self.newest
        last_wall = time.monotonic()
        while not pred():
            self.h.executor.spin_once(timeout_sec=0.01)
            if self.newest != last:
                last, last_wall = self.newest, time.monotonic()
            elif time.monotonic() - last_wall > STALL:
                return bool(pred())
            if start >= 0 and (self.newest - start) * T > sim_s:
                return bool(pred())
        return True

    def _relay(self, msg: Any) -> None:
        self.modes[_stamp(msg)] = self.mode
        if self.mode == "nan":
            msg.wrench.force.x = math.nan
        elif self.mode == "stuck":
            if self._stuck is None:
                self._stuck = msg.wrench.force.x
            msg.wrench.force.x = self._stuck
        self._pub_force.publish(msg)

    def phase(self) -> str:
        return self.status[-1].phase if self.status else ""

    def request(self, action: str, timeout: float, scheme: str = "switching") -> Any:
        deadline = time.monotonic() + timeout
        last = "no answer"
        while time.monotonic() < deadline:
            if not self.client.service_is_ready():
                self.h.spin_for(0.1)
                continue
            req = self.Grasp.Request(force_target=0.0, hold_time=-1.0)
            req.action = getattr(self.Grasp.Request, action.upper())
            req.scheme.id = req.scheme.SWITCHING if scheme == "switching" else req.scheme.MONITORING
            fut = self.client.call_async(req)
            assert self.h.spin_until(fut.done, STALL), f"{action}: no service answer"
            res = fut.result()
            if res.accepted:
                return res
            last = res.message
            self.h.spin_for(0.3)  # e.g. still reconstructing the phase after start
        raise AssertionError(
            f"{action} not accepted within {timeout} s: {last!r}; phase {self.phase()!r}"
        )

    def samples_after(self, n: int) -> bool:
        """``n`` more observer states (within 4 n samples of the plant's)."""
        k = len(self.obs)
        return self.until(lambda: len(self.obs) >= k + n, 4 * n * T)


def _stamp(m: Any) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def _sequence(
    h: Any,
    w: _World,
    la: Launcher,
    bringup: Path,
    tmp: Path,
    rec: dict[str, Any],
    procs: list[subprocess.Popen[bytes]],
) -> None:
    """The four steps of the module docstring; results go into ``rec``."""
    rec["world"] = w
    # 1. a switching grasp to hold --------------------------------------------------------
    assert w.until(lambda: len(w.obs) > 50, 1.0), "\n".join(la.lines[-40:])
    w.request("grasp", STALL)
    assert w.until(lambda: w.phase() == "hold", 10.0), [s.phase for s in w.status[-5:]]
    assert w.samples_after(300)
    rec["hold_states"] = list(w.states[-300:])
    # 2. force sensor NaN, then stuck ------------------------------------------------------
    i0 = len(w.obs)
    w.mode = "nan"
    assert w.samples_after(200)
    # by stamp: under load the observer's output lags the relay by a few samples
    rec["nan_obs"] = [o for o in w.obs[i0:] if w.modes.get(_stamp(o)) == "nan"]
    w.mode = "pass"
    w.until(lambda: w.obs[-1].sensor_fault == "", 2.0)
    rec["after_nan_obs"] = w.obs[-1]
    i1 = len(w.obs)
    w.mode = "stuck"
    assert w.samples_after(200)
    rec["stuck_obs"] = [o for o in w.obs[i1:] if w.modes.get(_stamp(o)) == "stuck"]
    w.mode = "pass"
    w.until(lambda: w.obs[-1].sensor_fault == "", 2.0)
    rec["after_stuck_obs"] = w.obs[-1]
    rec["phase_after_sensor_faults"] = w.phase()
    # 3. controller SIGKILL while holding ---------------------------------------------------
    pid = int(la.wait_for(r"\[launch\] started .*controller_node \(pid (\d+)\)", 1).group(1))
    h.spin_for(0.2)
    n_states = len(w.states)
    os.kill(pid, signal.SIGKILL)
    la.wait_for(r"\[launch\] ERROR: controller_node .* crashed: killed by SIGKILL", 10)
    h.spin_for(0.3)
    rec["states_at_kill"] = w.states[max(0, n_states - 200) :]
    # consecutive: a 0.3 s stall before the kill (a loaded machine) also counts in `timeouts`
    h.spin_until(lambda: w.plant and int(w.plant[-1]["consecutive_timeouts"]) >= 3, 20.0)
    rec["plant_killed"] = dict(w.plant[-1])
    rec["step_before_kill"] = _normal_step(rec["states_at_kill"])
    # 40 samples at the plant's 0.3 s lock-step timeout each
    w.until(lambda: w.phase() == "opening", 1.0)
    rec["status_after_kill"] = list(w.status[-5:])
    h.spin_for(0.5)
    rec["plant_held"] = dict(w.plant[-1])
    n_states = len(w.states)
    _set_plant_timeout(h, RESTART_TIMEOUT)
    ctrl2 = _start_by_hand(bringup, "controller_node", tmp / "controller2.log")
    procs.append(ctrl2)
    w.until(lambda: w.phase() == "aborted", 10.0)
    _set_plant_timeout(h, LOCKSTEP_TIMEOUT)
    rec["ctrl2_log"] = (tmp / "controller2.log").read_text()
    rec["restart_states"] = w.states[n_states:]
    rec["phase_after_restart"] = w.phase()
    rec["ctrl2_log"] = (tmp / "controller2.log").read_text()
    rec["plant_after_restart"] = dict(w.plant[-1])
    # 4. a new grasp; supervisor SIGKILL while holding --------------------------------------
    w.request("grasp", STALL)
    assert w.until(lambda: w.phase() == "hold", 10.0), (
        [(s.phase, s.event) for s in w.status[-8:]],
        [ln for ln in la.lines if "supervisor" in ln][-15:],
    )
    assert w.samples_after(200)
    rec["algorithm_before_sup_kill"] = w.states[-1].algorithm
    rec["u_before_sup_kill"] = w.states[-1].command
    pid = int(la.wait_for(r"\[launch\] started .*supervisor_node \(pid (\d+)\)", 1).group(1))
    n_states, n_status = len(w.states), len(w.status)
    os.kill(pid, signal.SIGKILL)
    la.wait_for(r"\[launch\] ERROR: supervisor_node .* crashed: killed by SIGKILL", 10)
    h.spin_until(lambda: any("watchdog" in s.status for s in w.states[n_states:]), 10.0)
    h.spin_for(1.0)
    rec["states_sup_dead"] = w.states[n_states:]
    rec["plant_sup_dead"] = dict(w.plant[-1])
    n_states, n_status = len(w.states), len(w.status)
    sup2 = _start_by_hand(bringup, "supervisor_node", tmp / "supervisor2.log")
    procs.append(sup2)
    h.spin_until(lambda: len(w.status) > n_status, 40.0)
    h.spin_for(0.3)
    rec["status_restarted"] = w.status[n_status:]
    rec["sup2_log"] = (tmp / "supervisor2.log").read_text()
    if w.phase() in ("hold", "contact"):  # (a force-limit abort may have opened it already)
        w.request("release", STALL)
    w.until(lambda: w.phase() in ("open", "aborted"), 10.0)
    rec["status_after_release"] = w.status[n_status:]
    rec["states_after_sup_restart"] = w.states[n_states:]


def _set_plant_timeout(h: Any, seconds: float) -> None:
    """The plant's lockstep_timeout, set at run time."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(h.node, f"/{NS}/plant_node")
    assert h.spin_until(client.services_are_ready, STALL), "plant parameter service"
    fut = client.set_parameters([Parameter("lockstep_timeout", value=seconds)])
    assert h.spin_until(fut.done, STALL), "plant parameter set: no answer"
    assert all(r.successful for r in fut.result().results), fut.result()


class _Rec(dict):
    """Results; a step that never ran fails its tests with the reason the sequence stopped."""

    def __missing__(self, key: str) -> Any:
        logs = "".join(
            f"\n--- {k}:\n{self[k][-1500:]}" for k in ("ctrl2_log", "sup2_log") if k in self
        )
        pytest.fail(
            f"{key!r} not recorded: the sequence stopped early: {self.get('error')}\n"
            + "\n".join(self.get("lines", [])[-25:])
            + logs
        )


@pytest.fixture(scope="module", autouse=True)
def _kill_safe_transport():
    """This file SIGKILLs nodes: UDPv4 only (nodes_support.KILL_SAFE_TRANSPORT says why)."""
    with kill_safe_transport():
        yield


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("rel_gripper")
    bringup = _bringup(tmp)
    rec: dict[str, Any] = _Rec()
    rec["bringup"] = bringup
    la = Launcher(bringup)
    procs: list[subprocess.Popen[bytes]] = []
    try:
        with harness("injector", f"/{NS}") as h:
            w = _World(h)
            try:
                _sequence(h, w, la, bringup, tmp, rec, procs)
            except AssertionError as exc:  # the tests that need the missing steps say so
                rec["error"] = str(exc)[:3000]
    finally:
        rec["lines"] = la.shutdown(procs)
    return rec


def _normal_step(states: list[Any]) -> float:
    """The largest per-sample command change in normal operation (the jump yardstick)."""
    u = np.array([s.command for s in states])
    return float(np.max(np.abs(np.diff(u))))


def test_observer_flags_nan_then_stuck_sensor_and_recovers(run) -> None:
    nan = run["nan_obs"]
    assert len(nan) > 100 and all(o.sensor_fault == "nan" and not o.sensor_ok for o in nan), [
        o.sensor_fault for o in nan if o.sensor_fault != "nan"
    ][:10]
    assert all(math.isfinite(o.force) for o in nan)  # the estimate goes on (model)
    assert run["after_nan_obs"].sensor_fault == "" and run["after_nan_obs"].sensor_ok
    stuck = run["stuck_obs"]
    flagged = [o for o in stuck if o.sensor_fault == "stuck"]
    assert flagged, {o.sensor_fault for o in stuck}
    first = stuck.index(flagged[0])
    assert 35 <= first <= 60  # stuck_samples = 40
    assert all(math.isfinite(o.force) for o in stuck)
    assert run["after_stuck_obs"].sensor_fault == ""


def test_sensor_faults_do_not_end_the_grasp(run) -> None:
    assert run["phase_after_sensor_faults"] == "hold"


def test_killed_controller_plant_holds_last_command_and_reports(run) -> None:
    st = run["plant_killed"]
    u_held = assert_plant_holds_last_command(
        st, run["world"].efforts, run["world"].commands, run["step_before_kill"]
    )
    held = run["plant_held"]
    assert float(held["command"]) == pytest.approx(u_held, rel=1e-8)  # printed with 9 digits
    assert "timeout" in held["events"]
    assert any(
        "crashed: killed by SIGKILL" in ln and "controller_node" in ln for ln in run["lines"]
    )


def test_supervisor_aborts_to_opening_when_the_controller_is_lost(run) -> None:
    events = [s.event for s in run["status_after_kill"]]
    assert any(e.startswith("abort") and "controller" in e for e in events), events
    assert run["status_after_kill"][-1].phase == "opening"


def _trace(states: list[Any], i: int) -> str:
    return "\n".join(
        f"  t={_stamp(s) / 1e9:.4f} {s.algorithm} r={s.reference:.6g} y={s.measurement:.6g} "
        f"u={s.command:.4f} {s.status}"
        for s in states[max(0, i - 5) : i + 5]
    )


def _first_sample(log: str) -> int:
    """The sample a (re)started controller answered first (its log line says so)."""
    m = re.search(r"first sample t = ([0-9.]+) s: starting from", log)
    assert m, log[-2000:]
    return round(float(m.group(1)) / T)


def _replay(run: dict[str, Any], k1: int, m: int, u0: float, *, late: bool) -> float:
    """The command the restarted controller sends for sample m, by the pure law: DSMC on the
    gripper's model with the bringup's gains, seeded (reset, the no-jump rule) with the
    measurement of its first sample k1 and ``u0``, then one update per sample k1 .. m with
    that sample's measurement and set-points (r_k, r_k+1), as the node computes it.  ``late``:
    the set-point of k1 was sent before the controller's reader had matched (the supervisor
    sends it with sample k1 - 1), so at k1 it had only r_k1+1, which its buffer then gives for
    both (ReferenceBuffer.lookup_full: everything in the future -> the newest)."""
    from piezo_ros.bringup import load_bringup
    from piezo_ros.control import ControllerModel, make_controller
    from piezo_ros.nodes.gains import gains_of
    from piezo_ros.physics.description import plant_from_name

    spec = next(n for n in load_bringup(run["bringup"]).nodes if n.executable == "controller_node")
    assert spec.parameters["algorithm"] == "dsmc" and "feedforward" not in spec.parameters
    model = ControllerModel.from_plant(plant_from_name(spec.parameters["plant"]))
    ctrl = make_controller("dsmc", model, gains_of(spec.parameters, "dsmc"))
    y, r = run["world"].positions, run["world"].setpoints
    missing = [k for k in range(k1, m + 2) if k not in r or (k <= m and k not in y)]
    assert not missing, f"samples not recorded: {missing[:5]}"
    ctrl.reset(y[k1], u0)
    u = math.nan
    for k in range(k1, m + 1):
        r_k = r[k + 1] if late and k == k1 else r[k]
        u = ctrl.update(r_k, y[k], r[k + 1]).u
    return float(u)


def test_restarted_controller_resumes_without_a_command_jump(run) -> None:
    """The new controller starts from the command the plant holds: its first command that the
    plant applied equals the pure law seeded with the held command at the controller's first
    sample (and run on to the sample that command answered) to 1e-9 V, and differs by volts
    from the same law started from 0 V, as an unseeded controller would.

    Decided by sample stamps, whenever the restart lands: the opening ramp runs on while no
    controller answers (one sample per lock-step timeout, so the more wall time the restart
    takes, the farther the set-point has moved from the held position: 17-33 samples, 1.0-1.9
    um, measured) and the first command catches up by what the law asks for, beyond the steps
    of the opening itself.  While it restarts the plant waits RESTART_TIMEOUT for each command,
    so every answer is applied (none held after a timeout while the law went on)."""
    states = run["restart_states"]
    assert len(states) > 100, run["ctrl2_log"][-2000:]
    assert "starting from it" in run["ctrl2_log"]
    efforts = run["world"].efforts
    k_held = int(run["plant_held"]["sample"])
    held = efforts[k_held]  # exact (plant_status prints 9 digits)
    assert float(run["plant_held"]["u_applied"]) == pytest.approx(held, rel=1e-8)
    k1 = _first_sample(run["ctrl2_log"])
    assert k1 > k_held
    # the first sample whose applied command (the one answering the sample before) is new
    m1 = next(k for k in sorted(efforts) if k > k1 and efforts[k] != held)
    first = efforts[m1]
    seeded = [_replay(run, k1, m1 - 1, held, late=late) for late in (False, True)]
    assert min(abs(first - u) for u in seeded) <= 1e-9, (first, seeded, k1, m1, held)
    unseeded = [_replay(run, k1, m1 - 1, 0.0, late=late) for late in (False, True)]
    assert min(abs(first - u) for u in unseeded) > 1.0, (unseeded, first)  # a start from 0 V
    assert run["phase_after_restart"] == "aborted"
    assert run["plant_after_restart"]["holding"] == "false"


def test_killed_supervisor_controller_keeps_force_mode_and_holds(run) -> None:
    assert run["algorithm_before_sup_kill"] == "force_pid"
    states = run["states_sup_dead"]
    assert states, "no controller_state after the supervisor died"
    assert all(s.algorithm == "force_pid" for s in states)
    wd = [s for s in states if "watchdog" in s.status]
    assert wd and wd[0].holding
    assert all(s.command == pytest.approx(states[0].command, abs=0.05) for s in states)
    assert (
        int(run["plant_sup_dead"]["timeouts"]) >= 1 and run["plant_sup_dead"]["holding"] == "true"
    )


def test_restarted_supervisor_learns_hold_from_the_topics(run) -> None:
    first = run["status_restarted"][0]
    assert first.phase in ("hold", "contact"), (first.phase, first.event, run["sup2_log"][-1500:])
    assert "restored" in run["sup2_log"]
    phases = [s.phase for s in run["status_after_release"]]
    assert "closing" not in phases and "idle" not in phases, phases
    assert phases[-1] in ("open", "aborted") and "opening" in phases, phases


def test_commands_stay_smooth_after_the_supervisor_restart(run) -> None:
    """No command step after the restart beyond the largest step of the normal opening phase
    before (the controller restart's opening, same controller, same ramp speed)."""
    states = run["states_after_sup_restart"]
    u = np.array([s.command for s in states])
    i = int(np.argmax(np.abs(np.diff(u))))
    limit = _normal_step(run["restart_states"][20:]) * 1.5
    assert abs(u[i + 1] - u[i]) <= limit, (
        limit,
        _trace(states, i),
        [(s.phase, s.event) for s in run["status_after_release"]][-6:],
    )
