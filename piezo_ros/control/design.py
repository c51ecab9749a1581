"""Gain design from closed-loop eigenvalues (the book's procedure) and the checks that go with it.

* ch. 4: PI state sliding function S = G E + K_I xi; assign the free eigenvalues lambda_u of
  U = W A (4.33, corrected) and lambda_v of V = B (Ga B)^-1 K_I (4.34) -> G, K_I  (4.78)
* ch. 5: output-integral sliding function, lambda_u2 = G / Omega (5.53)
  -> K_I = G/lambda_u2 - G (5.54)
* observers: Ackermann placement of eig(A - L C) (4.74), (5.46)
* ch. 7/8: PID gains -> K1, K2, K3 (7.30)-(7.32) with the Jury test of K1 z^2 + K2 z + K3
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from piezo_ros._typing import Float1D, Float2D
from piezo_ros.errors import ConfigError, ModelError

__all__ = [
    "StateSlidingDesign",
    "ch4_closed_loop_matrices",
    "ch4_design",
    "ch5_integral_gain",
    "incremental_pid_coefficients",
    "is_minimum_phase",
    "jury_stable_quadratic",
    "latency_filter",
    "observer_gain",
    "oidsmc_closed_loop",
]


@dataclass(frozen=True, slots=True)
class StateSlidingDesign:
    """Result of the ch. 4 design: the gains and the eigenvalues they realise."""

    g: Float1D
    k_i: Float1D
    lambda_u: float
    lambda_v: float

    @property
    def ga(self) -> Float1D:
        """Ga = G + K_I (4.28)."""
        return self.g + self.k_i


def ch4_closed_loop_matrices(
    a: Float2D, b: Float1D, g: Sequence[float] | Float1D, k_i: Sequence[float] | Float1D
) -> tuple[Float2D, Float2D, Float2D]:
    """U, V, W of (4.32)-(4.35), with the corrected U = W A (the printed bracket was lost)."""
    g_a = np.asarray(g, float) + np.asarray(k_i, float)
    gab = float(g_a @ b)
    if gab == 0.0:
        msg = "Ga B = 0: the sliding function cannot be inverted (4.27)"
        raise ModelError(msg)
    w = np.eye(b.size) - np.outer(b, g_a) / gab  # (4.35)
    u = w @ a  # (4.33) corrected: U = W A
    v = np.outer(b, np.asarray(k_i, float)) / gab  # (4.34)
    return u, v, w


def ch4_design(
    a: Float2D, b: Float1D, lambda_u: float, lambda_v: float, g2: float = 10000.0, k2: float = 1.0
) -> StateSlidingDesign:
    """The ch. 4 recipe: free eigenvalues lambda_u of U and lambda_v of V -> G, K_I.

    lambda_u = trace(U) depends only on r = rho1/rho2 (4.78); solve it for r, set
    rho2 = g2 + k2, rho1 = r rho2, then lambda_v = (k1 b1 + k2 b2)/(Ga B) gives k1.
    Book values (T = 0.5 ms, lambda_u = 0.2, lambda_v = 0.4, g2 = 1e4, k2 = 1):
    G = [344418.5, 10000], K_I = [20293358.5, 1].
    """
    if a.shape != (2, 2) or b.size != 2:
        msg = "ch4_design needs a second-order (2x2) model"
        raise ModelError(msg)
    a11, a12, a21, a22 = a[0, 0], a[0, 1], a[1, 0], a[1, 1]
    b1, b2 = float(b[0]), float(b[1])
    p = a22 * b1 - a12 * b2
    q = a11 * b2 - a21 * b1
    den = lambda_u * b1 - p
    if den == 0.0:
        msg = f"lambda_u = {lambda_u!r} cannot be assigned with this model"
        raise ConfigError(msg)
    r = (q - lambda_u * b2) / den  # lambda_u(r) = (p r + q)/(b1 r + b2)
    rho2 = g2 + k2
    rho1 = r * rho2
    gab = rho1 * b1 + rho2 * b2
    k1 = (lambda_v * gab - k2 * b2) / b1  # lambda_v = (k1 b1 + k2 b2)/(Ga B)
    g1 = rho1 - k1
    g = np.array([g1, g2])
    k_i = np.array([k1, k2])
    u, v, _ = ch4_closed_loop_matrices(a, b, g, k_i)
    return StateSlidingDesign(
        g=g, k_i=k_i, lambda_u=float(np.trace(u)), lambda_v=float(np.trace(v))
    )


def ch5_integral_gain(g: float, lambda_u2: float) -> float:
    """K_I = G/lambda_u2 - G (5.54), from the free closed-loop eigenvalue lambda_u2 = G/Omega."""
    if not 0.0 < lambda_u2 < 1.0:
        msg = f"lambda_u2 = {lambda_u2!r}, must be in (0, 1) for a stable, integrating loop"
        raise ConfigError(msg)
    return g / lambda_u2 - g


def oidsmc_closed_loop(a: Float2D, b: Float1D, c: Float1D, g: float, k_i: float) -> Float2D:
    """A_cl of the OIDSMC loop (5.17)-(5.20): [I - B (CB)^-1 C] A + (G/Omega) B (CB)^-1 C.

    Its eigenvalues are the sampling zero of G(z) (fixed) and G/Omega (5.53).
    """
    cb = float(c @ b)
    om = g + k_i
    proj = np.outer(b, c) / cb
    return (np.eye(b.size) - proj) @ a + (g / om) * proj


def observer_gain(a: Float2D, c: Float1D, poles: Sequence[float]) -> Float1D:
    """L with eig(A - L C) = poles (Ackermann on the dual); repeated real poles allowed."""
    n = a.shape[0]
    if len(poles) != n:
        msg = f"observer poles {list(poles)!r}: need {n} poles"
        raise ConfigError(msg)
    for p in poles:
        if not abs(p) < 1.0:
            msg = f"observer pole {p!r} must lie inside the unit circle"
            raise ConfigError(msg)
    obs = np.vstack([c @ np.linalg.matrix_power(a, i) for i in range(n)])
    if abs(np.linalg.det(obs)) < 1e-300:
        msg = "the model is not observable from the position"
        raise ModelError(msg)
    coeffs = np.real(np.poly(np.asarray(poles, dtype=complex)))
    phi = sum(coeffs[i] * np.linalg.matrix_power(a, n - i) for i in range(n + 1))
    e_n = np.zeros(n)
    e_n[-1] = 1.0
    return np.asarray(phi @ np.linalg.solve(obs, e_n), dtype=float)


def incremental_pid_coefficients(kp: float, ki: float, kd: float) -> tuple[float, float, float]:
    """K1 = Kp + Ki + Kd, K2 = -Kp - 2 Kd, K3 = Kd  (7.30)-(7.32), (8.19)-(8.21)."""
    return kp + ki + kd, -kp - 2.0 * kd, kd


def jury_stable_quadratic(k1: float, k2: float, k3: float) -> bool:
    """Roots of K1 z^2 + K2 z + K3 inside the unit circle (Jury), stronger than (8.36)-(8.37)."""
    if k1 == 0.0:
        return False
    a1, a2 = k2 / k1, k3 / k1
    return abs(a2) < 1.0 and abs(a1) < 1.0 + a2


def is_minimum_phase(b: Sequence[float]) -> bool:
    """All zeros of b_1 z^{m-1} + ... + b_m strictly inside the unit circle (ch. 7: required)."""
    coeffs = np.trim_zeros(np.asarray(b, dtype=float), "b")
    if coeffs.size <= 1:
        return True
    return bool(np.all(np.abs(np.roots(coeffs)) < 1.0))


def latency_filter(
    lead: int,
    nyquist_order: int = 1,
    taps: int | None = None,
    modes: Sequence[float] = (),
) -> tuple[float, ...]:
    """FIR taps F_0, F_1, ... (newest first) of the filtered Smith predictor (control/delay.py).

    F(q) = sum_i F_i q^i (q = z^-1) with F(1) = 1 (unity DC gain: no steady-state error), a
    zero of order ``nyquist_order`` at z = -1 (the Nyquist-rate model mismatch is not fed back)
    and, for ``lead`` > 0, a ramp lead of ``lead`` samples (-sum_i i F_i = lead: a smooth
    disturbance is predicted across the latency).  For each angular frequency w in ``modes``
    [rad/sample, in (0, pi)] F(e^{jw}) = e^{jw lead}: a sinusoid at w (a plant mode's ringing)
    is predicted ``lead`` samples ahead exactly.  ``taps`` None: the shortest such filter
    (lead 0, order 1: (0.5, 0.5); lead 1, order 1: (1.25, 0.5, -0.75)); ``taps = n``: the one of
    n taps with the least noise gain sum F_i^2 (minimum-norm solution of the constraints).
    """
    if int(lead) != lead or lead < 0:
        msg = f"lead = {lead!r}, must be an integer >= 0"
        raise ConfigError(msg)
    if int(nyquist_order) != nyquist_order or nyquist_order < 0:
        msg = f"nyquist_order = {nyquist_order!r}, must be an integer >= 0"
        raise ConfigError(msg)
    for w in modes:
        if not 0.0 < w < np.pi:
            msg = f"mode {w!r} rad/sample, must lie in (0, pi)"
            raise ConfigError(msg)
    shortest = 1 + int(nyquist_order) + (1 if lead else 0) + 2 * len(modes)
    n = shortest if taps is None else int(taps)
    if n < shortest:
        msg = f"taps = {taps!r}: the constraints need at least {shortest}"
        raise ConfigError(msg)
    i = np.arange(n, dtype=float)
    rows = [np.ones(n)]
    rhs = [1.0]
    for j in range(int(nyquist_order)):
        rows.append(i**j * (-1.0) ** i)
        rhs.append(0.0)
    if lead:
        rows.append(-i)
        rhs.append(float(lead))
    for w in modes:  # sum_i F_i e^{-jwi} = e^{jw lead}, real and imaginary parts
        rows.extend((np.cos(w * i), -np.sin(w * i)))
        rhs.extend((float(np.cos(w * lead)), float(np.sin(w * lead))))
    a = np.vstack(rows)
    coef = a.T @ np.linalg.solve(a @ a.T, np.asarray(rhs))  # minimum norm (exact if square)
    return tuple(float(v) for v in coef)
