"""What every controller shares: kinds, the output record, sat(), limits, NaN hold, anti-windup.

The controllers are pure objects (no rclpy): ``reset(y_meas, u_last)`` seeds their histories from
the measured state and the last applied command, and ``update(r, y, r_next=None)`` returns one
:class:`ControlOutput`.  All laws are written in incremental form (the newest applied command is
part of the state), so a new controller started from the last command gives no jump.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from enum import Enum
from typing import Any, NamedTuple, Protocol, TypeVar, runtime_checkable

from piezo_ros.errors import ConfigError, ControlError
from piezo_ros.validation import config_error, dataclass_from_mapping, require

__all__ = [
    "ControlOutput",
    "Controller",
    "ControllerBase",
    "ControllerKind",
    "params_from_mapping",
    "sat",
]


class ControllerKind(Enum):
    """The controller algorithms (values are the names used in parameters and messages)."""

    PID = "pid"
    DSMC = "dsmc"
    IODSMC = "iodsmc"
    MPOIDSMC = "mpoidsmc"
    MPDTSMC = "mpdtsmc"
    DSMPC = "dsmpc"
    FORCE_PID = "force_pid"
    FF = "ff"
    MRACPE = "mracpe"
    ADSMGIC = "adsmgic"

    @classmethod
    def parse(cls, value: ControllerKind | str) -> ControllerKind:
        """Accept an enum member or its (case-insensitive) name/value."""
        if isinstance(value, ControllerKind):
            return value
        text = str(value).strip().lower()
        for kind in cls:
            if text in (kind.value, kind.name.lower()):
                return kind
        names = ", ".join(k.value for k in cls)
        msg = f"unknown controller algorithm {value!r}; expected one of: {names}"
        raise ConfigError(msg)


class ControlOutput(NamedTuple):
    """One controller sample (SI: metres, volts; newtons in force mode).

    ``error`` is measurement - reference (the sign of ControllerState.error); ``equivalent`` and
    ``switching`` are the parts of the command before limits [V] (``switching`` holds the whole
    reaching-law part: sat() switching and/or the model-predictive move); ``disturbance`` is the
    lumped disturbance estimate [m] (one-step delayed); ``saturated`` says the command was
    clipped; ``holding`` says a non-finite input made the controller hold its last command.
    A NamedTuple: cheap to build at 10 kHz, immutable, fields by name.
    """

    u: float
    error: float
    sliding_variable: float = 0.0
    equivalent: float = 0.0
    switching: float = 0.0
    disturbance: float = 0.0
    saturated: bool = False
    holding: bool = False
    status: str = ""


@runtime_checkable
class Controller(Protocol):
    """The interface every controller implements (see docs/CONTRACTS.md)."""

    kind: ControllerKind

    @property
    def u_last(self) -> float:
        """The last applied command [V]."""
        ...

    def reset(self, y_meas: float, u_last: float) -> None:
        """Seed the histories from a measured output and the last applied command."""
        ...

    def update(self, r: float, y: float, r_next: float | None = None) -> ControlOutput:
        """One sample: set-point r for this sample, measurement y, optional next set-point."""
        ...


def sat(s: float, width: float) -> float:
    """Boundary-layer saturation (4.47), (6.29), (7.55), (11.14): sgn(s) outside |s| > width."""
    if width <= 0.0:
        return 0.0 if s == 0.0 else math.copysign(1.0, s)
    x = s / width
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    return x


P = TypeVar("P")


def _isfinite(x: Any) -> bool:
    try:
        return math.isfinite(x)
    except TypeError:
        return False


def params_from_mapping(cls: type[P], data: Mapping[str, Any] | None, source: str) -> P:
    """Build a frozen parameter dataclass from a mapping, rejecting unknown keys by name."""
    if data is None:
        return cls()
    return dataclass_from_mapping(cls, data, source, coerce=False)


def check_finite(name: str, value: float, rule: str = "must be finite") -> float:
    """Float conversion with a named error; used by the parameter dataclasses."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise config_error(None, name, value, "must be a number") from None
    require(math.isfinite(v), None, name, value, rule)
    return v


