"""Divergence guard: a loop that sits on a command limit or leaves the travel is stopped.

A controller designed for the wrong latency (or a wrong model) does not fail with an exception:
it oscillates with the commands on the amplifier limits and the stage swinging far beyond its
travel, which on hardware breaks the stage.  :class:`DivergenceGuard` watches each sample's
command and measured position; when, within the last ``periods`` samples, the command sat at a
limit for at least ``limit_fraction`` of them (a diverged loop slams between both limits, 65-90 %
of its samples), or the position stayed outside ``[travel_min, travel_max]`` for ``periods``
consecutive samples, it latches, returns the safe command from then on and says why (reason
string and the sample it tripped at).  Pure (no
rclpy): the controller node calls :meth:`DivergenceGuard.check` per sample, offline loops too.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any, NamedTuple

from piezo_ros.errors import ConfigError

__all__ = ["DivergenceGuard", "GuardDecision", "GuardParams"]


@dataclass(frozen=True, slots=True)
class GuardParams:
    """Limits the guard watches (SI).

    u_min, u_max : command limits [V] (the controller model's).  travel_min, travel_max : the
    stage's travel [m].  periods : consecutive samples at a limit / outside the travel before
    the guard trips (a step may sit on a limit for a few samples legitimately).
    safe_command : the command held after a trip [V].  limit_tolerance : a command within this
    of a limit counts as at the limit [V].
    """

    u_min: float
    u_max: float
    travel_min: float
    travel_max: float
    periods: int = 100
    limit_fraction: float = 0.5
    safe_command: float = 0.0
    limit_tolerance: float = 1e-9

    def __post_init__(self) -> None:
        values = (
            self.u_min,
            self.u_max,
            self.travel_min,
            self.travel_max,
            self.safe_command,
            self.limit_tolerance,
        )
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in values):
            msg = f"guard limits must be finite numbers, got {values!r}"
            raise ConfigError(msg)
        if not self.u_min < self.u_max:
            msg = f"guard: u_min = {self.u_min!r} must be < u_max = {self.u_max!r}"
            raise ConfigError(msg)
        if not self.travel_min < self.travel_max:
            msg = (
                f"guard: travel_min = {self.travel_min!r} must be < travel_max = "
                f"{self.travel_max!r}"
            )
            raise ConfigError(msg)
        if not self.u_min <= self.safe_command <= self.u_max:
            msg = (
                f"guard: safe_command = {self.safe_command!r} must lie in "
                f"[{self.u_min!r}, {self.u_max!r}]"
            )
            raise ConfigError(msg)
        if not (isinstance(self.periods, int) and self.periods >= 1):
            msg = f"guard: periods = {self.periods!r}, must be an integer >= 1"
            raise ConfigError(msg)
        if not 0.0 < self.limit_fraction <= 1.0:
            msg = f"guard: limit_fraction = {self.limit_fraction!r}, must be in (0, 1]"
            raise ConfigError(msg)
        if self.limit_tolerance < 0.0:
            msg = f"guard: limit_tolerance = {self.limit_tolerance!r}, must be >= 0"
            raise ConfigError(msg)

    @classmethod
    def from_model(
        cls, model: Any, travel_min: float, travel_max: float, **kwargs: Any
    ) -> GuardParams:
        """Command limits from a ControllerModel (``u_min``/``u_max``), the travel given."""
        return cls(
            u_min=float(model.u_min),
            u_max=float(model.u_max),
            travel_min=float(travel_min),
            travel_max=float(travel_max),
            **kwargs,
        )

    @classmethod
    def for_model(cls, model: Any, margin: float = 0.5, **kwargs: Any) -> GuardParams:
        """Travel from the model when none is configured: the static positions over the
        command range, [dc u_min, dc u_max], widened by ``margin`` of their span on both sides
        (hysteresis and creep move the stage beyond the linear static range)."""
        dc = float(model.dc_gain)
        lo, hi = sorted((dc * float(model.u_min), dc * float(model.u_max)))
        pad = float(margin) * (hi - lo)
        return cls.from_model(model, lo - pad, hi + pad, **kwargs)


class GuardDecision(NamedTuple):
    """One guard sample: the command to send, and (once tripped) why and since when."""

    u: float
    tripped: bool = False
    reason: str = ""
    sample: int = -1  # the sample the guard tripped at (-1: not tripped)


class DivergenceGuard:
    """Latched divergence detection; ``check(k, u, y)`` once per sample (k: sample index)."""

    def __init__(self, params: GuardParams) -> None:
        self.params = params
        self.reset()

    def reset(self) -> None:
        """Clear the counters and the latch (an operator's decision, never automatic)."""
        self._window: deque[int] = deque()  # per sample: +1 upper, -1 lower limit, 0 inside
        self._at_limit = 0  # samples of the window at a limit
        self._outside = 0
        self._tripped = False
        self.reason = ""
        self.sample = -1

    @property
    def tripped(self) -> bool:
        return self._tripped

    def check(self, k: int, u: float, y: float) -> GuardDecision:
        """Pass ``u`` on, or the safe command once the loop is judged diverged.

        A non-finite ``y`` neither counts nor clears the travel counter (the controller holds
        on it); a non-finite ``u`` counts as at a limit.
        """
        p = self.params
        if self._tripped:
            return GuardDecision(p.safe_command, True, self.reason, self.sample)
        side = 0
        if not math.isfinite(u) or u >= p.u_max - p.limit_tolerance:
            side = 1
        elif u <= p.u_min + p.limit_tolerance:
            side = -1
        win = self._window
        win.append(side)
        self._at_limit += side != 0
        if len(win) > p.periods:
            self._at_limit -= win.popleft() != 0
        if math.isfinite(y):
            self._outside = self._outside + 1 if not p.travel_min <= y <= p.travel_max else 0
        n = p.periods
        if len(win) == n and self._at_limit >= p.limit_fraction * n:
            upper = sum(1 for v in win if v > 0)
            self._trip(
                k,
                f"command at the limits [{p.u_min:g}, {p.u_max:g}] V in "
                f"{self._at_limit} of the last {n} periods ({upper} upper, "
                f"{self._at_limit - upper} lower)",
            )
        elif self._outside >= n:
            self._trip(
                k,
                f"position {y * 1e6:.3f} um outside the travel "
                f"[{p.travel_min * 1e6:.3f}, {p.travel_max * 1e6:.3f}] um "
                f"for {n} periods",
            )
        if self._tripped:
            return GuardDecision(p.safe_command, True, self.reason, self.sample)
        return GuardDecision(u)

    def _trip(self, k: int, why: str) -> None:
        self._tripped = True
        self.sample = int(k)
        self.reason = (
            f"divergence guard: {why} (sample {k}); holding the safe command "
            f"{self.params.safe_command:g} V"
        )
