"""force_observer_node and supervisor_node in-process (own Context, SingleThreadedExecutor), driven
by a test node that plays plant and controller: fusion and fault flags on the wire, the grasp
service, the switch to force set-points, the force-limit and lost-controller aborts, the relay,
and the phase reconstruction of a restarted supervisor."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from piezo_msgs.msg import Command, ControllerState, ForceEstimate, GraspStatus, Reference
from piezo_msgs.msg import ControlMode as ControlModeMsg
from piezo_msgs.msg import GraspScheme as GraspSchemeMsg
from piezo_msgs.msg import SensorFault as SensorFaultMsg
from piezo_msgs.srv import Grasp
from piezo_ros.nodes.qos import SAMPLE_QOS, STATUS_QOS

pytestmark = pytest.mark.ros


T_NS = 500_000


class Rig:
    """A context with the node under test and a 'world' node that publishes and records."""

    def __init__(self, node_cls, params: dict, namespace: str = "") -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        ns = {"namespace": namespace} if namespace else {}
        self.dut = node_cls(context=self.ctx, parameter_overrides=overrides, **ns)
        self.world = rclpy.create_node("world", context=self.ctx, **ns)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.dut)
        self.ex.add_node(self.world)
        w = self.world
        self.pub_js = w.create_publisher(JointState, "joint_states", SAMPLE_QOS)
        self.pub_f = w.create_publisher(WrenchStamped, "force", SAMPLE_QOS)
        self.pub_fe = w.create_publisher(WrenchStamped, "force_estimate", SAMPLE_QOS)
        self.pub_cs = w.create_publisher(ControllerState, "controller_state", SAMPLE_QOS)
        self.pub_applied: Any = None  # a test that plays a plant with applied_command sets it
        self.got: dict[str, list] = {
            k: []
            for k in (
                "force_estimate",
                "force_observer_state",
                "reference",
                "grasp_status",
                "joint_states_sync",
            )
        }
        w.create_subscription(
            WrenchStamped, "force_estimate", self.got["force_estimate"].append, SAMPLE_QOS
        )
        w.create_subscription(
            ForceEstimate,
            "force_observer_state",
            self.got["force_observer_state"].append,
            SAMPLE_QOS,
        )
        w.create_subscription(Reference, "reference", self.got["reference"].append, SAMPLE_QOS)
        w.create_subscription(
            JointState, "joint_states_sync", self.got["joint_states_sync"].append, SAMPLE_QOS
        )
        w.create_subscription(
            GraspStatus, "grasp_status", self.got["grasp_status"].append, STATUS_QOS
        )
        self.client = w.create_client(Grasp, "grasp")
        self.k = 0

    def spin(self, seconds: float = 0.0, until=None, timeout: float = 5.0) -> None:
        end = time.monotonic() + (seconds if until is None else timeout)
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.005)
            if until is not None and until():
                return
        if until is not None:
            pytest.fail("condition not met in time")

    def sample(
        self,
        x: float,
        f: float | None = None,
        fe: float | None = None,
        u: float | None = None,
        algorithm: str = "dsmc",
        status: str = "",
        applied: float | None = None,
        hold_requested: bool = False,
    ) -> None:
        """Publish sample k: controller_state of k-1 (command u), applied_command of k (the
        command that acted before it), joint_states, force, force_estimate."""
        sec, ns = divmod(self.k * T_NS, 1_000_000_000)
        if u is not None:
            cs = ControllerState(
                algorithm=algorithm,
                command=u,
                reference=x,
                status=status,
                holding=hold_requested,
                hold_requested=hold_requested,
            )
            cs.header.stamp.sec, cs.header.stamp.nanosec = (
                divmod((self.k - 1) * T_NS, 1_000_000_000) if self.k else (0, 0)
            )
            self.pub_cs.publish(cs)
        if applied is not None:
            assert self.pub_applied is not None, "create it before the sample (matching)"
            a = Command(data=applied)
            a.header.stamp.sec, a.header.stamp.nanosec = sec, ns
            self.pub_applied.publish(a)
        js = JointState(name=["tip"], position=[x])
        js.header.stamp.sec, js.header.stamp.nanosec = sec, ns
        self.pub_js.publish(js)
        for pub, val in ((self.pub_f, f), (self.pub_fe, fe)):
            if val is not None:
                w = WrenchStamped()
                w.header.stamp.sec, w.header.stamp.nanosec = sec, ns
                w.wrench.force.x = val
                pub.publish(w)
        self.k += 1

    def close(self) -> None:
        self.ex.shutdown()
        self.dut.destroy_node()
        self.world.destroy_node()
        rclpy.shutdown(context=self.ctx)


def _wait_matched(rig: Rig, n_pub: int = 2) -> None:
    rig.spin(
        until=lambda: (
            rig.pub_js.get_subscription_count() >= 1
            and rig.world.count_publishers("force_observer_state")
            + rig.world.count_publishers("grasp_status")
            >= 1
        ),
        timeout=5.0,
    )
    rig.spin(0.3)


# ---------------------------------------------------------------- force observer node
@pytest.fixture
def observer_rig():
    from piezo_ros.nodes.force_observer_node import ForceObserverNode

    rig = Rig(ForceObserverNode, {"plant": "ch11_gripper_demo", "stuck_samples": 20})
    _wait_matched(rig)
    yield rig
    rig.close()


def test_observer_node_fuses_then_flags_stuck_and_nan_sensor(observer_rig, rng) -> None:
    rig = observer_rig
    for _ in range(300):  # free, at rest: the sensor reads noise around 0
        rig.sample(0.0, f=float(rng.normal(0, 0.5e-3)), u=0.0)
        rig.spin(0.0015)
    rig.spin(until=lambda: len(rig.got["force_observer_state"]) >= 300)
    s = rig.got["force_observer_state"][-1]
    assert s.sensor_ok and s.sensor_fault.id == SensorFaultMsg.NONE
    var_s, var_m = 0.5003e-3**2, 3e-3**2  # plant sensor sigma, default model sigma
    assert s.variance == pytest.approx(1 / (1 / var_s + 1 / var_m), rel=1e-6)
    assert s.force == pytest.approx(
        (s.sensor_force / var_s + s.model_force / var_m) * s.variance, abs=1e-12
    )
    for _ in range(40):  # the sensor freezes at 7 mN
        rig.sample(0.0, f=7e-3, u=0.0)
        rig.spin(0.0015)
    rig.spin(until=lambda: len(rig.got["force_observer_state"]) >= 340)
    s = rig.got["force_observer_state"][-1]
    assert s.sensor_fault.id == SensorFaultMsg.STUCK and not s.sensor_ok
    e = rig.got["force_estimate"][-1]
    assert (
        e.wrench.force.x == pytest.approx(s.model_force) and abs(e.wrench.force.x) < 2e-3
    )  # not the 7 mN
    rig.sample(0.0, f=math.nan, u=0.0)
    rig.spin(until=lambda: len(rig.got["force_observer_state"]) >= 341)
    s = rig.got["force_observer_state"][-1]
    assert s.sensor_fault.id == SensorFaultMsg.NOT_FINITE and math.isfinite(s.force)


def test_observer_node_takes_the_command_from_applied_command(observer_rig, rng) -> None:
    """With applied_command published (the command that acted before each sample, stamped with
    the sample) the node needs no controller_state: its model force equals the pure
    ForceObserver fed the same x, u, reading."""
    from piezo_ros.grasp import ForceObserver

    rig = observer_rig
    rig.pub_applied = rig.world.create_publisher(Command, "applied_command", SAMPLE_QOS)
    rig.spin(until=lambda: rig.pub_applied.get_subscription_count() >= 1)
    ref = ForceObserver(rig.dut._obs.params)  # the node's parameters, a fresh state
    expected = []
    u_prev = 0.0
    for k in range(200):
        x, f = 2e-7 * k, float(rng.normal(0, 0.5e-3))
        rig.sample(x, f=f, applied=u_prev)
        expected.append(ref.update(x, u_prev, f).model_force)
        u_prev = 0.02 * k  # the command for sample k: a ramp [V]
        rig.spin(0.0015)
    rig.spin(until=lambda: len(rig.got["force_observer_state"]) >= 200)
    got = [s.model_force for s in rig.got["force_observer_state"][:200]]
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-15)
    assert max(abs(e) for e in expected) > 1e-3  # the command really moved the model
    assert rig.world.count_subscribers("controller_state") == 0


def test_observer_node_joins_the_inputs_of_a_sample_whatever_their_arrival_order(
    observer_rig, rng
) -> None:
    """Samples come in batches of 8 before the commands and force readings of the batch (the
    order a loaded free-running graph can deliver the three topics in): every sample still waits
    for its own stamp's command and reading, so the estimates equal the pure ForceObserver's.
    (Released when the next sample came, each sample would be modelled with an old command and
    counted as a missing reading.)"""
    from piezo_ros.grasp import ForceObserver

    rig = observer_rig
    rig.pub_applied = rig.world.create_publisher(Command, "applied_command", SAMPLE_QOS)
    rig.spin(until=lambda: rig.pub_applied.get_subscription_count() >= 1)
    ref = ForceObserver(rig.dut._obs.params)

    def stamped(msg: Any, k: int) -> Any:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(k * T_NS, 1_000_000_000)
        return msg

    expected = []
    n, batch = 96, 8
    for k0 in range(0, n, batch):
        ks = range(k0, k0 + batch)
        xs = {k: 2e-7 * k for k in ks}
        us = {k: 0.03 * k for k in ks}  # applied before sample k: a ramp [V]
        fs = {k: float(rng.normal(0, 0.5e-3)) for k in ks}
        for k in ks:
            rig.pub_js.publish(stamped(JointState(name=["tip"], position=[xs[k]]), k))
            expected.append(ref.update(xs[k], us[k], fs[k]))
        rig.spin(0.02)  # the samples are in before their inputs
        for k in ks:
            rig.pub_applied.publish(stamped(Command(data=us[k]), k))
            w = stamped(WrenchStamped(), k)
            w.wrench.force.x = fs[k]
            rig.pub_f.publish(w)
        rig.spin(until=lambda end=k0 + batch: len(rig.got["force_observer_state"]) >= end)
    got = rig.got["force_observer_state"]
    assert [s.model_force for s in got] == pytest.approx(
        [e.model_force for e in expected], rel=1e-9, abs=1e-15
    )
    assert [s.sensor_force for s in got] == [e.sensor_force for e in expected]
    assert [s.force for s in got] == pytest.approx([e.force for e in expected], rel=1e-9)
    assert rig.dut.missing == 0


def test_observer_node_model_only_without_force_publisher(rng) -> None:
    from piezo_ros.nodes.force_observer_node import ForceObserverNode

    rig = Rig(ForceObserverNode, {"plant": "ch11_gripper_demo"})
    try:
        rig.world.destroy_publisher(rig.pub_f)
        _wait_matched(rig)
        for _ in range(50):
            rig.sample(0.0, u=0.0)
            rig.spin(0.0015)
        rig.spin(until=lambda: len(rig.got["force_observer_state"]) >= 50)
        s = rig.got["force_observer_state"][-1]
        assert s.sensor_fault.id == SensorFaultMsg.ABSENT
        assert not s.sensor_ok and math.isnan(s.sensor_force)
        assert s.variance == pytest.approx(3e-3**2)
    finally:
        rig.close()


# ---------------------------------------------------------------- supervisor node
SUP = {
    "recover_window": 0.0,
    "liveness_timeout": 3.0,
    "relay_topic": "joint_states_sync",
    "pair_timeout": 0.0,
    "hold_time": 0.05,
    "approach_speed": 1e-4,
}


@pytest.fixture
def sup_rig():
    from piezo_ros.nodes.supervisor_node import SupervisorNode

    rig = Rig(SupervisorNode, SUP)
    _wait_matched(rig)
    yield rig
    rig.close()


_ACTIONS = {"grasp": Grasp.Request.GRASP, "release": Grasp.Request.RELEASE}
_SCHEMES = {
    "": GraspSchemeMsg.DEFAULT,
    "switching": GraspSchemeMsg.SWITCHING,
    "monitoring": GraspSchemeMsg.MONITORING,
}


def _call(rig: Rig, action: str, scheme: str = "") -> Grasp.Response:
    rig.spin(until=rig.client.service_is_ready)
    req = Grasp.Request(action=_ACTIONS[action], force_target=0.0, hold_time=-1.0)
    req.scheme.id = _SCHEMES[scheme]
    fut = rig.client.call_async(req)
    rig.spin(until=fut.done)
    return fut.result()


def _abort_opening(rig: Rig) -> Any:
    """The first grasp status in phase ``opening`` whose event is an abort, or None."""
    from piezo_ros.grasp import GraspPhase
    from piezo_ros.nodes.grasp_codes import name_of

    return next(
        (
            m
            for m in rig.got["grasp_status"]
            if name_of(GraspPhase, m.phase.id) == "opening" and m.event.startswith("abort")
        ),
        None,
    )


def _phase(rig: Rig) -> str:
    from piezo_ros.grasp import GraspPhase
    from piezo_ros.nodes.grasp_codes import name_of

    return (
        name_of(GraspPhase, rig.got["grasp_status"][-1].phase.id) if rig.got["grasp_status"] else ""
    )


def test_supervisor_node_grasp_switch_to_force_and_force_limit_abort(sup_rig) -> None:
    rig = sup_rig
    x = 0.0
    rig.sample(x, fe=0.0, u=0.0)
    rig.spin(until=lambda: rig.got["joint_states_sync"])
    res = _call(rig, "grasp", "switching")
    assert res.accepted, res.message
    for _ in range(100):  # closing at 100 um/s
        rig.sample(x, fe=0.0, u=1.0)
        rig.spin(0.002)
    rig.spin(until=lambda: _phase(rig) == "closing")
    refs = [r for r in rig.got["reference"] if len(r.position) and math.isfinite(r.position[0])]
    t = np.array([r.header.stamp.sec + r.header.stamp.nanosec * 1e-9 for r in refs[-50:]])
    p = np.array([r.position[0] for r in refs[-50:]])
    assert np.polyfit(t, p, 1)[0] == pytest.approx(1e-4, rel=1e-6)  # the ramp has v_r
    rig.spin(until=lambda: len(rig.got["joint_states_sync"]) == rig.k)  # every sample relayed
    for _ in range(5):  # contact: f >= f0
        rig.sample(x, fe=5e-3, u=1.0)
        rig.spin(0.002)
    rig.spin(until=lambda: _phase(rig) == "contact")
    rig.spin(until=lambda: len(rig.got["reference"][-1].force) == 1)
    ref = rig.got["reference"][-1]
    assert ref.force[0] == pytest.approx(20e-3)  # force set-point f_grip
    assert list(ref.name) == ["tip"] and not len(ref.hold)  # the joint of joint_states
    for _ in range(3):  # above the 30 mN limit
        rig.sample(x, fe=40e-3, u=1.0, algorithm="force_pid")
        rig.spin(0.002)
    # the abort opens the gripper; at x = 0 (home) the next sample already ends the grasp
    # (aborted): look for the opening status among those received, not only at the newest
    rig.spin(until=lambda: _abort_opening(rig) is not None)
    assert _abort_opening(rig).event.startswith("abort: force 40.00 mN > limit 30.00 mN")


@pytest.mark.parametrize("reports", [True, False], ids=["controller_holds", "controller_ignores"])
def test_supervisor_node_monitoring_hold_is_a_typed_request(sup_rig, reports: bool) -> None:
    """Monitoring scheme: f >= f_grip -> the reference carries ``hold = [True]`` (position NaN,
    no force); a controller that answers with ``hold_requested`` keeps it, one that never
    does is detected from that typed field alone and the supervisor holds the position
    measured at f_grip instead."""
    rig = sup_rig
    x = 3e-6
    rig.sample(x, fe=0.0, u=0.0)
    rig.spin(until=lambda: rig.got["joint_states_sync"])
    res = _call(rig, "grasp", "monitoring")
    assert res.accepted, res.message
    for _ in range(20):  # closing
        rig.sample(x, fe=0.0, u=1.0)
        rig.spin(0.002)
    for _ in range(4):  # f >= f_grip (20 mN): contact and at once hold
        rig.sample(x, fe=25e-3, u=1.0)
        rig.spin(0.002)
    rig.spin(until=lambda: _phase(rig) == "hold")
    n_ref = len(rig.got["reference"])
    for _ in range(30):  # the controller's answers to the hold set-points
        rig.sample(x, fe=25e-3, u=1.0, hold_requested=reports)
        rig.spin(0.002)
    rig.spin(until=lambda: len(rig.got["joint_states_sync"]) == rig.k)
    rig.spin(0.1)
    refs = rig.got["reference"][n_ref:]
    holds = [r for r in refs if len(r.hold) and r.hold[0]]
    assert holds and all(math.isnan(r.position[0]) and not len(r.force) for r in holds)
    assert all(list(r.name) == ["tip"] for r in refs)
    last = refs[-1]
    if reports:
        assert len(last.hold) == 1 and last.hold[0]  # the hold goes on
    else:  # fallback: a position set-point at the position measured at f_grip
        assert not len(last.hold) and last.position[0] == pytest.approx(x)


def test_supervisor_node_aborts_when_controller_is_lost() -> None:
    """Liveness on stamps: a machine stall (no samples at all) aborts nothing; once the samples
    go on without controller_state, the abort comes at the sample that is liveness_timeout
    (10 samples) past the newest controller_state stamp, however fast the samples come."""
    from piezo_ros.nodes.supervisor_node import SupervisorNode

    rig = Rig(SupervisorNode, {**SUP, "liveness_timeout": 10 * T_NS * 1e-9})
    try:
        _wait_matched(rig)
        x = 30e-6
        rig.sample(x, fe=0.0, u=0.0)
        rig.spin(until=lambda: rig.got["joint_states_sync"])
        assert _call(rig, "grasp").accepted
        for _ in range(20):
            rig.sample(x, fe=0.0, u=0.5)
            rig.spin(0.002)
        last_cs = rig.k - 2  # controller_state of sample k - 1 came with sample k

        def events() -> list[str]:
            return [m.event for m in rig.got["grasp_status"]]

        rig.spin(1.5)  # the whole graph stalls: nothing is lost
        assert not any(e.startswith("abort") for e in events())
        for _ in range(30):  # samples go on (fast), controller_state stops
            rig.sample(x, fe=0.0)
        rig.spin(until=lambda: len(rig.got["joint_states_sync"]) == rig.k)
        rig.spin(0.2)
        aborts = [m for m in rig.got["grasp_status"] if m.event.startswith("abort")]
        assert aborts and aborts[0].event.startswith("abort: controller lost: no controller_state")
        # stepped at sample last_cs + 10, status stamped one sample ahead (lead_samples 1)
        stamp = aborts[0].header.stamp.sec * 1_000_000_000 + aborts[0].header.stamp.nanosec
        assert stamp == (last_cs + 10 + 1) * T_NS
        assert _phase(rig) == "opening"  # 30 um from home: the tips are moving away
    finally:
        rig.close()


def test_restarted_supervisor_resumes_hold_from_the_topics() -> None:
    """A new supervisor hears force control at 20 mN on the topics: it resumes HOLD, not IDLE."""
    from piezo_ros.nodes.supervisor_node import SupervisorNode

    rig = Rig(SupervisorNode, {**SUP, "recover_window": 0.4, "hold_time": 2.7})
    try:
        ob = rig.world.create_publisher(ForceEstimate, "force_observer_state", SAMPLE_QOS)
        _wait_matched(rig)
        rig.k = 20_000  # a restart joins a running graph (its first sample is not sample 0)
        for _ in range(150):
            rig.sample(61e-6, fe=20e-3, u=5.0, algorithm="force_pid")
            ob.publish(ForceEstimate(force=20e-3, contact=True, sensor_ok=True))
            rig.spin(0.003)
        rig.spin(until=lambda: rig.got["grasp_status"] and _phase(rig) == "hold", timeout=3.0)
        s = rig.got["grasp_status"][-1]
        assert s.scheme.id == GraspSchemeMsg.SWITCHING
        assert s.control_mode.id == ControlModeMsg.FORCE
        assert "restored" in s.event
    finally:
        rig.close()


@pytest.mark.parametrize(
    ("module", "yaml_name"),
    [
        ("piezo_ros.nodes.force_observer_node", "force_observer_params.yaml"),
        ("piezo_ros.nodes.supervisor_node", "supervisor_params.yaml"),
    ],
)
def test_params_yaml_defaults_equal_declared_defaults(module: str, yaml_name: str) -> None:
    """config/<node>_params.yaml lists every declared parameter with its declared default."""
    import importlib
    from pathlib import Path

    import yaml

    specs = {s.name: s.default for s in importlib.import_module(module).PARAMS}
    path = Path(__file__).resolve().parents[1] / "config" / yaml_name
    values = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    values.pop("use_sim_time")
    assert set(values) == set(specs)
    for name, default in specs.items():
        assert (
            values[name] == pytest.approx(default)
            if isinstance(default, float)
            else values[name] == default
        ), name


def test_observer_node_parameter_updates_validated_with_reasons(observer_rig) -> None:
    rig = observer_rig
    dut = rig.dut
    res = dut.set_parameters([Parameter("model_std", value=-1.0)])[0]
    assert not res.successful and "model_std" in res.reason
    res = dut.set_parameters([Parameter("release_force", value=5e-3)])[0]  # > contact_force
    assert not res.successful and "release_force = 0.005, must be in" in res.reason
    assert dut.get_parameter("release_force").value == pytest.approx(1.5e-3)  # old value kept
    res = dut.set_parameters(
        [Parameter("outlier_sigma", value=6.0), Parameter("bias_lookback", value=0.05)]
    )
    assert all(r.successful for r in res)
    assert dut._obs.params.outlier_sigma == 6.0 and dut._obs._bias_hist.maxlen == 100


# ---------------------------------------------------------------- the Grasp action
class _ActionRig:
    """The supervisor rig with a Grasp action client and a /diagnostics reader."""

    def __init__(self, params: dict) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.action import ActionClient

        from piezo_msgs.action import Grasp as GraspAction
        from piezo_ros.nodes.diagnostics import DIAGNOSTICS_QOS
        from piezo_ros.nodes.supervisor_node import SupervisorNode

        self.rig = Rig(SupervisorNode, {**SUP, **params})
        self.GraspAction = GraspAction
        self.client = ActionClient(self.rig.world, GraspAction, "grasp")
        self.feedback: list = []
        self.diagnostics: list = []
        self.rig.world.create_subscription(
            DiagnosticArray, "/diagnostics", self.diagnostics.append, DIAGNOSTICS_QOS
        )
        _wait_matched(self.rig)
        self.rig.spin(until=self.client.server_is_ready)

    def send(self, start_time: float = 0.0, hold_time: float = -1.0):
        goal = self.GraspAction.Goal(start_time=start_time, hold_time=hold_time)
        goal.scheme.id = GraspSchemeMsg.SWITCHING
        fut = self.client.send_goal_async(
            goal, feedback_callback=lambda m: self.feedback.append(m.feedback)
        )
        self.rig.spin(until=fut.done)
        return fut.result()

    def result(self, handle, timeout: float = 5.0):
        fut = handle.get_result_async()
        self.rig.spin(until=fut.done, timeout=timeout)
        return fut.result()

    def supervisor_diagnostics(self) -> list:
        return [
            st
            for arr in self.diagnostics
            for st in arr.status
            if st.name.endswith("supervisor_node")
        ]

    def close(self) -> None:
        self.client.destroy()
        self.rig.close()


@pytest.fixture
def action_rig():
    a = _ActionRig({"hold_time": 0.05})
    yield a
    a.close()


def test_grasp_action_success_with_the_figures_of_that_grasp(action_rig) -> None:
    """closing -> contact (f >= f0) -> settled hold (f = f_grip +- 1 mN, alternating) ->
    opening -> open, driven sample by sample; the result's figures against the numbers the test
    chose: force RMSE 1 mN, hold mean 20 mN, every command step 0.001 V (u_k = 0.001 k),
    overall time from the stamps of the CLOSING and OPEN status messages."""
    from action_msgs.msg import GoalStatus

    from piezo_msgs.msg import GraspPhase as GraspPhaseMsg

    a, rig = action_rig, action_rig.rig

    def u() -> float:  # the command of sample k - 1
        return 0.001 * (rig.k - 1)

    rig.sample(0.0, fe=0.0, u=0.0)
    rig.spin(until=lambda: rig.got["joint_states_sync"])
    handle = a.send()
    assert handle.accepted
    for _ in range(20):  # closing
        rig.sample(0.0, fe=0.0, u=u())
        rig.spin(0.002)
    sign = 1.0
    for _ in range(200):  # contact, settled, then hold for 0.05 s
        sign = -sign
        rig.sample(0.0, fe=20e-3 + sign * 1e-3, u=u(), algorithm="force_pid")
        rig.spin(0.001)
    for _ in range(20):  # opening (x at home already) -> open
        rig.sample(0.0, fe=0.0, u=u())
        rig.spin(0.001)
    res = a.result(handle)
    assert res.status == GoalStatus.STATUS_SUCCEEDED
    r = res.result
    assert r.success and r.final_phase.id == GraspPhaseMsg.OPEN, r.reason
    assert "hold time 0.05 s elapsed" in r.reason
    assert r.force_rmse == pytest.approx(1e-3, rel=1e-9)
    assert r.hold_force_mean == pytest.approx(20e-3, abs=1e-3 / 50)
    assert r.max_in_phase_step == pytest.approx(0.001, rel=1e-9)
    assert r.max_command_jump == pytest.approx(0.001, rel=1e-9)
    st = rig.got["grasp_status"]

    def stamp_of(phase: int) -> float:
        m = next(m for m in st if m.phase.id == phase)
        return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9

    # both status stamps are one sample ahead of the step (lead_samples 1): the difference holds
    assert r.overall_time == pytest.approx(
        stamp_of(GraspPhaseMsg.OPEN) - stamp_of(GraspPhaseMsg.CLOSING), abs=1e-9
    )
    phases = {f.phase.id for f in a.feedback}
    assert {GraspPhaseMsg.CLOSING, GraspPhaseMsg.HOLD} <= phases


def test_grasp_action_rejects_a_second_goal_and_a_start_time_passed(action_rig) -> None:
    from action_msgs.msg import GoalStatus

    a, rig = action_rig, action_rig.rig
    for _ in range(5):
        rig.sample(0.0, fe=0.0, u=0.0)
    rig.spin(until=lambda: len(rig.got["joint_states_sync"]) == 5)
    assert not a.send(start_time=1e-3).accepted  # sample 2 is already past
    first = a.send(start_time=100.0)  # waits for its sample
    assert first.accepted
    second = a.send()
    assert not second.accepted
    rig.spin(
        until=lambda: any(
            "goal rejected: a grasp goal is running" in kv.value
            for st in a.supervisor_diagnostics()
            for kv in st.values
        )
    )
    fut = first.cancel_goal_async()
    rig.spin(until=fut.done)
    rig.sample(0.0, fe=0.0, u=0.0)  # the cancel is taken at the next sample
    res = a.result(first)
    assert res.status == GoalStatus.STATUS_CANCELED
    assert res.result.reason == "cancelled before the grasp started" and not res.result.success
    assert _phase(rig) in ("", "idle")  # never started
    assert a.send().accepted  # free again


def test_grasp_action_cancel_in_hold_releases_from_where_the_tips_are(action_rig) -> None:
    """Cancel in HOLD: the next set-point is a position ramp starting at the measured position
    (no set-point jump), and the goal ends CANCELED at OPEN."""
    from action_msgs.msg import GoalStatus

    from piezo_msgs.msg import GraspPhase as GraspPhaseMsg

    a, rig = action_rig, action_rig.rig
    x = 10e-6
    rig.sample(0.0, fe=0.0, u=0.0)
    rig.spin(until=lambda: rig.got["joint_states_sync"])
    handle = a.send(hold_time=0.0)  # hold until cancelled
    assert handle.accepted
    for _ in range(80):
        rig.sample(x, fe=20e-3, u=1.0, algorithm="force_pid")
        rig.spin(0.001)
    rig.spin(until=lambda: _phase(rig) == "hold")
    fut = handle.cancel_goal_async()
    rig.spin(until=fut.done)
    n_ref = len(rig.got["reference"])
    for _ in range(5):
        rig.sample(x, fe=20e-3, u=1.0, algorithm="force_pid")
        rig.spin(0.002)
    rig.spin(until=lambda: _phase(rig) == "opening")
    ramp = [r for r in rig.got["reference"][n_ref:] if not len(r.force)]
    assert ramp and ramp[0].position[0] == pytest.approx(x, abs=1e-4 * 5e-4 * 3)
    for _ in range(300):  # 10 um at 100 um/s: 200 samples of ramp; the tips are home
        rig.sample(0.0, fe=0.0, u=1.0)
        rig.spin(0.0005)
    res = a.result(handle, timeout=10.0)
    assert res.status == GoalStatus.STATUS_CANCELED
    assert not res.result.success
    assert res.result.reason.startswith("cancelled: release requested"), res.result.reason
    assert res.result.final_phase.id == GraspPhaseMsg.OPEN


def test_enumerations_on_the_wire_match_the_python_enums() -> None:
    """Every member of each grasp Enum has the uint8 constant of its name in the message, and
    the message has no constant without a member (a new phase must be added in both)."""
    from piezo_ros.nodes.grasp_codes import ENUM_MESSAGES, Named, from_code, name_of, to_code

    for cls, msg in ENUM_MESSAGES.items():
        # rosidl puts the constants on the message's metaclass
        constants = {k for k in dir(type(msg)) if k.isupper() and isinstance(getattr(msg, k), int)}
        goal_only = {"DEFAULT"} if msg is GraspSchemeMsg else set()  # "the configured one"
        assert constants == {m.name for m in cls} | goal_only, cls
        codes = [to_code(m) for m in cls]
        assert len(set(codes)) == len(codes) and all(0 <= c < 256 for c in codes)
        for m in cls:
            assert from_code(cls, to_code(m)) is m and name_of(cls, to_code(m)) == m.value
        with pytest.raises(ValueError, match="not defined"):
            from_code(cls, 255)
        assert name_of(cls, 255) == "unknown(255)"
    status = GraspStatus(event="e")
    status.phase.id = status.phase.HOLD
    assert Named(status).phase == "hold" and Named(status).event == "e"


def test_observer_diagnostics_levels_namespace_and_ros_time(rng) -> None:
    """/diagnostics of the observer: OK while sensor and model are fused, ERROR once the sensor
    is flagged stuck; hardware_id = the namespace, name = the node, stamped in ROS time (the
    simulated time of /clock here, not the wall clock)."""
    from builtin_interfaces.msg import Time as TimeMsg
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rosgraph_msgs.msg import Clock

    from piezo_ros.nodes.diagnostics import DIAGNOSTICS_QOS
    from piezo_ros.nodes.force_observer_node import ForceObserverNode

    params = {"plant": "ch11_gripper_demo", "stuck_samples": 20, "use_sim_time": True}
    rig = Rig(ForceObserverNode, params, namespace="g7")
    try:
        got: list = []
        rig.world.create_subscription(DiagnosticArray, "/diagnostics", got.append, DIAGNOSTICS_QOS)
        clock = rig.world.create_publisher(Clock, "/clock", 10)
        _wait_matched(rig)
        rig.spin(until=lambda: clock.get_subscription_count() >= 1)
        for _ in range(5):
            clock.publish(Clock(clock=TimeMsg(sec=12, nanosec=500_000_000)))
            rig.spin(0.05)

        def mine(level: int) -> list:
            return [
                (arr, st)
                for arr in got
                for st in arr.status
                if st.name == "/g7/force_observer_node" and st.level == level
            ]

        for _ in range(300):
            rig.sample(0.0, f=float(rng.normal(0, 0.5e-3)), u=0.0)
            rig.spin(0.0015)
        rig.spin(until=lambda: mine(DiagnosticStatus.OK), timeout=5.0)
        arr, st = mine(DiagnosticStatus.OK)[-1]
        assert st.hardware_id == "g7" and st.message == "sensor and model fused"
        assert (arr.header.stamp.sec, arr.header.stamp.nanosec) == (12, 500_000_000)
        for _ in range(40):  # the sensor freezes
            rig.sample(0.0, f=7e-3, u=0.0)
            rig.spin(0.0015)
        rig.spin(until=lambda: mine(DiagnosticStatus.ERROR), timeout=5.0)
        _, st = mine(DiagnosticStatus.ERROR)[0]
        assert st.message == "force sensor stuck: model-based estimate only"
        assert {kv.key: kv.value for kv in st.values}["sensor_fault"] == "stuck"
    finally:
        rig.close()


def test_samples_starting_again_at_zero_end_the_grasp_and_start_a_new_run(action_rig) -> None:
    """A restarted plant stamps from sample 0 again: the goal under way is aborted with that
    reason, the supervisor is idle, and the new run's samples are stepped (not ignored as
    out of order)."""
    from action_msgs.msg import GoalStatus

    a, rig = action_rig, action_rig.rig
    rig.sample(0.0, fe=0.0, u=0.0)
    rig.spin(until=lambda: rig.got["joint_states_sync"])
    handle = a.send(hold_time=0.0)
    assert handle.accepted
    for _ in range(50):  # closing
        rig.sample(0.0, fe=0.0, u=0.0)
        rig.spin(0.001)
    rig.spin(until=lambda: _phase(rig) == "closing")
    rig.k = 0  # the plant restarted
    n = len(rig.got["joint_states_sync"])
    for _ in range(20):
        rig.sample(0.0, fe=0.0, u=0.0)
        rig.spin(0.001)
    res = a.result(handle)
    assert res.status == GoalStatus.STATUS_ABORTED
    assert res.result.reason == "the plant restarted (sample time went back)"
    rig.spin(until=lambda: len(rig.got["joint_states_sync"]) >= n + 20)
    rig.spin(until=lambda: _phase(rig) == "idle")
    assert a.send().accepted  # the new run takes goals
