"""QoS profiles of the graph's topics: samples, /clock, status (docs/CONTRACTS.md).

A hardware driver may publish its samples with the sensor-data profile (``SENSOR_QOS``: best
effort), which a reliable reader never matches.  Every sample subscription of the graph
(``ParameterizedNode.watched_subscription``) accepts ROS 2's standard QoS override parameters,
so a bringup over such a driver sets, per reader and topic,
``qos_overrides./<ns>/joint_states.subscription.reliability: best_effort`` (docs/hardware.md);
the default stays reliable, which lock-step needs (a lost sample would stall it).
"""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSPolicyKind,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)
from rclpy.qos_overriding_options import QoSOverridingOptions

__all__ = ["CLOCK_QOS", "SAMPLE_QOS", "SENSOR_QOS", "STATUS_QOS", "sample_overrides"]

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
# Samples from hardware: ROS 2's sensor-data profile (best effort, keep last 5, volatile).
SENSOR_QOS = qos_profile_sensor_data


def sample_overrides() -> QoSOverridingOptions:
    """The QoS policies a sample subscription lets parameters override (reliability, depth,
    history): ``qos_overrides.<topic>.subscription.<policy>``, read-only, set at start-up."""
    return QoSOverridingOptions(
        policy_kinds=(QoSPolicyKind.RELIABILITY, QoSPolicyKind.DEPTH, QoSPolicyKind.HISTORY)
    )
