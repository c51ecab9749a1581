"""piezo_ros.physics: the simulated piezo plant (pure numpy/scipy, no rclpy).

A :class:`PlantDescription` (frozen blocks, YAML presets in config/) and a :class:`Plant`
with ``step(u)`` for closed loop and vectorised ``simulate(u)``; see docs/physics.md.
"""

from __future__ import annotations

from piezo_ros.physics.blocks import (
    Amplifier,
    Contact,
    Creep,
    DeadZone,
    Delay,
    LinearDynamics,
    Mode,
    Sensor,
)
from piezo_ros.physics.description import (
    PlantDescription,
    load_plant,
    load_preset,
    plant_from_mapping,
    plant_to_mapping,
    preset_names,
    preset_path,
    save_plant,
)
from piezo_ros.physics.hysteresis import (
    BoucWen,
    Hysteresis,
    InverseModifiedPI,
    ModifiedPI,
    PrandtlIshlinskii,
    bouc_wen_h,
    bouc_wen_update,
    dead_zone_superposition,
    play_operator,
)
from piezo_ros.physics.linear import dc_gain, linear_model, zoh
from piezo_ros.physics.metrics import hysteresis_loop_width
from piezo_ros.physics.plant import Plant, PlantOutput, SimResult
from piezo_ros.physics.preisach import Preisach, PreisachMemory

__all__ = [
    "Amplifier",
    "BoucWen",
    "Contact",
    "Creep",
    "DeadZone",
    "Delay",
    "Hysteresis",
    "InverseModifiedPI",
    "LinearDynamics",
    "Mode",
    "ModifiedPI",
    "Plant",
    "PlantDescription",
    "PlantOutput",
    "PrandtlIshlinskii",
    "Preisach",
    "PreisachMemory",
    "Sensor",
    "SimResult",
    "bouc_wen_h",
    "bouc_wen_update",
    "dc_gain",
    "dead_zone_superposition",
    "hysteresis_loop_width",
    "linear_model",
    "load_plant",
    "load_preset",
    "plant_from_mapping",
    "plant_to_mapping",
    "play_operator",
    "preset_names",
    "preset_path",
    "save_plant",
    "zoh",
]
