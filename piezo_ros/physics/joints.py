"""StageDescription: a stage with several joints, each its own one-joint plant description.

Why a third description beside ``PlantDescription`` and ``MultiInputPlantDescription``: the
axes of an XY stage are separate actuators with separate sensors, so each joint is the
existing one-joint plant (its own amplifier, hysteresis, dynamics, sensor); only the sample
time is shared, because the nodes advance every joint in one lock-step loop.  The nodes run
one loop per joint (one ``Plant``, one controller core), so an N-joint run equals the
one-joint loop run N times.

YAML (a preset ``config/plant_<name>.yaml`` or any path)::

    name: xy_stage
    source: ...
    joints:                        # in this order in joint_states
      x: {base: ch4_stage}         # a preset (or YAML path) as it is
      y:
        base: ch4_stage            # a preset, then these keys replace its own
        dynamics: {num: [4.0], den: [1.0, 250.0, 2.2e7]}

A one-joint plant file read with :func:`stage_from_name` is a stage with one joint.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from piezo_ros.config import config_dir, find_config
from piezo_ros.errors import ConfigError
from piezo_ros.physics.description import (
    PlantDescription,
    plant_from_mapping,
    plant_from_name,
    plant_to_mapping,
)
from piezo_ros.validation import config_error, load_yaml_file, with_line

__all__ = [
    "StageDescription",
    "is_multi_joint",
    "is_stage_file",
    "stage_from_mapping",
    "stage_from_name",
]

_KEYS = ("name", "source", "joints")
_JOINT_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


@dataclass(frozen=True, slots=True)
class StageDescription:
    """Joints (names, in order) and one plant description per joint, one sample time."""

    name: str
    joints: tuple[str, ...]
    plants: tuple[PlantDescription, ...]
    source: str = ""

    def __post_init__(self) -> None:
        if not self.joints or len(self.joints) != len(self.plants):
            msg = f"stage {self.name!r}: {len(self.joints)} joints, {len(self.plants)} plants"
            raise ConfigError(msg)
        if len(set(self.joints)) != len(self.joints):
            msg = f"stage {self.name!r}: joint names {list(self.joints)} repeat"
            raise ConfigError(msg)
        times = {p.sample_time for p in self.plants}
        if len(times) != 1:
            msg = (
                f"stage {self.name!r}: the joints' sample times {sorted(times)} differ; one "
                "lock-step loop advances every joint per sample"
            )
            raise ConfigError(msg)

    @property
    def sample_time(self) -> float:
        """The shared sample time [s]."""
        return float(self.plants[0].sample_time)

    def plant(self, joint: str) -> PlantDescription:
        """The description of ``joint``."""
        return self.plants[self.joints.index(joint)]


def is_multi_joint(data: Any) -> bool:
    """A mapping read from YAML describes a stage with joints."""
    return isinstance(data, Mapping) and "joints" in data


def _merged(base: Mapping[str, Any], changes: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``changes`` replacing keys (mappings merged key by key)."""
    out = dict(base)
    for key, value in changes.items():
        old = out.get(key)
        if isinstance(value, Mapping) and isinstance(old, Mapping):
            out[key] = _merged(old, value)
        else:
            out[key] = value
    return out


def stage_from_mapping(data: Any, source: str = "<mapping>") -> StageDescription:
    """Build a StageDescription; ConfigError naming the source and the dotted key."""
    if not isinstance(data, Mapping):
        raise config_error(source, "", data, "must be a mapping with `joints`")
    unknown = sorted(set(data) - set(_KEYS))
    if unknown:
        raise config_error(source, unknown[0], data[unknown[0]], f"unknown key (allowed: {_KEYS})")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise config_error(source, "name", name, "must be a non-empty string")
    joints = data.get("joints")
    if not isinstance(joints, Mapping) or not joints:
        raise config_error(source, "joints", joints, "must map joint names to plant descriptions")
    names: list[str] = []
    plants: list[PlantDescription] = []
    for joint, spec in joints.items():
        key = f"joints.{joint}"
        if not isinstance(joint, str) or not _JOINT_NAME.fullmatch(joint):
            raise config_error(source, key, joint, "joint names are identifiers")
        if not isinstance(spec, Mapping):
            raise config_error(source, key, spec, "must be a mapping (`base:` and changes)")
        changes = {k: v for k, v in spec.items() if k != "base"}
        base = spec.get("base")
        if base is None:
            mapping = dict(changes)
        elif isinstance(base, str):
            mapping = _merged(plant_to_mapping(plant_from_name(base)), changes)
        else:
            raise config_error(source, f"{key}.base", base, "must be a preset name or YAML path")
        if "name" not in changes:
            mapping["name"] = f"{name}_{joint}"
        plants.append(plant_from_mapping(mapping, f"{source}: {key}"))
        names.append(joint)
    src = data.get("source", "")
    return StageDescription(name, tuple(names), tuple(plants), str(src or ""))


def _stage_file(name: str) -> Path | None:
    """The stage file ``name`` names (a preset or a path), if it is one with ``joints``."""
    if name.endswith((".yaml", ".yml")) or "/" in name:
        path = find_config(name, what="plant description")
    else:
        path = config_dir() / f"plant_{name}.yaml"
        if not re.fullmatch(r"[A-Za-z0-9_]+", name or "") or not path.is_file():
            return None
    return path if is_stage_file(path) else None


def is_stage_file(path: Path) -> bool:
    """The YAML file at ``path`` describes a stage with ``joints`` (a top-level key)."""
    return re.search(r"^joints:", path.read_text(encoding="utf-8"), re.MULTILINE) is not None


def stage_from_name(name: str, rate: float = 0.0, joint_name: str = "axis") -> StageDescription:
    """The nodes' ``plant`` parameter as a stage: a stage file (preset or path) with
    ``joints``, or a one-joint plant named ``joint_name``; ``rate`` > 0 [Hz] sets the sample
    time of every joint."""
    path = _stage_file(name)
    if path is None:
        desc = plant_from_name(name, rate)
        return StageDescription(desc.name, (joint_name,), (desc,), desc.source)
    data, lines, source = load_yaml_file(path, "stage description")
    try:
        stage = stage_from_mapping(data, source)
    except ConfigError as err:
        raise with_line(err, lines) from None
    if rate > 0.0:
        plants = tuple(dataclasses.replace(p, sample_time=1.0 / rate) for p in stage.plants)
        stage = dataclasses.replace(stage, plants=plants)
    return stage
