"""Grasp-hold-release core (pure, no rclpy): force observer (10.42), supervisor (11.15), metrics.

See docs/grasp.md.  The nodes force_observer_node and supervisor_node wrap these objects.
"""

from __future__ import annotations

from piezo_ros.grasp._types import ControlMode, GraspPhase, GraspScheme, SensorFault
from piezo_ros.grasp.closed_loop import GraspRun, measure, run_grasp
from piezo_ros.grasp.metrics import GraspMetrics, grasp_metrics, phase_segments
from piezo_ros.grasp.observer import ForceEstimate, ForceObserver, ForceObserverParams, fuse
from piezo_ros.grasp.recovery import Observed, Reconstruction, reconstruct_phase
from piezo_ros.grasp.supervisor import GraspParams, GraspSupervisor, RequestResult, SupervisorOutput

__all__ = [
    "ControlMode",
    "ForceEstimate",
    "ForceObserver",
    "ForceObserverParams",
    "GraspMetrics",
    "GraspParams",
    "GraspPhase",
    "GraspRun",
    "GraspScheme",
    "GraspSupervisor",
    "Observed",
    "Reconstruction",
    "RequestResult",
    "SensorFault",
    "SupervisorOutput",
    "fuse",
    "grasp_metrics",
    "measure",
    "phase_segments",
    "reconstruct_phase",
    "run_grasp",
]
