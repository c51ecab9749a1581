"""Incremental PID: the book's baseline (6.31), (7.58), and the gripper's force loop (11.14).

u_k = u_{k-1} + K_P (e_k - e_{k-1}) + K_I e_k + K_D (e_k - 2 e_{k-1} + e_{k-2}),  e = r - y.

The stored u_{k-1} is the *applied* (limited) command, so the implicit integrator cannot wind
up, and any controller that hands over its last command is continued without a jump.
"""

from __future__ import annotations

from dataclasses import dataclass

from piezo_ros.control._base import ControllerBase, ControllerKind, check_finite

__all__ = ["IncrementalPID", "PIDParams"]


@dataclass(frozen=True, slots=True)
class PIDParams:
    """Incremental PID gains [V/m] (position) or [V/N] (force); e = r - y."""

    kp: float = 0.0
    ki: float = 0.0
    kd: float = 0.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            v = check_finite(name, getattr(self, name))
            object.__setattr__(self, name, v)
        if self.kp == 0.0 and self.ki == 0.0 and self.kd == 0.0:
            msg = "kp = ki = kd = 0, at least one gain must be non-zero"
            raise ValueError(msg)


class IncrementalPID(ControllerBase):
    """Incremental PID (7.58); ``kind`` is PID or FORCE_PID (same law, different signal)."""

    def __init__(
        self,
        params: PIDParams,
        u_min: float,
        u_max: float,
        kind: ControllerKind = ControllerKind.PID,
    ) -> None:
        super().__init__(u_min, u_max)
        self.params = params
        self.kind = kind
        self._e1 = 0.0
        self._e2 = 0.0
        self._pending_e = 0.0

    def _reseed(self, y: float, u_last: float) -> None:
        self._e1 = 0.0
        self._e2 = 0.0

    def _compute(
        self, r: float, y: float, r_next: float
    ) -> tuple[float, float, float, float, float]:
        p = self.params
        e = r - y
        e1 = self._e1
        du = p.kp * (e - e1) + p.ki * e + p.kd * (e - 2.0 * e1 + self._e2)  # (7.58)
        self._pending_e = e
        u = self._u_last + du
        return u, 0.0, u, 0.0, 0.0

    def _commit(self, u: float) -> None:
        self._e2 = self._e1
        self._e1 = self._pending_e
