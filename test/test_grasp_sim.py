"""A small gripper stand-in for the grasp core tests, and its own checks against closed forms.

First-order tip (time constant tau, gain G0) pushed back by the object through the tip compliance:
    tau x' + x = G0 u - F / k_tip,   F = K_c (x - x_c) when x > x_c, else 0,
integrated exactly (matrix exponential) per sample with the contact state of the sample start.
It is independent of piezo_ros.physics on purpose: the supervisor/observer tests then do not move
when the plant presets are retuned, and the presets get their own closed-loop test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest


@dataclass
class ToyOutput:
    position: float
    force: float
    position_true: float
    force_true: float


class ToyGripper:
    """Exact-ZOH toy gripper: step(u) returns sample k (before u acts) and then applies u."""

    def __init__(
        self,
        *,
        T: float = 5e-4,
        tau: float = 2e-3,
        gain: float = 13.8e-6,
        k_tip: float = 1.0e3,
        k_contact: float = 1.0e4,
        x_contact: float = 60e-6,
        pos_std: float = 0.115e-6,
        force_std: float = 0.5e-3,
        force_drift: float = 0.0,
        seed: int = 0,
    ) -> None:
        self.T, self.tau, self.gain = T, tau, gain
        self.k_tip, self.k_contact, self.x_contact = k_tip, k_contact, x_contact
        self.pos_std, self.force_std, self.force_drift = pos_std, force_std, force_drift
        self.rng = np.random.default_rng(seed)
        self.x = 0.0
        self.k = 0
        self._next = self._sample()

    def force_of(self, x: float) -> float:
        return self.k_contact * max(0.0, x - self.x_contact)

    def _sample(self) -> ToyOutput:
        f = self.force_of(self.x)
        drift = self.force_drift * self.k * self.T
        return ToyOutput(
            position=self.x + self.pos_std * self.rng.standard_normal(),
            force=f + drift + self.force_std * self.rng.standard_normal(),
            position_true=self.x,
            force_true=f,
        )

    def measure(self) -> ToyOutput:
        return self._next

    def step(self, u: float) -> ToyOutput:
        out = self._next
        r = self.k_contact / self.k_tip if self.x > self.x_contact else 0.0
        # tau x' = -(1 + r) x + G0 u + r x_c  -> exact over T for constant u
        pole = (1.0 + r) / self.tau
        x_inf = (self.gain * u + r * self.x_contact) / (1.0 + r)
        self.x = x_inf + (self.x - x_inf) * math.exp(-pole * self.T)
        self.k += 1
        self._next = self._sample()
        return out

    def steady_force(self, u: float) -> float:
        """Closed form: in contact x = (G0 u + r x_c)/(1 + r), F = K_c (G0 u - x_c)/(1 + r)."""
        r = self.k_contact / self.k_tip
        return max(0.0, self.k_contact * (self.gain * u - self.x_contact) / (1.0 + r))


def test_toy_gripper_steady_contact_force_matches_closed_form() -> None:
    """Held at 6 V the toy reaches K_c (G0 u - x_c)/(1 + K_c/k_tip) (= 12.55 mN/V beyond
    contact)."""
    g = ToyGripper(pos_std=0.0, force_std=0.0)
    for _ in range(400):
        out = g.step(6.0)
    assert out.force_true == pytest.approx(g.steady_force(6.0), rel=1e-9)
    assert g.steady_force(6.0) == pytest.approx(1e4 * (13.8e-6 * 6 - 60e-6) / 11, rel=1e-12)


def test_toy_gripper_free_motion_is_first_order_step() -> None:
    """Out of contact: x_k = G0 u (1 - exp(-k T / tau)) exactly."""
    g = ToyGripper(pos_std=0.0, force_std=0.0)
    xs = [g.step(2.0).position_true for _ in range(20)]
    k = np.arange(20)
    np.testing.assert_allclose(
        xs, 13.8e-6 * 2.0 * (1 - np.exp(-k * 5e-4 / 2e-3)), rtol=0, atol=1e-15
    )
