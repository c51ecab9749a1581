"""Typed gain parameters of the real controller_node process, through the standard services.

A controller_node process (DSMC on the ch. 4 stage, model and gains from
config/controller_ch4.yaml, one gain given on the command line) against an in-test plant (the
physics core).  ``gains.dsmc.lambda_p`` is changed half-way through the SetParameters service
(what ``ros2 param set`` calls); the commands must equal the pure core with the same gains,
switched at the same sample, and show no jump at the switch.  The parameter services also
report what runs: the config file's gains, the command-line override, units and ranges.
"""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest

from nodes_support import harness, node_process, plant_sample

pytestmark = pytest.mark.ros

NS = "/gains_test"
N_TOTAL = 400
SWITCH_AT = 200
EPS = 2.0e-8  # [m] gains.dsmc.eps on the command line (the config file says 1e-8)
LAMBDA_P = 3.0  # gains.dsmc.lambda_p after the switch (the config file says 1.0)


def _ref(t: float) -> float:
    return 1.0e-5 - 1.0e-5 * math.cos(2 * math.pi * 2.0 * t)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
    from rclpy.duration import Duration
    from sensor_msgs.msg import JointState

    from piezo_msgs.msg import Command, Reference
    from piezo_ros.nodes.qos import SAMPLE_QOS
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset("ch4_stage")
    T = desc.sample_time
    plant = Plant(desc, seed=5)
    log = tmp_path_factory.mktemp("gains") / "controller.log"
    params = {
        "config": "controller_ch4.yaml",
        "algorithm": "dsmc",
        "gains.dsmc.eps": EPS,
        "use_sim_time": False,
        "watchdog_min_timeout": 60.0,  # a loaded machine may pause this test's plant
    }
    rec: dict = {"y": [], "u": []}
    with node_process("controller_node", params, NS, log) as ctrl, harness("g_plant", NS) as h:
        node = h.node
        pub_y = node.create_publisher(JointState, "joint_states", SAMPLE_QOS)
        pub_r = node.create_publisher(Reference, "reference", SAMPLE_QOS)
        cmds: list[float] = []
        node.create_subscription(Command, "command", lambda m: cmds.append(m.data), SAMPLE_QOS)
        base = f"{NS}/controller_node"
        clients = {
            "set": node.create_client(SetParameters, f"{base}/set_parameters"),
            "get": node.create_client(GetParameters, f"{base}/get_parameters"),
            "describe": node.create_client(DescribeParameters, f"{base}/describe_parameters"),
            "list": node.create_client(ListParameters, f"{base}/list_parameters"),
        }
        assert h.spin_until(
            lambda: (
                pub_y.get_subscription_count() > 0
                and pub_r.get_subscription_count() > 0
                and all(c.service_is_ready() for c in clients.values())
            ),
            30.0,
        ), ctrl.text()

        def call(which: str, req):
            fut = clients[which].call_async(req)
            assert h.spin_until(fut.done, 10.0), which
            return fut.result()

        def get(*names: str) -> list:
            return list(call("get", GetParameters.Request(names=list(names))).values)

        rec["listed"] = set(call("list", ListParameters.Request()).result.names)
        rec["start"] = get(
            "gains.dsmc.lambda_p",
            "gains.dsmc.ks",
            "gains.dsmc.eps",
            "gains.pid.ki",
            "gains.mpdtsmc.observer_poles",
        )
        rec["describe"] = list(
            call("describe", DescribeParameters.Request(names=["gains.dsmc.ks"])).descriptors
        )
        for k in range(N_TOTAL + 2):
            m = Reference(name=["axis"])
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(round(k * T * 1e9), 10**9)
            m.position = [_ref(k * T)]
            pub_r.publish(m)
        assert pub_r.wait_for_all_acked(Duration(seconds=20))
        h.spin_for(0.3)

        for k in range(N_TOTAL):
            if k == SWITCH_AT:
                value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=LAMBDA_P)
                req = SetParameters.Request(
                    parameters=[ParameterMsg(name="gains.dsmc.lambda_p", value=value)]
                )
                rec["set"] = list(call("set", req).results)
                rec["after"] = get("gains.dsmc.lambda_p")
            y, u = plant_sample(h, pub_y, plant, cmds, k, ctrl.text)
            rec["y"].append(y)
            rec["u"].append(u)
        rec["log"] = ctrl.text()
        rec["exit"] = ctrl.stop()
    rec["T"] = T
    return rec


def _offline(rec) -> np.ndarray:
    """The pure core: config gains + the command-line eps, lambda_p switched at SWITCH_AT."""
    from piezo_ros.config import find_config
    from piezo_ros.control import load_controller_config, make_controller, switch_controller

    model, gains = load_controller_config(find_config("controller_ch4.yaml"))
    dsmc = {**gains["dsmc"], "eps": EPS}
    ctrl = make_controller("dsmc", model, dsmc)
    T, out, u_last = rec["T"], [], 0.0
    for k, y in enumerate(rec["y"]):
        if k == SWITCH_AT:
            new = make_controller("dsmc", model, {**dsmc, "lambda_p": LAMBDA_P})
            ctrl = switch_controller(ctrl, new, rec["y"][k - 1], u_last)
        o = ctrl.update(_ref(k * T), y, _ref((k + 1) * T))
        u_last = o.u
        out.append(o.u)
    return np.asarray(out)


def test_parameters_show_what_runs(run):
    """Each gain is listed on its own; values are the config file's unless given, typed."""
    assert {"gains.dsmc.lambda_p", "gains.force_pid.kd", "gains.adsmgic.k5"} <= run["listed"]
    assert "gains.dsmc" not in run["listed"]
    lam, ks, eps, ki, poles = run["start"]
    assert lam.double_value == 1.0 and ks.double_value == 2.0e-8  # controller_ch4.yaml
    assert eps.double_value == EPS  # the command line beats the file
    assert ki.double_value == 14649.4
    assert list(poles.double_array_value) == [-0.15, -0.15]
    d = run["describe"][0]
    assert "[m]" in d.description and d.floating_point_range[0].from_value == 0.0


def test_set_parameters_service_changes_lambda_p_without_a_jump(run):
    """The SetParameters call succeeds, the new value reads back, the commands equal the core
    switched at the same sample, and the step at the switch is an ordinary step."""
    assert run["set"][0].successful, run["set"][0].reason
    assert run["after"][0].double_value == LAMBDA_P
    u = np.asarray(run["u"])
    np.testing.assert_allclose(u, _offline(run), rtol=0, atol=1e-9)
    du = np.abs(np.diff(u))
    typical = np.percentile(du[20 : SWITCH_AT - 1], 99)
    assert abs(u[SWITCH_AT] - u[SWITCH_AT - 1]) <= 3 * typical + 1e-6
    assert np.ptp(u) > 0.5
    assert run["exit"] == 0


def test_old_yaml_string_form_is_refused_naming_the_new_keys(tmp_path):
    """A params file in the old `gains.dsmc: "{...}"` form: one error line naming the new
    keys, exit 1 (rclpy alone would ignore the undeclared name without a word)."""
    from piezo_ros.process import executable_path

    path = tmp_path / "old.yaml"
    path.write_text('/**:\n  ros__parameters:\n    gains:\n      dsmc: "{lambda_p: 4000.0}"\n')
    proc = subprocess.run(
        [executable_path("controller_node"), "--ros-args", "--params-file", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1, out
    assert "gains.dsmc.lambda_p" in out and "gains.dsmc.reaching" in out
    assert "Traceback" not in out
