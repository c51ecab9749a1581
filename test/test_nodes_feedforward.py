"""controller_node's `feedforward` parameter and ADSMGIC's force reference, over real processes.

Each case runs a controller_node process against an in-test plant (the physics core) and
compares every command with the pure control core fed the same set-points and measurements:
* PID + a Bouc-Wen feed-forward (ch. 2) from a model file as `piezo-ident hysteresis` writes
  it, on the ch. 2 stage; a feed-forward of another type than the file's is refused by name;
* ADSMGIC (ch. 10) on the ch. 10 gripper arm with set-points that carry a planned force
  beside the position: the core is given the same F_r through ``set_force_reference``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
import yaml

from nodes_support import harness, node_process, plant_sample

pytestmark = pytest.mark.ros

BW = {"type": "bouc_wen", "alpha": 0.35, "beta": 0.03, "gamma": 0.01, "gain": 1.0e-5}


def _drive(
    tmp,
    ns: str,
    preset: str,
    params: dict,
    setpoint: Callable[[float], tuple[float, float]],
    n: int,
    after: Callable | None = None,
) -> dict:
    """Set-points for k = 0..n+1, then n samples of the in-test plant; the node's commands.

    The controller runs with ``sync_inputs``: it computes sample k only once the set-point of
    k + 1 is in its buffer.  Without it, a controller process starved on a loaded machine could
    answer sample 0 before it had taken the set-points from its reader (a hold: 0 V), although
    they were acknowledged.  Before its first sample a synced controller also waits for the
    plant's held command: this test's plant latches 0 V on ``held_command``, as plant_node does.
    """
    from rclpy.duration import Duration
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from sensor_msgs.msg import JointState

    from piezo_msgs.msg import Command, Reference
    from piezo_ros.nodes.qos import SAMPLE_QOS, STATUS_QOS
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset(preset)
    T = desc.sample_time
    plant = Plant(desc, seed=7)
    rec: dict = {"y": [], "u": [], "T": T}
    # watchdog: a loaded machine may pause this test's plant for longer than the default
    params = {
        "plant": preset,
        "use_sim_time": False,
        "watchdog_min_timeout": 60.0,
        "sync_inputs": True,
        **params,
    }
    with (
        node_process("controller_node", params, ns, tmp / "ctrl.log") as ctrl,
        harness("ff_plant", ns) as h,
    ):
        pub_y = h.node.create_publisher(JointState, "joint_states", SAMPLE_QOS)
        pub_r = h.node.create_publisher(Reference, "reference", SAMPLE_QOS)
        pub_held = h.node.create_publisher(Command, "held_command", STATUS_QOS)
        pub_held.publish(Command(data=0.0))  # latched: the amplifier holds 0 V before sample 0
        cmds: list[float] = []
        h.node.create_subscription(Command, "command", lambda m: cmds.append(m.data), SAMPLE_QOS)
        client = AsyncParameterClient(h.node, f"{ns}/controller_node")
        assert h.spin_until(
            lambda: pub_y.get_subscription_count() > 0 and pub_r.get_subscription_count() > 0,
            30.0,
        ), ctrl.text()
        for k in range(n + 2):
            m = Reference(name=["axis"])
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(round(k * T * 1e9), 10**9)
            pos, force = setpoint(k * T)
            m.position, m.force = [pos], [force]
            pub_r.publish(m)
        assert pub_r.wait_for_all_acked(Duration(seconds=20))
        h.spin_for(0.3)
        for k in range(n):
            y, u = plant_sample(h, pub_y, plant, cmds, k, ctrl.text)
            rec["y"].append(y)
            rec["u"].append(u)
        if after is not None:
            assert client.wait_for_services(10.0)

            def set_params(*pairs):
                fut = client.set_parameters([Parameter(a, value=b) for a, b in pairs])
                assert h.spin_until(fut.done, 10.0)
                return list(fut.result().results)

            rec["after"] = after(set_params)
        rec["log"] = ctrl.text()
        rec["exit"] = ctrl.stop()
    return rec


def _sine(t: float) -> tuple[float, float]:
    return 2.0e-5 + 1.5e-5 * math.sin(2 * math.pi * 5.0 * t), math.nan


@pytest.fixture(scope="module")
def ff_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ff")
    path = tmp / "bw.yaml"
    path.write_text(yaml.safe_dump(BW))
    rec = _drive(
        tmp,
        "/ff_test",
        "ch2_stage",
        {"algorithm": "pid", "feedforward": "bw", "feedforward_file": str(path)},
        _sine,
        300,
        after=lambda set_params: {
            "wrong_type": set_params(("feedforward", "mpi")),
            "no_file": set_params(("feedforward_file", ""), ("feedforward", "lssvm")),
        },
    )
    rec["path"] = path
    return rec


def test_pid_with_bouc_wen_feedforward_equals_the_core(ff_run):
    """Every command == make_controller('pid', model, {..., feedforward: {file}}) offline."""
    from piezo_ros.control import ControllerModel, make_controller
    from piezo_ros.control.factory import default_params
    from piezo_ros.physics import load_preset

    model = ControllerModel.from_plant(load_preset("ch2_stage"))
    gains = {**default_params("pid", model), "feedforward": {"file": str(ff_run["path"])}}
    ctrl = make_controller("pid", model, gains)
    T, want = ff_run["T"], []
    for k, y in enumerate(ff_run["y"]):
        want.append(ctrl.update(_sine(k * T)[0], y, _sine((k + 1) * T)[0]).u)
    u = np.asarray(ff_run["u"])
    np.testing.assert_allclose(u, want, rtol=0, atol=1e-9)
    # the feed-forward really acts: the PID alone gives other commands
    alone = make_controller("pid", model, default_params("pid", model))
    u_alone = [
        alone.update(_sine(k * T)[0], y, _sine((k + 1) * T)[0]).u for k, y in enumerate(ff_run["y"])
    ]
    assert np.max(np.abs(u - u_alone)) > 0.1


def test_feedforward_of_another_type_or_without_a_file_is_refused(ff_run):
    """`feedforward: mpi` with a Bouc-Wen file, or no file at all: rejected, with the reason."""
    wrong = ff_run["after"]["wrong_type"][0]
    assert not wrong.successful and "needs 'modified_pi'" in wrong.reason
    # one by one: the empty file name is refused while feedforward is still bw
    no_file = ff_run["after"]["no_file"]
    assert not no_file[0].successful and "piezo-ident hysteresis" in no_file[0].reason
    assert ff_run["exit"] == 0


def _grasp(t: float) -> tuple[float, float]:
    """Position ramp to 40 um with a planned force that rises to 20 mN past contact."""
    r = min(t / 0.5, 1.0) * 4.0e-5
    return r, 0.02 * min(max(t - 0.2, 0.0) / 0.3, 1.0)


@pytest.fixture(scope="module")
def adsmgic_run(tmp_path_factory):
    return _drive(
        tmp_path_factory.mktemp("adsmgic"),
        "/adsmgic_test",
        "ch10_gripper",
        {"algorithm": "adsmgic", "config": "controller_ch10.yaml"},
        _grasp,
        60,
    )


def test_adsmgic_takes_the_set_points_force_reference(adsmgic_run):
    """The node passes each set-point's force as F_r (now and next): the core given the same
    set_force_reference gives the same commands; without it (F_r from r) they differ."""
    from piezo_ros.config import find_config
    from piezo_ros.control import load_controller_config, make_controller

    model, gains = load_controller_config(find_config("controller_ch10.yaml"))
    T = adsmgic_run["T"]

    def replay(with_force: bool) -> np.ndarray:
        ctrl = make_controller("adsmgic", model, gains["adsmgic"])
        out = []
        for k, y in enumerate(adsmgic_run["y"]):
            r, f = _grasp(k * T)
            r_next, f_next = _grasp((k + 1) * T)
            if with_force:
                ctrl.set_force_reference(f, f_next)
            out.append(ctrl.update(r, y, r_next).u)
        return np.asarray(out)

    u = np.asarray(adsmgic_run["u"])
    assert "force mode" not in adsmgic_run["log"]  # position + force: impedance, not force PID
    np.testing.assert_allclose(u, replay(True), rtol=0, atol=1e-9)
    assert np.max(np.abs(u - replay(False))) > 1e-3
