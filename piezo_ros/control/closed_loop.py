"""Closed-loop runs of a controller on the physics core's Plant (benchmarks and tests).

Timing as in the lock-step plant node: sample k is measured at t_k before u_k acts; the
controller gets r(t_k), y_k and the preview r(t_{k+1}); u_k is held over [t_k, t_k + T).

``latency_steps = L`` > 0 models the free-running plant (and hardware): the command computed from
sample k is applied from sample k + L on, over [t_{k+L}, t_{k+L+1}); until then the plant holds
the commands before it (u0 at the start).  L = 0 is the lock-step loop above.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from piezo_ros._typing import Float1D
from piezo_ros.control._base import ControllerBase
from piezo_ros.control.factory import switch_controller

__all__ = ["ClosedLoopResult", "run_closed_loop"]


@dataclass(frozen=True)
class ClosedLoopResult:
    """Arrays of one sample per period (axis 0 is time), SI."""

    t: Float1D
    reference: Float1D
    position: Float1D
    position_true: Float1D
    u: Float1D  # the command computed at sample k
    sliding_variable: Float1D
    saturated: Float1D
    holding: Float1D
    compute_time_s: Float1D
    u_applied: Float1D | None = None  # the command the plant held over [t_k, t_k+1) (latency)

    @property
    def error(self) -> Float1D:
        """Measured position - reference [m] (what the book's experiments report)."""
        return self.position - self.reference

    @property
    def error_true(self) -> Float1D:
        """True position - reference [m] (no sensor noise)."""
        return self.position_true - self.reference


def run_closed_loop(
    plant: Any,
    controller: ControllerBase,
    reference: Callable[[Any], Any],
    duration: float,
    *,
    u0: float = 0.0,
    switch: tuple[float, ControllerBase] | None = None,
    reference_override: Callable[[int, float], float] | None = None,
    latency_steps: int = 0,
) -> ClosedLoopResult:
    """Run ``controller`` on ``plant`` (physics.Plant, already reset) for ``duration`` [s].

    ``switch = (t_s, new_controller)`` hands over bumplessly at t_s; ``reference_override(k, r)``
    may replace a set-point (e.g. NaN injection in tests); ``latency_steps`` see the module.
    """
    if int(latency_steps) != latency_steps or latency_steps < 0:
        msg = f"latency_steps = {latency_steps!r}, must be an integer >= 0"
        raise ValueError(msg)
    dt = float(plant.sample_time)
    n = round(duration / dt)
    t = np.arange(n + 1, dtype=float) * dt + float(plant.t)
    r_all = np.asarray(reference(t), dtype=float)
    out_y = np.empty(n)
    out_yt = np.empty(n)
    out_u = np.empty(n)
    out_s = np.empty(n)
    out_sat = np.zeros(n)
    out_hold = np.zeros(n)
    out_tc = np.empty(n)
    pipe = deque([float(u0)] * int(latency_steps))  # computed, not yet applied (oldest first)
    out_ua = np.empty(n) if latency_steps else None
    first = plant.peek()
    controller.reset(first.position, u0)
    k_switch = -1 if switch is None else round(switch[0] / dt)
    ctrl = controller
    perf = time.perf_counter
    for k in range(n):
        meas = plant.peek()
        y = meas.position
        if k == k_switch and switch is not None:
            ctrl = switch_controller(ctrl, switch[1], y)
        r = r_all[k]
        if reference_override is not None:
            r = reference_override(k, r)
        t0 = perf()
        o = ctrl.update(r, y, r_all[k + 1])
        out_tc[k] = perf() - t0
        if out_ua is None:
            plant.step(o.u)
        else:
            pipe.append(o.u)
            out_ua[k] = pipe.popleft()
            plant.step(out_ua[k])
        out_y[k] = y
        out_yt[k] = meas.position_true
        out_u[k] = o.u
        out_s[k] = o.sliding_variable
        out_sat[k] = o.saturated
        out_hold[k] = o.holding
    return ClosedLoopResult(
        t=t[:n],
        reference=r_all[:n],
        position=out_y,
        position_true=out_yt,
        u=out_u,
        sliding_variable=out_s,
        saturated=out_sat,
        holding=out_hold,
        compute_time_s=out_tc,
        u_applied=out_u if out_ua is None else out_ua,
    )
