"""ros2 launch piezo_ros stage.launch.py [bringup:=<file>] [namespace:=<ns>] [plant:=<preset>]
[use_sim_time:=true|false] [autostart:=true|false] -- the graph of a bringup YAML.

Reads the same bringup file as ``piezo-ros launch`` (default config/bringup_stage.yaml), so a
full ROS 2 Jazzy install and a pip-only install start the same nodes with the same
parameters.  The other arguments are empty by default (the bringup's own choice); set, they
move every node to another namespace, replace the plant preset (or plant YAML) and set
use_sim_time on every node but the plant, which publishes /clock
(:func:`piezo_ros.bringup.with_overrides`).  ``autostart:=false`` starts the managed nodes
(plant, controller) as launch_ros LifecycleNodes that wait unconfigured, and the launch file
then drives them itself: configure, and activate once configured (what ``autostart`` does
inside the node otherwise).  ``launch``/``launch_ros`` are imported inside
generate_launch_description(): the module itself imports without them (the tests parse it
that way).
"""

from __future__ import annotations

from typing import Any

DEFAULT_BRINGUP = "bringup_stage.yaml"

# name -> (default, description); "" keeps the bringup's choice
ARGUMENTS = {
    "namespace": ("", 'namespace of every node ("" = the bringup\'s namespace)'),
    "plant": ("", 'plant preset or plant YAML of every node that has one ("" = the bringup\'s)'),
    "use_sim_time": ("", 'true | false for every node but the plant ("" = the bringup\'s)'),
    "autostart": (
        "",
        "false: managed nodes wait unconfigured and the launch configures and activates them "
        '("" = the nodes\' own autostart, true)',
    ),
}


def _flag(name: str, text: str) -> bool | None:
    """A launch argument as a bool; "" is None (no override)."""
    from piezo_ros.validation import require

    flags = {"": None, "true": True, "false": False}
    key = text.strip().lower()
    require(key in flags, "launch argument", name, text, "must be true or false")
    return flags[key]


def node_kwargs(
    bringup: str = DEFAULT_BRINGUP,
    namespace: str = "",
    plant: str = "",
    use_sim_time: str = "",
    autostart: str = "",
) -> list[dict[str, Any]]:
    """launch_ros.actions.Node keyword arguments for every node of the bringup file, with
    ``managed`` (a lifecycle node the launch must configure and activate itself)."""
    from piezo_ros.bringup import find_bringup, load_bringup, with_overrides
    from piezo_ros.nodes.container import node_class
    from piezo_ros.nodes.managed import ManagedNode

    start = _flag("autostart", autostart)

    graph = with_overrides(
        load_bringup(find_bringup(bringup)),
        namespace=namespace,
        plant=plant,
        use_sim_time=_flag("use_sim_time", use_sim_time),
    )
    out = []
    for spec in graph.nodes:
        params = dict(spec.parameters)
        lifecycle = issubclass(node_class(spec.executable), ManagedNode)
        if lifecycle and start is not None:
            params["autostart"] = start
        out.append(
            {
                "package": "piezo_ros",
                "executable": spec.executable,
                "name": spec.name,
                "namespace": spec.namespace or None,
                # Files first, then inline values: the same precedence as `piezo-ros launch`.
                "parameters": [*spec.params_files, params],
                "remappings": list(spec.remappings.items()),
                "required": spec.required,
                "managed": lifecycle and params.get("autostart", True) is False,
            }
        )
    return out


def _lifecycle_actions(node: Any) -> list[Any]:
    """Configure ``node`` once it is up, activate it once it is inactive (as ros2 lifecycle)."""
    import lifecycle_msgs.msg
    from launch.actions import EmitEvent, RegisterEventHandler
    from launch.events import matches_action
    from launch_ros.event_handlers import OnStateTransition
    from launch_ros.events.lifecycle import ChangeState

    def change(transition: int) -> Any:
        return EmitEvent(
            event=ChangeState(lifecycle_node_matcher=matches_action(node), transition_id=transition)
        )

    return [
        RegisterEventHandler(
            OnStateTransition(
                target_lifecycle_node=node,
                goal_state="inactive",
                entities=[change(lifecycle_msgs.msg.Transition.TRANSITION_ACTIVATE)],
            )
        ),
        change(lifecycle_msgs.msg.Transition.TRANSITION_CONFIGURE),
    ]


def _nodes(context: Any) -> list[Any]:
    from launch.actions import Shutdown
    from launch.substitutions import LaunchConfiguration
    from launch_ros.actions import LifecycleNode, Node

    args = {name: LaunchConfiguration(name).perform(context) for name in ("bringup", *ARGUMENTS)}
    actions = []
    for kw in node_kwargs(**args):
        required, managed = kw.pop("required"), kw.pop("managed")
        on_exit = Shutdown() if required else None
        if managed:
            kw["namespace"] = kw["namespace"] or ""  # LifecycleNode wants a namespace string
            node = LifecycleNode(output="screen", on_exit=on_exit, **kw)
            actions += [node, *_lifecycle_actions(node)]
        else:
            actions.append(Node(output="screen", on_exit=on_exit, **kw))
    return actions


def generate_launch_description() -> Any:
    """The LaunchDescription: the `bringup` and override arguments, and the nodes."""
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    from launch import LaunchDescription

    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "bringup",
                default_value=DEFAULT_BRINGUP,
                description="bringup YAML: a path or a file name in config/",
            ),
            *(
                DeclareLaunchArgument(name, default_value=default, description=text)
                for name, (default, text) in ARGUMENTS.items()
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
