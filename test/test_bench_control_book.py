"""The ch. 2 bench: the PID's stability boundary against the closed form, the references;
the ch. 10 bench's rule for the adaptation rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from piezo_ros.bench.control_book import (
    CH2_PID_MARGIN,
    CH10_KS_BAND,
    _pid_spectral_radius,
    ch2_fourth_reference,
    ch2_pid_gains,
    ch2_sealed_reference,
    ch2_test_reference,
    ch2_third_reference,
    ch10_band_gamma,
    ch10_run,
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


@pytest.mark.parametrize(
    ("make", "peak_fraction", "first_peak_s"),
    [
        (ch2_test_reference, 0.95, 0.5 + 4.0 + 2.0 + 0.2),
        (ch2_sealed_reference, 1.0, 3.5 + 0.4),
        (ch2_third_reference, 1.0, 0.5 + 2.4 + 3.0 + 1.0 / 3.0),
        (ch2_fourth_reference, 1.0, 0.5 + 2.4 + 0.25),
    ],
)
def test_ch2_references_ramp_to_the_floor_then_swing_to_their_peak(
    make, peak_fraction: float, first_peak_s: float
) -> None:
    # raised-cosine swings floor + a (range - floor) (1 - cos 2 pi f t) / 2: the largest a
    # peaks half a period into its segment
    r = make(88e-6)
    assert r(0.0) == 0.0
    assert r(0.25) == pytest.approx(5e-6, rel=1e-12)
    assert r(0.5) == pytest.approx(10e-6, rel=1e-12)
    assert r(first_peak_s) == pytest.approx(10e-6 + peak_fraction * 78e-6, rel=1e-9)
    t = np.arange(0.0, 10.0, 1e-3)
    assert np.max(r(t)) == pytest.approx(10e-6 + peak_fraction * 78e-6, rel=1e-6)


def test_ch10_band_gamma_is_the_largest_rate_that_keeps_ks_in_the_band() -> None:
    """Fig. 10.7g's band (3000-5000 around 3800, times the starting K_S): the rule's rate
    keeps K_S inside it over the run, 3 % more leaves it."""
    ks0 = 2e-4  # ADSMGICParams' default bound (10.31)
    gamma = ch10_band_gamma({})
    lo, hi = ch10_run({"adaptive": True, "gamma": gamma})["ks_range"]
    assert CH10_KS_BAND[0] * ks0 <= lo and hi <= CH10_KS_BAND[1] * ks0 * (1 + 1e-9)
    lo, hi = ch10_run({"adaptive": True, "gamma": 1.03 * gamma})["ks_range"]
    assert hi > CH10_KS_BAND[1] * ks0 or lo < CH10_KS_BAND[0] * ks0
