"""Grasp performance figures as in Table 11.3, computed from per-sample arrays.

Windows (the book: "RMSE describes the steady-state position/force tracking errors"):

* position RMSE: measured position - position set-point over the position-controlled phases
  CLOSING and OPENING, leaving out the first ``settle_time`` after each phase starts (the transient
  after the start and after the switch back from force control);
* force RMSE: measured force - f_grip over the HOLD phase (switching: after the force has settled
  at f_grip; monitoring: while the command is held constant after f_grip was reached);
* overall time: from the grasp request (CLOSING starts) to OPEN;
* command jump at a switch: |u_k - u_{k-1}| where sample k is the first of a new phase, compared
  with the largest per-sample change |u_k - u_{k-1}| with both samples inside one phase.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from piezo_ros.grasp._types import GraspPhase

__all__ = ["SETTLE_TIME", "GraspMetrics", "grasp_metrics", "phase_segments"]

SETTLE_TIME = 0.1  # [s] left out of the position window after each phase start (docs/grasp.md)
_POSITION_PHASES = (GraspPhase.CLOSING.value, GraspPhase.OPENING.value)


@dataclass(frozen=True, slots=True)
class GraspMetrics:
    """Table 11.3 figures of one grasp (SI units)."""

    position_rmse_m: float
    force_rmse_n: float
    overall_time_s: float
    max_command_jump_v: float
    max_in_phase_step_v: float
    max_force_n: float
    hold_force_mean_n: float
    position_samples: int
    force_samples: int
    switches: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _phase_values(phase: Iterable[Any]) -> np.ndarray:
    return np.asarray(
        [p.value if isinstance(p, GraspPhase) else str(p) for p in phase], dtype=object
    )


def phase_segments(t: npt.ArrayLike, phase: Iterable[Any]) -> list[tuple[str, float, float]]:
    """Runs of equal phase -> [(phase, t_start, t_end)] (t_end = start of the next run)."""
    tt = np.asarray(t, float)
    ph = _phase_values(phase)
    if len(tt) == 0:
        return []
    out: list[tuple[str, float, float]] = []
    start = 0
    for k in range(1, len(ph) + 1):
        if k == len(ph) or ph[k] != ph[start]:
            end = tt[k] if k < len(ph) else tt[-1]
            out.append((str(ph[start]), float(tt[start]), float(end)))
            start = k
    return out


def _rms(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if len(x) else math.nan


def grasp_metrics(
    t: npt.ArrayLike,
    phase: Iterable[Any],
    position: npt.ArrayLike,
    position_target: npt.ArrayLike,
    force: npt.ArrayLike,
    grip_force: float,
    command: npt.ArrayLike,
    *,
    settle_time: float = SETTLE_TIME,
) -> GraspMetrics:
    """Table 11.3 figures of one grasp from aligned per-sample arrays (see module docstring).

    ``phase[k]`` is the phase under which command k was computed; position/force are the sensor
    readings of sample k; position_target[k] the set-point for sample k (NaN outside position mode).
    """
    tt = np.asarray(t, float)
    ph = _phase_values(phase)
    x = np.asarray(position, float)
    xr = np.asarray(position_target, float)
    f = np.asarray(force, float)
    u = np.asarray(command, float)
    n = len(tt)
    if not (len(ph) == len(x) == len(xr) == len(f) == len(u) == n):
        msg = "grasp_metrics: all arrays must have the same length"
        raise ValueError(msg)
    # time since the current phase started
    since = np.zeros(n)
    t_start = tt[0] if n else 0.0
    for k in range(n):
        if k > 0 and ph[k] != ph[k - 1]:
            t_start = tt[k]
        since[k] = tt[k] - t_start
    pos_mask = np.isin(ph, _POSITION_PHASES) & (since >= settle_time) & np.isfinite(xr)
    hold_mask = ph == GraspPhase.HOLD.value
    position_rmse = _rms(x[pos_mask] - xr[pos_mask])
    force_rmse = _rms(f[hold_mask] - grip_force)
    grasping = np.isin(
        ph, [GraspPhase.CLOSING.value, GraspPhase.CONTACT.value, GraspPhase.HOLD.value]
    )
    max_force = float(np.nanmax(f[grasping])) if grasping.any() else math.nan
    hold_mean = float(np.nanmean(f[hold_mask])) if hold_mask.any() else math.nan
    # overall time: first CLOSING sample to the first OPEN/ABORTED sample after it
    closing = np.flatnonzero(ph == GraspPhase.CLOSING.value)
    overall = math.nan
    if len(closing):
        k0 = closing[0]
        done = np.flatnonzero(np.isin(ph[k0:], [GraspPhase.OPEN.value, GraspPhase.ABORTED.value]))
        if len(done):
            overall = float(tt[k0 + done[0]] - tt[k0])
    du = np.abs(np.diff(u)) if n > 1 else np.zeros(0)
    switch_idx = np.flatnonzero(ph[1:] != ph[:-1]) + 1 if n > 1 else np.zeros(0, int)
    inside = np.ones(len(du), bool)
    inside[switch_idx - 1] = False
    switches: list[dict[str, Any]] = [
        {"t": float(tt[k]), "from": str(ph[k - 1]), "to": str(ph[k]), "jump_v": float(du[k - 1])}
        for k in switch_idx
    ]
    # the switches that matter are those between controllers inside the grasp (not rest -> closing)
    jumps = [s["jump_v"] for s in switches]
    return GraspMetrics(
        position_rmse_m=position_rmse,
        force_rmse_n=force_rmse,
        overall_time_s=overall,
        max_command_jump_v=float(max(jumps)) if jumps else 0.0,
        max_in_phase_step_v=float(du[inside].max()) if inside.any() else 0.0,
        max_force_n=max_force,
        hold_force_mean_n=hold_mean,
        position_samples=int(pos_mask.sum()),
        force_samples=int(hold_mask.sum()),
        switches=switches,
    )
