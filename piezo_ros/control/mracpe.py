"""MRACPE: model-reference adaptive control with perturbation estimation (Xu & Tan ch. 9).

Plant (9.2): x'' + alpha1 x' + alpha0 x = beta0 u + f, hysteresis and everything unmodelled in
f.  The perturbation is estimated from backward differences (9.5)-(9.8)

    f_k = x''_k + alpha1 x'_k + alpha0 x_k - beta0 u_{k-1},

the reference model (9.10) x_m'' + a1 x_m' + a0 x_m = b0 u_d is driven by u_d = G_m^-1 x_d
(9.32), so with matched initial conditions x_m = x_d, and the law is (9.17)

    u = k0 u_d + k1 x + k2 x' + k3 f

with the gradient laws (9.18)-(9.21) k_i' = -eta_i e_hat phi_i, e_hat = E^T P B (9.16),
A^T P + P A = -Q (9.15), frozen while |e| <= eps (dead zone (9.27)-(9.30)).

Implementation choices (the book's gains and Table 9.1 are missing):
* The gains start at the matching values k0* = b0/beta0, k1* = (alpha0 - a0)/beta0,
  k2* = (alpha1 - a1)/beta0, k3* = -1/beta0 of the nominal model; with them the law is
  u_k = u_{k-1} + (b0 u_d - x'' - a1 x' - a0 x)/beta0 (9.31), incremental in the applied
  command, so a switch to MRACPE has no jump.
* eta_i = rate |k_i*| / (e_ref phi_ref_i): ``adapt_rate`` [1/s] is the relative speed at
  which a gain moves while the error sits at the dead-zone edge; the regressors differ by
  ~1e8 in scale, so raw eta_i would not be a usable parameter.
* Projection keeps each k_i within ``gain_band`` x |k_i*| of k_i* and k3 in [-1/beta0, 0]
  (|beta0 k3| > 1 makes the u_{k-1} recursion of (9.31) diverge).
* A leakage term -``leakage`` (k_i - k_i*) [1/s] (sigma-modification, not in the book) is
  added to the gradient laws: with the dead zone alone the gains drift on this kind of
  excitation (a single sine does not excite all four directions) and the error grows.
* u_d uses the one-sample preview x_d(t_{k+1}) like the repository's other laws.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg

from piezo_ros.control._base import ControllerBase, ControllerKind, check_finite, check_positive

__all__ = ["MRACPE", "MRACPEParams"]


@dataclass(frozen=True, slots=True)
class MRACPEParams:
    """MRACPE tuning (SI).  ``ref_frequency`` [Hz] / ``ref_damping`` set a1, a0 (b0 = a0)."""

    ref_frequency: float = 150.0
    ref_damping: float = 0.7
    eps: float = 0.2e-6
    adapt_rate: float = 10.0
    gain_band: float = 0.5
    q_ratio: float = 1.0
    leakage: float = 10.0

    def __post_init__(self) -> None:
        for name in ("ref_frequency", "ref_damping", "q_ratio"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        for name in ("eps", "adapt_rate", "gain_band", "leakage"):
            object.__setattr__(
                self, name, check_positive(name, getattr(self, name), allow_zero=True)
            )


class MRACPE(ControllerBase):
    """The ch. 9 law; ``alpha1, alpha0, beta0`` is the nominal plant (9.2) [SI]."""

    kind = ControllerKind.MRACPE

    def __init__(
        self,
        params: MRACPEParams,
        alpha1: float,
        alpha0: float,
        beta0: float,
        dt: float,
        u_min: float,
        u_max: float,
    ) -> None:
        super().__init__(u_min, u_max)
        self.params = params
        self.alpha1 = check_finite("alpha1", alpha1)
        self.alpha0 = check_finite("alpha0", alpha0)
        self.beta0 = check_positive("beta0", beta0)
        self.dt = check_positive("dt", dt)
        w = 2.0 * np.pi * params.ref_frequency
        self.a0 = w * w
        self.a1 = 2.0 * params.ref_damping * w
        self.b0 = self.a0
        a = np.array([[0.0, 1.0], [-self.a0, -self.a1]])
        q = np.diag([self.a0 * self.a0, params.q_ratio * self.a0])
        p = linalg.solve_continuous_lyapunov(a.T, -q)  # (9.15)
        self.p12, self.p22 = float(p[0, 1]), float(p[1, 1])
        self.k_star = np.array(
            [self.b0 / beta0, (alpha0 - self.a0) / beta0, (alpha1 - self.a1) / beta0, -1.0 / beta0]
        )
        u_span = u_max - u_min
        x_span = beta0 / alpha0 * u_span if alpha0 > 0 else u_span
        phi_ref = np.array([u_span, x_span, w * x_span, beta0 * u_span])
        e_ref = max(params.eps, 1e-9) * (abs(self.p12) + self.p22 * w)
        self.eta = params.adapt_rate * np.abs(self.k_star) / (e_ref * phi_ref)
        band = params.gain_band * np.abs(self.k_star)
        self.k_lo = self.k_star - band
        self.k_hi = self.k_star + band
        self.k_lo[3] = max(self.k_lo[3], -1.0 / beta0)
        self.k_hi[3] = min(self.k_hi[3], 0.0)
        self.k = self.k_star.copy()
        self.projected = 0
        self._pend: tuple[np.ndarray, float, float, float, float, bool] | None = None
        self._reseed(0.0, 0.0)

    def _reseed(self, y: float, u_last: float) -> None:
        self._x1 = y
        self._xd1 = 0.0
        self._r1: float | None = None
        self._rd1 = 0.0

    def _compute(
        self, r: float, y: float, r_next: float
    ) -> tuple[float, float, float, float, float]:
        t = self.dt
        xd = (y - self._x1) / t  # (9.6)
        xdd = (xd - self._xd1) / t
        f_hat = xdd + self.alpha1 * xd + self.alpha0 * y - self.beta0 * self._u_last  # (9.8)
        r1 = r if self._r1 is None else self._r1
        rd = (r - r1) / t
        rd_next = (r_next - r) / t
        rdd = (rd_next - (rd if self._r1 is not None else rd_next)) / t
        u_d = (rdd + self.a1 * rd_next + self.a0 * r_next) / self.b0  # (9.32)
        e = y - r  # (9.11)
        e_hat = self.p12 * e + self.p22 * (xd - rd)  # (9.16)
        k = self.k
        clipped = False
        if abs(e) > self.params.eps:  # (9.27)-(9.30)
            phi = np.array([u_d, y, xd, f_hat])
            leak = self.params.leakage * (k - self.k_star)
            k_free = k - t * (self.eta * e_hat * phi + leak)  # (9.18)-(9.21)
            k = np.clip(k_free, self.k_lo, self.k_hi)
            clipped = bool(np.any(k != k_free))
        u = k[0] * u_d + k[1] * y + k[2] * xd + k[3] * f_hat  # (9.17)
        self._pend = (k, y, xd, r, rd, clipped)
        return u, e_hat, u, 0.0, f_hat

    def _commit(self, u: float) -> None:
        if self._pend is None:
            return
        k, y, xd, r, rd, clipped = self._pend
        self.projected += int(clipped)
        self.k = k
        self._x1, self._xd1, self._r1, self._rd1 = y, xd, r, rd
