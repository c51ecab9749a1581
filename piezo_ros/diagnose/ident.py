"""Nominal linear model from the sim recording: ARX start, output-error (free-run) refinement.

Why output error: the diagnosis compares free-run simulations, so the nominal model must be good
in simulation, not one step ahead (an ARX fit on noisy data is biased in exactly that sense).
The order is chosen by free-run error on the held-out span; the smallest order within a few
percent of the best wins.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

from piezo_ros.diagnose.align import Recording
from piezo_ros.diagnose.model import DiscreteLinear
from piezo_ros.errors import IdentificationError

__all__ = ["LinearFit", "fit_arx", "identify_linear", "split_index"]

_MAX_OE_SAMPLES = 40_000


def split_index(n: int, start: int, fraction: float) -> int:
    """First held-out sample: ``fraction`` of the span after ``start`` is used for fitting."""
    return start + int(round((n - start) * fraction))


@dataclass(frozen=True, eq=False)
class LinearFit:
    """A chosen linear model and how well it simulates the held-out span [m]."""

    model: DiscreteLinear
    order: int
    holdout_rmse: float
    orders_tried: dict[int, float]


def fit_arx(rec: Recording, na: int, nb: int, stop: int) -> DiscreteLinear:
    """Least-squares ARX A(q) y = sum_j B_j(q) u_j + e on samples [.., stop) with valid lags."""
    y, u, ok = rec.y, rec.u, rec.valid
    lag = max(na, nb)
    k = np.arange(lag, stop)
    good = ok[k].copy()
    for i in range(1, na + 1):
        good &= ok[k - i]
    k = k[good]
    if k.size < 4 * (na + nb * rec.n_inputs):
        msg = f"{rec.name}: {k.size} usable samples for an ARX({na},{nb}) fit"
        raise IdentificationError(msg)
    cols = [-y[k - i] for i in range(1, na + 1)]
    for j in range(rec.n_inputs):
        cols += [u[k - i, j] for i in range(1, nb + 1)]
    phi = np.column_stack(cols)
    scale = np.maximum(np.std(phi, axis=0), 1e-300)
    theta, *_ = np.linalg.lstsq(phi / scale, y[k], rcond=None)
    theta = theta / scale
    a = np.concatenate([[1.0], theta[:na]])
    b = np.zeros((rec.n_inputs, nb + 1))
    for j in range(rec.n_inputs):
        b[j, 1:] = theta[na + j * nb : na + (j + 1) * nb]
    return DiscreteLinear(b, a, rec.sample_time)


def _rmse(rec: Recording, model: DiscreteLinear, start: int, stop: int) -> float:
    e = rec.y - model.simulate(rec.u)
    m = rec.valid[start:stop]
    val = float(np.sqrt(np.mean(e[start:stop][m] ** 2))) if np.any(m) else np.inf
    return val if np.isfinite(val) else np.inf


def _refine_oe(rec: Recording, start: DiscreteLinear, burn: int, stop: int) -> DiscreteLinear:
    """Free-run (output-error) least squares of all coefficients, started from ``start``."""
    na = start.a.size - 1
    nb = start.b.shape[1] - 1
    n_in = rec.n_inputs
    stop = min(stop, burn + _MAX_OE_SAMPLES)
    sub = slice(0, stop)
    u, y, ok = rec.u[sub], rec.y[sub], rec.valid[sub].copy()
    ok[:burn] = False
    scale = max(float(np.std(y[ok])), 1e-300)

    def build(theta: np.ndarray) -> DiscreteLinear:
        a = np.concatenate([[1.0], theta[:na]])
        b = np.zeros((n_in, nb + 1))
        b[:, 1:] = theta[na:].reshape(n_in, nb)
        return DiscreteLinear(b, a, rec.sample_time)

    def resid(theta: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            r = (y - build(theta).simulate(u))[ok] / scale
        return np.where(np.isfinite(r), np.clip(r, -1e6, 1e6), 1e6)

    theta0 = np.concatenate([start.a[1:], start.b[:, 1:].ravel()])
    try:
        sol = optimize.least_squares(resid, theta0, method="lm", x_scale="jac",
                                     max_nfev=60 * theta0.size)
    except (ValueError, np.linalg.LinAlgError):
        return start
    cand = build(sol.x)
    return cand if cand.is_stable() else start


def identify_linear(
    rec: Recording, max_order: int = 6, fraction: float = 0.6, burn: int = 0,
    tolerance: float = 0.03,
) -> LinearFit:
    """Choose and fit the linear model of ``rec`` by held-out free-run error.

    Raises
    ------
    IdentificationError
        No order gives a stable model.
    """
    stop = split_index(rec.n, burn, fraction)
    tried: dict[int, float] = {}
    fits: dict[int, DiscreteLinear] = {}
    for order in range(1, max_order + 1):
        try:
            arx = fit_arx(rec, order, order, stop)
        except IdentificationError:
            break
        cand = arx if arx.is_stable() else None
        b0 = burn
        refined = _refine_oe(rec, arx if cand else _stabilised(arx), b0, stop)
        best = refined
        if cand is not None and _rmse(rec, cand, b0, stop) < _rmse(rec, refined, b0, stop):
            best = cand
        if not best.is_stable():
            continue
        fits[order] = best
        tried[order] = _rmse(rec, best, stop, rec.n)
    if not fits:
        msg = f"{rec.name}: no stable linear model up to order {max_order}"
        raise IdentificationError(msg)
    best_rmse = min(tried.values())
    order = min(o for o, r in tried.items() if r <= best_rmse * (1.0 + tolerance))
    return LinearFit(fits[order], order, tried[order], tried)


def _stabilised(model: DiscreteLinear) -> DiscreteLinear:
    """Reflect unstable poles into the unit circle (a start for the OE refinement)."""
    roots = np.roots(model.a)
    roots = np.where(np.abs(roots) >= 1.0, 0.98 / np.conj(roots), roots)
    a = np.real(np.poly(roots))
    gain = np.sum(model.a) / np.sum(a) if np.sum(a) != 0 else 1.0
    return DiscreteLinear(model.b / gain, a, model.sample_time)
