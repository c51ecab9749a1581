"""Creep feed-forward around any hysteresis / linear feed-forward of this package.

Creep (the slow drift of a piezo stack after a voltage change) is modelled by the physics core
as first-order lags in parallel with the fast dynamics, driven by the hysteresis output w:
x_creep(s) = sum_i k_i / (tau_i s + 1) w(s).  A feed-forward that inverts only the fast part
overshoots the set-point by the creep that builds up after each move, and a feedback law removes
it only at its own (slow, for a lightly damped stage) integral rate.

:class:`CreepFeedforward` predicts the creep the feed-forward's own past commands have built up
(exact ZOH recursion c_{i,k+1} = a_i c_{i,k} + (1 - a_i) k_i w_k, a_i = exp(-T / tau_i)) and asks
the inner feed-forward for the fast part only: y_fast = y_d - c_k.  The loop is stable whenever
the creep gain is below the fast gain (sum k_i < D), which a bounded creep always is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from piezo_ros.errors import ConfigError
from piezo_ros.physics.hysteresis import BoucWen, bouc_wen_update

__all__ = ["CreepFeedforward", "creep_feedforward"]


class CreepFeedforward:
    """``inner`` (a Feedforward of the fast part) with the predicted creep taken off the target.

    ``gains`` [m per command volt] and ``time_constants`` [s] are the creep terms;
    ``hysteresis`` (command-volt Bouc-Wen, or None) turns the command into the w that drives
    the creep, as in the plant.
    """

    def __init__(
        self,
        inner: Any,
        gains: Sequence[float],
        time_constants: Sequence[float],
        dt: float,
        hysteresis: BoucWen | None = None,
    ) -> None:
        if len(gains) != len(time_constants) or not gains:
            msg = "creep feed-forward: gains and time_constants must be equal-length, non-empty"
            raise ConfigError(msg)
        if any(t <= 0.0 or not math.isfinite(t) for t in time_constants):
            msg = f"creep feed-forward: time_constants {list(time_constants)} must be > 0"
            raise ConfigError(msg)
        self.inner = inner
        self.gains = tuple(float(g) for g in gains)
        self.decay = tuple(math.exp(-float(dt) / float(t)) for t in time_constants)
        self.hyst = hysteresis
        self.reset()

    def reset(self) -> None:
        """At rest from t = 0: no creep built up, hysteresis state zero."""
        self.inner.reset()
        self._c = [0.0] * len(self.gains)
        self._h = 0.0
        self._u = 0.0
        self._pend: tuple[list[float], float, float] = (self._c, 0.0, 0.0)

    def peek(self, r: float, r_next: float) -> float:
        """The inner feed-forward's command for the target minus the predicted creep."""
        c = sum(self._c)
        u = float(self.inner.peek(r - c, r_next - c))
        h = self._h
        if self.hyst is not None:
            hy = self.hyst
            h = bouc_wen_update(self._h, u - self._u, hy.alpha, hy.beta, hy.gamma)
        w = u - h
        nxt = [
            a * ci + (1.0 - a) * g * w
            for ci, a, g in zip(self._c, self.decay, self.gains, strict=True)
        ]
        self._pend = (nxt, h, u)
        return u

    def commit(self) -> None:
        """Advance the creep and hysteresis states with the last peeked command."""
        self.inner.commit()
        self._c, self._h, self._u = self._pend


def creep_feedforward(spec: Mapping[str, Any], inner: Any, dt: float) -> CreepFeedforward:
    """Wrap ``inner`` with the ``creep`` entry of a feed-forward mapping.

    ``spec["creep"] = {gains: [m/V per command volt], time_constants: [s]}``; a ``bouc_wen``
    spec's own alpha/beta/gamma give the hysteresis that drives the creep.
    """
    creep = spec.get("creep")
    if not isinstance(creep, Mapping):
        msg = f"feedforward creep = {creep!r}: must be a mapping with gains, time_constants"
        raise ConfigError(msg)
    try:
        gains = [float(v) for v in creep["gains"]]
        taus = [float(v) for v in creep["time_constants"]]
    except (KeyError, TypeError, ValueError):
        msg = f"feedforward creep = {dict(creep)!r}: needs numeric gains and time_constants"
        raise ConfigError(msg) from None
    hyst = None
    if spec.get("type") == "bouc_wen" and float(spec.get("alpha", 0.0)) > 0.0:
        hyst = BoucWen(float(spec["alpha"]), float(spec["beta"]), float(spec["gamma"]))
    return CreepFeedforward(inner, gains, taus, dt, hyst)
