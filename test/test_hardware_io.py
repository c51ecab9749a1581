"""Stage I/O protocol: the limits GuardedIO enforces itself, SimulatedIO's hardware timing
(checked against run_closed_loop with the same latency), system-time stamps, the DAQ template."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from piezo_ros.control import load_controller_config, make_controller, make_reference
from piezo_ros.control.closed_loop import run_closed_loop
from piezo_ros.errors import ConfigError
from piezo_ros.hardware import (
    DAQStageTemplate,
    GuardedIO,
    Reading,
    SafetyLimits,
    SimulatedIO,
    StageIO,
    StageIOError,
)
from piezo_ros.physics import Plant, load_preset

from conftest import CONFIG

REPO = Path(__file__).resolve().parents[1]


class FakeIO:
    """A StageIO that records what reaches the 'device' and replays given positions."""

    def __init__(self, positions: list[float], rate: float = 1000.0) -> None:
        self.positions = list(positions)
        self.written: list[float] = []
        self._rate = rate
        self.opened = self.closed = False

    @property
    def rate(self) -> float:
        return self._rate

    def open(self) -> None:
        self.opened = True

    def close(self) -> None:
        self.closed = True

    def read(self) -> Reading:
        return Reading(time.time_ns(), self.positions.pop(0), math.nan)

    def write(self, volts: float) -> float:
        self.written.append(volts)
        return volts


LIM = SafetyLimits(
    v_min=-2.0,
    v_max=10.0,
    travel_min=0.0,
    travel_max=50e-6,
    slew_rate=2000.0,
    travel_samples=3,
    safe_voltage=0.5,
)


def test_every_implementation_satisfies_the_protocol():
    plant = Plant(load_preset("ch4_stage"))
    for io in (
        FakeIO([]),
        SimulatedIO(plant),
        DAQStageTemplate(2000.0, position_scale=1e-5),
        GuardedIO(FakeIO([]), LIM),
    ):
        assert isinstance(io, StageIO)


def test_voltage_is_clamped_and_slew_limited_by_the_driver():
    fake = FakeIO([])
    io = GuardedIO(fake, LIM)  # 2000 V/s at 1 kHz: 2 V per tick
    io.open()
    assert fake.written == [0.5]  # opened on the safe voltage
    got = [io.write(v) for v in (20.0, 20.0, 20.0, 20.0, 20.0, -7.0)]
    assert got == [2.5, 4.5, 6.5, 8.5, 10.0, 8.0]
    assert fake.written[1:] == got
    assert io.clamped == 6 and io.slewed == 5
    assert io.write(math.nan) == 8.0 and io.rejected == 1  # NaN: the last value is held
    io.close()
    assert fake.written[-1] == 0.5 and fake.closed


def test_travel_violation_trips_latches_and_writes_the_safe_voltage():
    fake = FakeIO([10e-6, 60e-6, 61e-6, 10e-6, 62e-6, 63e-6, 64e-6, 20e-6])
    io = GuardedIO(
        fake,
        SafetyLimits(
            v_min=-2.0,
            v_max=10.0,
            travel_min=0.0,
            travel_max=50e-6,
            travel_samples=3,
            safe_voltage=0.5,
        ),
    )
    io.open()
    io.write(3.0)
    for _ in range(4):  # 2 outside, back inside: the count restarts
        io.read()
    assert not io.tripped
    for _ in range(3):
        io.read()
    assert io.tripped and "64.000 um outside the travel [0.000, 50.000] um" in io.reason
    assert fake.written[-1] == 0.5
    assert io.write(4.0) == 0.5  # latched: commands are ignored
    io.read()
    assert io.tripped
    io.reset()
    assert io.write(4.0) == 4.0


def test_safety_limits_are_validated():
    for kw in (
        {"v_min": 1.0, "v_max": 0.0},
        {"safe_voltage": 11.0},
        {"slew_rate": 0.0},
        {"travel_min": 1.0, "travel_max": 0.0},
        {"travel_samples": 0},
        {"v_max": math.inf},
    ):
        with pytest.raises(ConfigError):
            SafetyLimits(
                **{"v_min": -2.0, "v_max": 10.0, "travel_min": 0.0, "travel_max": 1e-4, **kw}
            )


def test_simulated_io_stamps_in_system_time():
    io = SimulatedIO(Plant(load_preset("ch4_stage"), seed=1))
    with pytest.raises(StageIOError):
        io.read()
    io.open()
    before = time.time_ns()
    stamps = [io.read().stamp_ns for _ in range(20)]
    after = time.time_ns()
    assert before <= stamps[0] and stamps[-1] <= after  # system time, not k * T
    assert all(b >= a for a, b in itertools.pairwise(stamps))
    assert stamps[0] > 1_600_000_000 * 10**9  # an epoch time, not sim time
    assert io.rate == pytest.approx(2000.0) and io.ticks == 20


@pytest.mark.parametrize("latency", [0, 1, 2])
def test_simulated_io_timing_equals_the_offline_loop_with_the_same_latency(latency):
    """A controller over SimulatedIO gives bit-for-bit run_closed_loop(latency_steps=...)."""
    model, gains = load_controller_config(CONFIG / "controller_ch4.yaml")
    ref = make_reference("sine", amplitude=8e-6, frequency=1.0, offset=8e-6)
    desc = load_preset("ch4_stage")
    design = model.replace(latency_steps=latency)
    offline = run_closed_loop(
        Plant(desc, seed=4),
        make_controller("dsmc", design, gains["dsmc"]),
        ref,
        0.1,
        latency_steps=latency,
    )
    io = SimulatedIO(Plant(desc, seed=4), latency_steps=latency, clock=lambda: 0)
    ctrl = make_controller("dsmc", design, gains["dsmc"])
    io.open()
    dt = 1.0 / io.rate
    ys, us = [], []
    for k in range(offline.t.size):
        y = io.read().position
        if k == 0:
            ctrl.reset(y, 0.0)
        u = ctrl.update(ref(k * dt), y, ref((k + 1) * dt)).u
        io.write(u)
        ys.append(y)
        us.append(u)
    assert np.array_equal(np.asarray(ys), offline.position)
    assert np.array_equal(np.asarray(us), offline.u)


def test_simulated_io_reports_force_of_the_gripper_and_nan_without_a_sensor():
    grip = SimulatedIO(Plant(load_preset("ch11_gripper"), seed=1))
    grip.open()
    assert math.isfinite(grip.read().force)
    stage = SimulatedIO(Plant(load_preset("ch4_stage"), seed=1))
    stage.open()
    assert math.isnan(stage.read().force)


def test_daq_template_converts_units_and_says_what_to_fill_in():
    class Card(DAQStageTemplate):
        def __init__(self) -> None:
            super().__init__(1000.0, position_scale=1e-5, force_scale=0.01, force_offset=0.001)
            self.out: list[float] = []

        def _device_open(self) -> None:
            pass

        def _device_read(self) -> tuple[float, float]:
            return 2.0, 0.5

        def _device_write(self, volts: float) -> None:
            self.out.append(volts)

        def _device_close(self) -> None:
            pass

    card = Card()
    card.open()
    r = card.read()
    assert r.position == pytest.approx(2e-5) and r.force == pytest.approx(0.004)
    assert card.write(3.0) == 3.0
    card.close()
    assert card.out == [3.0, 0.0]  # close writes the safe 0 V first
    with pytest.raises(NotImplementedError, match="connect the DAQ"):
        DAQStageTemplate(1000.0, position_scale=1e-5).open()
    with pytest.raises(ConfigError):
        DAQStageTemplate(0.0, position_scale=1e-5)


def test_hardware_imports_with_rclpy_blocked():
    code = "import sys; sys.modules['rclpy'] = None\nimport piezo_ros.hardware\nprint('ok')"
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


class _FakeTime:
    """A monotonic clock that ``sleep`` advances: LoopbackIO's timing without waiting."""

    def __init__(self) -> None:
        self.ns = 10**9

    def monotonic_ns(self) -> int:
        return self.ns

    def sleep(self, seconds: float) -> None:
        self.ns += round(seconds * 1e9)


