"""The ch. 2, 3, 9 and 10 presets reproduce the book's open-loop numbers they are tuned to."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from piezo_ros.control.metrics import hysteresis_width
from piezo_ros.physics import Plant, dc_gain, load_preset


def _loop(name: str, f: float, lo: float, hi: float, periods: int = 2):
    desc = load_preset(name)
    dt = desc.sample_time
    n = round(periods / f / dt)
    t = np.arange(n) * dt
    u = lo + 0.5 * (hi - lo) * (1 - np.cos(2 * np.pi * f * t))
    x = Plant(desc).simulate(u).position_true
    last = slice(n - round(1 / f / dt), n)
    return hysteresis_width(u[last], x[last]), float(np.ptp(x[last]))


def test_ch2_stage_loop_widens_with_frequency_over_about_90_um():
    w1, travel = _loop("ch2_stage", 1.0, 0.0, 8.0, 3)
    w10, _ = _loop("ch2_stage", 10.0, 0.0, 8.0, 3)
    assert 0.10 <= w1 <= 0.15  # ch. 1: 10-15 % of travel
    assert w10 > w1 + 0.02  # Fig. 2.3: wider at higher frequency
    assert travel == pytest.approx(90e-6, rel=0.05)  # Table 2.4 percentages: ~87-90 um


def test_ch2_stage_preisach_meets_the_targets_written_in_its_yaml():
    """The family-neutral ch. 2 stage: the targets it was fixed from (its YAML comments)."""
    w1, travel = _loop("ch2_stage_preisach", 1.0, 0.0, 8.0, 3)
    assert w1 == pytest.approx(0.129, abs=0.003)  # ch2_stage's 12.9 % at 1 Hz, 0-8 V
    assert travel == pytest.approx(90e-6, rel=0.02)  # Table 2.4 percentages: ~87-90 um
    w10, _ = _loop("ch2_stage_preisach", 10.0, 0.0, 8.0, 3)
    assert w10 > w1 + 0.02  # Fig. 2.3: wider at higher frequency
    # Fig. 2.2c: the loop widens with the amplitude (loops from 0 V)
    widths = [_loop("ch2_stage_preisach", 1.0, 0.0, hi, 3)[0] for hi in (2.0, 4.0, 6.0, 8.0)]
    assert all(b > a for a, b in itertools.pairwise(widths))
    assert widths[0] < 0.5 * widths[-1]


def test_ch2_stage_preisach_loop_is_asymmetric_widest_in_the_upper_half():
    """Not point-symmetric about its centre as a PI loop is: the branches' gap at 6 V is
    well above the gap at 2 V (1 Hz, 0-8 V, the last of three periods)."""
    desc = load_preset("ch2_stage_preisach")
    dt = desc.sample_time
    n = round(3.0 / dt)
    t = np.arange(n) * dt
    u = 4.0 * (1 - np.cos(2 * np.pi * t))
    x = Plant(desc).simulate(u).position_true[-round(1.0 / dt) :]
    u = u[-round(1.0 / dt) :]
    up = np.gradient(u) > 0
    order = np.argsort(u[~up])
    gap = np.interp([2.0, 6.0], u[~up][order], x[~up][order]) - np.interp([2.0, 6.0], u[up], x[up])
    assert gap[1] > 1.3 * gap[0] > 0


def test_ch3_hysteresis_travel_exceeds_the_small_signal_gain_as_the_text_implies():
    w, travel = _loop("ch3_hysteresis", 0.5, 0.0, 100.0)
    assert travel == pytest.approx(242e-6, rel=0.03)  # ~236-249 um
    assert travel > 1.2 * dc_gain(load_preset("ch3_hysteresis")) * 100.0  # 192.5 um (3.16)
    assert 0.10 <= w <= 0.15


def test_ch9_stage_matches_fig_9_4():
    w, travel = _loop("ch9_stage", 0.2, 0.0, 10.0)
    assert w == pytest.approx(0.174, abs=0.005)  # h/H = 16.5/94.9
    assert travel == pytest.approx(94.9e-6, rel=0.02)


def test_ch10_gripper_one_volt_gives_about_ten_um_and_twenty_mn():
    desc = load_preset("ch10_gripper")
    n = round(2.0 / desc.sample_time)
    sim = Plant(desc).simulate(np.full(n, 1.0))
    x, f = sim.position_true[-1], sim.force_true[-1]
    # quasi-static x = G(0) w / (1 + K_e / k_tip), F = K_e x (Fig. 10.5: ~10 um, ~20 mN)
    assert 8e-6 < x < 11e-6
    assert f == pytest.approx(2000.0 * x, rel=1e-9)
