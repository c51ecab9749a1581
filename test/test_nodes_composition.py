"""Composed start-up (no processes): the bringup the container gets is the launcher's graph.

``write_bringup`` of a bringup's specs, with a demo's overrides and another namespace applied,
loads back to exactly those specs (names, namespaces, params files, parameters, remappings,
required), and ``piezo-ros launch --composed --print`` names the container on that file.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys

from conftest import CONFIG, REPO


def test_written_bringup_loads_back_to_the_same_specs(tmp_path) -> None:
    from piezo_ros.bringup import load_bringup
    from piezo_ros.nodes.composition import write_bringup

    specs = load_bringup(CONFIG / "bringup_gripper.yaml").nodes
    changed = [
        dataclasses.replace(
            s,
            namespace="elsewhere",
            parameters={**s.parameters, "grasp_sequence": "switching, monitoring", "x": [1, 2]},
        )
        for s in specs
    ]
    back = load_bringup(write_bringup(changed, tmp_path / "b.yaml")).nodes
    assert back == tuple(changed)


def test_launch_composed_print_names_the_container() -> None:
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "piezo_ros.cli.piezo_ros",
            "launch",
            "--composed",
            "--print",
            "bringup_gripper.yaml",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    (line,) = proc.stdout.splitlines()
    assert line.split()[1:] == [
        "-m",
        "piezo_ros.nodes.container",
        str(CONFIG / "bringup_gripper.yaml"),
    ]
