"""piezo_ros.hardware: the stage I/O protocol (pure, no rclpy) behind the free-running plant node.

``StageIO`` (open/close, read -> position [m], force [N], system-time stamp; write volts; rate),
``GuardedIO`` (voltage, slew and travel limits enforced by the driver itself), ``SimulatedIO``
(the physics Plant with hardware timing), ``LoopbackIO`` (the Plant on its own real-time
converter clock, as a DAQ), ``DAQStageTemplate`` (what a DAQ / SDK driver fills
in) and ``CommandPipe`` (the declared, fixed command latency of a free-running plant).  See
docs/hardware.md.
"""

from __future__ import annotations

from piezo_ros.hardware.io import (
    GuardedIO,
    Reading,
    SafetyLimits,
    StageIO,
    StageIOError,
    system_time_ns,
)
from piezo_ros.hardware.latency import CommandPipe
from piezo_ros.hardware.loopback import LoopbackIO
from piezo_ros.hardware.simulated import SimulatedIO
from piezo_ros.hardware.template import DAQStageTemplate

__all__ = [
    "CommandPipe",
    "DAQStageTemplate",
    "GuardedIO",
    "LoopbackIO",
    "Reading",
    "SafetyLimits",
    "SimulatedIO",
    "StageIO",
    "StageIOError",
    "system_time_ns",
]
