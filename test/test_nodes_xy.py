"""A stage with two joints (config/plant_xy_stage.yaml) over real node processes, in lock-step.

The XY bringup (plant + controller + reference, `piezo-ros launch`): joint_states names x and y,
one command per sample carries both voltages, the plant applies each joint's, and each joint
tracks its own sine as well as the one-joint loop run offline.  Plant + controller with this
test's own Reference publisher (every set-point in before sample 0, so nothing depends on
arrival order): each joint's positions and commands equal the one-joint loop of the pure cores
(that joint's Plant, seeded seed + j, and a DSMC core on that joint's model) run once per joint,
to 1e-9; a set-point naming only y leaves x's alone, and one naming an unknown joint is rejected
with a logged reason while the controller keeps answering.

Each record keeps the first message per sample (the controller's watchdog repeats the last
sample's state once the plant has stopped) and checks what it received: this test's reader may
lose messages while it lags behind the loop on a loaded machine.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest
import yaml

from conftest import CONFIG
from nodes_support import (
    STAGE_PLANT_PARAMS,
    STAGE_READY,
    Launcher,
    harness,
    node_process,
    sample_index,
)

pytestmark = pytest.mark.ros

T = 5e-4  # [s] the stage's sample time
N = 1200  # samples of the graph run (0.6 s)
# the bringup's set-points per joint (bringup_xy_stage.yaml: joint_params)
SINES = {
    "x": {"amplitude": 8.0e-6, "frequency": 1.0, "offset": 1.0e-5},
    "y": {"amplitude": 4.0e-6, "frequency": 2.0, "offset": 6.0e-6},
}


def _stamp_ns(m: Any) -> int:
    return int(m.header.stamp.sec) * 10**9 + int(m.header.stamp.nanosec)


def _controller_params() -> dict[str, Any]:
    """The bringup's controller parameters (config/controller_xy_stage_params.yaml)."""
    data = yaml.safe_load((CONFIG / "controller_xy_stage_params.yaml").read_text())
    return dict(data["/**"]["ros__parameters"])


