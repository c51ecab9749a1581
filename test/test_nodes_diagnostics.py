"""The /diagnostics reporter: one status per node, named and stamped as aggregators expect."""

from __future__ import annotations

import time

import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from piezo_ros.nodes.diagnostics import WARN, DiagnosticsReporter, diagnostic_status

pytestmark = pytest.mark.ros


def test_status_carries_level_name_namespace_and_values() -> None:
    rclpy.init()
    try:
        node = Node("probe_node", namespace="stage")
        listener = Node("listener")
        got: list[DiagnosticArray] = []
        listener.create_subscription(DiagnosticArray, "/diagnostics", got.append, 10)
        DiagnosticsReporter(node, lambda: (WARN, "saturated", {"u": 1.5, "n": 3}), period=0.05)
        ex = SingleThreadedExecutor()
        ex.add_node(node)
        ex.add_node(listener)
        deadline = time.monotonic() + 20.0
        while not got and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert got, "no /diagnostics message within 20 s"
        st = got[0].status[0]
        assert st.name == "/stage/probe_node"
        assert st.hardware_id == "stage"
        assert st.level == DiagnosticStatus.WARN
        assert st.message == "saturated"
        assert {kv.key: kv.value for kv in st.values} == {"u": "1.5", "n": "3"}
        ex.shutdown()
    finally:
        rclpy.shutdown()


def test_unknown_level_is_refused() -> None:
    with pytest.raises(ValueError, match="level"):
        diagnostic_status("n", "h", 7, "", {})
