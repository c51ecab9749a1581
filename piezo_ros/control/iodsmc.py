"""Input-output digital sliding-mode controllers on an ARX model: DSMC, IODSMC and DSMPC.

One engine, three books' laws (timing: y_k measured, u_k applied over [kT, (k+1)T), r_{k+1}
known):

* model (7.14)/(8.1) in the "+" convention:
  y_{k+1} = sum alpha_i y_{k+1-i} + sum b_j u_{k+1-j} + p_k
* one-step-delayed disturbance (7.23)/(6.7)/(11.5): p_hat_k = p_{k-1} = residual at y_k
* sliding function, written as s_{k+1} = c1 e_{k+1} + h_k:
  - PI (6.12)-(6.13), (11.2)-(11.3): s = lP e + lI xi,  c1 = lP + lI, h_k = lI xi_k
  - incremental PID (7.28)-(7.32), (8.17)-(8.21): s_k = s_{k-1} + K1 e_k + K2 e_{k-1} + K3 e_{k-2},
    c1 = K1, h_k = s_k + K2 e_k + K3 e_{k-1}
* reaching law: "delta_s_zero" s_{k+1} = s_k (6.14), (8.22);
  "s_next_zero" s_{k+1} = 0 (7.33), (11.4)
* switching (6.19), (7.49), (8.22): u_sw = -(Ks/b_1) sat(s_k / eps)  (Ks in metres)
* prediction (8.43)-(8.59), closed form:
  u_pc = -gamma1 s_k + gamma2 c1 (p_tilde_{k-1} + Ks sat(s_k))

Written as u_k = u_{k-1} + ... (7.56)/(11.9) once p_hat is substituted, so the newest applied
command is the integrator state and a switch from any controller is bumpless.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from operator import mul

import numpy as np

from piezo_ros._typing import Float1D
from piezo_ros.control._base import ControllerBase, ControllerKind, check_finite, check_positive
from piezo_ros.errors import ConfigError, ControlError

__all__ = [
    "DSMCParams",
    "DSMPCParams",
    "IODSMCParams",
    "InputOutputSMC",
    "euler_arx",
    "predictive_gains",
]

_REACHING = ("delta_s_zero", "s_next_zero")
_MODELS = ("arx", "zoh", "euler")


def euler_arx(
    num: Sequence[float], den: Sequence[float], dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """Backward-Euler second-order model of ch. 6, (6.3)-(6.6), as (alpha, b) in our timing.

    m_bar x_{k-2} + b_bar x_{k-1} + k_bar x_k = d_bar u_k  with m_bar = 1/T^2,
    b_bar = -b/T - 2/T^2, k_bar = k + b/T + 1/T^2, d_bar = d; shifted one sample so that u_k acts
    on y_{k+1} (the contract's timing).
    """
    if len(den) != 3 or len(num) != 1:
        msg = "euler model needs a second-order G(s) = d/(s^2 + b s + k)"
        raise ConfigError(msg)
    d = num[0] / den[0]
    b = den[1] / den[0]
    k = den[2] / den[0]
    mb = 1.0 / dt**2
    bb = -b / dt - 2.0 / dt**2
    kb = k + b / dt + 1.0 / dt**2
    return np.array([-bb / kb, -mb / kb]), np.array([d / kb])


def predictive_gains(beta: float, horizon: int, weight: float) -> tuple[float, float]:
    """(gamma1, gamma2) of the DSMPC/MPDTSMC first move (8.55)-(8.58), (4.62)-(4.64).

    g = first row of beta (beta^2 Lam^T Lam + w I)^-1 Lam^T, Lam = tril(ones(N, N));
    gamma1 = g . 1, gamma2 = g . [1, 2, ..., N].
    """
    if horizon < 1:
        msg = f"horizon = {horizon!r}, must be >= 1"
        raise ConfigError(msg)
    lam = np.tril(np.ones((horizon, horizon)))
    hess = beta**2 * lam.T @ lam + weight * np.eye(horizon)
    g = beta * np.linalg.solve(hess, lam.T)[0]
    return float(g.sum()), float(g @ np.arange(1, horizon + 1))


def _check_choice(name: str, value: str, allowed: Sequence[str]) -> str:
    text = str(value)
    if text not in allowed:
        msg = f"{name} = {value!r}, must be one of {', '.join(allowed)}"
        raise ConfigError(msg)
    return text


@dataclass(frozen=True, slots=True)
class DSMCParams:
    """DSMC (ch. 6 / ch. 11): PI sliding function s = lambda_p e + lambda_i xi, e = y - r.

    lambda_p, lambda_i : sliding-function weights (unitless; only their ratio matters for the
      equivalent control).  ks [m] switching gain, eps [m] boundary layer of s.
    reaching : "delta_s_zero" (ch. 6, (6.14)) or "s_next_zero" (ch. 11, (11.4)).
    model : "zoh" (exact ZOH of the continuous 2nd-order model), "euler" (book ch. 6), "arx".
    """

    lambda_p: float = 1.0
    lambda_i: float = 0.1
    ks: float = 0.0
    eps: float = 1e-6
    reaching: str = "delta_s_zero"
    model: str = "zoh"

    def __post_init__(self) -> None:
        object.__setattr__(self, "lambda_p", check_positive("lambda_p", self.lambda_p, True))
        object.__setattr__(self, "lambda_i", check_positive("lambda_i", self.lambda_i, True))
        if self.lambda_p + self.lambda_i <= 0.0:
            msg = "lambda_p + lambda_i must be > 0"
            raise ConfigError(msg)
        object.__setattr__(self, "ks", check_positive("ks", self.ks, True))
        object.__setattr__(self, "eps", check_positive("eps", self.eps))
        object.__setattr__(self, "reaching", _check_choice("reaching", self.reaching, _REACHING))
        object.__setattr__(self, "model", _check_choice("model", self.model, _MODELS))


def _check_pid_surface(p: IODSMCParams | DSMPCParams) -> None:
    """kp, ki, kd finite with K1 = kp + ki + kd != 0 (7.30); ks >= 0, eps > 0 [m] (7.49)."""
    for name in ("kp", "ki", "kd"):
        object.__setattr__(p, name, check_finite(name, getattr(p, name)))
    if p.kp + p.ki + p.kd == 0.0:
        msg = "kp + ki + kd = K1 must be non-zero"
        raise ConfigError(msg)
    object.__setattr__(p, "ks", check_positive("ks", p.ks, True))
    object.__setattr__(p, "eps", check_positive("eps", p.eps))


@dataclass(frozen=True, slots=True)
class IODSMCParams:
    """IODSMC (ch. 7 / incremental form of ch. 11): incremental PID sliding function.

    kp, ki, kd : the PID gains that define K1 = kp + ki + kd, K2 = -kp - 2 kd, K3 = kd
      (7.30)-(7.32) (unitless here: only ratios matter); ks [m], eps [m] as in (7.49), (7.55).
    """

    kp: float = 0.001
    ki: float = 0.0055
    kd: float = 0.001
    ks: float = 0.0
    eps: float = 1e-6
    reaching: str = "s_next_zero"
    model: str = "arx"

    def __post_init__(self) -> None:
        _check_pid_surface(self)
        object.__setattr__(self, "reaching", _check_choice("reaching", self.reaching, _REACHING))
        object.__setattr__(self, "model", _check_choice("model", self.model, _MODELS))


@dataclass(frozen=True, slots=True)
class DSMPCParams:
    """DSMPC (ch. 8): the ch. 8 DSMC (delta_s_zero) plus the predictive first move (8.59).

    horizon N_h >= 1, weight w [V^-2 m^2 scale: SI]; w -> inf gives plain DSMC, w = 0 deadbeat.
    """

    kp: float = 0.001
    ki: float = 0.0055
    kd: float = 0.001
    ks: float = 0.0
    eps: float = 1e-6
    horizon: int = 10
    weight: float = 0.0
    model: str = "arx"

    def __post_init__(self) -> None:
        _check_pid_surface(self)
        if int(self.horizon) != self.horizon or int(self.horizon) < 1:
            msg = f"horizon = {self.horizon!r}, must be an integer >= 1"
            raise ConfigError(msg)
        object.__setattr__(self, "horizon", int(self.horizon))
        object.__setattr__(self, "weight", check_positive("weight", self.weight, True))
        object.__setattr__(self, "model", _check_choice("model", self.model, _MODELS))


class InputOutputSMC(ControllerBase):
    """The shared engine of DSMC, IODSMC and DSMPC (see the module docstring)."""

    def __init__(
        self,
        kind: ControllerKind,
        alpha: Sequence[float] | np.ndarray,
        b: Sequence[float] | np.ndarray,
        *,
        sliding: str,
        gains: tuple[float, ...],
        ks: float,
        eps: float,
        reaching: str,
        u_min: float,
        u_max: float,
        horizon: int = 0,
        weight: float = 0.0,
    ) -> None:
        super().__init__(u_min, u_max)
        self.kind = kind
        self.alpha = np.asarray(alpha, dtype=float)
        self.b = np.asarray(b, dtype=float)
        if self.b.size < 1 or self.b[0] == 0.0:
            msg = f"{kind.value}: b_1 = {b!r} must be non-zero (the law divides by it)"
            raise ControlError(msg)
        self.n = self.alpha.size
        self.m = self.b.size
        if sliding not in ("pi", "pid"):
            msg = f"sliding = {sliding!r}, must be pi or pid"
            raise ControlError(msg)
        self.sliding = sliding
        if sliding == "pi":
            lam_p, lam_i = gains
            self.k1 = lam_p + lam_i  # lambda_A (6.16)
            self.k2 = 0.0
            self.k3 = 0.0
            self.k_int = lam_i
            self.lam_p = lam_p
        else:
            kp, ki, kd = gains
            self.k1 = kp + ki + kd  # (7.30)
            self.k2 = -kp - 2.0 * kd  # (7.31)
            self.k3 = kd  # (7.32)
            self.k_int = ki
            self.lam_p = 0.0
        if not eps > 0.0:
            msg = f"{kind.value}: eps = {eps!r}, must be > 0"
            raise ControlError(msg)
        self.ks = ks
        self.eps = eps
        self.reaching = reaching
        self.horizon = horizon
        self.weight = weight
        if horizon > 0:
            self.gamma1, self.gamma2 = predictive_gains(self.k1 * self.b[0], horizon, weight)
        else:
            self.gamma1 = self.gamma2 = 0.0
        self._al = [float(v) for v in self.alpha]
        self._bl = [float(v) for v in self.b]
        self._b1 = self._bl[0]
        self._a1 = self._al[0] if self._al else 0.0
        self._pi = sliding == "pi"
        self._delta_s = reaching == "delta_s_zero"
        self._inv_k1 = 1.0 / self.k1
        self._ks_b1 = ks / self._b1
        self._P = 0.0
        self._Q = 0.0
        self._ys = [0.0] * self.n  # y_{k-1}, ..., y_{k-n} (before sample k)
        self._us = [0.0] * self.m  # u_{k-1}, ..., u_{k-m}
        self._xi = 0.0  # PI: sum of e; PID: s_k itself
        self._s = 0.0
        self._e1 = 0.0
        self._e2 = 0.0
        self._p_prev = 0.0
        self._pending: tuple[float, float, float, float, float] | None = None

    def linear_polynomials(self) -> tuple[Float1D, Float1D]:
        """(P_u, P_y), coefficients of q^0, q^1, ... (q = z^-1): P_u(q) u_k + P_y(q) y_k = 0.

        The law as a linear controller for r = 0 (e = y), so that a latency design can place
        the closed-loop poles of the linear model (control/delay.py).  With alpha(q) =
        alpha_1 + alpha_2 q + ..., beta(q) = b_1 + b_2 q + ..., A = 1 - q alpha: the disturbance
        estimate (7.23) is p_hat = A y - q beta u and the prediction of y_{k+1} alpha y + beta u
        + p_hat is set to r_{k+1} + e_next (7.36), so (1 - q) beta u + (alpha + A) y = e_next
        + b_1 u_pc, times (1 - q) to clear the integrator of xi or s ((6.13), (7.29)).  The
        switching term (7.49) is left out (bounded, and a constant outside its layer), the
        predictive move (8.59) kept; anti-windup inactive.  A factor (1 - q) common to both
        (no second integrator) is divided out.
        """
        poly = np.polynomial.polynomial
        one_q = np.array([1.0, -1.0])
        beta = self.b.copy()
        a_q = poly.polysub([1.0], poly.polymulx(self.alpha))
        if self._pi:
            n_s = poly.polyadd(self.lam_p * one_q, [self.k_int])  # (1 - q) s, (6.12)-(6.13)
            n_h = np.array([self.k_int])  # (1 - q) h
        else:
            n_s = np.array([self.k1, self.k2, self.k3])  # (1 - q) s, (7.29)
            n_h = poly.polyadd(n_s, poly.polymul(one_q, [self.k2, self.k3]))  # (7.34)
        target = n_s if self._delta_s else np.zeros(1)  # (6.14) / (7.33)
        n_next = poly.polysub(target, n_h) / self.k1  # (1 - q) e_next
        b1 = self._b1
        c_p = self.gamma2 * self.k1  # (8.59): -gamma1 s + gamma2 K1 (p_hat_{k-1} - p_hat_k)
        one_q2 = poly.polymul(one_q, one_q)
        p_u = poly.polymul(poly.polymul(one_q2, beta), [1.0, -c_p * b1])
        p_y = poly.polymul(one_q, poly.polyadd(self.alpha, a_q))
        p_y = poly.polysub(p_y, n_next)
        p_y = poly.polyadd(p_y, b1 * self.gamma1 * n_s)
        p_y = poly.polyadd(p_y, b1 * c_p * poly.polymul(one_q2, a_q))
        if abs(poly.polyval(1.0, p_y)) <= 1e-12 * float(np.max(np.abs(p_y))):
            p_u = poly.polydiv(p_u, one_q)[0]
            p_y = poly.polydiv(p_y, one_q)[0]
        return np.asarray(p_u, dtype=float), np.asarray(p_y, dtype=float)

    # -- helpers ------------------------------------------------------------------------
    # The sums over past samples are formed once the command is known (in _commit), so that
    # _compute - the latency between measurement and command - is O(1):
    #   P_k = sum_i alpha_i y_{k-i} + sum_j b_j u_{k-j}          p_hat_k = y_k - P_k   (7.23)
    #   Q_k = sum_{i>=2} alpha_i y_{k+1-i} + sum_{j>=2} b_j u_{k+1-j}
    #   x0_k = alpha_1 y_k + Q_k + p_hat_k  (prediction of y_{k+1} without b_1 u_k, (7.36))
    def _sums(self) -> None:
        ys, us, al, bl = self._ys, self._us, self._al, self._bl
        # ys = [y_{k-1}, y_{k-2}, ...] and us = [u_{k-1}, u_{k-2}, ...] for the coming sample k
        self._P = sum(map(mul, al, ys)) + sum(map(mul, bl, us))
        self._Q = sum(map(mul, al[1:], ys)) + sum(map(mul, bl[1:], us))

    def _reseed(self, y: float, u_last: float) -> None:
        self._ys = [y] * self.n
        self._us = [u_last] * self.m
        self._xi = 0.0
        self._s = 0.0
        self._e1 = 0.0
        self._e2 = 0.0
        self._sums()
        self._p_prev = y - self._P

    # -- one sample ---------------------------------------------------------------------
    def _compute(
        self, r: float, y: float, r_next: float
    ) -> tuple[float, float, float, float, float]:
        p_hat = y - self._P  # (7.23), (11.5)
        e = y - r
        # Conditional integration (anti-windup): e > 0 asks for less command.
        integrate = self._integrate_allowed(-e)
        if self._pi:
            xi = self._xi + e if integrate else self._xi  # (6.13), (11.3)
            s = self.lam_p * e + self.k_int * xi  # (6.12), (11.2)
            h = self.k_int * xi  # s_{k+1} = c1 e_{k+1} + h
        else:
            de = self.k1 * e + self.k2 * self._e1 + self.k3 * self._e2
            if not integrate:
                de -= self.k_int * e
            s = self._s + de  # (7.29)
            xi = s
            h = s + self.k2 * e + self.k3 * self._e1  # (7.34)
        e_next = ((s if self._delta_s else 0.0) - h) * self._inv_k1
        x0 = self._a1 * y + self._Q + p_hat  # (7.36)
        b1 = self._b1
        u_eq = (r_next + e_next - x0) / b1
        eps = self.eps
        sw = s / eps
        if sw > 1.0:
            sw = 1.0
        elif sw < -1.0:
            sw = -1.0
        u_sw = -self._ks_b1 * sw  # (7.49), (7.55)
        if self.horizon > 0:
            p_tilde_prev = self._p_prev - p_hat  # p~_{k-1} = p_{k-2} - p_{k-1}
            q = p_tilde_prev + self.ks * sw
            u_sw += -self.gamma1 * s + self.gamma2 * self.k1 * q  # (8.58)-(8.59), closed form
        self._pending = (y, xi, s, e, p_hat)
        return u_eq + u_sw, s, u_eq, u_sw, p_hat

    def _commit(self, u: float) -> None:
        y, xi, s, e, p_hat = self._pending  # type: ignore[misc]
        ys = self._ys
        ys.insert(0, y)
        ys.pop()
        us = self._us
        us.insert(0, u)
        us.pop()
        self._xi = xi
        self._s = s
        self._e2 = self._e1
        self._e1 = e
        self._p_prev = p_hat
        self._sums()
