"""ros2 launch piezo_ros gripper.launch.py [bringup:=<file>] [namespace:=<ns>] [plant:=<preset>]
[use_sim_time:=true|false] -- the ch. 11 gripper graph.

The same graph as ``piezo-ros launch bringup_gripper.yaml``: plant, controller, force observer,
supervisor and recorder in /gripper.  All the work, the arguments included, is in
stage.launch.py; this file only changes the default bringup.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

DEFAULT_BRINGUP = "bringup_gripper.yaml"


def _stage_launch() -> Any:
    spec = importlib.util.spec_from_file_location(
        "piezo_ros_stage_launch", Path(__file__).with_name("stage.launch.py")
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    module.DEFAULT_BRINGUP = DEFAULT_BRINGUP
    return module


def node_kwargs(bringup: str = DEFAULT_BRINGUP, **overrides: str) -> list[dict[str, Any]]:
    """launch_ros.actions.Node keyword arguments for every node of the bringup file; the
    overrides are stage.launch.py's (namespace, plant, use_sim_time)."""
    return _stage_launch().node_kwargs(bringup, **overrides)


def generate_launch_description() -> Any:
    """The LaunchDescription of stage.launch.py with bringup_gripper.yaml as the default."""
    return _stage_launch().generate_launch_description()
