"""Hysteresis models from a recording of command u [V] and position y [m] (Xu & Tan ch. 2-3).

* :func:`fit_bouc_wen` - Bouc-Wen (2.1)-(2.3), n = 1, in two steps as in ch. 3: the linear
  dynamics (a1, a0) come from the small-signal model, then (D, alpha, beta, gamma) minimise the
  mean squared output error (2.3)/(3.3); with ``identify_dynamics`` ch. 2's seven parameters
  (m, b, k, d, alpha, beta, gamma: the dynamics too) minimise (2.3) together.  The book
  searches with PSO; a multi-start trust-region least squares on the exact (ZOH) forward
  simulation finds the same minimum deterministically.
* :func:`fit_mpi` - modified PI (2.10) with the book's thresholds (2.38)-(2.39), zero initial
  states, and the weights w_h, w*_s that minimise the error model (2.40); the error model is
  linear in the weights, so a bounded linear least squares replaces PSO.  w*_s0 = 1 fixes
  the scale; the forward dead zone follows from the involution (2.16)-(2.18).
* :func:`fit_lssvm_inverse` - inverse LSSVM (Fig. 2.16b): inputs the 50 Hz zero-phase
  filtered position and its velocity (2.41), output the command; (gamma, sigma) and
  optionally the velocity interval by blocked cross-validation (or leave-one-out).
* :func:`fit_lssvm_h` - ch. 3 LSSVM model of h (3.6), (3.8)-(3.15).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import optimize, signal

from piezo_ros.control.feedforward import HysteresisRegressor
from piezo_ros.control.lssvm import LSSVM, select_lssvm
from piezo_ros.errors import ModelError
from piezo_ros.physics.hysteresis import (
    BoucWen,
    ModifiedPI,
    PrandtlIshlinskii,
    _inverse_thresholds,
    _inverse_weights,
    bouc_wen_h,
    play_operator,
)

__all__ = [
    "VELOCITY_STEPS",
    "BoucWenFit",
    "first_reversal",
    "fit_bouc_wen",
    "fit_lssvm_h",
    "fit_lssvm_inverse",
    "fit_mpi",
    "floor_command",
    "hysteresis_target",
    "midpoints",
    "prefilter",
    "simulate_bouc_wen",
]


def _check(u: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
    ua = np.asarray(u, dtype=float).ravel()
    ya = np.asarray(y, dtype=float).ravel()
    if ua.size != ya.size or ua.size < 20:
        msg = f"recording: command ({ua.size}) and position ({ya.size}) need >= 20 paired samples"
        raise ModelError(msg)
    if not (np.all(np.isfinite(ua)) and np.all(np.isfinite(ya))):
        msg = "recording: command and position must be finite"
        raise ModelError(msg)
    return ua, ya


def prefilter(y: Any, dt: float, cutoff: float = 50.0, order: int = 4) -> np.ndarray:
    """Zero-phase low-pass (filtfilt, Butterworth) at ``cutoff`` Hz; identity if above Nyquist."""
    ya = np.asarray(y, dtype=float)
    nyq = 0.5 / dt
    if cutoff >= nyq:
        return ya.copy()
    b, a = signal.butter(order, cutoff / nyq)
    return np.asarray(signal.filtfilt(b, a, ya), dtype=float)


# --------------------------------------------------------------------------- Bouc-Wen


@dataclass(frozen=True)
class BoucWenFit:
    """Identified Bouc-Wen (volts form): y'' + a1 y' + a0 y = a0 D (u - h)."""

    hysteresis: BoucWen
    gain: float
    a1: float
    a0: float
    rmse: float

    def to_mapping(self) -> dict[str, Any]:
        """The ``feedforward`` mapping of make_feedforward (type bouc_wen); a dynamic model
        carries its own (a1, a0), which may be identified rather than the stage model's."""
        out: dict[str, Any] = {
            "type": "bouc_wen",
            "alpha": self.hysteresis.alpha,
            "beta": self.hysteresis.beta,
            "gamma": self.hysteresis.gamma,
            "gain": self.gain,
            "dynamic": self.a0 > 0.0,
        }
        if self.a0 > 0.0:
            out |= {"a1": self.a1, "a0": self.a0}
        return out


