"""The real controller_node process against an in-test plant (the physics core) over DDS.

One scripted run covers: commands equal the pure controller core fed the same set-points and
measurements; NaN and out-of-order references rejected; gains and algorithm changed at run
time without a command jump; out-of-range parameter updates rejected with a reason (old value
kept); the watchdog holding a safe command and reporting, then resuming without a jump.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from nodes_support import harness, node_process

pytestmark = pytest.mark.ros

PRESET = "ch4_stage"
NS = "/ctrl_test"
N_REF = 800         # < the subscription depth (1000): all of them are queued
SAFE = 1.5          # [V] watchdog safe command
PID2 = "{kp: 0.0, ki: 3000.0, kd: 0.0}"
SWITCH_GAINS_AT = 150
SWITCH_ALGO_AT = 300
SILENCE_AT = 450
N_TOTAL = 550


def _ref(t: float) -> float:
    return 1.0e-5 + 1.0e-5 * math.sin(2 * math.pi * 2.0 * t)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """Run the script; return what the test plant sent and what the controller answered."""
    from piezo_msgs.msg import ControllerState
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from piezo_ros.nodes._common import SAMPLE_QOS
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset(PRESET)
    T = desc.sample_time
    plant = Plant(desc, seed=3)
    log = tmp_path_factory.mktemp("ctrl") / "controller.log"
    params = {"plant": PRESET, "algorithm": "pid", "watchdog_periods": 1,
              "watchdog_min_timeout": 2.0, "watchdog_action": "safe_command",
              "safe_command": SAFE, "use_sim_time": False}
    rec = {"y": [], "u": [], "states": [], "events": {}, "param_results": {}}
    with node_process("controller_node", params, NS, log) as ctrl, harness("fake_plant", NS) as h:
        pub_y = h.node.create_publisher(JointState, "joint_states", SAMPLE_QOS)
        pub_r = h.node.create_publisher(JointState, "reference", SAMPLE_QOS)
        cmds: list[float] = []
        h.node.create_subscription(Float64, "command", lambda m: cmds.append(m.data), SAMPLE_QOS)
        h.node.create_subscription(ControllerState, "controller_state",
                                   lambda m: rec["states"].append(m), SAMPLE_QOS)
        client = AsyncParameterClient(h.node, f"{NS}/controller_node")
        assert h.spin_until(lambda: pub_y.get_subscription_count() > 0
                            and pub_r.get_subscription_count() > 0
                            and client.services_are_ready(), 30.0), ctrl.text()

        def ref_msg(t_ns: int, pos: float) -> JointState:
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 10**9)
            m.position = [pos]
            return m

        for k in range(N_REF):
            pub_r.publish(ref_msg(round(k * T * 1e9), _ref(k * T)))
        pub_r.publish(ref_msg(round(5 * T * 1e9), 1.0))             # out of order: rejected
        pub_r.publish(ref_msg(round(N_REF * T * 1e9), math.nan))     # NaN: rejected
        h.spin_for(0.5)

        def set_params(*pairs: tuple[str, object]) -> list:
            fut = client.set_parameters([Parameter(n, value=v) for n, v in pairs])
            assert h.spin_until(fut.done, 10.0)
            return list(fut.result().results)

        def get_param(name: str):
            fut = client.get_parameters([name])
            assert h.spin_until(fut.done, 10.0)
            v = fut.result().values[0]
            return v.integer_value if v.type == 2 else v.string_value

        def sample(k: int) -> float:
            y = plant.peek().position
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(round(k * T * 1e9), 10**9)
            m.position = [y]
            m.velocity = [0.0]
            n0 = len(cmds)
            pub_y.publish(m)
            assert h.spin_until(lambda: len(cmds) > n0, 10.0), f"no command for sample {k}\n{ctrl.text()}"
            u = cmds[n0]
            plant.step(u)
            rec["y"].append(y)
            rec["u"].append(u)
            return u

        for k in range(N_TOTAL):
            if k == SWITCH_GAINS_AT:
                rec["param_results"]["gains"] = set_params(("gains.pid", PID2))
            if k == SWITCH_ALGO_AT:
                rec["param_results"]["algorithm"] = set_params(("algorithm", "iodsmc"))
                rec["param_results"]["bad_range"] = set_params(("watchdog_periods", 0))
                rec["param_results"]["bad_choice"] = set_params(("algorithm", "bogus"))
                rec["param_results"]["bad_yaml"] = set_params(("gains.dsmc", "{ks: "))
                rec["param_results"]["bad_gain"] = set_params(("gains.iodsmc", "{no_such: 1}"))
                rec["watchdog_periods_after"] = get_param("watchdog_periods")
                rec["algorithm_after"] = get_param("algorithm")
                rec["param_results"]["timeout"] = set_params(("watchdog_min_timeout", 0.3))
            if k == SILENCE_AT:
                n_cmd, n_state = len(cmds), len(rec["states"])
                h.spin_for(1.0)                              # > 0.3 s without a measurement
                rec["events"]["watchdog_cmds"] = cmds[n_cmd:]
                rec["events"]["watchdog_states"] = rec["states"][n_state:]
            sample(k)
        # A NaN measurement: hold, logged, node alive.
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(round(N_TOTAL * T * 1e9), 10**9)
        m.position = [math.nan]
        n0 = len(cmds)
        pub_y.publish(m)
        assert h.spin_until(lambda: len(cmds) > n0, 10.0)
        rec["nan_cmd"] = cmds[n0]
        h.spin_for(0.2)
        rec["log"] = ctrl.text()
        rec["exit"] = ctrl.stop()
    rec["desc"], rec["T"] = desc, T
    return rec


def _replica(rec):
    """The same controller sequence computed offline with the pure core."""
    from piezo_ros.control import ControllerModel, make_controller, switch_controller

    model = ControllerModel.from_plant(rec["desc"])
    T = rec["T"]
    ctrl = make_controller("pid", model, None)
    out = []
    u_last = 0.0
    for k, y in enumerate(rec["y"]):
        if k == SWITCH_GAINS_AT:
            ctrl = switch_controller(ctrl, make_controller("pid", model, {"kp": 0.0, "ki": 3000.0, "kd": 0.0}),
                                     rec["y"][k - 1], u_last)
        if k == SWITCH_ALGO_AT:
            ctrl = switch_controller(ctrl, make_controller("iodsmc", model, None), rec["y"][k - 1], u_last)
        if k == SILENCE_AT:
            u_last = SAFE
            ctrl.reset(y, SAFE)
        o = ctrl.update(_ref(k * T), y, _ref((k + 1) * T))
        u_last = o.u
        out.append(o.u)
    return np.asarray(out)


def test_commands_equal_the_pure_controller_core(run):
    """Every command == the offline core fed the same set-points and measurements."""
    u = np.asarray(run["u"])
    ref = _replica(run)
    assert np.ptp(u) > 0.5                     # it really controlled something
    np.testing.assert_allclose(u, ref, rtol=0, atol=1e-9)


def test_runtime_gain_and_algorithm_switch_accepted_without_jump(run):
    """Both switches succeed; the step in u at each switch is no larger than the usual step."""
    assert run["param_results"]["gains"][0].successful
    assert run["param_results"]["algorithm"][0].successful
    u = np.asarray(run["u"])
    du = np.abs(np.diff(u[: SILENCE_AT]))
    typical = np.percentile(du[10:SWITCH_GAINS_AT], 99)
    for k in (SWITCH_GAINS_AT, SWITCH_ALGO_AT):
        assert abs(u[k] - u[k - 1]) <= 3 * typical + 1e-3, (k, u[k - 1], u[k], typical)


def test_bad_parameter_updates_rejected_with_reason_old_value_kept(run):
    """Out of range, bad choice, bad YAML and bad gain names: each rejected, with its reason."""
    pr = run["param_results"]
    bad = pr["bad_range"][0]
    # rclpy checks the descriptor's IntegerRange before our on-set callback; either reason names it
    assert not bad.successful and "watchdog_periods" in bad.reason
    assert "out of range" in bad.reason or "must be >= 1" in bad.reason
    assert not pr["bad_choice"][0].successful and "must be one of" in pr["bad_choice"][0].reason
    assert not pr["bad_yaml"][0].successful and "not valid YAML" in pr["bad_yaml"][0].reason
    assert not pr["bad_gain"][0].successful and "no_such" in pr["bad_gain"][0].reason
    assert run["watchdog_periods_after"] == 1
    assert run["algorithm_after"] == "iodsmc"
    assert pr["timeout"][0].successful


def test_references_nan_and_out_of_order_rejected_and_logged(run):
    """Two bad set-points -> two logged errors; the good ones were used (commands matched)."""
    log = run["log"]
    assert "reference rejected: out of order" in log
    assert "reference rejected: position nan not finite" in log


def test_watchdog_holds_safe_command_and_reports(run):
    """Silence: one safe command published, a holding state naming the watchdog, then resume."""
    ev = run["events"]
    assert ev["watchdog_cmds"] == [SAFE]
    st = [s for s in ev["watchdog_states"] if s.holding]
    assert st and st[0].status.startswith("watchdog: no measurement for")
    assert st[0].command == SAFE
    assert "measurements resumed" in run["log"]
    u = np.asarray(run["u"])
    # The first command after the resume starts from the safe command (no jump back).
    typical = np.percentile(np.abs(np.diff(u[10:SWITCH_GAINS_AT])), 99)
    assert abs(u[SILENCE_AT] - SAFE) <= 3 * typical + 1e-3


def test_nan_measurement_holds_last_command_and_node_survives(run):
    """A NaN position: the last command is repeated, an error logged, clean exit later."""
    assert run["nan_cmd"] == run["u"][-1]
    assert "measurement nan not finite" in run["log"]
    assert run["exit"] == 0