def test_loopback_io_on_time_is_the_plant_stepped_once_per_tick() -> None:
    """Read on time: the same samples as stepping a second Plant with the held voltages."""
    from piezo_ros.hardware import LoopbackIO

    desc = load_preset("ch4_stage")
    clock = _FakeTime()
    io = LoopbackIO(Plant(desc, seed=4), monotonic_ns=clock.monotonic_ns, sleep=clock.sleep)
    ref = Plant(desc, seed=4)
    assert isinstance(io, StageIO) and io.rate == pytest.approx(1.0 / desc.sample_time)
    io.open()
    volts = [0.0, 1.0, 2.5, 2.5, -1.0, 4.0, 0.5]
    t_prev = clock.ns
    for k, v in enumerate(volts):
        r = io.read()
        if k:
            ref.step(volts[k - 1])  # the voltage written after the previous tick
            assert clock.ns - t_prev == round(desc.sample_time * 1e9)  # waited one period
        t_prev = clock.ns
        assert r.position == ref.peek().position
        assert abs(r.stamp_ns - time.time_ns()) < 10**9  # system time, not k T
        io.write(v)
    assert io.overruns == 0 and io.tick == len(volts) - 1


def test_loopback_io_moves_on_while_the_driver_is_late() -> None:
    """A read three periods late returns the newest tick; the stage moved with the held voltage
    over the missed ones, which are counted."""
    from piezo_ros.hardware import LoopbackIO

    desc = load_preset("ch4_stage")
    clock = _FakeTime()
    io = LoopbackIO(Plant(desc, seed=5), monotonic_ns=clock.monotonic_ns, sleep=clock.sleep)
    ref = Plant(desc, seed=5)
    io.open()
    io.read()
    io.write(3.0)
    clock.ns += round(3.2 * desc.sample_time * 1e9)  # the driver was busy
    r = io.read()
    for _ in range(3):
        ref.step(3.0)
    assert io.tick == 3 and io.overruns == 2
    assert r.position == ref.peek().position
    with pytest.raises(StageIOError):
        LoopbackIO(Plant(desc)).read()