def simulate_bouc_wen(
    u: Any,
    dt: float,
    gain: float,
    alpha: float,
    beta: float,
    gamma: float,
    a1: float = 0.0,
    a0: float = 0.0,
) -> np.ndarray:
    """Forward model output for a held (ZOH) input sequence from rest (y_k before u_k acts)."""
    ua = np.asarray(u, dtype=float)
    w = ua - bouc_wen_h(ua, 0.0, 0.0, alpha, beta, gamma)
    if a0 <= 0.0:
        return gain * w
    numd, dend, _ = signal.cont2discrete(([gain * a0], [1.0, a1, a0]), dt, method="zoh")
    return np.asarray(signal.lfilter(np.ravel(numd), dend, w), dtype=float)


def fit_bouc_wen(
    u: Any,
    y: Any,
    dt: float,
    a1: float = 0.0,
    a0: float = 0.0,
    starts: int = 6,
    identify_dynamics: bool = False,
) -> BoucWenFit:
    """(D, alpha, beta, gamma) minimising (2.3) with the dynamics (a1, a0) fixed.

    beta = |gamma| + exp(p) keeps the loop bounded; alpha >= 0.  Starts spread over the
    loop-shape space (gamma/beta from -0.9 to 0.9), the best final error wins.

    ``identify_dynamics`` (needs a0 > 0, the starting model): ch. 2's seven parameters (m,
    b, k, d, alpha, beta, gamma; m, b, k up to their common scale) minimise (2.3) together,
    from the same starts: the book's ch. 2 fits the dynamics to the record too (ch. 3 takes
    them from the linear model, the default here).  The dynamics are searched as b/k and
    m/k (a1 = (b/k) / (m/k), a0 = 1 / (m/k)): far below the mode the response is nearly
    linear in them (y ~ D (w - (b/k) w' - (m/k) w'')), where (wn, zeta) stall the trust
    region.  On a record of slow swings the identified (a1, a0) are what best carries the
    stage's rate dependence (creep, viscoelastic lag), not its resonance.
    """
    ua, ya = _check(u, y)
    if identify_dynamics and a0 <= 0.0:
        msg = "fit_bouc_wen: identify_dynamics needs a starting second-order model (a0 > 0)"
        raise ModelError(msg)
    span = float(np.ptp(ua)) or 1.0
    d0 = float(np.polyfit(ua, ya, 1)[0]) or 1e-6
    dyn0 = [a1 / a0, 1.0 / a0] if identify_dynamics else []

    def unpack(p: np.ndarray) -> tuple[float, float, float, float, float, float]:
        d, alpha, g, lp = (float(v) for v in p[:4])
        dyn = (a1, a0) if not identify_dynamics else (float(p[4] / p[5]), float(1.0 / p[5]))
        return d, alpha, abs(g) + math.exp(lp), g, *dyn

    def resid(p: np.ndarray) -> np.ndarray:
        return (simulate_bouc_wen(ua, dt, *unpack(p)) - ya) / (abs(d0) * span)

    lo = [-np.inf, 0.0, -np.inf, -30.0, *([0.0, 1e-6 * dyn0[1]] if dyn0 else [])]
    hi = [np.inf, 5.0, np.inf, 30.0, *([np.inf, np.inf] if dyn0 else [])]
    best: Any = None
    for i in range(starts):
        ratio = -0.9 + 1.8 * i / max(starts - 1, 1)
        beta0 = 3.0 / span
        lp0 = math.log(beta0 * (1 - abs(ratio)) + 1e-3 / span)
        p0 = np.array([d0, 0.3, ratio * beta0, lp0, *dyn0])
        res = optimize.least_squares(
            resid,
            p0,
            bounds=(lo, hi),
            x_scale=np.array([abs(d0), 0.1, beta0, 1.0, *dyn0]),
            max_nfev=400,
        )
        if best is None or res.cost < best.cost:
            best = res
    d, alpha, beta, g, fa1, fa0 = unpack(best.x)
    err = simulate_bouc_wen(ua, dt, d, alpha, beta, g, fa1, fa0) - ya
    return BoucWenFit(BoucWen(alpha, beta, g), d, fa1, fa0, float(np.sqrt(np.mean(err * err))))


# --------------------------------------------------------------------------- MPI


