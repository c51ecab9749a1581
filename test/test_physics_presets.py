"""Presets against the book's numbers (Xu & Tan 2016): DC gains, modes, hysteresis, noise."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from piezo_ros.physics import (
    BoucWen,
    Plant,
    dc_gain,
    hysteresis_loop_width,
    linear_model,
    load_preset,
)


def _open_loop(name: str, f: float, lo: float, hi: float, periods: int = 2, **changes):
    """True position over the last period of a (lo..hi) V cosine at f Hz, from rest."""
    desc = load_preset(name)
    if changes:
        desc = dataclasses.replace(desc, **changes)
    T = desc.sample_time
    n_per = round(1.0 / (f * T))
    t = np.arange(periods * n_per) * T
    u = (lo + hi) / 2 - (hi - lo) / 2 * np.cos(2 * math.pi * f * t)
    y = Plant(desc).simulate(u).position_true
    return u[-n_per:], y[-n_per:]


def _mode(desc) -> tuple[float, float]:
    """(natural frequency [Hz], damping ratio) of the dominant (lowest) pole pair."""
    _, den = linear_model(desc)
    p = min((r for r in np.roots(den) if r.imag > 0), key=abs)
    return abs(p) / (2 * math.pi), -p.real / abs(p)


def test_loop_width_metric_on_a_synthetic_loop() -> None:
    """Branches u -+ a sin(pi u / 10) over 0..10: h/H = 2a / 10 exactly (independent loop)."""
    a = 0.7
    th = np.linspace(0, 4 * math.pi, 4001)
    u = 5 - 5 * np.cos(th)
    rising = np.sin(th) > 0
    y = np.where(rising, u - a * np.sin(math.pi * u / 10), u + a * np.sin(math.pi * u / 10))
    assert hysteresis_loop_width(u, y) == pytest.approx(2 * a / 10, rel=1e-4)
    assert hysteresis_loop_width(u, u) == pytest.approx(0.0, abs=1e-12)


def test_ch4_stage_has_the_books_hysteresis_at_05hz_10v() -> None:
    """Fig. 4.2: h/H = 11.3 / 78.4 = 14.4 % for the 0.5 Hz, 0-10 V sine (+- 1 %)."""
    u, y = _open_loop("ch4_stage", 0.5, 0.0, 10.0)
    width = hysteresis_loop_width(u, y)
    assert width == pytest.approx(11.3 / 78.4, abs=0.01)
    assert 0.134 <= width <= 0.154


def test_ch4_stage_linear_part_is_eq_476() -> None:
    """(4.76): DC 5.461 um/V, first mode 522.07 Hz, zeta 0.0280; 2 kHz; gain 10, -2..10 V."""
    desc = load_preset("ch4_stage")
    assert dc_gain(desc) == pytest.approx(5.46097e-6, rel=1e-5)
    fn, zeta = _mode(desc)
    assert fn == pytest.approx(522.07, rel=1e-4)
    assert zeta == pytest.approx(0.028001, rel=1e-4)
    assert desc.sample_time == 0.5e-3
    amp = desc.amplifier
    assert (amp.gain, amp.v_min, amp.v_max) == (10.0, -2.0, 10.0)
    assert isinstance(desc.hysteresis, BoucWen)


def test_ch3_bimorph_is_eq_316_with_the_books_bouc_wen() -> None:
    """(3.16): DC 1.925 um/V, wn = 2545.0 rad/s (405 Hz), zeta 3.6287e-4; BW values of sec. 3.4."""
    desc = load_preset("ch3_bimorph")
    assert dc_gain(desc) == pytest.approx(1.247e7 / 6.477e6 * 1e-6, rel=1e-9)
    fn, zeta = _mode(desc)
    assert 2 * math.pi * fn == pytest.approx(2545.0, rel=1e-4)
    assert zeta == pytest.approx(3.6287e-4, rel=1e-3)
    hyst = desc.hysteresis
    assert isinstance(hyst, BoucWen)
    assert (hyst.alpha, hyst.beta, hyst.gamma) == (0.1947, 3.3626, -2.8526)
    assert desc.sample_time == 0.004
    # the book's identified BW is nearly linear (digest: "do not use for 10-15 %")
    u, y = _open_loop("ch3_bimorph", 0.5, 0.0, 100.0)
    assert hysteresis_loop_width(u, y) < 0.03


def test_ch6_bimorph_is_eq_630() -> None:
    """(6.30): DC 19.20 um/V, 388.0 Hz, zeta 0.0260, T = 0.004 s."""
    desc = load_preset("ch6_bimorph")
    assert dc_gain(desc) == pytest.approx(19.20e-6, rel=1e-3)
    fn, zeta = _mode(desc)
    assert fn == pytest.approx(388.0, rel=1e-3)
    assert zeta == pytest.approx(0.0260, rel=1e-2)
    assert desc.sample_time == 0.004
    u, y = _open_loop("ch6_bimorph", 1.0, 0.0, 2.0)
    assert 0.10 <= hysteresis_loop_width(u, y) <= 0.15  # ch. 1: 10-15 % of travel


def test_ch7_stage_hysteresis_and_range() -> None:
    """Ch. 7: open-loop h/H 14.1 % at 1 Hz; 138 um per tip at 0-10 V; 4th order; 0.34 um 3 sigma."""
    desc = load_preset("ch7_stage")
    u, y = _open_loop("ch7_stage", 1.0, 0.0, 10.0)
    assert hysteresis_loop_width(u, y) == pytest.approx(0.141, abs=0.01)
    u, y = _open_loop("ch7_stage", 0.5, 0.0, 10.0)
    assert np.ptp(y) == pytest.approx(138e-6, rel=0.03)
    _, den = linear_model(desc)
    assert len(den) - 1 == 4
    assert 3 * desc.sensor.noise_std == pytest.approx(0.34e-6, rel=1e-3)


def test_ch11_gripper_range_hysteresis_sensors_and_contact() -> None:
    """Ch. 11: 276 um gripping range (2 x 138) at 0.5 Hz, 0-10 V without the wire; 2 kHz; noise."""
    desc = load_preset("ch11_gripper")
    u, y = _open_loop("ch11_gripper", 0.5, 0.0, 10.0, contact=None)
    assert 2 * np.ptp(y) == pytest.approx(276e-6, rel=0.03)
    assert hysteresis_loop_width(u, y) == pytest.approx(0.141, abs=0.01)
    assert desc.sample_time == 0.5e-3
    assert 3 * desc.sensor.noise_std == pytest.approx(0.345e-6, rel=1e-3)
    assert desc.sensor.offset == pytest.approx(-0.016e-6)
    assert 3 * desc.force_sensor.noise_std == pytest.approx(1.501e-3, rel=1e-3)
    assert desc.contact is not None and desc.creep is not None
    # with the wire: the tip stops near the contact point and a grasp force of tens of mN builds
    u, y = _open_loop("ch11_gripper", 0.5, 0.0, 10.0)
    assert np.max(y) < desc.contact.object_position + 15e-6
    ramp = np.minimum(np.arange(10000) / 1000.0, 5.0)  # 0 -> 5 V in 2.5 s, then held 2.5 s
    res = Plant(desc).simulate(ramp)
    free = Plant(dataclasses.replace(desc, contact=None)).simulate(ramp).position_true
    ct = desc.contact
    k_series = ct.stiffness * ct.tip_stiffness / (ct.stiffness + ct.tip_stiffness)
    assert res.force_true[-1] == pytest.approx(k_series * (free[-1] - ct.object_position), rel=2e-3)
    assert 0.005 < res.force_true[-1] < 0.030  # the book grasps at f_grip = 20 mN
