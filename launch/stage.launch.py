"""ros2 launch piezo_ros stage.launch.py [bringup:=<file>] -- the graph of a bringup YAML.

Reads the same bringup file as ``piezo-ros launch`` (default config/bringup_stage.yaml), so a
full ROS 2 Jazzy install and a pip-only install start the same nodes with the same
parameters.  ``launch``/``launch_ros`` are imported inside generate_launch_description(): the
module itself imports without them (the tests parse it that way).
"""

from __future__ import annotations

from typing import Any

DEFAULT_BRINGUP = "bringup_stage.yaml"


def node_kwargs(bringup: str = DEFAULT_BRINGUP) -> list[dict[str, Any]]:
    """launch_ros.actions.Node keyword arguments for every node of the bringup file."""
    from piezo_ros.bringup import find_bringup, load_bringup

    out = []
    for spec in load_bringup(find_bringup(bringup)).nodes:
        out.append(
            {
                "package": "piezo_ros",
                "executable": spec.executable,
                "name": spec.name,
                "namespace": spec.namespace or None,
                # Files first, then inline values: the same precedence as `piezo-ros launch`.
                "parameters": [*spec.params_files, dict(spec.parameters)],
                "remappings": list(spec.remappings.items()),
                "required": spec.required,
            }
        )
    return out


def _nodes(context: Any) -> list[Any]:
    from launch.actions import Shutdown
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import Node

    actions = []
    for kw in node_kwargs(LaunchConfiguration("bringup").perform(context)):
        required = kw.pop("required")
        actions.append(Node(output="screen", on_exit=Shutdown() if required else None, **kw))
    return actions


def generate_launch_description() -> Any:
    """The LaunchDescription: a `bringup` argument and the nodes it names."""
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    from launch import LaunchDescription

    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "bringup",
                default_value=DEFAULT_BRINGUP,
                description="bringup YAML: a path or a file name in config/",
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
