"""PlantDescription: the whole plant as one frozen dataclass, read from and written to YAML.

Errors name the file, the YAML line (when known), the dotted key, the value and the rule:
``config/plant_x.yaml:7: amplifier.gain = -1.0, must be > 0``.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from piezo_ros.config import config_dir, find_config
from piezo_ros.errors import ConfigError
from piezo_ros.physics.blocks import (
    Amplifier,
    Contact,
    Creep,
    DeadZone,
    Delay,
    LinearDynamics,
    Sensor,
)
from piezo_ros.physics.hysteresis import Hysteresis, hysteresis_from_mapping, hysteresis_to_mapping
from piezo_ros.validation import (
    check_keys,
    config_error,
    get_float,
    get_mapping,
    load_yaml_file,
    rebuild,
    require,
    with_line,
)

if TYPE_CHECKING:
    from piezo_ros.physics.multi_input import MultiInputPlantDescription

__all__ = [
    "PlantDescription",
    "load_plant",
    "load_preset",
    "plant_from_mapping",
    "plant_from_name",
    "plant_to_mapping",
    "preset_names",
    "preset_path",
    "save_plant",
]

_CODE = "<python>"
_KEYS = (
    "name",
    "source",
    "sample_time",
    "amplifier",
    "dead_zone",
    "hysteresis",
    "dynamics",
    "creep",
    "delay",
    "sensor",
    "force_sensor",
    "contact",
)


@dataclass(frozen=True, slots=True, kw_only=True)
class PlantDescription:
    """A simulated piezo plant: blocks in signal-chain order (docs/physics.md).

    command u -> amplifier (clamp, x gain) -> delay -> dead zone -> hysteresis ->
    linear dynamics + creep (+ contact force fed back) -> sensor / force_sensor.
    """

    name: str
    sample_time: float
    amplifier: Amplifier
    dynamics: LinearDynamics
    sensor: Sensor
    dead_zone: DeadZone | None = None
    hysteresis: Hysteresis | None = None
    creep: Creep | None = None
    delay: Delay | None = None
    force_sensor: Sensor | None = None
    contact: Contact | None = None
    source: str = ""

    def __post_init__(self) -> None:
        require(
            isinstance(self.name, str) and bool(self.name),
            _CODE,
            "name",
            self.name,
            "must be a non-empty string",
        )
        require(isinstance(self.source, str), _CODE, "source", self.source, "must be a string")
        require(
            math.isfinite(self.sample_time) and self.sample_time > 0,
            _CODE,
            "sample_time",
            self.sample_time,
            "must be > 0",
        )
        if self.delay is not None:
            n = self.delay.time / self.sample_time
            require(
                abs(n - round(n)) <= 1e-6 * max(1.0, n),
                _CODE,
                "delay.time",
                self.delay.time,
                f"must be a whole number of samples (sample_time = {self.sample_time!r})",
            )
        if self.contact is not None:
            require(
                self.dynamics.dc_gain() != 0.0,
                _CODE,
                "contact",
                "<contact>",
                "needs dynamics with a non-zero DC gain",
            )

    @classmethod
    def from_mapping(cls, data: Any, source: str = "<mapping>") -> PlantDescription:
        """Same as :func:`plant_from_mapping`."""
        return plant_from_mapping(data, source)

    def to_mapping(self) -> dict[str, Any]:
        """Same as :func:`plant_to_mapping`."""
        return plant_to_mapping(self)

    @property
    def delay_samples(self) -> int:
        """Input delay in whole samples."""
        return 0 if self.delay is None else self.delay.samples(self.sample_time)


def _opt(data: Mapping[str, Any], key: str, reader: Any, source: str) -> Any:
    value = data.get(key)
    return None if value is None else reader(value, source, key)


def plant_from_mapping(mapping: Any, source: str = "<mapping>") -> PlantDescription:
    """Build a PlantDescription from a YAML-like mapping (unknown keys rejected)."""
    data = get_mapping(mapping, source, "")
    check_keys(data, _KEYS, source, "")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise config_error(source, "name", name, "must be a non-empty string")
    cite = data.get("source", "")
    if not isinstance(cite, str):
        raise config_error(source, "source", cite, "must be a string")
    for key in ("amplifier", "dynamics", "sensor"):
        if data.get(key) is None:
            raise config_error(source, key, data.get(key), "is required (a mapping)")
    kwargs: dict[str, Any] = {
        "name": name,
        "source": cite,
        "sample_time": get_float(data, "sample_time", source, ""),
        "amplifier": Amplifier.from_mapping(data["amplifier"], source, "amplifier"),
        "dynamics": LinearDynamics.from_mapping(data["dynamics"], source, "dynamics"),
        "sensor": Sensor.from_mapping(data["sensor"], source, "sensor"),
        "dead_zone": _opt(data, "dead_zone", DeadZone.from_mapping, source),
        "hysteresis": _opt(data, "hysteresis", hysteresis_from_mapping, source),
        "creep": _opt(data, "creep", Creep.from_mapping, source),
        "delay": _opt(data, "delay", Delay.from_mapping, source),
        "force_sensor": _opt(data, "force_sensor", Sensor.from_mapping, source),
        "contact": _opt(data, "contact", Contact.from_mapping, source),
    }
    try:
        return PlantDescription(**kwargs)
    except ConfigError as err:
        raise rebuild(err, source, "") from None


def plant_to_mapping(desc: PlantDescription) -> dict[str, Any]:
    """YAML-ready mapping; ``plant_from_mapping(plant_to_mapping(d)) == d``."""

    def block(b: Any) -> Any:
        return None if b is None else b.to_mapping()

    return {
        "name": desc.name,
        "source": desc.source,
        "sample_time": float(desc.sample_time),
        "amplifier": desc.amplifier.to_mapping(),
        "dead_zone": block(desc.dead_zone),
        "hysteresis": None if desc.hysteresis is None else hysteresis_to_mapping(desc.hysteresis),
        "dynamics": desc.dynamics.to_mapping(),
        "creep": block(desc.creep),
        "delay": block(desc.delay),
        "sensor": desc.sensor.to_mapping(),
        "force_sensor": block(desc.force_sensor),
        "contact": block(desc.contact),
    }


# --------------------------------------------------------------------------- YAML files


def load_plant(path: str | Path) -> PlantDescription | MultiInputPlantDescription:
    """Read a plant YAML file; ConfigError (with file, line, key, value, rule) when invalid.

    A file with ``inputs`` (several command channels) gives a
    :class:`~piezo_ros.physics.multi_input.MultiInputPlantDescription`.
    """
    from piezo_ros.physics.multi_input import is_multi_input, multi_input_from_mapping

    data, lines, source = load_yaml_file(path, "plant description")
    try:
        if is_multi_input(data):
            return multi_input_from_mapping(data, source)
        return plant_from_mapping(data, source)
    except ConfigError as err:
        raise with_line(err, lines) from None


def save_plant(desc: PlantDescription | MultiInputPlantDescription, path: str | Path) -> None:
    """Write ``desc`` as YAML (floats written with repr: exact round trip)."""
    from piezo_ros.physics.multi_input import multi_input_to_mapping

    header = f"# plant description {desc.name!r} written by piezo_ros.physics.save_plant\n"
    mapping = (
        plant_to_mapping(desc)
        if isinstance(desc, PlantDescription)
        else multi_input_to_mapping(desc)
    )
    text = yaml.safe_dump(mapping, sort_keys=False, default_flow_style=None, width=100)
    Path(path).write_text(header + text, encoding="utf-8")


# --------------------------------------------------------------------------- presets


def preset_names() -> list[str]:
    """Names ``<name>`` of the available ``config/plant_<name>.yaml`` presets."""
    from piezo_ros.physics.joints import is_stage_file

    # stages with several joints (physics.joints.stage_from_name) are not one-joint presets
    names = {
        p.stem[len("plant_") :] for p in config_dir().glob("plant_*.yaml") if not is_stage_file(p)
    }
    # node parameter files (config/plant_params.yaml, ...) share the prefix: not presets
    return sorted(n for n in names if n != "params" and not n.endswith("_params"))


def preset_path(name: str) -> Path:
    """Path of preset ``name``: ``plant_<name>.yaml`` in the package's config/."""
    if not re.fullmatch(r"[A-Za-z0-9_]+", name or ""):
        msg = f"preset name {name!r}: must be letters, digits and '_'"
        raise ConfigError(msg)
    p = config_dir() / f"plant_{name}.yaml"
    if not p.is_file():
        msg = f"preset {name!r}: not found (available: {', '.join(preset_names())})"
        raise ConfigError(msg)
    from piezo_ros.physics.joints import is_stage_file

    if is_stage_file(p):
        msg = (
            f"preset {name!r} is a stage with several joints: physics.joints.stage_from_name "
            "reads it (the nodes' `plant` parameter takes it)"
        )
        raise ConfigError(msg)
    return p


def load_preset(name: str) -> PlantDescription:
    """Load ``config/plant_<name>.yaml`` by name."""
    desc = load_plant(preset_path(name))
    if not isinstance(desc, PlantDescription):
        msg = f"preset {name!r} has several inputs; presets are single-input plants"
        raise ConfigError(msg)
    return desc


def plant_from_name(name: str, rate: float = 0.0) -> PlantDescription:
    """A preset name or a YAML path (the nodes' ``plant`` parameter); ``rate`` > 0 [Hz] sets
    the sample time."""
    if name.endswith((".yaml", ".yml")) or "/" in name:
        loaded = load_plant(find_config(name, what="plant description"))
        if not isinstance(loaded, PlantDescription):
            msg = (
                f"plant {name!r} has {len(loaded.inputs)} inputs; a node runs a one-input "
                "plant (physics.multi_input.MultiInputPlant simulates it offline)"
            )
            raise ConfigError(msg)
        desc = loaded
    else:
        desc = load_preset(name)
    if rate > 0.0:
        desc = dataclasses.replace(desc, sample_time=1.0 / rate)
    return desc