def check_positive(name: str, value: float, allow_zero: bool = False) -> float:
    """A finite number > 0 (or >= 0)."""
    v = check_finite(name, value)
    rule = "must be >= 0" if allow_zero else "must be > 0"
    require(v > 0.0 or (v == 0.0 and allow_zero), None, name, value, rule)
    return v


class ControllerBase:
    """NaN hold, command limits and the saturation direction shared by all controllers.

    Subclasses implement ``_compute(r, y, r_next) -> (u_raw, s, eq, sw, d)`` without touching
    state,
    ``_commit(u_applied)`` that advances their state, and ``_reseed(y, u_last)``.
    """

    kind: ControllerKind = ControllerKind.PID

    def __init__(self, u_min: float, u_max: float) -> None:
        if not (math.isfinite(u_min) and math.isfinite(u_max)) or u_min >= u_max:
            msg = f"command limits [{u_min!r}, {u_max!r}] must be finite with u_min < u_max"
            raise ControlError(msg)
        self.u_min = float(u_min)
        self.u_max = float(u_max)
        self._u_last = 0.0
        # +1: the last command was clipped at u_max, -1: at u_min, 0: inside the limits.
        self._sat_dir = 0
        self._seeded = False

    @property
    def u_last(self) -> float:
        """The last applied (limited) command [V]."""
        return self._u_last

    def reset(self, y_meas: float, u_last: float) -> None:
        """Seed from a measured output and the last applied command (bumpless start)."""
        u0 = float(u_last)
        if not math.isfinite(u0):
            msg = f"reset: u_last = {u_last!r}, must be finite"
            raise ControlError(msg)
        y0 = float(y_meas)
        if not math.isfinite(y0):
            msg = f"reset: y_meas = {y_meas!r}, must be finite"
            raise ControlError(msg)
        self._u_last = min(max(u0, self.u_min), self.u_max)
        self._sat_dir = 0
        self._reseed(y0, self._u_last)
        self._seeded = True

    def update(self, r: float, y: float, r_next: float | None = None) -> ControlOutput:
        """One control sample; a non-finite r, r_next or y holds the last command."""
        rn = r if r_next is None else r_next
        if not (_isfinite(r) and _isfinite(rn) and _isfinite(y)):
            return self._hold(r, y)
        if not self._seeded:
            self.reset(y, self._u_last)
        u_raw, s, eq, sw, d = self._compute(float(r), float(y), float(rn))
        if not _isfinite(u_raw):
            self._reseed(float(y), self._u_last)
            return ControlOutput(
                self._u_last, y - r, holding=True, status="hold: non-finite command computed"
            )
        if u_raw > self.u_max:
            u = self.u_max
            self._sat_dir = 1
        elif u_raw < self.u_min:
            u = self.u_min
            self._sat_dir = -1
        else:
            u = u_raw
            self._sat_dir = 0
        self._commit(u)
        self._u_last = u
        if self._sat_dir:
            return ControlOutput(u, y - r, s, eq, sw, d, True, False, "saturated")
        return ControlOutput(u, y - r, s, eq, sw, d)

    def _hold(self, r: float, y: float) -> ControlOutput:
        y_ok = _isfinite(y)
        what = "reference" if y_ok else "measurement"
        if y_ok:
            # Keep the histories current so that the return to control is bumpless.
            self._reseed(float(y), self._u_last)
            self._seeded = True
        err = y - r if y_ok and _isfinite(r) else math.nan
        return ControlOutput(self._u_last, err, holding=True, status=f"hold: non-finite {what}")

    def _integrate_allowed(self, push: float) -> bool:
        """Anti-windup by conditional integration.

        ``push`` is the sign of the command change the integrand asks for; integration stops
        while the last command sat at the limit in that direction.
        """
        return not (self._sat_dir != 0 and push * self._sat_dir > 0)

    # -- hooks ----------------------------------------------------------------------------
    def _reseed(self, y: float, u_last: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _compute(
        self, r: float, y: float, r_next: float
    ) -> tuple[float, float, float, float, float]:
        """(u_raw, s, equivalent, switching, disturbance) without changing state."""
        raise NotImplementedError  # pragma: no cover - abstract

    def _commit(self, u: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError
