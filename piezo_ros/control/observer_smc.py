"""Observer-based discrete-time sliding-mode controllers of ch. 4 and ch. 5.

* MPDTSMC / DTSMC (ch. 4): full-state error E = X_hat - X_d, PI sliding function
  S = G E + K_I xi (4.22)-(4.24), equivalent control (4.27) with d_hat_k = d_{k-1} (4.29),
  then either the switching term -(GaB)^-1 Ga Ks sat(S/delta) (4.38), (4.47) [DTSMC] or the
  model-predictive first move (4.62)-(4.65) [MPDTSMC]; Luenberger observer (4.71)-(4.74).
* MPOIDSMC / OIDSMC (ch. 5): output error E = y - r, S = G E + K_I xi (5.8)-(5.11), equivalent
  control (5.16), predictive term (5.37) [MPOIDSMC]; second-order discrete sliding-mode observer
  (5.43)-(5.44).

The one-step-delayed disturbance inside the observers uses the matched, output-based form
f_{k-1} = B (CB)^-1 (y_k - C A X_hat_{k-1} - CB u_{k-1}) (digest ch. 4-5, sec. 2.8 (ii)): the
recursive state-difference form is unstable with the placed gains.  All units SI.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from piezo_ros.control._base import (
    ControllerBase,
    ControllerKind,
    check_finite,
    check_positive,
    sat,
)
from piezo_ros.control.design import observer_gain
from piezo_ros.control.iodsmc import predictive_gains
from piezo_ros.errors import ConfigError, ControlError

__all__ = [
    "MPDTSMCParams",
    "MPOIDSMCParams",
    "OutputIntegralSMC",
    "StateSMC",
]


def _vec(name: str, value: Sequence[float], n: int) -> tuple[float, ...]:
    try:
        out = tuple(check_finite(name, v) for v in value)
    except TypeError:
        msg = f"{name} = {value!r}, must be a list of {n} numbers"
        raise ConfigError(msg) from None
    if len(out) != n:
        msg = f"{name} = {value!r}, must have {n} elements"
        raise ConfigError(msg)
    return out


@dataclass(frozen=True, slots=True)
class MPDTSMCParams:
    """Ch. 4 gains in SI (position m, velocity m/s; G and K_I are unit-free).

    g, k_i : sliding-function rows (book: [344418.5, 10000], [20293358.5, 1]).
    predictive : True = MPDTSMC (4.65), False = DTSMC (4.38).
    horizon, weight : N and lambda of (4.60); book N = 12, lambda = 1e19 in um -> 1e7 in SI.
    ks [m, m/s], delta : DTSMC switching gain and boundary layer (book [1, 50] um, 1e8 -> 100 SI).
    observer_poles : eig(A - L C), book (-0.15, -0.15) "as designed" (digest sec. 2.8 (a)).
    """

    g: tuple[float, ...] = (344418.5, 10000.0)
    k_i: tuple[float, ...] = (20293358.5, 1.0)
    predictive: bool = True
    horizon: int = 12
    weight: float = 1.0e7
    ks: tuple[float, ...] = (1.0e-6, 50.0e-6)
    delta: float = 100.0
    observer_poles: tuple[float, ...] = (-0.15, -0.15)

    def __post_init__(self) -> None:
        object.__setattr__(self, "g", _vec("g", self.g, 2))
        object.__setattr__(self, "k_i", _vec("k_i", self.k_i, 2))
        object.__setattr__(self, "ks", _vec("ks", self.ks, 2))
        object.__setattr__(self, "observer_poles", _vec("observer_poles", self.observer_poles, 2))
        object.__setattr__(self, "predictive", bool(self.predictive))
        if int(self.horizon) != self.horizon or int(self.horizon) < 1:
            msg = f"horizon = {self.horizon!r}, must be an integer >= 1"
            raise ConfigError(msg)
        object.__setattr__(self, "horizon", int(self.horizon))
        object.__setattr__(self, "weight", check_positive("weight", self.weight, True))
        object.__setattr__(self, "delta", check_positive("delta", self.delta))


@dataclass(frozen=True, slots=True)
class MPOIDSMCParams:
    """Ch. 5 gains (unit-free G, K_I; SI elsewhere).

    g, k_i : output-integral sliding function; book G = 1, K_I = G/lambda_u2 - G (5.54).
    predictive : True = MPOIDSMC (5.38), False = OIDSMC (5.16).
    horizon, weight : N and w of (5.34) in SI (book w = 2e5 in um units -> 2e-7 SI).
    observer_poles : eig(A - H C); ko [m], delta_o [m] : SMO switching gain and layer (5.43).
    model : "observer" (the book: second-order model + sliding-mode observer), "arx" (the
      state is the exact input-output state of the ARX model, as in ch. 7; for high-order
      plants), "auto" (observer for a delay-free second-order model, else arx).
    """

    g: float = 1.0
    k_i: float = 0.1111111111111111
    predictive: bool = True
    horizon: int = 10
    weight: float = 2.0e-7
    observer_poles: tuple[float, ...] = (-0.15, -0.15)
    ko: tuple[float, ...] = field(default=(0.0, 0.0))
    delta_o: float = 1.0e-7
    model: str = "auto"

    def __post_init__(self) -> None:
        if self.model not in ("auto", "observer", "arx"):
            msg = f"model = {self.model!r}, must be one of auto, observer, arx"
            raise ConfigError(msg)
        object.__setattr__(self, "g", check_positive("g", self.g))
        object.__setattr__(self, "k_i", check_positive("k_i", self.k_i, True))
        object.__setattr__(self, "predictive", bool(self.predictive))
        if int(self.horizon) != self.horizon or int(self.horizon) < 1:
            msg = f"horizon = {self.horizon!r}, must be an integer >= 1"
            raise ConfigError(msg)
        object.__setattr__(self, "horizon", int(self.horizon))
        object.__setattr__(self, "weight", check_positive("weight", self.weight, True))
        object.__setattr__(self, "observer_poles", _vec("observer_poles", self.observer_poles, 2))
        object.__setattr__(self, "ko", _vec("ko", self.ko, 2))
        object.__setattr__(self, "delta_o", check_positive("delta_o", self.delta_o))


class _ObserverBase(ControllerBase):
    """State observer with the matched, output-based one-step-delayed disturbance.

    The 2x2 algebra is written out in floats: numpy's per-call overhead on 2-vectors would
    cost more than the whole law at 10 kHz.
    """

    def __init__(
        self,
        a: np.ndarray,
        b: np.ndarray,
        c: np.ndarray,
        poles: Sequence[float],
        dt: float,
        u_min: float,
        u_max: float,
    ) -> None:
        super().__init__(u_min, u_max)
        if a.shape != (2, 2) or not np.array_equal(c, [1.0, 0.0]):
            msg = "the ch. 4/5 controllers need a second-order model in [x, x'] coordinates"
            raise ControlError(msg)
        self.a = a
        self.b = b
        self.c = c
        self.dt = dt
        self.cb = float(c @ b)
        if self.cb == 0.0:
            msg = "CB = 0: the model has no direct position response to the command"
            raise ControlError(msg)
        self.ca = c @ a
        self.l_gain = observer_gain(a, c, poles)
        self._a11, self._a12 = float(a[0, 0]), float(a[0, 1])
        self._a21, self._a22 = float(a[1, 0]), float(a[1, 1])
        self._b1, self._b2 = float(b[0]), float(b[1])
        self._l1, self._l2 = float(self.l_gain[0]), float(self.l_gain[1])
        self._xh = (0.0, 0.0)  # X_hat_k (predicted at k-1)
        self._xh_prev = (0.0, 0.0)  # X_hat_{k-1}

    def _seed_observer(self, y: float, u_last: float) -> None:
        # Static equilibrium for u_last: X = [y, 0]; the disturbance takes up the rest.
        self._xh = (y, 0.0)
        self._xh_prev = (y, 0.0)

    def _cf_delayed(self, y: float) -> float:
        """C f_{k-1} = y_k - C A X_hat_{k-1} - CB u_{k-1}; f_{k-1} = B (CB)^-1 C f  (4.73)."""
        x1, x2 = self._xh_prev
        return y - (self._a11 * x1 + self._a12 * x2) - self._b1 * self._u_last

    def _propagate(
        self, u: float, f_scale: float, y_tilde: float, extra: tuple[float, float]
    ) -> None:
        """X_hat_{k+1} = A X_hat_k + B u_k + f_{k-1} + L y~_k + extra  (4.71), (5.43)."""
        x1, x2 = self._xh
        n1 = (
            self._a11 * x1
            + self._a12 * x2
            + self._b1 * (u + f_scale)
            + self._l1 * y_tilde
            + extra[0]
        )
        n2 = (
            self._a21 * x1
            + self._a22 * x2
            + self._b2 * (u + f_scale)
            + self._l2 * y_tilde
            + extra[1]
        )
        self._xh_prev = self._xh
        self._xh = (n1, n2)


class StateSMC(_ObserverBase):
    """MPDTSMC (predictive) / DTSMC (switching) of ch. 4."""

    kind = ControllerKind.MPDTSMC

    def __init__(
        self,
        params: MPDTSMCParams,
        a: np.ndarray,
        b: np.ndarray,
        c: np.ndarray,
        dt: float,
        u_min: float,
        u_max: float,
    ) -> None:
        super().__init__(a, b, c, params.observer_poles, dt, u_min, u_max)
        self.params = params
        g = np.asarray(params.g)
        k_i = np.asarray(params.k_i)
        ga = g + k_i  # (4.28)
        self.gab = float(ga @ b)
        if self.gab == 0.0:
            msg = "Ga B = 0: choose G, K_I with Ga B != 0 (4.27)"
            raise ControlError(msg)
        ga_a = ga @ a
        self._g1, self._g2 = float(g[0]), float(g[1])
        self._k1, self._k2 = float(k_i[0]), float(k_i[1])
        self._ga1, self._ga2 = float(ga[0]), float(ga[1])
        self._gaa1, self._gaa2 = float(ga_a[0]), float(ga_a[1])
        self.ga_ks = float(ga @ np.asarray(params.ks))
        self.gamma1, self.gamma2 = predictive_gains(self.gab, params.horizon, params.weight)
        self._predictive = params.predictive
        self._delta = params.delta
        self._inv_dt = 1.0 / dt
        self._xi = (0.0, 0.0)
        self._e_prev = (0.0, 0.0)
        self._d_prev = (0.0, 0.0)
        self._first = True
        self._pending: (
            tuple[float, tuple[float, float], tuple[float, float], tuple[float, float], float]
            | None
        ) = None

    def _reseed(self, y: float, u_last: float) -> None:
        self._seed_observer(y, u_last)
        self._xi = (0.0, 0.0)
        self._e_prev = (0.0, 0.0)
        self._d_prev = (0.0, 0.0)
        self._first = True

    def _compute(
        self, r: float, y: float, r_next: float
    ) -> tuple[float, float, float, float, float]:
        cf = self._cf_delayed(y)
        x1, x2 = self._xh
        e1 = x1 - r  # (4.21) with the estimate,
        e2 = x2 - (r_next - r) * self._inv_dt  # X_d = [x_d, x_d']
        xi1, xi2 = self._xi
        if self._integrate_allowed(-(self._k1 * e1 + self._k2 * e2)):
            xi1 += e1  # (4.24)
            xi2 += e2
        ge = self._g1 * e1 + self._g2 * e2
        s = ge + self._k1 * xi1 + self._k2 * xi2  # (4.22)
        # (4.29): d_{k-1} = E_k - A E_{k-1} - B u_{k-1}; after a reset E_{k-1} := E_k (at rest
        # this gives d = -B u_last, so the law continues from the last command).
        p1, p2 = (e1, e2) if self._first else self._e_prev
        a = self
        d1 = e1 - (a._a11 * p1 + a._a12 * p2) - a._b1 * a._u_last
        d2 = e2 - (a._a21 * p1 + a._a22 * p2) - a._b2 * a._u_last
        q1, q2 = (d1, d2) if self._first else self._d_prev
        ga_d = self._ga1 * d1 + self._ga2 * d2
        # (4.27)/(4.30) with S_k - K_I xi_k = G E_k:
        u_eq = (ge - (self._gaa1 * e1 + self._gaa2 * e2) - ga_d) / self.gab
        if self._predictive:
            ga_eps = ga_d - (self._ga1 * q1 + self._ga2 * q2)  # Ga epsilon_{k-1} (4.63)
            u_rl = -(self.gamma1 * s + self.gamma2 * ga_eps)  # (4.64)
        else:
            u_rl = -self.ga_ks * sat(s, self._delta) / self.gab  # (4.38), (4.47)
        self._pending = (cf, (xi1, xi2), (e1, e2), (d1, d2), y - x1)
        return u_eq + u_rl, s, u_eq, u_rl, cf

    def _commit(self, u: float) -> None:
        assert self._pending is not None
        cf, xi, e, d, y_tilde = self._pending
        self._propagate(u, cf / self.cb, y_tilde, (0.0, 0.0))  # (4.71)
        self._xi = xi
        self._e_prev = e
        self._d_prev = d
        self._first = False
        self._pending = None


class OutputIntegralSMC(_ObserverBase):
    """MPOIDSMC (predictive) / OIDSMC of ch. 5 with the discrete sliding-mode observer."""

    kind = ControllerKind.MPOIDSMC

    def __init__(
        self,
        params: MPOIDSMCParams,
        a: np.ndarray,
        b: np.ndarray,
        c: np.ndarray,
        dt: float,
        u_min: float,
        u_max: float,
    ) -> None:
        super().__init__(a, b, c, params.observer_poles, dt, u_min, u_max)
        self.params = params
        self.om = params.g + params.k_i  # (5.14)
        self.gamma1, self.gamma2 = predictive_gains(
            self.om * self.cb, params.horizon, params.weight
        )
        self._ko1, self._ko2 = (float(v) for v in params.ko)
        self._g = params.g
        self._ki = params.k_i
        self._predictive = params.predictive
        self._delta_o = params.delta_o
        self._inv_omcb = 1.0 / (self.om * self.cb)
        self._xi = 0.0
        self._cd_prev = 0.0
        self._first = True
        self._pending: tuple[float, ...] | None = None

    def _reseed(self, y: float, u_last: float) -> None:
        self._seed_observer(y, u_last)
        self._xi = 0.0
        self._first = True
        self._cd_prev = 0.0

    def _compute(
        self, r: float, y: float, r_next: float
    ) -> tuple[float, float, float, float, float]:
        cd = self._cf_delayed(y)  # C d_{k-1} (5.15)
        cd_prev = cd if self._first else self._cd_prev
        e = y - r  # (5.8): measured output
        xi = self._xi + e if self._integrate_allowed(-e) else self._xi  # (5.11)
        s = self._g * e + self._ki * xi  # (5.9)
        x1, x2 = self._xh
        ca_x = self._a11 * x1 + self._a12 * x2
        # (5.16): u = (Omega CB)^-1 [S - Omega C A X - Omega C d + Omega R_{k+1} - K_I xi]
        u_eq = (self._g * e + self.om * (r_next - ca_x - cd)) * self._inv_omcb
        u_rl = 0.0
        if self._predictive:
            u_rl = -(self.gamma1 * s + self.gamma2 * self.om * (cd - cd_prev))  # (5.37)
        self._pending = (y - x1, xi, cd)  # y~_k (5.44)
        return u_eq + u_rl, s, u_eq, u_rl, cd

    def _commit(self, u: float) -> None:
        assert self._pending is not None
        y_tilde, xi, cd = self._pending
        sw = sat(y_tilde, self._delta_o)
        # (5.43): X_hat_{k+1} = A X_hat + B u + H y~ + d_{k-1} + K_o sat(y~/delta_o)
        self._propagate(u, cd / self.cb, y_tilde, (self._ko1 * sw, self._ko2 * sw))
        self._xi = xi
        self._cd_prev = cd
        self._first = False
        self._pending = None
