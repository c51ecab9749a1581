"""piezo_ros.monitor: live model health (no rclpy).

A shadow of the nominal plant fed the commands the stage received, its error judged over
sliding windows against a noise floor measured from the data (OK / WARN / ERROR with
hysteresis), and the diagnosis candidates fitted on the data after an onset to name the effect.
"""

from __future__ import annotations

from piezo_ros.monitor.core import (
    ERROR,
    LEVEL_NAMES,
    OK,
    WARN,
    FitRequest,
    FitResult,
    ModelMonitor,
    MonitorSettings,
    WindowResult,
    run_fit,
)

__all__ = [
    "ERROR",
    "LEVEL_NAMES",
    "OK",
    "WARN",
    "FitRequest",
    "FitResult",
    "ModelMonitor",
    "MonitorSettings",
    "WindowResult",
    "run_fit",
]
