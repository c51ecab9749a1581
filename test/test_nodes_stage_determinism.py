"""The shipped stage bringup gives the same samples on every run, from sample 0 on.

``bringup_stage.yaml`` as shipped (only its namespace changed, and the plant also waits for
this test's ``gate``): plant, PID controller with ``sync_inputs`` and the reference node's 2 Hz
sine, in lock-step.  Each sample's position and command equal the same loop run on the pure
cores (seed 0, the set-points from sample 0 on) to 1e-9: the commands depend on sample stamps
only, never on when the reference node's first set-points arrived (without ``sync_inputs`` the
first set-point's sample moved from run to run on a loaded machine).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from conftest import CONFIG
from nodes_support import (
    STAGE_PLANT_PARAMS,
    STAGE_READY,
    Launcher,
    harness,
    sample_index,
    stage_pid_loop,
)

pytestmark = pytest.mark.ros

T = 5e-4  # [s] ch4_stage sample time
N = 1000  # samples compared (0.5 s)


@pytest.fixture(scope="module")
def graph(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The shipped stage bringup until this test has N samples of joint_states and command."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Empty

    from piezo_msgs.msg import Command
    from piezo_ros.nodes.qos import SAMPLE_QOS

    ns = "stage_det_test"
    text = (CONFIG / "bringup_stage.yaml").read_text()
    assert "sync_inputs: true" in text and STAGE_PLANT_PARAMS in text
    text = text.replace("namespace: stage", f"namespace: {ns}")
    text = text.replace(
        STAGE_PLANT_PARAMS, STAGE_PLANT_PARAMS.replace(STAGE_READY, f"gate, {STAGE_READY}")
    )
    bringup = tmp_path_factory.mktemp("stage_det") / "bringup.yaml"
    bringup.write_text(text)
    rec: dict[str, Any] = {"js": {}, "cmd": {}}
    la = Launcher(bringup)
    try:
        with harness("observer", f"/{ns}") as h:
            subs = [
                h.node.create_subscription(
                    JointState,
                    "joint_states",
                    lambda m: rec["js"].setdefault(sample_index(m, T), float(m.position[0])),
                    SAMPLE_QOS,
                ),
                h.node.create_subscription(
                    Command,
                    "command",
                    lambda m: rec["cmd"].setdefault(sample_index(m, T), float(m.data)),
                    SAMPLE_QOS,
                ),
            ]
            assert h.spin_until(lambda: all(s.get_publisher_count() for s in subs), 120.0), (
                "\n".join(la.lines[-30:])
            )
            h.spin_for(0.3)
            h.node.create_publisher(Empty, "gate", 1)
            assert h.spin_until(
                lambda: all(max(d, default=-1) >= N for d in (rec["js"], rec["cmd"])), 240.0
            ), "\n".join(la.lines[-30:])
    finally:
        rec["lines"] = la.shutdown()
    return rec


def test_every_sample_equals_the_offline_loop_from_sample_0(graph: dict[str, Any]) -> None:
    """Sample 0 is answered with the set-point of sample 1 already in, and every received
    sample's position and command equal the pure loop's to 1e-9 (the reader may lose a few
    messages on a loaded machine: what it received is compared, most of it and sample 0)."""
    ys, us = stage_pid_loop(N)
    for key, want in (("js", ys), ("cmd", us)):
        ks = [k for k in range(N) if k in graph[key]]
        assert 0 in ks and len(ks) >= N // 2, (key, len(ks), ks[:3])
        got = np.array([graph[key][k] for k in ks])
        err = np.abs(got - want[ks])
        scale = np.max(np.abs(want))
        assert err.max() <= 1e-9 * scale, (key, int(ks[int(np.argmax(err))]), float(err.max()))
