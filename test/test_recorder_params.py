"""recorder_node parameters in-process: validation with reasons, old values kept, clean close."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def node(tmp_path: Path):
    """A RecorderNode in its own context, destroyed (bag closed) after the test."""
    import rclpy
    from rclpy.parameter import Parameter

    from piezo_ros.nodes.recorder_node import RecorderNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    rec = RecorderNode(context=ctx, parameter_overrides=[
        Parameter("output", value=str(tmp_path / "bag")),
        Parameter("topics", value=["/stage/command"]),
    ])  # fmt: skip
    try:
        yield rec
    finally:
        rec.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_out_of_range_and_nan_flush_interval_are_rejected_and_the_old_value_kept(node) -> None:
    """-1 s (below 0.01), NaN: rejected with a reason; 0.25 s accepted and applied."""
    from rclpy.parameter import Parameter

    for bad in (-1.0, math.nan, 61.0):
        result = node.set_parameters([Parameter("max_flush_interval", value=bad)])[0]
        assert not result.successful
        assert result.reason
        assert node.get_parameter("max_flush_interval").value == 1.0
        assert node.writer.max_flush_interval == 1.0
    ok = node.set_parameters([Parameter("max_flush_interval", value=0.25)])[0]
    assert ok.successful
    assert node.writer.max_flush_interval == 0.25


def test_structural_parameters_are_read_only(node) -> None:
    """storage / output cannot change while a bag is open."""
    from rclpy.parameter import Parameter

    result = node.set_parameters([Parameter("storage", value="sqlite3")])[0]
    assert not result.successful
    assert node.writer.storage == "mcap"


def test_destroy_closes_the_bag_with_metadata(tmp_path: Path) -> None:
    """No messages: still a complete, readable bag after destroy_node()."""
    import rclpy
    from rclpy.parameter import Parameter

    from piezo_ros.bag import bag_info
    from piezo_ros.nodes.recorder_node import RecorderNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        rec = RecorderNode(
            context=ctx, parameter_overrides=[Parameter("output", value=str(tmp_path / "empty"))]
        )
        assert rec.wanted("/stage/joint_states") and rec.wanted("/clock")
        assert not rec.wanted("/rosout") and not rec.wanted("/stagex/joint_states")
        rec.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    info = bag_info(tmp_path / "empty")
    assert info.complete
    assert info.message_count == 0
    assert info.version == 9


def test_help_prints_the_parameter_table_without_starting_ros() -> None:
    """--help: exit 0, every parameter listed."""
    proc = subprocess.run(
        [sys.executable, "-m", "piezo_ros.nodes.recorder_node", "--help"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    for name in ("output", "storage", "max_flush_interval", "queue_depth", "topics"):
        assert name in proc.stdout


def test_relative_topic_names_resolve_in_the_node_namespace(tmp_path: Path) -> None:
    """topics: ['joint_states', '/clock'] in namespace /stage -> /stage/joint_states, /clock."""
    import rclpy
    from rclpy.parameter import Parameter

    from piezo_ros.nodes.recorder_node import RecorderNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        rec = RecorderNode(
            context=ctx,
            namespace="/stage",
            parameter_overrides=[
                Parameter("output", value=str(tmp_path / "ns")),
                Parameter("topics", value=["joint_states", "/clock"]),
            ],
        )
        assert rec.topics == ("/stage/joint_states", "/clock")
        assert rec.wanted("/stage/joint_states") and not rec.wanted("/stage/command")
        rec.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
