"""The ch. 2 PID design of the book bench: its stability boundary against the closed form."""

from __future__ import annotations

import math

import pytest

from piezo_ros.bench.control_book import (
    CH2_PID_MARGIN,
    _pid_spectral_radius,
    ch2_pid_gains,
)
from piezo_ros.control import ControllerModel
from piezo_ros.physics import load_preset


@pytest.fixture(scope="module")
def model() -> ControllerModel:
    return ControllerModel.from_plant(load_preset("ch2_stage"))


def test_pure_integral_limit_is_two_zeta_wn_t(model: ControllerModel) -> None:
    # a lightly damped mode under integral control: K_I K_dc < 2 zeta wn T (small T)
    _, den = model.second_order()
    wn = math.sqrt(den[2] / den[0])
    zeta = den[1] / den[0] / (2.0 * wn)
    limit = 2.0 * zeta * wn * model.sample_time
    assert _pid_spectral_radius(model, 0.0, 0.98 * limit, 0.0) < 1.0
    assert _pid_spectral_radius(model, 0.0, 1.02 * limit, 0.0) > 1.0


def test_ch2_pid_keeps_its_margin_and_the_d_term_raises_the_integral_gain(
    model: ControllerModel,
) -> None:
    g = {k: v * model.dc_gain for k, v in ch2_pid_gains(model).items()}
    assert g["kp"] == 0.0
    assert g["kd"] > 0.0
    m = CH2_PID_MARGIN
    assert _pid_spectral_radius(model, 0.0, 0.99 * m * g["ki"], m * g["kd"]) < 1.0
    assert _pid_spectral_radius(model, 0.0, 1.05 * m * g["ki"], m * g["kd"]) > 1.0
    # the pure integral law with the same margin: 2 zeta wn T / margin
    _, den = model.second_order()
    i_only = den[1] / den[0] * model.sample_time / m
    assert g["ki"] > 1.3 * i_only
