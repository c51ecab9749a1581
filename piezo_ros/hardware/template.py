"""Template of a stage driver for a DAQ card or a vendor SDK (copy, then fill in the marked parts).

The plant node (free-running) calls, per sample period: ``read()`` -> publish joint_states
(and force) stamped with ``Reading.stamp_ns`` -> the controller answers -> ``write(volts)``.
Wrap the driver in :class:`piezo_ros.hardware.GuardedIO` so the safety limits hold even if the
node or the controller misbehave; enforce them in the device as well where it can (output
range of the D/A, the amplifier's own limits).  docs/hardware.md has the topic and timing
contract.

What a driver must keep:

* ``read()`` blocks until the sample of the next tick is due, takes position and force as
  close together as the hardware allows, and stamps them with system time
  (``piezo_ros.hardware.system_time_ns()``, or the DAQ's own timestamp converted to system time);
  never sim time, there is no ``/clock`` with hardware.
* ``write(volts)`` queues the value for the next tick of the converter (hardware-timed output),
  so the loop has a fixed latency of one sample (``latency_steps = 1`` in the controller model).
  A value written late (after the next tick) is output one tick later: count those.
* ``close()`` writes the safe voltage before releasing the device, and is idempotent.
* Units at the interface are SI: volts at the amplifier input, metres, newtons.
"""

from __future__ import annotations

from piezo_ros.hardware.io import Reading, StageIOError, check_rate, system_time_ns

__all__ = ["DAQStageTemplate"]


class DAQStageTemplate:
    """A skeleton StageIO: replace the ``_device_*`` methods with the DAQ / SDK calls.

    ``position_scale`` [m per sensor unit] and ``force_scale`` [N per sensor unit] convert the
    raw channels (e.g. volts of a capacitive sensor's conditioner, 10 V = 100 um -> 1e-5).
    """

    def __init__(
        self,
        rate: float,
        *,
        position_scale: float,
        force_scale: float = 0.0,
        position_offset: float = 0.0,
        force_offset: float = 0.0,
    ) -> None:
        self._rate = check_rate(rate)
        self.position_scale = float(position_scale)
        self.force_scale = float(force_scale)
        self.position_offset = float(position_offset)
        self.force_offset = float(force_offset)
        self._open = False

    @property
    def rate(self) -> float:
        return self._rate

    def open(self) -> None:
        self._device_open()  # e.g. create the task, hardware-timed at self.rate
        self._open = True

    def close(self) -> None:
        if self._open:
            try:
                self._device_write(0.0)
            finally:
                self._device_close()
                self._open = False

    def read(self) -> Reading:
        if not self._open:
            msg = "DAQStageTemplate: open() it first"
            raise StageIOError(msg)
        raw_x, raw_f = self._device_read()  # blocks until the tick
        stamp = system_time_ns()
        force = (raw_f * self.force_scale - self.force_offset) if self.force_scale else float("nan")
        return Reading(stamp, raw_x * self.position_scale - self.position_offset, force)

    def write(self, volts: float) -> float:
        if not self._open:
            msg = "DAQStageTemplate: open() it first"
            raise StageIOError(msg)
        self._device_write(float(volts))  # output at the next tick
        return float(volts)

    # -- fill these in --------------------------------------------------------------------
    def _device_open(self) -> None:
        msg = "connect the DAQ / SDK here (hardware-timed sampling at self.rate)"
        raise NotImplementedError(msg)

    def _device_read(self) -> tuple[float, float]:
        """(position channel, force channel) in sensor units, for the tick just taken."""
        msg = "read one sample of both channels here (blocking until the tick)"
        raise NotImplementedError(msg)

    def _device_write(self, volts: float) -> None:
        msg = "queue the output value for the next tick here"
        raise NotImplementedError(msg)

    def _device_close(self) -> None:
        msg = "release the device here"
        raise NotImplementedError(msg)
