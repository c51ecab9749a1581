"""Guards on what reaches a node: non-finite values, QoS and message-type mismatches."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from rclpy.node import Node

__all__ = ["TopicTypeGuard", "finite", "make_event_callbacks", "type_name"]


def finite(value: Any) -> bool:
    """True for a real finite number (bools and non-numbers are not)."""
    if type(value) is float:  # the usual case first: a dozen calls per sample of the graph
        return math.isfinite(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return math.isfinite(value)


def make_event_callbacks(node: Node, topic: str, *, publisher: bool) -> Any:
    """Event callbacks that log QoS and type mismatches instead of staying silent."""
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

    def on_qos(status: Any) -> None:
        node.get_logger().error(
            f"QoS mismatch on {topic!r}: {status.total_count} incompatible endpoint(s), "
            f"last policy id {status.last_policy_kind}",
        )

    def on_type(status: Any) -> None:
        node.get_logger().error(
            f"type mismatch on {topic!r}: {status.total_count} endpoint(s) with another "
            "message type",
        )

    cls = PublisherEventCallbacks if publisher else SubscriptionEventCallbacks
    return cls(incompatible_qos=on_qos, incompatible_type=on_type)


def type_name(msg_cls: type) -> str:
    """ROS type name of a message class: ``std_msgs/msg/Float64``."""
    return f"{msg_cls.__module__.split('.')[0]}/msg/{msg_cls.__name__}"


class TopicTypeGuard:
    """Logs an error for every other endpoint on our topics with a different message type.

    Fast DDS does not raise rclpy's ``incompatible_type`` event, so the graph is checked on a
    wall-clock timer instead (one graph query per topic and period); each offending endpoint is
    reported once.  QoS mismatches come through the event callbacks (make_event_callbacks).
    """

    def __init__(self, node: Node, topics: Mapping[str, type], period: float = 1.0) -> None:
        from rclpy.clock import Clock, ClockType

        self._node = node
        self._topics = {node.resolve_topic_name(t): type_name(c) for t, c in topics.items()}
        self._seen: set[tuple[str, str, str, str]] = set()
        self.mismatches = 0
        self._timer = node.create_timer(
            period, self.check, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def check(self) -> None:
        node = self._node
        for topic, expected in self._topics.items():
            for role, infos in (
                ("publishes", node.get_publishers_info_by_topic(topic)),
                ("subscribes to", node.get_subscriptions_info_by_topic(topic)),
            ):
                for info in infos:
                    if info.topic_type == expected:
                        continue
                    who = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                    key = (topic, role, who, info.topic_type)
                    if key in self._seen:
                        continue
                    self._seen.add(key)
                    self.mismatches += 1
                    node.get_logger().error(
                        f"type mismatch on {topic!r}: {who} {role} it as {info.topic_type}, "
                        f"this node uses {expected}; no messages will pass"
                    )
