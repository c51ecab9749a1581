"""LoopbackIO: a stage that moves in real time, behind the StageIO protocol, like a DAQ.

The second StageIO next to :class:`~piezo_ros.hardware.SimulatedIO`, with a hardware time base:
the physics Plant is the "device", and it advances on its own converter clock (a monotonic
schedule of ticks k T from ``open``), whether or not the driver keeps up.  ``read()`` blocks
until the next tick and returns that sample, stamped with the system time it was taken; a driver
that comes back after several ticks gets the newest sample, and the ones it missed are counted
(``overruns``) while the stage moved on with the held voltage, as a real stage does.  ``write``
sets the voltage held from the current tick on (no latency of its own: the driver's
:class:`~piezo_ros.hardware.CommandPipe` declares the loop's).  Used to run the nodes over a
stage in system time without a device (tests, `stage_driver_node io:=loopback`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from piezo_ros.hardware.io import Clock, Reading, StageIOError, check_rate, system_time_ns

__all__ = ["LoopbackIO"]


class LoopbackIO:
    """StageIO over ``physics.Plant`` in real time; ``read`` waits for the converter's tick."""

    def __init__(
        self,
        plant: Any,
        *,
        clock: Clock = system_time_ns,
        monotonic_ns: Clock = time.monotonic_ns,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.plant = plant
        self._period_ns = round(float(plant.sample_time) * 1e9)
        self._rate = check_rate(1.0 / float(plant.sample_time))
        self._clock = clock
        self._monotonic = monotonic_ns
        self._sleep = sleep
        self._open = False
        self._t0 = 0
        self._tick = -1  # the tick of the sample returned last
        self._held = 0.0
        self.overruns = 0  # ticks whose sample no read returned (the driver came too late)

    @property
    def rate(self) -> float:
        return self._rate

    @property
    def tick(self) -> int:
        """Index of the converter tick read last (-1 before the first read)."""
        return self._tick

    def open(self) -> None:
        self._t0 = self._monotonic()
        self._tick = -1
        self._held = 0.0
        self.overruns = 0
        self._open = True

    def close(self) -> None:
        self._open = False

    def read(self) -> Reading:
        """Wait for the next tick; the stage moved over every period since the last read."""
        if not self._open:
            msg = "LoopbackIO: open() it first"
            raise StageIOError(msg)
        nxt = self._tick + 1
        wait_ns = self._t0 + nxt * self._period_ns - self._monotonic()
        if wait_ns > 0:
            self._sleep(wait_ns * 1e-9)
            due = nxt
        else:  # late: the newest tick that has passed
            due = max(nxt, (self._monotonic() - self._t0) // self._period_ns)
        stamp = self._clock()
        for _ in range(due - max(self._tick, 0)):  # the plant starts at tick 0
            self.plant.step(self._held)
        self.overruns += due - nxt
        self._tick = due
        out = self.plant.peek()
        force = float(out.force)
        return Reading(stamp, float(out.position), force if math.isfinite(force) else math.nan)

    def write(self, volts: float) -> float:
        """The voltage held from the current tick on."""
        if not self._open:
            msg = "LoopbackIO: open() it first"
            raise StageIOError(msg)
        self._held = float(volts)
        return self._held
