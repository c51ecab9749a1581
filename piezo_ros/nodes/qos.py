"""QoS profiles of the graph's topics: samples, /clock, status (docs/CONTRACTS.md)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["CLOCK_QOS", "SAMPLE_QOS", "STATUS_QOS"]

# Samples (joint_states, command, reference, force): reliable and deep, so a burst after a VM
# hiccup is queued, not dropped (depth 10 loses most messages above 6 kHz). A
# reliable keep-last writer overwrites what a starved reader has not acknowledged: 5000 is
# 2.5 s at 2 kHz (1000 lost samples in free-running tests on a busy 2-core machine).
SAMPLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# /clock: reliable publisher; rclpy's time source subscribes best-effort depth 1 (compatible).
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# Status and diagnostics: a late joiner gets the latest one.
STATUS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
