"""force_observer_node and supervisor_node in-process (own Context, SingleThreadedExecutor), driven
by a test node that plays plant and controller: fusion and fault flags on the wire, the grasp
service, the switch to force set-points, the force-limit and lost-controller aborts, the relay,
and the phase reconstruction of a restarted supervisor."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from piezo_msgs.msg import ControllerState, ForceEstimate, GraspStatus
from piezo_msgs.srv import Grasp
from piezo_ros.nodes.qos import SAMPLE_QOS, STATUS_QOS

pytestmark = pytest.mark.ros


T_NS = 500_000


class Rig:
    """A context with the node under test and a 'world' node that publishes and records."""

    def __init__(self, node_cls, params: dict) -> None:
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        overrides = [Parameter(k, value=v) for k, v in params.items()]
        self.dut = node_cls(context=self.ctx, parameter_overrides=overrides)
        self.world = rclpy.create_node("world", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.dut)
        self.ex.add_node(self.world)
        w = self.world
        self.pub_js = w.create_publisher(JointState, "joint_states", SAMPLE_QOS)
        self.pub_f = w.create_publisher(WrenchStamped, "force", SAMPLE_QOS)
        self.pub_fe = w.create_publisher(WrenchStamped, "force_estimate", SAMPLE_QOS)
        self.pub_cs = w.create_publisher(ControllerState, "controller_state", SAMPLE_QOS)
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
        w.create_subscription(JointState, "reference", self.got["reference"].append, SAMPLE_QOS)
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
        effort: float | None = None,
    ) -> None:
        """Publish sample k: controller_state of k-1 (command u), joint_states, force,
        force_estimate."""
        sec, ns = divmod(self.k * T_NS, 1_000_000_000)
        if u is not None:
            cs = ControllerState(algorithm=algorithm, command=u, reference=x, status=status)
            cs.header.stamp.sec, cs.header.stamp.nanosec = (
                divmod((self.k - 1) * T_NS, 1_000_000_000) if self.k else (0, 0)
            )
            self.pub_cs.publish(cs)
        js = JointState(name=["tip"], position=[x], effort=[] if effort is None else [effort])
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
    assert s.sensor_ok and s.sensor_fault == ""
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
    assert s.sensor_fault == "stuck" and not s.sensor_ok
    e = rig.got["force_estimate"][-1]
    assert (
        e.wrench.force.x == pytest.approx(s.model_force) and abs(e.wrench.force.x) < 2e-3
    )  # not the 7 mN
    rig.sample(0.0, f=math.nan, u=0.0)
    rig.spin(until=lambda: len(rig.got["force_observer_state"]) >= 341)
    s = rig.got["force_observer_state"][-1]
    assert s.sensor_fault == "nan" and math.isfinite(s.force)


def test_observer_node_takes_the_command_from_effort(observer_rig, rng) -> None:
    """With effort[0] in joint_states (the command that acted before the sample) the node needs no
    controller_state: its model force equals the pure ForceObserver fed the same x, u, reading."""
    from piezo_ros.grasp import ForceObserver

    rig = observer_rig
    ref = ForceObserver(rig.dut._obs.params)  # the node's parameters, a fresh state
    expected = []
    u_prev = 0.0
    for k in range(200):
        x, f = 2e-7 * k, float(rng.normal(0, 0.5e-3))
        rig.sample(x, f=f, effort=u_prev)
        expected.append(ref.update(x, u_prev, f).model_force)
        u_prev = 0.02 * k  # the command for sample k: a ramp [V]
        rig.spin(0.0015)
    rig.spin(until=lambda: len(rig.got["force_observer_state"]) >= 200)
    got = [s.model_force for s in rig.got["force_observer_state"][:200]]
    assert got == pytest.approx(expected, rel=1e-9, abs=1e-15)
    assert max(abs(e) for e in expected) > 1e-3  # the command really moved the model
    assert rig.world.count_subscribers("controller_state") == 0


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
        assert s.sensor_fault == "absent" and not s.sensor_ok and math.isnan(s.sensor_force)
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


def _call(rig: Rig, action: str, scheme: str = "") -> Grasp.Response:
    rig.spin(until=rig.client.service_is_ready)
    fut = rig.client.call_async(
        Grasp.Request(action=action, scheme=scheme, force_target=0.0, hold_time=-1.0)
    )
    rig.spin(until=fut.done)
    return fut.result()


def _phase(rig: Rig) -> str:
    return rig.got["grasp_status"][-1].phase if rig.got["grasp_status"] else ""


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
    rig.spin(until=lambda: len(rig.got["reference"][-1].effort) == 1)
    assert rig.got["reference"][-1].effort[0] == pytest.approx(20e-3)  # force set-point f_grip
    for _ in range(3):  # above the 30 mN limit
        rig.sample(x, fe=40e-3, u=1.0, algorithm="force_pid")
        rig.spin(0.002)
    rig.spin(until=lambda: _phase(rig) == "opening")
    assert rig.got["grasp_status"][-1].event.startswith("abort: force 40.00 mN > limit 30.00 mN")


def test_supervisor_node_aborts_when_controller_is_lost() -> None:
    from piezo_ros.nodes.supervisor_node import SupervisorNode

    rig = Rig(SupervisorNode, {**SUP, "liveness_timeout": 0.4})
    try:
        _wait_matched(rig)
        x = 30e-6
        rig.sample(x, fe=0.0, u=0.0)
        rig.spin(until=lambda: rig.got["joint_states_sync"])
        assert _call(rig, "grasp").accepted
        for _ in range(20):
            rig.sample(x, fe=0.0, u=0.5)
            rig.spin(0.002)
        t0 = time.monotonic()

        def events() -> list[str]:
            return [m.event for m in rig.got["grasp_status"]]

        while time.monotonic() - t0 < 2.0:  # samples go on, controller_state stops
            rig.sample(x, fe=0.0)
            rig.spin(0.002)
            if any(e.startswith("abort") for e in events()):
                break
        dt = time.monotonic() - t0
        abort = [e for e in events() if e.startswith("abort")]
        assert abort and abort[0].startswith("abort: controller lost: no controller_state")
        assert _phase(rig) == "opening"  # 30 um from home: the tips are moving away
        assert 0.35 < dt < 1.5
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
        assert s.scheme == "switching" and s.control_mode == "force"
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
