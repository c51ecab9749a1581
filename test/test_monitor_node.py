"""model_monitor_node over a real process: /diagnostics answers equal the bag replay's.

The test publishes a recorded-like run (the stage of ``monitor_support``, its gain stepped at a
known time) on the stage's topics, as plant and controller would in lock-step, writes the same
messages to a bag, and compares every window and fit the node reported with the replay's.
"""

from __future__ import annotations

from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from monitor_support import INPUT, OUTPUT, TYPES, T, desc, gain_step_run

from piezo_ros.bag import write_series_bag
from piezo_ros.monitor import WARN
from piezo_ros.monitor.replay import replay_bag
from piezo_ros.physics import save_plant

from nodes_support import harness, node_process, status_values

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_node_answers_equal_the_replay_of_the_same_run(tmp_path: Path) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from piezo_msgs.msg import Command
    from piezo_ros.nodes.qos import SAMPLE_QOS
    from piezo_ros.timebase import set_stamp

    t, u, y = gain_step_run(1.5, 2.45, 1.004)
    bag = tmp_path / "run"
    write_series_bag(bag, t, {OUTPUT: y, f"{INPUT}.data": u}, types=TYPES)
    model = tmp_path / "plant.yaml"
    save_plant(desc(), model)
    params = {"model": str(model), "diagnostics_period": 0.2, "fit_worker": "process"}
    with (
        node_process("model_monitor_node", params, "", tmp_path / "node.log") as proc,
        harness("monitor_probe", "stage") as h,
    ):
        got: list[dict[str, str]] = []
        levels: list[int] = []

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                if st.name.endswith("model_monitor_node"):
                    got.append(status_values(msg))
                    levels.append(st.level[0] if isinstance(st.level, bytes) else st.level)

        h.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
        pub_y = h.node.create_publisher(JointState, "/stage/joint_states", SAMPLE_QOS)
        pub_u = h.node.create_publisher(Command, "/stage/command", SAMPLE_QOS)
        # both ends matched: ours (the writers see the node's readers) and the node's (its
        # ~/ready: its readers see our writers); before that, samples could be dropped
        assert h.spin_until(
            lambda: (
                pub_y.get_subscription_count() > 0
                and pub_u.get_subscription_count() > 0
                and h.node.count_publishers("/model_monitor_node/ready") > 0
            ),
            60.0,
        ), proc.text()
        for k in range(t.size):
            js = JointState()
            set_stamp(js.header.stamp, round(k * T * 1e9))
            js.position = [float(y[k])]
            pub_y.publish(js)
            cmd = Command()
            set_stamp(cmd.header.stamp, round(k * T * 1e9))
            cmd.data = float(u[k])
            pub_u.publish(cmd)
            if k % 50 == 0:
                h.executor.spin_once(timeout_sec=0.0)
        run = replay_bag(bag, desc(), INPUT, OUTPUT)
        last_window = len(run.windows) - 1
        last_fit = run.fits[-1].id

        def seen(key: str, value: int) -> bool:
            return any(g.get(key) == str(value) for g in got)

        assert h.spin_until(
            lambda: seen("window", last_window) and seen("fit_id", last_fit), 90.0
        ), (
            f"want window {last_window}, fit {last_fit}; the node's last answers: {got[-3:]}",
            proc.text(),
        )
    assert WARN in levels or 2 in levels
    for g in got:
        if "window" in g:
            w = run.windows[int(g["window"])]
            assert g["error_rms"] == f"{w.error_rms:.6g}"
            assert g["noise_floor"] == f"{w.noise_floor:.6g}"
        if "fit_id" in g:
            f = next(f for f in run.fits if f.id == int(g["fit_id"]))
            assert g["effect"] == f.effect
            for name, value in f.params.items():
                assert g[f"param.{name}"].split()[0] == f"{value:.6g}"
    final = [g for g in got if g.get("fit_id") == str(last_fit)][-1]
    assert final["effect"] == "gain_mismatch"
