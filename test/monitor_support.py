"""Test support for the monitor: a stage simulated by independent code (scipy, not physics)."""

from __future__ import annotations

import numpy as np
from scipy import signal

from piezo_ros.physics import Amplifier, LinearDynamics, PlantDescription, Sensor

T = 5e-4  # 2 kHz
F0, ZETA, DC, AMP = 400.0, 0.05, 0.5e-6, 10.0  # mode [Hz], damping, m per actuator V, V/V
NOISE = 3e-9


def desc() -> PlantDescription:
    w = 2 * np.pi * F0
    return PlantDescription(
        name="test_stage",
        sample_time=T,
        amplifier=Amplifier(v_min=-100.0, v_max=100.0, gain=AMP),
        dynamics=LinearDynamics(num=(DC * w * w,), den=(1.0, 2 * ZETA * w, w * w)),
        sensor=Sensor(noise_std=NOISE),
    )


def command(n: int, rng: np.random.Generator) -> np.ndarray:
    t = np.arange(n) * T
    u = 3.0 + 2.5 * np.sin(2 * np.pi * 1.1 * t) + 0.3 * np.sin(2 * np.pi * 17.0 * t + 1.0)
    return u * np.clip(t / 0.05, 0.0, 1.0)


def stage(u: np.ndarray, gain: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Independent simulation: ZOH of the mode by scipy, y_k before u_k acts, white noise."""
    w = 2 * np.pi * F0
    num, den, _ = signal.cont2discrete(([DC * w * w], [1.0, 2 * ZETA * w, w * w]), T, "zoh")
    x = signal.lfilter(np.ravel(num), np.ravel(den), AMP * gain * u)
    return x + NOISE * rng.standard_normal(u.size)


def gain_step_run(
    t0: float, t_end: float, gain: float, seed: int = 7
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, u, y) of the stage whose actuator gain changes by ``gain`` at ``t0`` [s]."""
    rng = np.random.default_rng(seed)
    n = round(t_end / T)
    t = np.arange(n) * T
    u = command(n, rng)
    return t, u, stage(u, np.where(t >= t0, gain, 1.0), rng)


TYPES = {
    "/stage/command": "piezo_msgs/msg/Command",
    "/stage/joint_states": "sensor_msgs/msg/JointState",
}
INPUT, OUTPUT = "/stage/command", "/stage/joint_states.position[0]"