def fit_mpi(u: Any, y: Any, n: int = 12, m: int = 6) -> ModifiedPI:
    """MPI (2.10) from (u, y) via the error model (2.40) with thresholds (2.38)-(2.39).

    Returns the forward operator (volts -> metres).  w_h >= 0 and the inverse dead-zone
    weights keep positive cumulative sums, so both (2.12)-(2.13) and (2.16)-(2.17) exist.
    u_k is paired with the position in the middle of its hold interval (:func:`midpoints`).
    """
    u_all, y_all = _check(u, y)
    ua = u_all[:-1]
    ya = 0.5 * (y_all[:-1] + y_all[1:])
    r = tuple(i / (n + 1) * float(np.max(np.abs(ua))) for i in range(n + 1))  # (2.38)
    ds = tuple(j / (m + 1) * float(np.max(np.abs(ya))) for j in range(m + 1))  # (2.39)
    plays = PrandtlIshlinskii(r, (1.0,) * (n + 1)).plays(ua)  # y0 = 0
    dz = np.column_stack([ya if d == 0.0 else np.maximum(ya - d, 0.0) for d in ds])
    # (2.40): plays @ w_h - dz @ w*_s = 0 with w*_s0 = 1  ->  plays @ w_h - dz[:,1:] @ w = y
    a = np.hstack([plays, -dz[:, 1:]])
    scale = np.max(np.abs(a), axis=0)
    scale[scale == 0.0] = 1.0
    lo = np.concatenate([np.zeros(n + 1), np.full(m, -1.0 / m)])
    hi = np.concatenate([np.full(n + 1, np.inf), np.full(m, np.inf)])
    lo[0] = 1e-12
    sol = optimize.lsq_linear(a / scale, ya, bounds=(lo * scale, hi * scale)).x / scale
    w_h = tuple(float(v) for v in sol[: n + 1])
    w_s_inv = (1.0, *(float(v) for v in sol[n + 1 :]))
    acc = np.cumsum(w_s_inv)
    if np.any(acc <= 0.0):
        msg = "fit_mpi: the inverse dead-zone slopes are not all positive; use smaller m"
        raise ModelError(msg)
    # forward dead zone from the involution (2.16)-(2.18) applied to (w*_s, d*)
    return ModifiedPI(r, w_h, _inverse_thresholds(ds, w_s_inv), _inverse_weights(w_s_inv))


# --------------------------------------------------------------------------- LSSVM