def _offline(joint: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(positions, commands) of the one-joint loop of joint ``joint`` on the pure cores:
    its plant seeded 0 + joint (the plant node's seed + j), a DSMC core on its model with the
    bringup's gains, its sine (SINES) from sample 0 on."""
    from piezo_ros.control import ControllerModel, make_controller
    from piezo_ros.control.references import make_reference
    from piezo_ros.nodes.gains import gains_of
    from piezo_ros.physics import Plant
    from piezo_ros.physics.joints import stage_from_name

    stage = stage_from_name("xy_stage")
    desc = stage.plants[joint]
    params = _controller_params()
    gains = gains_of(params, "dsmc")
    ctrl = make_controller("dsmc", ControllerModel.from_plant(desc), gains)
    ref = make_reference("sine", **SINES[stage.joints[joint]])
    plant = Plant(desc, seed=joint)
    ys, us = [], []
    for k in range(n):
        y = plant.peek().position
        o = ctrl.update(ref(k * T), y, ref((k + 1) * T))
        plant.step(o.u)
        ys.append(y)
        us.append(o.u)
    return np.asarray(ys), np.asarray(us)


def _past(rec: dict[str, dict[Any, Any]], n: int) -> bool:
    """Every record has a message of a sample >= n (one topic's messages come in order)."""
    return all(
        max((k if isinstance(k, int) else k[0] for k in d), default=-1) >= n for d in rec.values()
    )


def _recorders(h: Any, rec: dict[str, dict[Any, Any]]) -> list[Any]:
    """Subscriptions filling ``rec[topic]`` (first message per sample) for the topics it has:
    js (joint_states), cmd (command), applied (applied_command), state (controller_state,
    keyed by (sample, joint): its reference)."""
    from sensor_msgs.msg import JointState

    from piezo_msgs.msg import Command, ControllerState
    from piezo_ros.nodes.qos import SAMPLE_QOS

    topics = {
        "js": (JointState, "joint_states", lambda m: sample_index(m, T)),
        "cmd": (Command, "command", lambda m: sample_index(m, T)),
        "applied": (Command, "applied_command", lambda m: sample_index(m, T)),
        "state": (ControllerState, "controller_state", lambda m: (sample_index(m, T), m.joint)),
    }
    subs = []
    for key, (kind, topic, index) in topics.items():
        if key not in rec:
            continue

        def store(m: Any, d: dict[Any, Any] = rec[key], index: Any = index, key: str = key) -> None:
            d.setdefault(index(m), m.reference if key == "state" else m)

        subs.append(h.node.create_subscription(kind, topic, store, SAMPLE_QOS))
    return subs


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    """The XY bringup in its own namespace until this test has N samples of each topic."""
    from std_msgs.msg import Empty

    ns = "xy_graph_test"
    text = (CONFIG / "bringup_xy_stage.yaml").read_text()
    text = text.replace("namespace: stage", f"namespace: {ns}")
    assert STAGE_PLANT_PARAMS in text
    # no timeout (a timeout holds a command at a wall-clock moment); sample 0 once this test's
    # `gate` is up: it comes when its subscriptions have matched their publishers.  No
    # max_samples: a graph that stops takes the messages it has not sent yet along
    new = (
        "parameters: {lockstep_timeout: 20.0, "
        "wait_for_nodes: [controller_node, reference_node], wait_for_topics: [reference], "
        f"wait_for_publishers: [gate, {STAGE_READY}]}}"
    )
    bringup = tmp_path_factory.mktemp("xy") / "bringup.yaml"
    bringup.write_text(text.replace(STAGE_PLANT_PARAMS, new))
    rec: dict[str, Any] = {"js": {}, "cmd": {}, "applied": {}, "state": {}}
    la = Launcher(bringup)
    try:
        with harness("observer", f"/{ns}") as h:
            subs = _recorders(h, rec)
            assert h.spin_until(lambda: all(s.get_publisher_count() for s in subs), 120.0), (
                "\n".join(la.lines[-30:])
            )
            h.spin_for(0.3)
            h.node.create_publisher(Empty, "gate", 1)
            assert h.spin_until(lambda: _past(rec, N), 240.0), "\n".join(la.lines[-30:])
    finally:
        rec["lines"] = la.shutdown()
    return rec


def _received(d: dict[int, Any], n: int) -> list[int]:
    """The samples < n received; most of them, and the first ones, or the test says so."""
    ks = [k for k in range(n) if k in d]
    assert len(ks) >= n // 2, f"only {len(ks)} of {n} samples received"
    return ks


def test_joint_states_name_both_joints_and_one_command_carries_both(graph):
    """joint_states: name [x, y], a position and a velocity per joint; each sample answered
    by one command naming both joints (data NaN: no one-joint voltage)."""
    for k in _received(graph["js"], N):
        m = graph["js"][k]
        assert list(m.name) == ["x", "y"]
        assert len(m.position) == 2
        assert len(m.velocity) == 2
    for k in _received(graph["cmd"], N):
        m = graph["cmd"][k]
        assert list(m.name) == ["x", "y"]
        assert len(m.joint_data) == 2
        assert math.isnan(m.data)


def test_applied_command_per_joint_is_the_command_of_the_sample_before(graph):
    """applied_command of sample k + 1 holds, per joint, the command answering sample k."""
    pairs = [k for k in range(N - 1) if k + 1 in graph["applied"] and k in graph["cmd"]]
    assert len(pairs) > N // 2
    for k in pairs:
        applied = graph["applied"][k + 1]
        assert list(applied.name) == ["x", "y"]
        np.testing.assert_allclose(applied.joint_data, graph["cmd"][k].joint_data, atol=1e-12)


def test_each_joint_tracks_its_own_sine(graph):
    """After 0.2 s each joint follows its sine within twice the offline loop's RMS error (plus
    the 3 nm sensor noise), and far closer than the other joint's sine: x and y are not
    swapped or mixed."""
    from piezo_ros.control.references import make_reference

    for j, name in enumerate("xy"):
        # the bringup's reference node starts on its first /clock: the window starts 0.2 s
        # after the first sample the controller had this joint's set-point for
        had = [k for (k, joint), r in graph["state"].items() if joint == name and math.isfinite(r)]
        assert had, f"{name}: the controller reported no set-point"
        start = min(had) * T + 0.2
        ks = [k for k in _received(graph["js"], N) if k * T >= start]
        assert len(ks) >= N // 4, f"{name}: first set-point at sample {min(had)}"
        t = np.asarray(ks) * T
        r = make_reference("sine", **SINES[name])(t)
        y = np.array([graph["js"][k].position[j] for k in ks])
        ys_ref, _ = _offline(j, N)
        rms = float(np.sqrt(np.mean((y - r) ** 2)))
        rms_ref = float(np.sqrt(np.mean((ys_ref[ks] - r) ** 2)))
        assert rms < 2.0 * rms_ref + 3e-9, (name, rms, rms_ref)
        other = make_reference("sine", **SINES["yx"[j]])(t)
        assert rms < 0.1 * float(np.sqrt(np.mean((y - other) ** 2)))


# ------------------------------------------------------------------ plant + controller
def _run_pair(tmp: Any, ns: str, refs: list[tuple[float, list[str], list[float]]], n: int) -> dict:
    """plant_node + controller_node (xy_stage, the bringup's controller parameters) and this
    test's Reference publisher: every set-point of ``refs`` (stamp [s], names, positions [m])
    published before sample 0 (the plant waits for this test's `gate`); n samples recorded."""
    from rclpy.duration import Duration
    from std_msgs.msg import Empty

    from piezo_msgs.msg import Reference
    from piezo_ros.nodes.qos import SAMPLE_QOS

    plant_params = {
        "plant": "xy_stage",
        "lockstep_timeout": 20.0,
        "wait_for_topics": ["reference", "controller_state"],
        "wait_for_publishers": ["gate"],
    }
    # no sync_inputs: every set-point is in before sample 0, and after the last one a sample
    # waiting for the next set-point would stall the lock-step loop
    ctrl_params = {
        **_controller_params(),
        "plant": "xy_stage",
        "use_sim_time": False,
        "sync_inputs": False,
    }
    rec: dict[str, Any] = {"js": {}, "cmd": {}, "state": {}}
    with (
        node_process("controller_node", ctrl_params, ns, tmp / "ctrl.log") as ctrl,
        node_process("plant_node", plant_params, ns, tmp / "plant.log") as plant,
        harness("script", ns) as h,
    ):
        pub = h.node.create_publisher(Reference, "reference", SAMPLE_QOS)
        subs = _recorders(h, rec)
        assert h.spin_until(
            lambda: pub.get_subscription_count() > 0 and all(s.get_publisher_count() for s in subs),
            60.0,
        ), ctrl.text()
        for t_s, names, positions in refs:
            m = Reference(name=names, position=positions)
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(round(t_s * 1e9), 10**9)
            pub.publish(m)
        assert pub.wait_for_all_acked(Duration(seconds=20))
        h.spin_for(0.5)  # the controller has taken them from its reader
        gate = h.node.create_publisher(Empty, "gate", 1)
        assert h.spin_until(lambda: _past(rec, n), 240.0), plant.text()
        gate.destroy()
        rec["ctrl_log"] = ctrl.text()
        rec["ctrl_alive"] = ctrl.proc.poll() is None
    return rec


@pytest.fixture(scope="module")
def loops(tmp_path_factory):
    """Both sines of the bringup as this test's set-points, samples 0 .. N + 1."""
    from piezo_ros.control.references import make_reference

    gens = [make_reference("sine", **SINES[j]) for j in "xy"]
    refs = [(k * T, ["x", "y"], [g(k * T) for g in gens]) for k in range(N + 2)]
    return _run_pair(tmp_path_factory.mktemp("xy_loops"), "/xy_loops_test", refs, N)


@pytest.mark.parametrize("joint", [0, 1])
def test_each_joint_equals_the_one_joint_loop_run_offline(loops, joint):
    """Positions and commands of joint j == the one-joint loop of the pure cores (joint j's
    plant and model, seed j, its sine) to 1e-9 at every sample received: the joints run
    independent loops in step, and the two joints really differ."""
    ys_ref, us_ref = _offline(joint, N)
    ks = _received(loops["js"], N)
    ys = np.array([loops["js"][k].position[joint] for k in ks])
    np.testing.assert_allclose(ys, ys_ref[ks], rtol=0, atol=1e-9 * 1e-5)  # [m]: 1e-9 of 10 um
    ks = _received(loops["cmd"], N)
    us = np.array([loops["cmd"][k].joint_data[joint] for k in ks])
    assert np.ptp(us) > 0.5  # it controlled something
    np.testing.assert_allclose(us, us_ref[ks], rtol=0, atol=1e-9)
    other = _offline(1 - joint, N)[1]
    assert np.max(np.abs(us_ref - other)) > 0.1


# (stamp [s], names, positions [m]): x and y; y alone; y with an unknown joint (rejected); x alone
N_NAMED = 1000  # samples (0.5 s)
SCRIPT = [
    (0.0, ["x", "y"], [5.0e-6, 3.0e-6]),
    (0.15, ["y"], [6.0e-6]),
    (0.25, ["y", "z"], [1.0e-6, 1.0e-6]),
    (0.30, ["x"], [7.0e-6]),
]


@pytest.fixture(scope="module")
def named(tmp_path_factory):
    """SCRIPT as this test's set-points."""
    return _run_pair(tmp_path_factory.mktemp("xy_named"), "/xy_named_test", SCRIPT, N_NAMED)


def _set_point(t_s: float, joint: str) -> float:
    """What SCRIPT means for ``joint`` at t: the newest accepted set-point naming it."""
    value = math.nan
    for stamp, names, positions in SCRIPT:
        if "z" in names or stamp > t_s + 1e-12 or joint not in names:
            continue
        value = positions[names.index(joint)]
    return value


def test_a_reference_naming_one_joint_leaves_the_other_alone(named):
    """Every sample's set-point per joint (controller_state of that joint) is the newest
    accepted one naming that joint: y's at 0.15 s did not change x's, x's at 0.3 s did not
    change y's; with states received in every span between two set-points."""
    spans = [0.0, 0.15, 0.25, 0.30, N_NAMED * T]
    for joint in "xy":
        got = {k: r for (k, j), r in named["state"].items() if j == joint and k < N_NAMED}
        for lo, hi in itertools.pairwise(spans):
            assert any(lo <= k * T < hi for k in got), f"no state of {joint} in [{lo}, {hi}) s"
        wrong = [(k, r) for k, r in got.items() if r != _set_point(k * T, joint)]
        assert not wrong, wrong[:5]


def test_a_reference_with_an_unknown_joint_is_rejected_and_the_node_keeps_running(named):
    """The set-points stamped 0.25 s name joint z: rejected whole (y keeps 6 um, previous
    test), the reason logged; the controller answered every sample after it and still runs."""
    assert "reference rejected: unknown joint 'z' (joints: x, y)" in named["ctrl_log"]
    assert named["ctrl_alive"]
    ks = _received(named["cmd"], N_NAMED)
    assert max(ks) == N_NAMED - 1 or max(named["cmd"]) >= N_NAMED
    last = named["cmd"][max(named["cmd"])]
    assert list(last.name) == ["x", "y"]
    assert all(math.isfinite(u) for u in last.joint_data)
