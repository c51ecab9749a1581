"""Node health on ``/diagnostics`` (diagnostic_msgs), as diagnostic aggregators expect it.

Every node of the graph reports through :class:`DiagnosticsReporter`: one ``DiagnosticStatus``
per node, ``name`` = the node's fully qualified name, ``hardware_id`` = its namespace (the
stage or gripper it serves), levels OK / WARN / ERROR, stamped in ROS time (simulated time
when ``use_sim_time`` is set).  Diagnostics are for people and aggregators: state another node
needs travels on typed topics, never parsed out of these strings.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["DIAGNOSTICS_QOS", "ERROR", "OK", "WARN", "DiagnosticsReporter", "diagnostic_status"]

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR

# As diagnostic_updater publishes: reliable, volatile, a small queue (a late aggregator gets
# the next period's report).
DIAGNOSTICS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

# What a node reports: (level, message, key-values).
Report = tuple[int, str, Mapping[str, object]]


def diagnostic_status(
    name: str, hardware_id: str, level: int, message: str, values: Mapping[str, object]
) -> DiagnosticStatus:
    """One DiagnosticStatus; values are turned into KeyValue strings (``str(v)``)."""
    if level not in (OK, WARN, ERROR, DiagnosticStatus.STALE):
        raise ValueError(f"diagnostic level must be OK, WARN, ERROR or STALE, got {level!r}")
    st = DiagnosticStatus()
    st.level = level
    st.name = name
    st.hardware_id = hardware_id
    st.message = message
    st.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    return st


class DiagnosticsReporter:
    """Publishes ``report()`` of a node on ``/diagnostics`` every ``period`` seconds (ROS time
    stamp, wall-clock timer: diagnostics must keep coming while simulated time stands still).

    ``publish_now()`` sends at once, for an event (a fault, a mode change) between periods.
    """

    def __init__(self, node: Node, report: Callable[[], Report], period: float = 1.0) -> None:
        if not period > 0.0:
            raise ValueError(f"diagnostics period must be > 0 s, got {period!r}")
        self._node = node
        self._report = report
        self._pub = node.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        ns = node.get_namespace().strip("/")
        self.hardware_id = ns or node.get_name()
        self.name = node.get_fully_qualified_name()
        # A steady-clock timer: with use_sim_time a ROS-time timer stops when /clock stops.
        self._timer = node.create_timer(
            period, self.publish_now, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def status(self) -> DiagnosticStatus:
        """The node's current status (what the next message carries)."""
        level, message, values = self._report()
        return diagnostic_status(self.name, self.hardware_id, level, message, values)

    def publish_now(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self._node.get_clock().now().to_msg()
        arr.status = [self.status()]
        self._pub.publish(arr)

    def destroy(self) -> None:
        """Stop the timer and the publisher (a lifecycle node's cleanup)."""
        self._node.destroy_timer(self._timer)
        self._node.destroy_publisher(self._pub)
