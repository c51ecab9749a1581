"""ADSMGIC: adaptive discrete sliding-mode generalised impedance control (Xu & Tan ch. 10).

The arm (10.1) m x'' + b x' + k x = d u - F + P, discretised by backward differences
(10.2)-(10.5) with m_ = m/T^2, b_ = -2m/T^2 - b/T, k_ = m/T^2 + b/T + k, d_ = d.  The target
generalised impedance (10.9) M e_x'' + B e_x' + K e_x + K_f e_f = 0 (e_x = x - x_r,
e_f = F - F_r) gives the sliding function (10.21)

    s_k = M_ e_{x,k-2} + B_ e_{x,k-1} + K_ e_{x,k} + Kf_ e_{f,k} + K5 s_{k-1}

and the law (10.25)-(10.27) with the boundary layer (10.32) and the adaptive switching gain
(10.33) K_S,k = max(0, K_S,k-1 + gamma sign(s_k s_{k-1})).  The contact force comes from the
observer (10.42) F = (d_p/s_p)(u_k - u_{k-1}) - (1/s_p) G^-1[x - x1], x1 the free-motion
position for the same voltage (a free-motion model stepped with the applied command), or from
a force sensor (:meth:`ADSMGIC.set_force`).

Time alignment (the book's backward-Euler model makes x_k depend on u_k): the sample read at
tick k is the book's x_{k-1}, F_{k-1}; u_k is held over the next period.  F_k of (10.25) is
not measured yet: by default it is held at F_{k-1} (the term F_k - F_{k-1} drops out and its
error, (1 - Kf_ k_/K_) (F_k - F_{k-1}), enters P~_k); ``delayed_force_increment`` estimates
the increment by its one-step-delayed value F_{k-1} - F_{k-2}, the device (10.6) uses for P.
Units are SI (m, N, V): s and ``delta`` are in m/s^2 (K_ e_x), ``ks`` and ``gamma`` in N.
The book's K_S = 3800 belongs to its mass-normalised model (m = 1 in (10.1)) and needs the
missing mass to convert; K_S follows the rule (10.31), K_S >= |P~_k|, on the plant at hand.
s holds no mass (K_ e_x + Kf_ e_f), so the book's delta = 1e5 um/s^2 is 0.1 m/s^2: with the
bound it makes c = K_ K_S / (k_ delta) > 2, the fixed gain chatters across the layer (Fig.
10.6h) and (10.33) lowers it (Table 10.2 case I in the bench, ``config/controller_ch10.yaml``).
The defaults keep the book's ratio instead, c = 1.711 * 3800 / 1e5 = 0.065 (T = 0.02 s,
(10.11), (10.43)): s then decays smoothly inside the layer, s_k = (1 - c) s_{k-1} - (K_/k_)
P~_k by (10.28) with (10.32), and the fixed gain never chatters (docs/control.md).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal

from piezo_ros.control._base import ControllerBase, ControllerKind, check_positive, sat

__all__ = ["ADSMGIC", "ADSMGICParams", "ForceObserver1042", "LinearFreeMotion"]


@dataclass(frozen=True, slots=True)
class ADSMGICParams:
    """Arm model (SI), target impedance, switching and planning parameters.

    ``stiffness`` k [N/m] and the voltage->position G_p = gain wn^2/(s^2 + 2 z wn s + wn^2)
    fix m = k/wn^2, b = 2 z wn m, d = gain k (10.43).  ``kf_ratio`` = K_f/K in m/N
    (book K_f = K/5 in um/mN = 2e-4 m/N).  ``ks`` [N]: the bound (10.31) of the perturbation
    estimation error (on ch10_gripper |P~_k| has 95th percentile 1.3e-4 N, maximum
    2.6e-4 N).  ``delta`` [m/s^2]: the layer with the book's contraction
    c = K_ K_S / (k_ delta) = 0.065 for the defaults at T = 0.02 s (the book's delta read
    in its own units is 0.1 m/s^2, the shipped ch. 10 config's).
    ``adaptive`` switches (10.33) on, starting from ``ks``; ``gamma`` [N per sample] is the
    largest rate that keeps K_S inside the band of Fig. 10.7g (3000-5000 around 3800) over
    the 10 s run: 3800 -> 5000 in 500 samples is 6.3e-4 K_S per sample.  ``force_per_m``,
    ``contact_m``: F_r = force_per_m max(0, r - contact_m) when no force reference is given.
    ``delayed_force_increment``: F_k - F_{k-1} in (10.25) by F_{k-1} - F_{k-2} (one-step
    delayed, as (10.6) estimates P) instead of 0 (F_k held at F_{k-1}).  In contact the
    increment is the arm's own doing (F = K_e x), and answering it with voltage is positive
    feedback that only the K_f term holds back: on ch10_gripper the loop runs away for
    ``kf_ratio`` <= 5e-5 m/N, the book's case III (K_f = 0) included.
    """

    stiffness: float = 2170.0
    gain: float = 1.9e-5
    natural_frequency: float = 387.98
    damping_ratio: float = 0.026
    imp_frequency: float = 500.0
    imp_damping: float = 1.0
    kf_ratio: float = 2e-4
    k5: float = 0.43
    ks: float = 2e-4
    delta: float = 14.4
    adaptive: bool = False
    gamma: float = 1.26e-7
    force_per_m: float = 2000.0
    contact_m: float = 0.0
    delayed_force_increment: bool = False

    def __post_init__(self) -> None:
        for name in (
            "stiffness",
            "gain",
            "natural_frequency",
            "damping_ratio",
            "imp_frequency",
            "imp_damping",
            "delta",
        ):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        for name in ("kf_ratio", "ks", "gamma", "force_per_m"):
            object.__setattr__(
                self, name, check_positive(name, getattr(self, name), allow_zero=True)
            )
        if not 0.0 <= float(self.k5) < 1.0:
            msg = f"k5 = {self.k5!r}, must be in [0, 1)"
            raise ValueError(msg)


class LinearFreeMotion:
    """x1 of (10.42) from the linear G_p (ZOH): the position without force for the same u."""

    def __init__(self, gain: float, wn: float, zeta: float, dt: float) -> None:
        num, den, _ = signal.cont2discrete(
            ([gain * wn * wn], [1.0, 2 * zeta * wn, wn * wn]), dt, method="zoh"
        )
        self.b = np.ravel(num)[1:].tolist()
        self.a = np.ravel(den)[1:].tolist()
        self.reset(0.0)

    def reset(self, u0: float) -> None:
        """Rest at the static position of a held u0."""
        x0 = u0 * sum(self.b) / (1.0 + sum(self.a))
        self._x = [x0] * len(self.a)
        self._u = [u0] * len(self.b)

    def position(self) -> float:
        """x1 at the current sample."""
        return self._x[0]

    def step(self, u: float) -> None:
        """Apply u over one period."""
        self._u = [u, *self._u[:-1]]
        x = sum(bi * ui for bi, ui in zip(self.b, self._u, strict=True)) - sum(
            ai * xi for ai, xi in zip(self.a, self._x, strict=True)
        )
        self._x = [x, *self._x[:-1]]


class ForceObserver1042:
    """(10.42) with G the unity-DC second-order model, G^-1 by backward differences."""

    def __init__(
        self, free: Any, stiffness: float, gain: float, wn: float, zeta: float, dt: float
    ) -> None:
        self.free = free
        self.k_tip = float(stiffness)  # 1 / s_p
        self.dp_sp = float(gain) * float(stiffness)
        self.c1 = 2.0 * zeta / wn / dt
        self.c2 = 1.0 / (wn * wn * dt * dt)
        self._d1 = 0.0
        self._d2 = 0.0

    def reset(self, u0: float) -> None:
        self.free.reset(u0)
        self._d1 = self._d2 = 0.0

    def estimate(self, x: float, du: float) -> tuple[float, float]:
        """(F, x - x1) at this sample; ``du`` = u_{k-1} - u_{k-2} (the held increment)."""
        d = x - self.free.position()
        ginv = d + self.c1 * (d - self._d1) + self.c2 * (d - 2.0 * self._d1 + self._d2)
        return self.dp_sp * du - self.k_tip * ginv, d

    def commit(self, d: float, u: float) -> None:
        self._d2, self._d1 = self._d1, d
        self.free.step(u)


class ADSMGIC(ControllerBase):
    """The ch. 10 law; ``update(r, y, r_next)`` with r the position reference [m]."""

    kind = ControllerKind.ADSMGIC

    def __init__(
        self,
        params: ADSMGICParams,
        dt: float,
        u_min: float,
        u_max: float,
        free_motion: Any | None = None,
        force_reference: Callable[[float], float] | None = None,
    ) -> None:
        super().__init__(u_min, u_max)
        p = self.params = params
        self.dt = check_positive("dt", dt)
        wn = 2.0 * math.pi * p.natural_frequency
        k = p.stiffness
        m = k / (wn * wn)
        b = 2.0 * p.damping_ratio * wn * m
        t2 = dt * dt
        self.mb, self.bb = m / t2, -2.0 * m / t2 - b / dt  # (10.5)
        self.kb, self.db = m / t2 + b / dt + k, p.gain * k
        wi = 2.0 * math.pi * p.imp_frequency
        mi, bi, ki = 1.0, 2.0 * p.imp_damping * wi, wi * wi
        self.Mb, self.Bb = mi / t2, -2.0 * mi / t2 - bi / dt  # (10.11)
        self.Kb, self.Kfb = mi / t2 + bi / dt + ki, p.kf_ratio * ki
        free = free_motion or LinearFreeMotion(p.gain, wn, p.damping_ratio, dt)
        self.observer = ForceObserver1042(free, k, p.gain, wn, p.damping_ratio, dt)
        self.force_reference = force_reference or (
            lambda r: p.force_per_m * max(0.0, r - p.contact_m)
        )
        self._f_ext: float | None = None
        self._fr: tuple[float, float] | None = None
        self.ks = p.ks
        self.last_force = 0.0
        self._reseed(0.0, 0.0)

    @property
    def contraction(self) -> float:
        """c = K_ K_S / (k_ delta) with the starting K_S: the share of s that (10.28) with
        (10.32) removes per step inside the layer, s_k = (1 - c) s_{k-1} - (K_/k_) P~_k.
        c < 1 lets s decay with its sign kept; c in (1, 2) makes it overshoot zero every
        step (the fixed gain chatters inside the layer); c > 2 leaves the layer."""
        return self.Kb * self.params.ks / (self.kb * self.params.delta)

    def estimation_error(self, s: Any, ks: Any) -> np.ndarray:
        """P~ of (10.28) along a run, from the s and K_S of each update (unclipped commands):
        P~ = -(k_/K_)(s_k - s_{k-1}) - K_S,k sat(s_{k-1}), one value per step (n - 1)."""
        sv = np.asarray(s, dtype=float)
        kv = np.asarray(ks, dtype=float)[:-1]
        layer = np.clip(sv[:-1] / self.params.delta, -1.0, 1.0)
        return -(self.kb / self.Kb) * np.diff(sv) - kv * layer

    def set_force(self, force: float | None) -> None:
        """Use a force sensor reading for the next update (None: the observer (10.42))."""
        self._f_ext = force

    def set_force_reference(self, f_r: float, f_r_next: float) -> None:
        """Planned force now and at the next sample [N] for the next update (else F_r(r))."""
        self._fr = (float(f_r), float(f_r_next))

    def _force_refs(self, r: float, r_next: float) -> tuple[float, float]:
        if self._fr is not None:
            return self._fr
        return self.force_reference(r), self.force_reference(r_next)

    def _reseed(self, y: float, u_last: float) -> None:
        self._x = [y, y]  # x_{k-2}, x_{k-3} of the book (newest first)
        self._ex = [0.0, 0.0]  # e_{x,k-2}, e_{x,k-3}
        self._s1 = 0.0  # s_{k-2}
        self._u2 = u_last  # u_{k-2}
        self._f2: float | None = None  # F_{k-2}, the force read one tick before
        self.ks = self.params.ks
        self.observer.reset(u_last)
        self._pend: tuple[Any, ...] | None = None

    def _compute(
        self, r: float, y: float, r_next: float
    ) -> tuple[float, float, float, float, float]:
        p = self.params
        f_obs, dxx1 = self.observer.estimate(y, self._u_last - self._u2)
        f = f_obs if self._f_ext is None else self._f_ext
        ex = y - r
        fr, fr_next = self._force_refs(r, r_next)
        ef = f - fr
        s = (
            self.Mb * self._ex[1]
            + self.Bb * self._ex[0]
            + self.Kb * ex
            + self.Kfb * ef
            + p.k5 * self._s1
        )  # (10.21)
        ks = self.ks
        if p.adaptive:
            ks = max(0.0, ks + p.gamma * math.copysign(1.0, s * self._s1))  # (10.33)
        # F_k - F_{k-1}: 0 (F_k held at F_{k-1}) or its one-step-delayed value (10.6)
        df = 0.0
        if p.delayed_force_increment and self._f2 is not None:
            df = f - self._f2
        efk = f + df - fr_next
        ueq = (
            self._u_last
            + self.kb
            / (self.Kb * self.db)
            * ((1.0 - p.k5) * s - self.Mb * self._ex[0] - self.Bb * ex - self.Kfb * efk)
            - (
                self.mb * self._x[1]
                + (self.bb - self.mb) * self._x[0]
                + (self.kb - self.bb) * y
                - self.kb * r_next
                - df
            )
            / self.db
        )  # (10.25)
        usw = -ks / self.db * sat(s, p.delta)  # (10.27)
        self._pend = (y, ex, s, ks, dxx1, f)
        self.last_force = f
        return ueq + usw, s, ueq, usw, f

    def _commit(self, u: float) -> None:
        if self._pend is None:
            return
        y, ex, s, ks, dxx1, f = self._pend
        self._x = [y, self._x[0]]
        self._ex = [ex, self._ex[0]]
        self._s1 = s
        self.ks = ks
        self._u2 = self._u_last
        self._f2 = f
        self.observer.commit(dxx1, u)
        self._f_ext = None
        self._fr = None
