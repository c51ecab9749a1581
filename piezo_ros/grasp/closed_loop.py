"""Offline grasp-hold-release loop: plant, observer, supervisor and controllers without ROS.

The same objects the nodes wrap, run sample by sample (what the node graph does over DDS, minus
the transport): y_k measured -> observer -> supervisor -> controller -> u_k -> plant.  Used by the
tests (every transition, force bound, no jump at a switch) and as the demo's reference run.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from piezo_ros.grasp._types import ControlMode, GraspPhase, GraspScheme
from piezo_ros.grasp.metrics import GraspMetrics, grasp_metrics
from piezo_ros.grasp.observer import ForceObserver
from piezo_ros.grasp.supervisor import GraspSupervisor

__all__ = ["GraspRun", "measure", "run_grasp"]


def measure(plant: Any) -> Any:
    """Sample k of the plant before command k acts (``peek()``/``measure()`` if offered, else a
    stepped copy)."""
    for name in ("peek", "measure"):
        fn = getattr(plant, name, None)
        if fn is not None:
            return fn()
    return copy.deepcopy(plant).step(0.0)


@dataclass
class GraspRun:
    """Per-sample record of one offline run (arrays, SI units)."""

    t: np.ndarray
    phase: list[GraspPhase]
    mode: list[ControlMode]
    position: np.ndarray
    position_true: np.ndarray
    force: np.ndarray
    force_true: np.ndarray
    force_estimate: np.ndarray
    position_target: np.ndarray
    force_target: np.ndarray
    command: np.ndarray
    sensor_ok: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    events: list[tuple[float, str]] = field(default_factory=list)
    grip_force: float = 20e-3

    def metrics(self, settle_time: float = 0.1) -> GraspMetrics:
        return grasp_metrics(
            self.t,
            self.phase,
            self.position,
            self.position_target,
            self.force,
            self.grip_force,
            self.command,
            settle_time=settle_time,
        )


def run_grasp(
    plant: Any,
    position_controller: Any,
    force_controller: Any,
    observer: ForceObserver,
    supervisor: GraspSupervisor,
    *,
    duration: float,
    scheme: GraspScheme | None = None,
    start_at: float = 0.0,
    u0: float = 0.0,
    stop_when_open: bool = True,
    hook: Callable[[int, float, Any], Any] | None = None,
) -> GraspRun:
    """Run until ``duration`` [s] (or the grasp is over).  ``hook(k, t, y)`` may return a
    replacement
    measurement (fault injection) or a ("request", action) tuple; it is called before each
    sample."""
    T = supervisor.params.sample_time
    n = round(duration / T)
    rec: dict[str, list[Any]] = {
        k: [] for k in ("t", "phase", "mode", "x", "xt", "f", "ft", "fe", "xr", "fr", "u", "ok")
    }
    u = u0
    mode = ControlMode.POSITION
    y = measure(plant)
    position_controller.reset(float(y.position), u)
    observer.reset(command=u)
    requested = False
    for k in range(n):
        t = k * T
        if hook is not None:
            res = hook(k, t, y)
            if isinstance(res, tuple) and res and res[0] == "request":
                supervisor.request(res[1], t=t, position=float(y.position))
            elif res is not None:
                y = res
        if not requested and t >= start_at:
            supervisor.request("grasp", t=t, position=float(y.position), scheme=scheme)
            requested = True
        est = observer.update(float(y.position), u, float(y.force))
        out = supervisor.update(t, float(y.position), est.force)
        if out.mode is not mode:  # bumpless: the new controller starts from u_{k-1}
            if out.mode is ControlMode.POSITION:
                position_controller.reset(float(y.position), u)
            elif out.mode is ControlMode.FORCE:
                force_controller.reset(est.force, u)
            mode = out.mode
        if mode is ControlMode.POSITION:
            r_next = supervisor.position_target_at(t + T)
            r_next = r_next if math.isfinite(r_next) else out.position_target
            u = float(position_controller.update(out.position_target, float(y.position), r_next).u)
        elif mode is ControlMode.FORCE:
            u = float(force_controller.update(out.force_target, est.force).u)
        # ControlMode.HOLD: u unchanged (constant voltage)
        for key, val in (
            ("t", t),
            ("phase", out.phase),
            ("mode", mode),
            ("x", y.position),
            ("xt", getattr(y, "position_true", math.nan)),
            ("f", y.force),
            ("ft", getattr(y, "force_true", math.nan)),
            ("fe", est.force),
            ("xr", out.position_target),
            ("fr", out.force_target),
            ("u", u),
            ("ok", est.sensor_ok),
        ):
            rec[key].append(val)
        plant.step(u)
        y = measure(plant)
        if (
            stop_when_open
            and requested
            and out.phase in (GraspPhase.OPEN, GraspPhase.ABORTED)
            and out.time_in_phase >= 0.05
        ):
            break
    arr = {k: np.asarray(v, float) for k, v in rec.items() if k not in ("phase", "mode", "ok")}
    return GraspRun(
        t=arr["t"],
        phase=rec["phase"],
        mode=rec["mode"],
        position=arr["x"],
        position_true=arr["xt"],
        force=arr["f"],
        force_true=arr["ft"],
        force_estimate=arr["fe"],
        position_target=arr["xr"],
        force_target=arr["fr"],
        command=arr["u"],
        sensor_ok=np.asarray(rec["ok"], bool),
        events=list(supervisor.events),
        grip_force=supervisor.active_params.grip_force,
    )
