"""``~/ready``: a node's sign that its subscriptions are matched to their publishers.

A publisher volatile and reliable sends only to readers it has matched, and a reader drops what
comes before it has matched the writer, so a peer that must not lose the first samples (a
lock-step plant, a test publishing a run) waits for this topic's publisher (a graph query,
``wait_for_publishers`` of the plant).  The topic is created only once the node is ready; the
latched message says what it is ready for.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from std_msgs.msg import String

from piezo_ros.nodes.qos import STATUS_QOS

__all__ = ["READY_TOPIC", "advertise_ready", "all_matched"]

READY_TOPIC = "~/ready"


def all_matched(subscriptions: Iterable[Any]) -> bool:
    """Every subscription (None: not created yet) is matched to at least one publisher."""
    subs = list(subscriptions)
    return bool(subs) and all(s is not None and s.get_publisher_count() > 0 for s in subs)


def advertise_ready(node: Any, text: str, topic: str = READY_TOPIC) -> Any:
    """Create ``topic`` (``~/ready``) and latch ``text`` on it; returns the publisher (keep it
    alive: the topic's existence is the signal)."""
    pub = node.create_publisher(String, topic, STATUS_QOS)
    pub.publish(String(data=text))
    return pub
