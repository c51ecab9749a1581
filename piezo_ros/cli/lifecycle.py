"""``piezo-ros lifecycle NODE get|set TRANSITION``: ``ros2 lifecycle`` for pip-only users.

Calls the lifecycle_msgs services every managed node offers (``<node>/get_state``,
``<node>/change_state``, ``<node>/get_available_transitions``), as ``ros2 lifecycle get`` and
``ros2 lifecycle set`` do.  ``shutdown`` is accepted from any primary state (the node's
``<state>_shutdown`` transition).
"""

from __future__ import annotations

from typing import Any

__all__ = ["TRANSITIONS", "lifecycle"]

TRANSITIONS = ("configure", "activate", "deactivate", "cleanup", "shutdown")


def _call(node: Any, srv_type: Any, name: str, request: Any, timeout: float) -> Any:
    import rclpy

    client = node.create_client(srv_type, name)
    if not client.wait_for_service(timeout_sec=timeout):
        return None
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    return future.result()


def lifecycle(target: str, action: str, transition: str | None, timeout: float = 10.0) -> int:
    """Print the state (``get``) or trigger ``transition`` (``set``); exit code 0 on success,
    1 when the node refuses the transition, 2 when no managed node answers."""
    import rclpy
    from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState

    name = target if target.startswith("/") else f"/{target}"
    rclpy.init()
    node = rclpy.create_node("piezo_ros_lifecycle_cli")
    try:
        got = _call(node, GetState, f"{name}/get_state", GetState.Request(), timeout)
        if got is None:
            print(
                f"piezo-ros lifecycle: no managed node {name} answers "
                f"({name}/get_state not found within {timeout:g} s)"
            )
            return 2
        state = got.current_state.label
        if action == "get":
            avail = _call(
                node,
                GetAvailableTransitions,
                f"{name}/get_available_transitions",
                GetAvailableTransitions.Request(),
                timeout,
            )
            labels = [t.transition.label for t in avail.available_transitions] if avail else []
            print(f"{state} [{got.current_state.id}]")
            if labels:
                print("available transitions: " + ", ".join(labels))
            return 0
        label = f"{state}_shutdown" if transition == "shutdown" else str(transition)
        req = ChangeState.Request()
        req.transition.label = label
        done = _call(node, ChangeState, f"{name}/change_state", req, timeout)
        after = _call(node, GetState, f"{name}/get_state", GetState.Request(), timeout)
        now = after.current_state.label if after is not None else "?"
        if done is not None and done.success:
            print(f"{name}: {transition} done, now {now}")
            return 0
        print(f"{name}: {transition} refused in state {state}, now {now} (the node's log says why)")
        return 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
