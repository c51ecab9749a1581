"""The XY stage's files without ROS: the stage description (physics.joints), the bringup's
command lines (a joint named y must reach rcl as a string), the one-joint fallback."""

from __future__ import annotations

import dataclasses
import math

import pytest

from piezo_ros.errors import ConfigError
from piezo_ros.physics import load_preset, plant_to_mapping
from piezo_ros.physics.joints import stage_from_mapping, stage_from_name

from conftest import CONFIG


def test_xy_stage_has_two_joints_each_a_one_joint_plant() -> None:
    """x is the ch. 4 stage as it is; y differs in dynamics and hysteresis only; one T."""
    stage = stage_from_name("xy_stage")
    assert stage.joints == ("x", "y")
    ch4 = load_preset("ch4_stage")
    assert dataclasses.replace(stage.plant("x"), name=ch4.name) == ch4
    y = stage.plant("y")
    assert y.dynamics.den == (1.0, 240.0, 1.6e7)
    assert y.dynamics != ch4.dynamics
    assert y.hysteresis != ch4.hysteresis
    assert (
        dataclasses.replace(y, name=ch4.name, dynamics=ch4.dynamics, hysteresis=ch4.hysteresis)
        == ch4
    )
    assert stage.sample_time == ch4.sample_time


def test_a_one_joint_plant_is_a_stage_with_one_joint_named_by_the_caller() -> None:
    stage = stage_from_name("ch4_stage", joint_name="tip")
    assert stage.joints == ("tip",)
    assert stage.plants == (load_preset("ch4_stage"),)


def test_rate_sets_every_joints_sample_time() -> None:
    stage = stage_from_name("xy_stage", rate=4000.0)
    assert {p.sample_time for p in stage.plants} == {2.5e-4}


def test_joints_of_different_sample_times_are_refused() -> None:
    x = plant_to_mapping(load_preset("ch4_stage"))
    data = {"name": "s", "joints": {"x": x, "y": {**x, "sample_time": 1e-4}}}
    with pytest.raises(ConfigError, match="sample times"):
        stage_from_mapping(data, "<test>")


def test_an_unknown_key_or_a_bad_joint_is_named() -> None:
    with pytest.raises(ConfigError, match="coupling"):
        stage_from_mapping({"name": "s", "joints": {"x": {"base": "ch4_stage"}}, "coupling": 1})
    with pytest.raises(ConfigError, match=r"joints\.x"):
        stage_from_mapping({"name": "s", "joints": {"x": "ch4_stage"}})
    with pytest.raises(ConfigError, match="amplifier"):
        stage_from_mapping({"name": "s", "joints": {"x": {"base": "ch4_stage", "amplifier": 3}}})


def test_the_xy_stage_is_no_one_joint_preset() -> None:
    """load_preset (one-joint plants) names the reader to use instead."""
    with pytest.raises(ConfigError, match="several joints"):
        load_preset("xy_stage")


def test_bringup_passes_joint_y_as_a_string() -> None:
    """rcl reads YAML 1.1: a bare `y` would be a bool and the reference node would not start."""
    from piezo_ros.bringup import load_bringup, yaml_scalar

    assert yaml_scalar(["x", "y"]) == "[x, 'y']"
    assert yaml_scalar(["n", "axis"]) == "['n', axis]"
    bringup = load_bringup(CONFIG / "bringup_xy_stage.yaml")
    ref = next(n for n in bringup.nodes if n.executable == "reference_node")
    assert "joints:=[x, 'y']" in ref.ros_args()


def test_commands_by_joint_name():
    """A message naming a subset leaves the other joints' values; an unknown name or arrays of
    other lengths are rejected with the reason; one joint travels in ``data``, several in
    ``name`` / ``joint_data`` with ``data`` NaN."""
    from piezo_ros.nodes.joint_commands import by_name, command_message, fill_command

    joints = ("x", "y", "z")
    assert by_name(joints, ["z", "x"], [3.0, 1.0], [0.5, 0.5, 0.5]) == [1.0, 0.5, 3.0]
    assert by_name(joints, [], [], [0.5, 0.5, 0.5]) == [0.5, 0.5, 0.5]
    assert by_name(joints, ["w"], [1.0], [0.0] * 3) == "unknown joint 'w' (joints: x, y, z)"
    assert by_name(joints, ["x"], [1.0, 2.0], [0.0] * 3, what="joint_data") == (
        "1 names, 2 joint_data"
    )
    one = command_message(("tip",))
    fill_command(one, [2.5])
    assert (one.data, list(one.name), list(one.joint_data)) == (2.5, [], [])
    several = command_message(joints)
    fill_command(several, [1.0, 2.0, 3.0])
    assert math.isnan(several.data)
    assert (list(several.name), list(several.joint_data)) == (["x", "y", "z"], [1.0, 2.0, 3.0])
