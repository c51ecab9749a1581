"""The typestore: project types registered from msg_defs with ROS's hashes and CDR layout."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from piezo_ros.bag import make_typestore
from piezo_ros.bag.typestore import find_msg_dirs, project_type_texts
from piezo_ros.errors import BagError

REPO = Path(__file__).resolve().parents[1]
INSTALLED = REPO / "install" / "piezo_msgs" / "share" / "piezo_msgs"
TS = make_typestore()


def _rosidl_hash(kind: str, name: str, type_name: str) -> str:
    """The RIHS01 hash rosidl generated at build time (install/.../<Name>.json)."""
    data = json.loads((INSTALLED / kind / f"{name}.json").read_text())
    for entry in data["type_hashes"]:
        if entry["type_name"] == type_name:
            return entry["hash_string"]
    raise AssertionError(f"{type_name} not in {name}.json")


@pytest.mark.parametrize("name", ["ControllerState", "ForceEstimate", "GraspStatus"])
def test_project_message_hashes_match_rosidl(name: str) -> None:
    """Our registration of msg_defs/*.msg hashes exactly as the colcon-built interfaces."""
    type_name = f"piezo_msgs/msg/{name}"
    assert TS.hash_rihs01(type_name) == _rosidl_hash("msg", name, type_name)


@pytest.mark.parametrize("part", ["Request", "Response"])
def test_service_halves_register_under_their_rosidl_names(part: str) -> None:
    """Grasp.srv -> piezo_msgs/srv/Grasp_Request / _Response with rosidl's hashes."""
    type_name = f"piezo_msgs/srv/Grasp_{part}"
    assert TS.hash_rihs01(type_name) == _rosidl_hash("srv", "Grasp", type_name)


def test_jazzy_standard_types_are_present() -> None:
    """The types CONTRACTS.md uses are in the store."""
    for name in (
        "sensor_msgs/msg/JointState",
        "geometry_msgs/msg/WrenchStamped",
        "std_msgs/msg/Float64",
        "rosgraph_msgs/msg/Clock",
        "diagnostic_msgs/msg/DiagnosticArray",
    ):
        assert name in TS.fielddefs


def test_source_tree_definitions_are_found_without_an_install(tmp_path: Path) -> None:
    """msg_defs/ alone is enough (pip-only users); the texts are the files' contents."""
    texts = project_type_texts([REPO / "msg_defs"])
    assert (
        texts["piezo_msgs/msg/ControllerState"]
        == (REPO / "msg_defs" / "msg" / "ControllerState.msg").read_text()
    )
    assert REPO / "msg_defs" in find_msg_dirs()


def test_unparsable_definition_names_the_type(tmp_path: Path) -> None:
    """A broken .msg is a BagError naming piezo_msgs/msg/<Name>."""
    (tmp_path / "msg").mkdir()
    (tmp_path / "msg" / "Broken.msg").write_text("float64 [[[ nonsense\n")
    with pytest.raises(BagError, match="piezo_msgs/msg/Broken: cannot parse"):
        make_typestore([tmp_path])


def test_cdr_from_rclpy_decodes_with_our_store() -> None:
    """rclpy.serialization of a real piezo_msgs message decodes to the same values here."""
    from rclpy import serialization as rclpy_serialization

    from piezo_msgs.msg import ControllerState

    msg = ControllerState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    msg.algorithm, msg.reference, msg.command, msg.saturated = "iodsmc", 1.25e-6, -3.5, True
    msg.status = "holding: watchdog"
    data = rclpy_serialization.serialize_message(msg)
    back = TS.deserialize_cdr(data, "piezo_msgs/msg/ControllerState")
    assert (back.header.stamp.sec, back.header.stamp.nanosec) == (12, 345)
    assert (back.algorithm, back.reference, back.command, back.saturated, back.status) == (
        "iodsmc",
        1.25e-6,
        -3.5,
        True,
        "holding: watchdog",
    )
    # And the other way: our bytes deserialize in rclpy (padding may differ, values not).
    again = rclpy_serialization.deserialize_message(
        bytes(TS.serialize_cdr(back, "piezo_msgs/msg/ControllerState")), ControllerState
    )
    assert again == msg
    assert np.isclose(again.reference, 1.25e-6)


def test_bag_core_imports_without_rclpy() -> None:
    """piezo_ros.bag is a pure core: importing it with rclpy blocked works."""
    code = (
        "import sys; sys.modules['rclpy'] = None; import piezo_ros.bag, piezo_ros.bag.plot;"
        "print(len(piezo_ros.bag.__all__))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert int(proc.stdout) > 10
