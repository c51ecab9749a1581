"""Composed container: the stage graph (plant, controller, reference, recorder) in one process on
one executor, with the nodes' own names, namespace, params files and parameters."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from piezo_ros.errors import ConfigError

from conftest import CONFIG, REPO

N = 2000
pytestmark = pytest.mark.ros  # imports rclpy and the message packages


def test_container_runs_the_stage_graph_in_one_process(tmp_path):
    bag = tmp_path / "bag"
    bringup = tmp_path / "stage.yaml"
    bringup.write_text(
        textwrap.dedent(f"""
        namespace: stage
        parameters: {{plant: ch4_stage}}
        nodes:
          - executable: plant_node
            params_file: {CONFIG / "plant_params.yaml"}
            parameters: {{wait_for_nodes: [controller_node, setpoints, recorder_node],
                         wait_for_topics: [reference, command], max_samples: {N}, seed: 2}}
            required: true
          - executable: controller_node
            params_file: {CONFIG / "controller_params.yaml"}
            parameters: {{watchdog_min_timeout: 30.0}}
          - executable: reference_node
            name: setpoints
            params_file: {CONFIG / "reference_params.yaml"}
            parameters: {{lead_time: 0.5}}
          - executable: recorder_node
            parameters: {{output: "{bag}", topics: [/stage/joint_states, /stage/command]}}
    """)
    )
    out = subprocess.run(
        [sys.executable, "-m", "piezo_ros.nodes.container", str(bringup)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    log = out.stdout + out.stderr
    assert "[stage.setpoints]" in log  # the renamed node kept its name
    assert f"max_samples = {N} reached" in log
    from piezo_ros.bag import read_series

    s = read_series(bag, ["/stage/joint_states.position[0]", "/stage/command.data"])
    y = s["/stage/joint_states.position[0]"]
    u = s["/stage/command.data"]
    assert len(y.values) == N and len(u.values) >= N - 1
    # the loop was closed in the process: the default PID tracks the params file's 2 Hz sine as
    # the same controller does offline on the same plant and seed
    from piezo_ros.control import ControllerModel, make_controller, make_reference, rmse
    from piezo_ros.control.closed_loop import run_closed_loop
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset("ch4_stage")
    ref = make_reference("sine", amplitude=1e-5, frequency=2.0, offset=1e-5)
    offline = run_closed_loop(
        Plant(desc, seed=2),
        make_controller("pid", ControllerModel.from_plant(desc)),
        ref,
        N * desc.sample_time,
    )
    graph_e = np.asarray(y.values)[400:] - ref(np.arange(N) * desc.sample_time)[400:]
    assert rmse(graph_e) == pytest.approx(rmse(offline.error[400:]), rel=0.2)


def test_node_class_lookup():
    from piezo_ros.nodes.container import node_class

    assert node_class("plant_node").__name__ == "PlantNode"
    assert node_class("supervisor_node").__name__ == "SupervisorNode"
    with pytest.raises(ConfigError, match="not a node executable"):
        node_class("no_such_node")
