"""SimulatedIO: the physics core's Plant behind the StageIO protocol, with hardware timing.

Each ``read()`` is one tick: the plant advances over the period since the previous tick with
the voltage the converter held, and the new sample is returned, stamped with the system time.
A value written after tick k is output from tick k + ``latency_steps`` on (1: a DAQ that writes
at its next tick), so a controller run over SimulatedIO sees what it sees on hardware, and the
same as ``run_closed_loop(..., latency_steps=...)`` (tested).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

from piezo_ros.hardware.io import Clock, Reading, StageIOError, check_rate, system_time_ns

__all__ = ["SimulatedIO"]


class SimulatedIO:
    """StageIO over ``physics.Plant``; ``clock`` gives the stamps (system time by default)."""

    def __init__(
        self,
        plant: Any,
        *,
        latency_steps: int = 1,
        clock: Clock = system_time_ns,
        initial_voltage: float = 0.0,
    ) -> None:
        if int(latency_steps) != latency_steps or latency_steps < 0:
            msg = f"latency_steps = {latency_steps!r}, must be an integer >= 0"
            raise StageIOError(msg)
        self.plant = plant
        self.latency_steps = int(latency_steps)
        self._rate = check_rate(1.0 / float(plant.sample_time))
        self._clock = clock
        self._v0 = float(initial_voltage)
        self._pipe: deque[float] = deque()
        self._held = self._v0
        self._open = False
        self._ticks = 0

    @property
    def rate(self) -> float:
        return self._rate

    @property
    def ticks(self) -> int:
        """Samples read since ``open``."""
        return self._ticks

    def open(self) -> None:
        self._pipe = deque([self._v0] * self.latency_steps)
        self._held = self._v0
        self._ticks = 0
        self._open = True

    def close(self) -> None:
        self._open = False

    def _require_open(self) -> None:
        if not self._open:
            msg = "SimulatedIO: open() it first"
            raise StageIOError(msg)

    def read(self) -> Reading:
        """Tick: advance over the last period (held voltage), return the new sample."""
        self._require_open()
        if self._ticks:
            if self.latency_steps:
                self._pipe.append(self._held)
                self.plant.step(self._pipe.popleft())
            else:
                self.plant.step(self._held)
        self._ticks += 1
        out = self.plant.peek()
        force = float(out.force)
        return Reading(
            self._clock(), float(out.position), force if math.isfinite(force) else math.nan
        )

    def write(self, volts: float) -> float:
        """The value output from tick k + latency_steps on (the last write before it wins)."""
        self._require_open()
        self._held = float(volts)
        return self._held
