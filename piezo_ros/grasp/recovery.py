"""Reconstruct the grasp phase after a supervisor restart from what the other nodes publish.

A restarted supervisor must not start over blindly (it could drive a closed gripper back into a
closing ramp).  It listens for a short window and decides from, in order: a recent grasp_status of
another publisher (the previous instance, if it still runs), then the controller's mode and the
slope of its reference, the force estimate and the observer's contact flag.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from piezo_ros.grasp._types import GraspPhase, GraspScheme

__all__ = ["Observed", "Reconstruction", "reconstruct_phase"]


@dataclass(frozen=True, slots=True)
class Observed:
    """What the restarted supervisor heard during its listening window (None = not heard)."""

    status_phase: str | None = None  # grasp_status.phase of another publisher
    status_scheme: str | None = None
    status_time_in_phase: float = 0.0  # [s]
    status_age: float = math.inf  # [s] since that status was stamped
    controller_algorithm: str | None = None  # controller_state.algorithm ("force_pid", "dsmc", ...)
    controller_holding: bool | None = None  # controller_state.holding
    reference_slope: float | None = None  # d(controller_state.reference)/dt in position mode [m/s]
    force: float | None = None  # force estimate [N]
    contact: bool | None = None  # observer's contact flag
    position: float = math.nan  # [m]


@dataclass(frozen=True, slots=True)
class Reconstruction:
    phase: GraspPhase
    scheme: GraspScheme | None
    time_in_phase: float
    reason: str


def reconstruct_phase(
    obs: Observed,
    *,
    contact_force: float,
    home_position: float,
    home_tolerance: float,
    max_status_age: float = 1.0,
    slope_threshold: float = 5e-6,
) -> Reconstruction:
    """Decide which phase to resume in (pure; see module docstring for the order of evidence)."""
    if obs.status_phase is not None and obs.status_age <= max_status_age:
        try:
            phase = GraspPhase(obs.status_phase)
            scheme = GraspScheme(obs.status_scheme) if obs.status_scheme else None
        except ValueError:
            pass
        else:
            return Reconstruction(
                phase,
                scheme,
                obs.status_time_in_phase + obs.status_age,
                f"restored from grasp_status ({phase.value}, {obs.status_age:.2f} s old)",
            )
    force = obs.force if obs.force is not None and math.isfinite(obs.force) else None
    in_contact = bool(obs.contact) or (force is not None and abs(force) >= contact_force)
    algorithm = (obs.controller_algorithm or "").lower()
    slope = (
        obs.reference_slope
        if obs.reference_slope is not None and math.isfinite(obs.reference_slope)
        else 0.0
    )
    fdesc = "?" if force is None else f"{force * 1e3:.2f} mN"
    if in_contact:
        if algorithm == "force_pid":
            return Reconstruction(
                GraspPhase.HOLD,
                GraspScheme.SWITCHING,
                0.0,
                f"restored: in contact (f = {fdesc}) under force control -> hold",
            )
        if obs.controller_holding:
            return Reconstruction(
                GraspPhase.HOLD,
                GraspScheme.MONITORING,
                0.0,
                f"restored: in contact (f = {fdesc}) with the command held -> hold",
            )
        if slope < -slope_threshold:
            return Reconstruction(
                GraspPhase.OPENING,
                None,
                0.0,
                f"restored: in contact (f = {fdesc}), reference moving away -> opening",
            )
        return Reconstruction(
            GraspPhase.CONTACT,
            GraspScheme.MONITORING,
            0.0,
            f"restored: in contact (f = {fdesc}) under position control -> contact",
        )
    if slope > slope_threshold:
        return Reconstruction(
            GraspPhase.CLOSING, None, 0.0, "restored: no contact, reference closing -> closing"
        )
    if slope < -slope_threshold:
        return Reconstruction(
            GraspPhase.OPENING, None, 0.0, "restored: no contact, reference opening -> opening"
        )
    if math.isfinite(obs.position) and abs(obs.position - home_position) <= home_tolerance:
        return Reconstruction(GraspPhase.OPEN, None, 0.0, "restored: at home, no contact -> open")
    return Reconstruction(
        GraspPhase.IDLE, None, 0.0, "restored: no contact, not moving -> idle (holding position)"
    )
