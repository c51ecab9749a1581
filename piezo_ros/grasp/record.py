"""The samples of one grasp as the supervisor steps them -> its Table 11.3 figures.

The supervisor knows, for each sample k it steps, the phase its command was computed under,
the measured position, the set-point it published for k and the force it decided on; the
command u_k comes later on ``controller_state`` (stamped t_k).  The record joins the two by
stamp, so the figures of a grasp are known when it ends, without a bag.
"""

from __future__ import annotations

import math

import numpy as np

from piezo_ros.grasp._types import GraspPhase
from piezo_ros.grasp.metrics import SETTLE_TIME, GraspMetrics, grasp_metrics
from piezo_ros.timebase import NS_PER_S

__all__ = ["GraspRecord"]


class GraspRecord:
    """Per-sample arrays of one grasp, from the sample before CLOSING to the one at rest.

    ``add`` once per stepped sample (stamp order), ``command`` whenever the command of a stamp
    arrives (any order); ``metrics`` uses the samples up to the last one whose command is known
    (the command of the final sample may still be on its way when the grasp ends).
    """

    def __init__(self, settle_time: float = SETTLE_TIME) -> None:
        self.settle_time = settle_time
        self._t: list[int] = []
        self._phase: list[str] = []
        self._x: list[float] = []
        self._xr: list[float] = []
        self._f: list[float] = []
        self._u: dict[int, float] = {}

    def __len__(self) -> int:
        return len(self._t)

    def add(self, t_ns: int, phase: GraspPhase, x: float, x_target: float, f: float) -> None:
        """One stepped sample: stamp [ns], phase of its command, position [m], set-point [m]
        (NaN outside position mode), force [N]."""
        self._t.append(int(t_ns))
        self._phase.append(phase.value)
        self._x.append(float(x))
        self._xr.append(float(x_target))
        self._f.append(float(f))

    def command(self, t_ns: int, u: float) -> None:
        """The command [V] computed for the sample stamped ``t_ns`` (the newest one wins)."""
        self._u[int(t_ns)] = float(u)

    def metrics(self, grip_force: float) -> GraspMetrics:
        """Table 11.3 figures (:func:`piezo_ros.grasp.grasp_metrics`) of the recorded grasp."""
        u = np.array([self._u.get(t, math.nan) for t in self._t], dtype=float)
        known = np.flatnonzero(np.isfinite(u))
        n = int(known[-1]) + 1 if len(known) else 0
        # a command lost in the middle is bridged by the one before (a held command)
        for k in range(1, n):
            if not math.isfinite(u[k]):
                u[k] = u[k - 1]
        t = np.asarray(self._t[:n], dtype=np.int64) / NS_PER_S  # as the bag analysis divides
        return grasp_metrics(
            t,
            self._phase[:n],
            self._x[:n],
            self._xr[:n],
            self._f[:n],
            grip_force,
            u[:n],
            settle_time=self.settle_time,
        )
