"""Gain design and model discretisation against the book's printed numbers (ch. 4, 5, 6, 7/8)."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_ros.control import (
    ControllerModel,
    ch4_closed_loop_matrices,
    ch4_design,
    ch5_integral_gain,
    euler_arx,
    incremental_pid_coefficients,
    is_minimum_phase,
    jury_stable_quadratic,
    observer_gain,
    oidsmc_closed_loop,
    predictive_gains,
)
from piezo_ros.errors import ConfigError

T4 = 5e-4
# (4.76) in SI: 5.876e7 um/V/s^2 = 58.76 m/V/s^2
CH4 = ControllerModel.from_transfer_function(
    [58.76], [1.0, 183.7, 1.076e7], T4, u_min=-2.0, u_max=10.0
)
G_BOOK = [344418.5, 10000.0]
KI_BOOK = [20293358.5, 1.0]


def test_zoh_of_476_matches_printed_477():
    """(4.77): A = [[-0.0388, 0.0003], [-3126.6906, -0.0921]], B = [5.6729, 17075.5580] um."""
    a, b, c = CH4.state_space()
    printed_a = np.array([[-0.0388, 0.0003], [-3126.6906, -0.0921]])
    printed_b = np.array([5.6729, 17075.5580]) * 1e-6
    assert a[1, 0] == pytest.approx(printed_a[1, 0], rel=2e-3)
    assert a[0, 0] == pytest.approx(printed_a[0, 0], rel=2e-3)
    assert a[1, 1] == pytest.approx(printed_a[1, 1], rel=2e-3)
    assert a[0, 1] == pytest.approx(printed_a[0, 1], rel=4e-2)
    np.testing.assert_allclose(b, printed_b, rtol=2e-3)
    np.testing.assert_array_equal(c, [1.0, 0.0])
    # det A = exp(-183.7 T): an exact property of the ZOH
    assert np.linalg.det(a) == pytest.approx(np.exp(-183.7 * T4), rel=1e-10)


def test_ch4_design_reproduces_book_gains():
    """lambda_u = 0.2, lambda_v = 0.4, g2 = 1e4, k2 = 1.

    -> G = [344418.5, 1e4], K_I = [20293358.5, 1].
    """
    a, b, _ = CH4.state_space()
    d = ch4_design(a, b, 0.2, 0.4)
    np.testing.assert_allclose(d.g, G_BOOK, rtol=1e-4)
    np.testing.assert_allclose(d.k_i, KI_BOOK, rtol=1e-4)
    assert d.lambda_u == pytest.approx(0.2, abs=1e-12)
    assert d.lambda_v == pytest.approx(0.4, abs=1e-12)


def test_book_gains_give_eigenvalues_02_and_04():
    """The printed G, K_I realise eig(U) = {0.2, 0}, eig(V) = {0.4, 0}, eig(W) = {1, 0}."""
    a, b, _ = CH4.state_space()
    u, v, w = ch4_closed_loop_matrices(a, b, G_BOOK, KI_BOOK)
    np.testing.assert_allclose(sorted(np.linalg.eigvals(u).real), [0.0, 0.2], atol=2e-4)
    np.testing.assert_allclose(sorted(np.linalg.eigvals(v).real), [0.0, 0.4], atol=2e-4)
    np.testing.assert_allclose(sorted(np.linalg.eigvals(w).real), [0.0, 1.0], atol=1e-9)
    # Ga B = 2.878545e8 in um units
    ga = np.add(G_BOOK, KI_BOOK)
    assert ga @ b * 1e6 == pytest.approx(2.878545e8, rel=1e-5)


def test_printed_433_without_bracket_is_unstable():
    """The literal (4.33) U = I - B(GaB)^-1 Ga A has eigenvalues {1.331, 1}: why U = W A is used."""
    a, b, _ = CH4.state_space()
    ga = np.add(G_BOOK, KI_BOOK)
    u_lit = np.eye(2) - np.outer(b, ga @ a) / (ga @ b)
    eig = sorted(np.abs(np.linalg.eigvals(u_lit)))
    assert eig[-1] == pytest.approx(1.331, abs=2e-3)
    assert eig[0] == pytest.approx(1.0, abs=1e-6)


def test_mpc_first_row_matches_digest_vectors():
    """N = 12, lambda = 1e19 (um units, GaB = 2.87854e8): c_S = 0.069990, c_eps = 0.417909."""
    beta = 2.87854e8
    g1, g2 = predictive_gains(beta, 12, 1e19)
    assert beta * g1 == pytest.approx(0.069990, abs=2e-6)
    assert beta * g2 == pytest.approx(0.417909, abs=2e-6)
    # The same loop in SI: beta and lambda scale by 1e-6 and 1e-12.
    s1, s2 = predictive_gains(beta * 1e-6, 12, 1e7)
    assert beta * 1e-6 * s1 == pytest.approx(beta * g1, rel=1e-9)
    assert beta * 1e-6 * s2 == pytest.approx(beta * g2, rel=1e-9)


@pytest.mark.parametrize("n", [1, 5, 12, 20])
def test_mpc_without_weight_is_deadbeat(n):
    """lambda -> 0: c_S = c_eps = 1 for any horizon (4.68 / 8.58 limit)."""
    g1, g2 = predictive_gains(3.0, n, 0.0)
    assert 3.0 * g1 == pytest.approx(1.0, rel=1e-9)
    assert 3.0 * g2 == pytest.approx(1.0, rel=1e-9)


def test_observer_gain_places_double_pole():
    """eig(A - L C) = {-0.15, -0.15} needs L = [0.168904, -3115.364] (digest sec. 2.8 (a))."""
    a, _, c = CH4.state_space()
    l_gain = observer_gain(a, c, [-0.15, -0.15])
    assert l_gain[0] == pytest.approx(0.168904, abs=2e-6)
    assert l_gain[1] == pytest.approx(-3115.364, rel=1e-5)
    eig = np.linalg.eigvals(a - np.outer(l_gain, c))
    np.testing.assert_allclose(eig.real, [-0.15, -0.15], atol=1e-6)
    np.testing.assert_allclose(eig.imag, 0.0, atol=1e-6)


@pytest.mark.parametrize(("lam", "ki"), [(0.8, 0.25), (0.9, 0.1111111), (0.95, 0.0526316)])
def test_ch5_integral_gain_and_fixed_eigenvalue(lam, ki):
    """(5.54) K_I = G/lambda - G with G = 1; eig(A_cl) = {sampling zero -0.96691, lambda}."""
    k_i = ch5_integral_gain(1.0, lam)
    assert k_i == pytest.approx(ki, rel=1e-6)
    a, b, c = CH4.state_space()
    eig = sorted(np.linalg.eigvals(oidsmc_closed_loop(a, b, c, 1.0, k_i)).real)
    assert eig[0] == pytest.approx(-0.96691, abs=1e-5)
    assert eig[1] == pytest.approx(lam, abs=1e-9)
    # The fixed eigenvalue is the zero of the ZOH model's numerator
    assert CH4.arx_zeros()[0] == pytest.approx(-0.96691, abs=1e-5)


def test_ch5_integral_gain_rejects_unstable_choice():
    with pytest.raises(ConfigError, match="lambda_u2"):
        ch5_integral_gain(1.0, 1.2)


def test_incremental_pid_coefficients_ch8():
    """Kp = 0.001, Ki = 0.0055, Kd = 0.001 -> K1 = 0.0075, K2 = -0.003, K3 = 0.001; |z| = 0.365."""
    k1, k2, k3 = incremental_pid_coefficients(0.001, 0.0055, 0.001)
    assert (k1, k2, k3) == pytest.approx((0.0075, -0.003, 0.001))
    roots = np.roots([k1, k2, k3])
    assert np.abs(roots) == pytest.approx([0.365148, 0.365148], abs=1e-5)
    assert jury_stable_quadratic(k1, k2, k3)
    assert not jury_stable_quadratic(1.0, -2.5, 1.2)


def test_minimum_phase_check():
    assert is_minimum_phase(CH4.arx_b)  # zero at -0.967
    assert not is_minimum_phase([1.0, 1.2])  # zero at -1.2
    assert is_minimum_phase([2.0])


def test_euler_model_of_ch6_matches_digest():
    """(6.30) at T = 4 ms: x_k = 18.8995 u_k + 0.025956 x_{k-1} - 0.010352 x_{k-2} (um)."""
    alpha, b = euler_arx([1.141e8], [1.0, 126.8, 5.943e6], 0.004)
    assert b[0] == pytest.approx(18.8995, rel=1e-5)
    assert alpha[0] == pytest.approx(0.025956, rel=1e-4)
    assert alpha[1] == pytest.approx(-0.010352, rel=1e-4)