def midpoints(y: Any, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y, y', y'') at t_k + T/2 for k = 0..N-2: the instant the held command u_k targets.

    y_mid = (y_k + y_{k+1})/2, y' = (y_{k+1} - y_k)/T, y'' = central difference of y'.
    """
    ya = np.asarray(y, dtype=float)
    vel = np.diff(ya) / dt
    acc = np.gradient(vel, dt) if vel.size > 1 else np.zeros_like(vel)
    return 0.5 * (ya[:-1] + ya[1:]), vel, acc


def _decimate_step(n: int, n_max: int) -> int:
    return max(1, math.ceil(n / n_max))


def _decimate_index(n: int, n_max: int) -> np.ndarray:
    return np.arange(0, n, _decimate_step(n, n_max))


def first_reversal(y: Any, tol: float = 0.02) -> int:
    """Index of the first turning point of ``y``: the extremum of its first motion, found
    once ``y`` has come back from it by ``tol`` of its range (so filtered noise at rest is no
    reversal); 0 if ``y`` never moves or never comes back (nothing to skip)."""
    ya = np.asarray(y, dtype=float).ravel()
    band = tol * float(np.ptp(ya)) if ya.size else 0.0
    dev = ya - ya[0]
    moved = np.flatnonzero(np.abs(dev) > band)
    if band <= 0.0 or moved.size == 0:
        return 0
    z = math.copysign(1.0, dev[moved[0]]) * ya  # the first motion is upwards in z
    back = np.flatnonzero(np.maximum.accumulate(z) - z > band)
    if back.size == 0:
        return 0
    return int(np.argmax(z[: back[0]]))


def floor_command(u: Any, y: Any, dt: float, floor_m: float, cutoff: float = 50.0) -> float:
    """The command [V] at which the record's descending branches pass the position
    ``floor_m`` (median over every downward crossing of the ``cutoff`` filtered position
    while the command falls; linear between samples).

    The level a training excitation should turn at so that its lower reversals lie where
    those of an operating range starting at ``floor_m`` do: a memoryless inverse learns
    only the branches its training runs."""
    ua, ya = _check(u, y)
    yf = prefilter(ya, dt, cutoff)
    falling = np.diff(ua) < 0.0
    k = np.flatnonzero(falling[:-1] & (yf[:-2] > floor_m) & (yf[1:-1] <= floor_m))
    if k.size == 0:
        msg = f"floor_command: no descending branch of the record passes {floor_m!r} m"
        raise ModelError(msg)
    w = (yf[k] - floor_m) / (yf[k] - yf[k + 1])
    return float(np.median(ua[k] + w * (ua[k + 1] - ua[k])))


# candidate velocity intervals of (2.41) for a leave-one-out choice, in training spacings.
# Not the default: on ch2_stage leave-one-out picks 4 (0.08 s), and the feed-forward is then
# worse on every closed-loop reference than with the book's one spacing (docs/control.md)
VELOCITY_STEPS = (1, 2, 3, 4, 5, 6, 7, 8)


def fit_lssvm_inverse(
    u: Any,
    y: Any,
    dt: float,
    cutoff: float = 50.0,
    n_max: int = 500,
    velocity_steps: Sequence[int] = (1,),
    play_fractions: Sequence[float] = (),
    skip_virgin: bool = True,
    acceleration: bool = False,
    folds: int | None = 10,
    **grid: Any,
) -> tuple[LSSVM, dict[str, Any]]:
    """Inverse LSSVM: (y_f, y_f') -> u, y_f the zero-phase ``cutoff`` filtered position.

    At most ``n_max`` evenly spaced samples train the model (book: 500 at 0.02 s).  The
    velocity is the backward difference (2.41) of the position at the middle of each
    command's hold interval (:func:`midpoints`, as the feed-forward takes the reference)
    over T_v = j training spacings (default j = 1, the book's); with several j in
    ``velocity_steps`` (e.g. :data:`VELOCITY_STEPS`) j is chosen with (gamma, sigma) by the
    smallest validation error (T_v decides how much of the path's past the memoryless
    map sees).  The validation (the book's Bayesian inference is not reproduced): ``folds``
    contiguous blocks of the training samples (default 10, blocked cross-validation,
    ``info["cv_rmse"]``), or ``folds=None`` exact leave-one-out (``info["loo_rmse"]``, given
    at the chosen point either way).  Leave-one-out on samples 0.02 s apart along one record
    scores interpolation between neighbours of the same path and picks narrow kernels
    whose ripple a new reference meets (docs/control.md, ch. 2).  Every candidate trains on
    the same samples (those with the longest candidate's history), so their errors compare.
    ``info["velocity_interval"]`` = T_v, which the feed-forward must use;
    ``info["velocity_loo"]`` the best validation error per candidate T_v.

    ``play_fractions`` (not the book's; the feed-forward type ``lssvm_play``): thresholds
    r_i = f_i max|y_f| ((2.38) applied to the position) whose play states y_f - P_r[y_f]
    (2.4), run from 0 over the whole record, join the inputs; ``info["play_thresholds"]``.

    ``skip_virgin`` (default; the book is silent): without play states, training samples
    start at the first reversal of y_f (:func:`first_reversal`).  A record that starts at
    rest begins on the initial loading (virgin) curve, a branch the loops never revisit
    (from the first turning point on, the memory of the rest state is wiped out); to a
    memoryless f(y, y') it is the same (y, y') as later ascending branches with another u
    (on ch2_stage those samples have the largest leave-one-out residuals, 0.3-0.6 V against
    0.11 V RMS).  ``info["train_start"]`` [s] is the first training sample's time.

    ``acceleration`` (not the book's; the feed-forward's ``acceleration: true``): the second
    backward difference over the same T_v, (y(t) - 2 y(t - T_v) + y(t - 2 T_v)) / T_v^2,
    joins the inputs after the velocity.  Near a turning point y_turn - y = y'^2 / (2 |y''|),
    so with the curvature the memoryless map knows how far the path is past its last
    reversal whatever the swing's rate; with (y, y') alone it infers that distance from the
    curvature the training's swings had at that level (docs/control.md, ch. 2).
    """
    ua, ya = _check(u, y)
    steps = sorted({int(j) for j in velocity_steps})
    if not steps or steps[0] < 1:
        msg = f"fit_lssvm_inverse: velocity_steps {velocity_steps!r} must be integers >= 1"
        raise ModelError(msg)
    ym = midpoints(prefilter(ya, dt, cutoff), dt)[0]
    if any(not 0.0 < f < 1.0 for f in play_fractions):
        msg = f"fit_lssvm_inverse: play_fractions {play_fractions!r} must lie in (0, 1)"
        raise ModelError(msg)
    r_play = [float(f) * float(np.max(np.abs(ym))) for f in play_fractions]
    states = [ym - play_operator(ym, r, 0.0) for r in r_play]
    step = _decimate_step(ym.size, n_max)
    start = first_reversal(ym) if skip_virgin else 0
    reach = (2 if acceleration else 1) * steps[-1] * step  # the oldest sample an input needs
    idx = np.arange(max(reach, start), ym.size, step)
    if idx.size < 3:
        msg = f"fit_lssvm_inverse: the record is too short for a {steps[-1]}-spacing velocity"
        raise ModelError(msg)
    best: tuple[LSSVM, dict[str, Any]] | None = None
    per_interval: dict[float, float] = {}
    for j in steps:
        lag = j * step
        vel = (ym[idx] - ym[idx - lag]) / (lag * dt)  # (2.41)
        cols = [ym[idx], vel]
        if acceleration:  # idx >= 2 lag (reach): the second difference has its history
            cols.append((vel - (ym[idx - lag] - ym[idx - 2 * lag]) / (lag * dt)) / (lag * dt))
        x = np.column_stack([*cols, *(st[idx] for st in states)])
        model, info = select_lssvm(x, ua[:-1][idx], folds=folds, **grid)
        info["score"] = info.get("cv_rmse", info["loo_rmse"])
        per_interval[lag * dt] = info["score"]
        if best is None or info["score"] < best[1]["score"]:
            best = (model, {**info, "velocity_interval": lag * dt})
    assert best is not None
    return best[0], {
        **best[1],
        "velocity_loo": per_interval,
        "play_thresholds": r_play,
        "train_start": float(idx[0] * dt),
        "acceleration": bool(acceleration),
    }


def hysteresis_target(
    u: Any, y: Any, dt: float, a1: float, a0: float, b0: float, cutoff: float | None = 50.0
) -> np.ndarray:
    """h_k (3.6) = y'' + a1 y' + a0 y - b0 u_k at t_k + T/2, k = 0..N-2 (filtered y)."""
    ua, ya = _check(u, y)
    yf = ya if cutoff is None else prefilter(ya, dt, cutoff)
    ym, vel, acc = midpoints(yf, dt)
    return acc + a1 * vel + a0 * ym - b0 * ua[:-1]


def fit_lssvm_h(
    u: Any,
    y: Any,
    dt: float,
    a1: float,
    a0: float,
    b0: float,
    orders: tuple[tuple[int, int], ...] = ((1, 1), (2, 2), (3, 3)),
    cutoff: float | None = 50.0,
    n_max: int = 800,
    **grid: Any,
) -> tuple[LSSVM, HysteresisRegressor, dict[str, float]]:
    """LSSVM of h (3.8)-(3.15) on the causal regressor [u_{k-1..k-m}, h_{k-1..k-l}].

    Trained series-parallel (measured h lags, (3.6)); the feed-forward then runs it on its
    own outputs.  The orders (m, l) and (gamma, sigma) are those of the smallest
    leave-one-out error of h on the training record.
    """
    ua, _ = _check(u, y)
    h = hysteresis_target(ua, y, dt, a1, a0, b0, cutoff)
    best: tuple[LSSVM, HysteresisRegressor, dict[str, float]] | None = None
    for m, l in orders:
        reg = HysteresisRegressor(m, l)
        x, target = reg.matrix(ua[:-1], h)
        idx = _decimate_index(target.size, n_max)
        model, info = select_lssvm(x[idx], target[idx], **grid)
        if best is None or info["loo_rmse"] < best[2]["loo_rmse"]:
            best = (model, reg, {**info, "m": float(m), "l": float(l)})
    if best is None:
        msg = "fit_lssvm_h: no orders given"
        raise ModelError(msg)
    return best
