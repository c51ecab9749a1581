"""The I/O protocol between the free-running plant node and a stage: simulated or real.

A lab puts its own amplifier and sensors where the simulated plant is.  The node only needs
:class:`StageIO`: ``open``/``close``, ``read()`` -> :class:`Reading` (position [m], force [N] or
NaN, a system-time stamp [ns]) once per sample period, ``write(volts)`` and ``rate`` [Hz].
:class:`GuardedIO` wraps any StageIO and enforces the safety limits *itself* (voltage range,
slew rate, travel), so a diverging controller or a wrong command never reaches the amplifier
unchecked; a travel violation latches and writes the safe voltage until :meth:`GuardedIO.reset`.

Timing (docs/hardware.md): ``read()`` returns the sample of the current tick; a value written
after it is output by the converter at the next tick, i.e. one sample of computational latency
(``ControllerModel.latency_steps = 1``).  Stamps are system time (``time.time_ns``): hardware
has no ``/clock``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple, Protocol, runtime_checkable

from piezo_ros.errors import ConfigError, PiezoError

__all__ = [
    "Clock",
    "GuardedIO",
    "Reading",
    "SafetyLimits",
    "StageIO",
    "StageIOError",
    "check_rate",
    "system_time_ns",
]


def system_time_ns() -> int:
    """The stamp clock of hardware samples: system time (CLOCK_REALTIME) in nanoseconds."""
    return time.time_ns()


class StageIOError(PiezoError, RuntimeError):
    """A stage I/O failure (not opened, device error)."""


class Reading(NamedTuple):
    """One sample of the stage."""

    stamp_ns: int  # system time when the sample was taken [ns]
    position: float  # [m]
    force: float  # [N], NaN without a force sensor


@runtime_checkable
class StageIO(Protocol):
    """What a stage driver implements (the simulated plant is one, a DAQ another)."""

    @property
    def rate(self) -> float:
        """Sample rate [Hz] at which ``read`` is called (and the converter runs)."""
        ...

    def open(self) -> None:
        """Acquire the device; after it, ``read``/``write`` work."""
        ...

    def close(self) -> None:
        """Write a safe output and release the device (idempotent)."""
        ...

    def read(self) -> Reading:
        """The sample of the current tick (blocks until it is due, for a hardware clock)."""
        ...

    def write(self, volts: float) -> float:
        """Output ``volts`` [V] from the next tick on; returns the value written."""
        ...


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """Limits a driver enforces on its own (SI).

    v_min, v_max : output range [V] (the amplifier's input range).  slew_rate : largest |dV/dt|
    [V/s] (inf = off); a step is spread over several ticks.  travel_min, travel_max : allowed
    position [m]; ``travel_samples`` consecutive readings outside trip the guard (latched).
    safe_voltage : written after a trip and by ``close`` [V].
    """

    v_min: float
    v_max: float
    travel_min: float
    travel_max: float
    slew_rate: float = math.inf
    travel_samples: int = 3
    safe_voltage: float = 0.0

    def __post_init__(self) -> None:
        nums = (self.v_min, self.v_max, self.travel_min, self.travel_max, self.safe_voltage)
        if not all(math.isfinite(v) for v in nums):
            msg = f"safety limits must be finite, got {nums!r}"
            raise ConfigError(msg)
        if not self.v_min < self.v_max or not self.v_min <= self.safe_voltage <= self.v_max:
            msg = (
                f"safety limits: need v_min < v_max and safe_voltage inside, got "
                f"[{self.v_min!r}, {self.v_max!r}], safe {self.safe_voltage!r}"
            )
            raise ConfigError(msg)
        if not self.travel_min < self.travel_max:
            msg = f"safety limits: travel [{self.travel_min!r}, {self.travel_max!r}] is empty"
            raise ConfigError(msg)
        if not self.slew_rate > 0.0:
            msg = f"safety limits: slew_rate = {self.slew_rate!r}, must be > 0 [V/s]"
            raise ConfigError(msg)
        if not (isinstance(self.travel_samples, int) and self.travel_samples >= 1):
            msg = f"safety limits: travel_samples = {self.travel_samples!r}, must be >= 1"
            raise ConfigError(msg)


class GuardedIO:
    """A StageIO that enforces :class:`SafetyLimits` around another StageIO."""

    def __init__(self, io: StageIO, limits: SafetyLimits) -> None:
        self.io = io
        self.limits = limits
        self._v = limits.safe_voltage
        self._outside = 0
        self.tripped = False
        self.reason = ""
        self.clamped = 0  # writes clipped to [v_min, v_max]
        self.slewed = 0  # writes limited by the slew rate
        self.rejected = 0  # non-finite writes (the last value is held)

    @property
    def rate(self) -> float:
        return self.io.rate

    @property
    def voltage(self) -> float:
        """The value last written to the device [V]."""
        return self._v

    def open(self) -> None:
        self.io.open()
        self._v = self.io.write(self.limits.safe_voltage)

    def close(self) -> None:
        try:
            self.io.write(self.limits.safe_voltage)
        finally:
            self.io.close()

    def read(self) -> Reading:
        """Read and watch the travel: outside it for ``travel_samples`` readings -> trip."""
        reading = self.io.read()
        lim = self.limits
        x = reading.position
        if math.isfinite(x) and not lim.travel_min <= x <= lim.travel_max:
            self._outside += 1
            if self._outside >= lim.travel_samples and not self.tripped:
                self.tripped = True
                self.reason = (
                    f"position {x * 1e6:.3f} um outside the travel "
                    f"[{lim.travel_min * 1e6:.3f}, {lim.travel_max * 1e6:.3f}] um for "
                    f"{self._outside} samples: safe voltage {lim.safe_voltage:g} V"
                )
                self._v = self.io.write(lim.safe_voltage)
        elif math.isfinite(x):
            self._outside = 0
        return reading

    def write(self, volts: float) -> float:
        """Clamp, slew-limit and write; after a trip only the safe voltage is written."""
        lim = self.limits
        if self.tripped:
            v = lim.safe_voltage
        elif not math.isfinite(volts):
            self.rejected += 1
            v = self._v
        else:
            v = min(max(float(volts), lim.v_min), lim.v_max)
            if v != volts:
                self.clamped += 1
            step = lim.slew_rate / self.io.rate
            if abs(v - self._v) > step:
                self.slewed += 1
                v = self._v + math.copysign(step, v - self._v)
        self._v = self.io.write(v)
        return self._v

    def reset(self) -> None:
        """Clear a travel trip (an operator's decision)."""
        self.tripped = False
        self.reason = ""
        self._outside = 0


def check_rate(rate: float) -> float:
    """A finite sample rate > 0 [Hz]."""
    if not (math.isfinite(rate) and rate > 0.0):
        msg = f"rate = {rate!r}, must be a finite number > 0 [Hz]"
        raise ConfigError(msg)
    return float(rate)


Clock = Callable[[], int]
