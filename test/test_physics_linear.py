"""Linear part: exact ZOH against closed forms and scipy.signal (lsim, dlsim, freqresp)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from piezo_ros.physics import (
    Amplifier,
    LinearDynamics,
    Mode,
    Plant,
    PlantDescription,
    Sensor,
    dc_gain,
    linear_model,
    zoh,
)
from piezo_ros.physics.linear import ss_to_tf

# book eq. (4.76) in SI per command volt (digest ch. 4-5 sec. 1.4)
NUM_476 = (58.76,)
DEN_476 = (1.0, 183.7, 1.076e7)
T_476 = 5e-4


def _plant(dynamics: LinearDynamics, T: float = T_476, gain: float = 1.0) -> Plant:
    desc = PlantDescription(
        name="lin",
        sample_time=T,
        amplifier=Amplifier(v_min=-1e3, v_max=1e3, gain=gain),
        dynamics=dynamics,
        sensor=Sensor(),
    )
    return Plant(desc)


@pytest.mark.parametrize("T", [1e-4, 5e-4, 0.01, 1.0])
def test_zoh_double_integrator_matches_closed_form(T: float) -> None:
    """x'' = u: Ad = [[1, T], [0, 1]], Bd = [T^2/2, T] (python-control's discrete_test)."""
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    ad, bd = zoh(a, b, T)
    np.testing.assert_allclose(ad, [[1.0, T], [0.0, 1.0]], rtol=1e-14, atol=1e-300)
    np.testing.assert_allclose(bd[:, 0], [T * T / 2.0, T], rtol=1e-14)


def test_zoh_first_order_matches_closed_form() -> None:
    """x' = -x/tau + u/tau: Ad = exp(-T/tau), Bd = 1 - exp(-T/tau)."""
    tau, T = 0.013, 0.004
    ad, bd = zoh(np.array([[-1.0 / tau]]), np.array([[1.0 / tau]]), T)
    assert ad[0, 0] == pytest.approx(math.exp(-T / tau), rel=1e-14)
    assert bd[0, 0] == pytest.approx(1.0 - math.exp(-T / tau), rel=1e-13)


def test_book_476_discrete_matrices_match_printed_values() -> None:
    """(4.77): exact ZOH of (4.76) in um, gives G(z) = (5.67316 z + 5.48544)/(z^2 + 0.131096 z +
    0.912242)."""
    plant = _plant(LinearDynamics(num=NUM_476, den=DEN_476))
    blk = plant._lin.blocks[0]
    num_um = blk.num * 1e6
    np.testing.assert_allclose(num_um, [0.0, 5.67316, 5.48544], rtol=2e-6, atol=1e-12)
    np.testing.assert_allclose(blk.den, [1.0, 0.131096, 0.912242], rtol=5e-6)
    # det A = exp(-183.7 T) (digest), independent of the realisation
    assert np.linalg.det(blk.ad) == pytest.approx(math.exp(-183.7 * T_476), rel=1e-12)


def test_markov_tf_matches_scipy_ss2tf_on_a_well_scaled_system(rng: np.random.Generator) -> None:
    """ss_to_tf (Markov parameters) == scipy.signal.ss2tf where the latter is accurate."""
    ad = np.array([[0.5, 0.2, 0.0], [-0.1, 0.7, 0.3], [0.0, 0.05, 0.2]])
    bd = rng.normal(size=(3, 1))
    c = rng.normal(size=(1, 3))
    num, den = ss_to_tf(ad, bd, c)
    num_s, den_s = signal.ss2tf(ad, bd, c, np.zeros((1, 1)))
    np.testing.assert_allclose(den, den_s, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(num, num_s[0], rtol=1e-10, atol=1e-13)


def test_step_response_matches_scipy_lsim_with_held_input() -> None:
    """Plant (no hysteresis) == scipy.signal.lsim of G(s) with a piecewise-constant input."""
    plant = _plant(LinearDynamics(num=NUM_476, den=DEN_476))
    n = 400
    u = np.ones(n)
    u[200:] = 0.3
    res = plant.simulate(u)
    t = np.arange(n) * T_476
    _, y_ref, _ = signal.lsim((NUM_476, DEN_476), u, t, interp=False)
    scale = float(np.max(np.abs(y_ref)))
    np.testing.assert_allclose(res.position_true, y_ref, rtol=0, atol=1e-9 * scale)


def test_modes_sum_matches_dlsim_of_scipy_zoh() -> None:
    """Two modes: response == sum of scipy dlsim of cont2discrete(zoh) of each mode."""
    modes = (
        Mode(dc_gain=1e-6, natural_frequency=244.0, damping_ratio=0.05),
        Mode(dc_gain=2e-7, natural_frequency=900.0, damping_ratio=0.02),
    )
    T = 2.5e-4
    plant = _plant(LinearDynamics(modes=modes), T=T)
    rng = np.random.default_rng(3)
    u = rng.uniform(-1, 1, 3000)
    res = plant.simulate(u)
    y_ref = np.zeros_like(u)
    for m in modes:
        wn = 2 * math.pi * m.natural_frequency
        ss = signal.tf2ss([m.dc_gain * wn**2], [1, 2 * m.damping_ratio * wn, wn**2])
        ad, bd, cd, dd, _ = signal.cont2discrete(ss, T, method="zoh")
        _, y, _ = signal.dlsim((ad, bd, cd, dd, T), u)
        y_ref += y[:, 0]
    np.testing.assert_allclose(res.position_true, y_ref, rtol=0, atol=1e-10 * np.max(np.abs(y_ref)))


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")  # dfreqresp's ss -> tf
@pytest.mark.parametrize("f", [2.0, 50.0, 300.0, 522.0, 800.0])
def test_sine_steady_state_matches_discrete_freqresp(f: float) -> None:
    """Steady-state gain/phase of a sampled sine == scipy dfreqresp of the ZOH model of G(s)."""
    plant = _plant(LinearDynamics(num=NUM_476, den=DEN_476))
    t = np.arange(int(0.4 / T_476)) * T_476
    u = np.sin(2 * math.pi * f * t)
    y = plant.simulate(u).position_true
    tail = slice(len(t) // 2, None)  # transient decays with exp(-91.85 t): < 1e-7 after 0.2 s
    basis = np.column_stack([np.sin(2 * math.pi * f * t[tail]), np.cos(2 * math.pi * f * t[tail])])
    coef, *_ = np.linalg.lstsq(basis, y[tail], rcond=None)
    measured = complex(coef[0], coef[1])  # y = Re(H e^{jwt}) / j-convention: H = a + j b
    ad, bd, cd, dd, _ = signal.cont2discrete(signal.tf2ss(NUM_476, DEN_476), T_476, method="zoh")
    _, h = signal.dfreqresp((ad, bd, cd, dd, T_476), w=[2 * math.pi * f * T_476])
    assert abs(measured - h[0]) <= 1e-6 * abs(h[0])
    # and, far below Nyquist, close to the continuous G(jw) times the ZOH half-sample delay
    if f <= 50.0:
        _, hc = signal.freqresp((NUM_476, DEN_476), w=[2 * math.pi * f])
        zoh_lag = np.exp(-1j * math.pi * f * T_476)
        assert abs(measured - hc[0] * zoh_lag) <= 2e-3 * abs(hc[0])


def test_dc_gain_and_linear_model_include_the_amplifier_gain() -> None:
    """dc_gain = gain x G(0); linear_model(desc) is that transfer function (book 5.461 um/V)."""
    plant = _plant(LinearDynamics(num=(5.876,), den=DEN_476), gain=10.0)
    assert dc_gain(plant.desc) == pytest.approx(5.876e1 / 1.076e7, rel=1e-12)
    assert dc_gain(plant.desc) == pytest.approx(5.46097e-6, rel=1e-5)
    num, den = linear_model(plant.desc)
    np.testing.assert_allclose(num, NUM_476, rtol=1e-12)
    np.testing.assert_allclose(den, DEN_476, rtol=1e-12)
    # a long constant command settles at the DC gain
    res = plant.simulate(np.full(4000, 2.0))
    assert res.position_true[-1] == pytest.approx(2.0 * dc_gain(plant.desc), rel=1e-9)


def test_linear_model_of_modes_is_their_sum() -> None:
    """linear_model of two modes evaluated at s = j w equals the sum of the two mode TFs."""
    modes = (
        Mode(dc_gain=1e-6, natural_frequency=100.0, damping_ratio=0.1),
        Mode(dc_gain=-3e-7, natural_frequency=700.0, damping_ratio=0.2),
    )
    desc = _plant(LinearDynamics(modes=modes)).desc
    num, den = linear_model(desc)
    s = 1j * 2 * math.pi * 333.0
    ref = sum(np.polyval(n, s) / np.polyval(d, s) for n, d in (m.tf() for m in modes))
    assert np.polyval(num, s) / np.polyval(den, s) == pytest.approx(ref, rel=1e-12)
    assert dc_gain(desc) == pytest.approx(7e-7, rel=1e-12)
