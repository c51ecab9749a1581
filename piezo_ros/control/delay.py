"""Input-delay compensation (Smith predictor) around any controller of this package.

The book's laws predict one sample ahead (u_k acts on y_{k+1}).  With an extra input delay of
d samples (D/A-A/D pipeline, the ch7_stage preset) they would act on stale data, so the
controller is given y*_k = y_k + yhat_k - yhat_{k-d}: the measurement plus the delay-free model's
response to the commands still "in the pipe".  With an exact model y* is the delay-free output
(Smith 1957); a model error only enters through the d-sample difference.

y* leads y by d samples, so the inner law is given the set-points d samples ahead.  The
interface only carries r_k and r_{k+1}; they are extrapolated linearly (r_{k+d} = r_k + d dr)
while the reference is smooth (the last two increments agree to 50 %), which removes the
d-sample lag on ramps and sines; at a jump the set-point is used as is (no extrapolated kick).

A computational latency (``ControllerModel.latency_steps``: the command of sample k is applied
from sample k + L on, as by a free-running plant or a DAQ that writes at its next tick) is a
known input delay too, and is compensated here with ``delay = delay_steps + latency_steps``.
The plain Smith predictor leaves the laws that invert b_1 fragile then: their command carries
the ZOH sampling zero (-0.967 on ch4_stage) as a lightly damped Nyquist-rate mode, and with the
delay that mode goes unstable once the plant's incremental gain drops below about 0.75 of the
model's, which the Bouc-Wen hysteresis does after every reversal (measured: a 4 V limit cycle).
So with a latency the model-mismatch term passes a FIR filter F (the filtered Smith
predictor, Normey-Rico & Camacho 2002): y*_k = yhat_k + F(z) (y_k - yhat_{k-d}), with F(1) = 1
(no steady-state error), F(-1) = 0 (the Nyquist-rate mismatch is not fed back) and a ramp lead
of the latency.  The mismatch is the plant's response to what the linear model does not know
(the hysteresis above all), so it rings at the plant's modes: a mode that decays by less than
1 % per sample (ARX pole radius > 0.99, e.g. ch3_bimorph's 405 Hz mode with zeta 3.6e-4,
aliased to 95 Hz at 250 Hz, which rings for ~270 samples) is no transient an average removes,
and a filter that passes it with the wrong phase makes the loop feed it back one sample late.
F therefore also predicts each such mode's ringing exactly across the latency
(F(e^{jw}) = e^{jwL}); its length is the shortest whose white-noise gain sum F_i^2 stays within
that of the 8-tap filter without modes (the extra constraints cost no extra sensor noise), so
presets without such a mode keep the 8 taps.  See :func:`latency_taps`.

The filter is not for every law: its lead makes up for the latency in a law that rejects a
disturbance fast, and costs averaging lag (and a noise path unlike the lock-step loop's).  A law
that rejects slowly loses little to one stale sample: the plain predictor raises its steady
error under a ramp disturbance by (e + L) / e, e that error lock-step.  So the plain predictor is
kept where that factor is at most PLAIN_RAMP_COST and its linear loop stays stable for plant
gains over PLAIN_GAIN_RANGE (closed-loop poles of the linear model with the latency,
:class:`LinearLoop`, from the law's own linear form); see :func:`plain_predictor_suits`.

The PID is not compensated for the latency (only for ``delay_steps``): a low-bandwidth law loses
little phase to one sample at its crossover, and a predictor would replace the measured,
hysteretic response that holds its gains by the linear model's (ch7_stage's book-tuned gains are
unstable on the linear model: with the predictor its triangle error grows 4x).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from math import isfinite
from operator import mul
from typing import Any

import numpy as np

from piezo_ros.control._base import ControllerBase, ControllerKind, ControlOutput
from piezo_ros.control.design import latency_filter

__all__ = [
    "LATENCY_FILTER_TAPS",
    "LATENCY_UNCOMPENSATED",
    "PLAIN_GAIN_RANGE",
    "PLAIN_RAMP_COST",
    "RINGING_POLE_RADIUS",
    "DelayCompensated",
    "LinearLoop",
    "compensate",
    "latency_taps",
    "plain_predictor_suits",
    "ringing_modes",
]

_new_output = tuple.__new__

# Laws whose design ignores the latency (compensated for delay_steps only): no model inside.
LATENCY_UNCOMPENSATED = frozenset({ControllerKind.PID, ControllerKind.FORCE_PID})
# Length of the mismatch filter without ringing modes; its noise gain bounds the longer ones.
LATENCY_FILTER_TAPS = 8
# A model pole beyond this radius decays by less than 1 % per sample: its ringing is predicted.
RINGING_POLE_RADIUS = 0.99
# The plain predictor is kept where it costs the loop less than 10 % of its rejection of a
# slowly varying (ramp) disturbance ...
PLAIN_RAMP_COST = 1.1
# ... and its linear loop stays stable for plant gains over this range of the model's (the
# hysteresis lowers the incremental gain after each reversal; 0.5: a 6 dB gain margin).
PLAIN_GAIN_RANGE = (0.5, 1.0)


class DelayCompensated(ControllerBase):
    """Wraps ``inner`` (a delay-free law) for a plant with ``delay`` extra samples.

    ``taps`` (F_0, F_1, ...) filter the mismatch y_k - yhat_{k-d} (newest first); None is the
    plain Smith predictor y*_k = y_k + yhat_k - yhat_{k-d}.
    """

    def __init__(
        self,
        inner: ControllerBase,
        alpha: Sequence[float],
        b: Sequence[float],
        delay: int,
        taps: Sequence[float] | None = None,
    ) -> None:
        super().__init__(inner.u_min, inner.u_max)
        if delay < 1:
            msg = f"delay = {delay!r}, must be >= 1 (use the controller itself for 0)"
            raise ValueError(msg)
        self.inner = inner
        self.kind = inner.kind
        self.delay = int(delay)
        self._al = [float(v) for v in alpha]
        self._bl = [float(v) for v in b]
        self._yh: list[float] = []  # yhat_k, yhat_{k-1}, ..., (len = max(n, d) + 1)
        self._uh: list[float] = []  # u_{k-1}, ..., u_{k-m}
        self._dr_prev = 0.0
        self.taps = None if taps is None else tuple(float(v) for v in taps)
        if self.taps is not None and not self.taps:
            msg = "taps must hold at least one coefficient (or be None for the plain predictor)"
            raise ValueError(msg)
        self._mis: list[float] = []  # y_k - yhat_{k-d}, newest first (len = len(taps))

    @property
    def u_last(self) -> float:
        """The last applied command [V]."""
        return self.inner.u_last

    def reset(self, y_meas: float, u_last: float) -> None:
        """Seed the model at rest under u_last (differences start at zero), then the law."""
        self.inner.reset(y_meas, u_last)
        u0 = self.inner.u_last
        dc = sum(self._bl) / (1.0 - sum(self._al)) if abs(1.0 - sum(self._al)) > 1e-12 else 0.0
        self._yh = [dc * u0] * (max(len(self._al), self.delay) + 1)
        self._uh = [u0] * len(self._bl)
        self._dr_prev = 0.0
        # at rest the mismatch is what the model does not explain of y (offset, creep ...)
        self._mis = [float(y_meas) - self._yh[self.delay]] * len(self.taps or ())
        self._seeded = True

    def update(self, r: float, y: float, r_next: float | None = None) -> ControlOutput:
        """Control on the Smith-predicted output; the model then advances with the command."""
        if not self._seeded:
            self.reset(y, self.inner.u_last)
        yh = self._yh
        rn = r if r_next is None else r_next
        dr = rn - r
        # smooth: preview d samples further; at a jump (or a NaN) no extrapolated kick
        shift = self.delay * dr if abs(dr - self._dr_prev) <= 0.5 * abs(dr) and dr == dr else 0.0
        self._dr_prev = dr if dr == dr else 0.0
        taps = self.taps
        if taps is None:
            y_star = y + yh[0] - yh[self.delay]
        else:
            mis = self._mis
            m = y - yh[self.delay]
            if isfinite(m):  # a NaN/inf measurement must not stay in the filter's history
                mis.insert(0, m)
                mis.pop()
                y_star = yh[0] + sum(map(mul, taps, mis))
            else:
                y_star = m
        out = self.inner.update(r + shift, y_star, rn + shift)
        uh = self._uh
        uh.insert(0, out[0])
        uh.pop()
        # advance the delay-free model with the applied command: yhat_{k+1}
        yh.insert(0, sum(map(mul, self._al, yh)) + sum(map(mul, self._bl, uh)))
        yh.pop()
        if out[7]:  # holding: error already reported against the raw input
            return out
        return _new_output(ControlOutput, (out[0], y - r, *out[2:]))


def ringing_modes(alpha: Sequence[float]) -> tuple[float, ...]:
    """Angular frequencies [rad/sample] of the model's lightly damped modes (ascending).

    The complex poles of z^n - alpha_1 z^{n-1} - ... - alpha_n with radius above
    RINGING_POLE_RADIUS; their angle is the mode's frequency as sampled (aliased).
    """
    poles = np.roots(np.r_[1.0, -np.asarray(alpha, dtype=float)])
    ws = {
        round(abs(float(np.angle(p))), 12)
        for p in poles
        if abs(p.imag) > 1e-12 and abs(p) > RINGING_POLE_RADIUS
    }
    return tuple(sorted(ws))


def latency_taps(
    kind: ControllerKind, latency_steps: int, alpha: Sequence[float] = ()
) -> tuple[float, ...] | None:
    """The mismatch filter for ``kind`` with a latency (None: no filter).

    Model-based laws (DSMC, IODSMC, DSMPC, MPOIDSMC, MPDTSMC, ...): the minimum-noise filter with
    F(1) = 1, a zero at Nyquist, a ramp lead of the latency and an exact prediction of each
    ringing mode of the model ``alpha`` across it
    (:func:`piezo_ros.control.design.latency_filter`).  The lead makes up for the latency in
    their one-step-delayed disturbance estimate ((6.7), (7.23), (4.29), (5.15)).  Length: 8 taps
    without ringing modes (the averaging keeps the sensor noise that the lead would amplify
    down); with them, the shortest whose noise gain sum F_i^2 is no larger than that.
    """
    if latency_steps <= 0 or kind in LATENCY_UNCOMPENSATED:
        return None
    base = latency_filter(latency_steps, 1, LATENCY_FILTER_TAPS)
    modes = ringing_modes(alpha)
    if not modes:
        return base
    budget = sum(v * v for v in base) * (1.0 + 1e-9)
    n = 3 + 2 * len(modes)  # the shortest filter that meets the constraints
    while True:
        taps = latency_filter(latency_steps, 1, n, modes)
        if sum(v * v for v in taps) <= budget:
            return taps
        n += 1


@dataclass(frozen=True)
class LinearLoop:
    """A law's linear form in the loop with the (filtered) predictor, on the ARX model.

    The law P_u(q) u + P_y(q) y* = 0 (q = z^-1; coefficients of q^0, q^1, ...) acts on the
    predicted output y* = F y + (1 - F q^d) (B/A) u; the plant is y = gain q^d (B/A) u with
    A = 1 - sum alpha_i q^i, B = sum b_j q^j.  ``delay`` 0: no predictor; ``taps`` None: the
    plain predictor (F = 1).
    """

    p_u: tuple[float, ...]
    p_y: tuple[float, ...]
    alpha: tuple[float, ...]
    b: tuple[float, ...]
    delay: int
    taps: tuple[float, ...] | None = None

    def _terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """P_u A, P_y B and F q^d (0 without predictor)."""
        poly = np.polynomial.polynomial
        a_q = poly.polysub([1.0], poly.polymulx(np.asarray(self.alpha, dtype=float)))
        b_q = poly.polymulx(np.asarray(self.b, dtype=float))
        f_qd = np.zeros(1)
        if self.delay:
            f = [1.0] if self.taps is None else list(self.taps)
            f_qd = np.concatenate([np.zeros(self.delay), f])
        return poly.polymul(self.p_u, a_q), poly.polymul(self.p_y, b_q), f_qd

    def characteristic(self, gain: float = 1.0) -> np.ndarray:
        """Delta = P_u A + P_y B (1 + (gain - 1) F q^d) (P_u A + gain P_y B without predictor)."""
        poly = np.polynomial.polynomial
        pua, pyb, f_qd = self._terms()
        factor = [gain] if not self.delay else poly.polyadd([1.0], (gain - 1.0) * f_qd)
        return np.asarray(poly.polyadd(pua, poly.polymul(pyb, factor)), dtype=float)

    def pole_radius(self, gain: float = 1.0) -> float:
        """The largest |z| of the closed-loop poles (the roots of Delta in z)."""
        c = np.trim_zeros(self.characteristic(gain), "b")
        return float(np.max(np.abs(np.roots(c)))) if c.size > 1 else 0.0

    def ramp_error(self) -> float:
        """Steady error per unit slope [samples] of an output ramp disturbance (gain 1).

        The error's transfer function from an output disturbance is
        E = (P_u A + P_y B (1 - F q^d)) / (P_u A + P_y B) (P_u A / (...) without predictor);
        with integral action E(1) = 0 and the ramp error is -E'(1).  0 for a loop that
        follows a ramp without error (a second integrator; a ramp lead of F keeps it).
        """
        poly = np.polynomial.polynomial
        pua, pyb, f_qd = self._terms()
        num = poly.polyadd(pua, poly.polymul(pyb, poly.polysub([1.0], f_qd))) if self.delay else pua
        den = poly.polyadd(pua, pyb)
        return float(-poly.polyval(1.0, poly.polyder(num)) / poly.polyval(1.0, den))


def plain_predictor_suits(inner: ControllerBase, model: Any) -> bool:
    """Whether ``inner`` keeps the plain predictor (F = 1) for the model's latency.

    The filter buys a ramp lead (and robustness at Nyquist) with averaging; a law that rejects a
    disturbance slowly gains little from the lead: one sample of latency raises its steady ramp
    error e by a factor (e + L) / e.  The plain predictor is kept when that factor is at most
    PLAIN_RAMP_COST and its linear loop is stable for every plant gain in PLAIN_GAIN_RANGE
    times the model's.  Decided for the input-output SMC engine (DSMC, IODSMC, DSMPC, the ARX
    MPOIDSMC), whose linear form is known; the state-space laws keep the filter.
    """
    latency = int(getattr(model, "latency_steps", 0))
    polys = getattr(inner, "linear_polynomials", None)
    if latency <= 0 or polys is None or inner.kind in LATENCY_UNCOMPENSATED:
        return False
    p_u, p_y = polys()
    d0 = int(model.delay_steps)
    lock = LinearLoop(tuple(p_u), tuple(p_y), tuple(model.alpha), tuple(model.arx_b), d0)
    plain = dataclasses.replace(lock, delay=d0 + latency)
    e_lock = lock.ramp_error()
    if not e_lock > 0.0 or plain.ramp_error() > PLAIN_RAMP_COST * e_lock:
        return False
    lo, hi = PLAIN_GAIN_RANGE
    return all(plain.pole_radius(g) < 1.0 for g in np.linspace(lo, hi, 21))


def compensate(inner: ControllerBase, model: Any) -> ControllerBase:
    """``inner`` behind the predictor for ``model.delay_steps + model.latency_steps`` (or as is).

    Laws in LATENCY_UNCOMPENSATED get the predictor for ``delay_steps`` only.
    """
    latency = int(getattr(model, "latency_steps", 0))
    if inner.kind in LATENCY_UNCOMPENSATED:
        latency = 0
    delay = int(model.delay_steps) + latency
    if delay <= 0:
        return inner
    taps = None
    if latency and not plain_predictor_suits(inner, model):
        taps = latency_taps(inner.kind, latency, model.alpha)
    return DelayCompensated(inner, model.alpha, model.arx_b, delay, taps)
