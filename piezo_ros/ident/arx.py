"""ARX least squares with order selection (the input-output model IODSMC needs, (7.12)).

y_k + a_1 y_{k-1} + ... + a_n y_{k-n} = b_1 u_{k-1} + ... + b_m u_{k-m} + c + e_k

``c`` (an offset) is estimated and dropped from the model: the controllers' one-step-delayed
disturbance estimate absorbs it.  Orders are chosen by the free-run simulation error on a held-out
tail of the data (default) or by AIC on the one-step residuals of the fitting span.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from piezo_ros._typing import Float1D
from piezo_ros.errors import IdentificationError

__all__ = ["ArxCandidate", "ArxFit", "fit_arx", "select_arx", "simulate_arx"]


@dataclass(frozen=True, slots=True)
class ArxCandidate:
    """Score of one (n, m) order pair."""

    n: int
    m: int
    aic: float
    holdout_nrmse: float


@dataclass(frozen=True, slots=True)
class ArxFit:
    """Fitted ARX model (a, b) with its orders and the table of candidates it was chosen from."""

    a: tuple[float, ...]
    b: tuple[float, ...]
    offset: float
    n: int
    m: int
    criterion: str
    holdout_nrmse: float
    aic: float
    candidates: tuple[ArxCandidate, ...] = field(default=())

    @property
    def dc_gain(self) -> float:
        """Static gain [m/V]."""
        return sum(self.b) / (1.0 + sum(self.a))

    def summary(self) -> str:
        """One line: orders, score, zeros (minimum phase matters for IODSMC)."""
        zeros = np.roots(self.b) if len(self.b) > 1 else np.zeros(0)
        mp = "minimum phase" if np.all(np.abs(zeros) < 1.0) else "NON-minimum phase"
        return (
            f"ARX(n={self.n}, m={self.m}) by {self.criterion}: hold-out NRMSE "
            f"{self.holdout_nrmse:.4g}, AIC {self.aic:.1f}, "
            f"DC gain {self.dc_gain * 1e6:.4g} um/V, {mp}"
        )


def _regressors(u: np.ndarray, y: np.ndarray, n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    k0 = max(n, m)
    rows = y.size - k0
    cols = [-y[k0 - i : k0 - i + rows] for i in range(1, n + 1)]
    cols += [u[k0 - j : k0 - j + rows] for j in range(1, m + 1)]
    cols.append(np.ones(rows))
    return np.column_stack(cols), y[k0:]


def fit_arx(
    u: Float1D, y: Float1D, n: int, m: int, rows: np.ndarray | None = None
) -> tuple[tuple[float, ...], tuple[float, ...], float, float]:
    """Least-squares ARX(n, m): returns (a, b, offset, residual variance).

    ``rows`` optionally selects the equation rows (sample indices k >= max(n, m)) to fit on.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if n < 0 or m < 1:
        msg = f"fit_arx: orders n = {n}, m = {m}; need n >= 0 and m >= 1"
        raise IdentificationError(msg)
    phi, target = _regressors(u, y, n, m)
    if rows is not None:
        k0 = max(n, m)
        sel = rows[rows >= k0] - k0
        phi, target = phi[sel], target[sel]
    if phi.shape[0] <= 2 * phi.shape[1]:
        msg = f"fit_arx: {y.size} samples are too few for ARX({n}, {m})"
        raise IdentificationError(msg)
    # Scale columns for conditioning (positions ~1e-6 m, commands ~1 V).
    scale = np.max(np.abs(phi), axis=0)
    scale[scale == 0.0] = 1.0
    theta, *_ = np.linalg.lstsq(phi / scale, target, rcond=None)
    theta = theta / scale
    res = target - phi @ theta
    a = tuple(float(v) for v in theta[:n])
    b = tuple(float(v) for v in theta[n : n + m])
    return a, b, float(theta[-1]), float(np.mean(res * res))


def simulate_arx(
    a: Iterable[float],
    b: Iterable[float],
    u: Float1D,
    y0: Float1D | None = None,
    offset: float = 0.0,
) -> Float1D:
    """Free-run simulation of the ARX model for command u (initial outputs y0, default 0)."""
    a_arr = np.asarray(tuple(a), dtype=float)
    b_arr = np.asarray(tuple(b), dtype=float)
    u = np.asarray(u, dtype=float)
    num = np.concatenate([[0.0], b_arr])
    den = np.concatenate([[1.0], a_arr])
    k0 = max(a_arr.size, b_arr.size)
    if y0 is None or k0 == 0:
        return signal.lfilter(num, den, u) + signal.lfilter([1.0], den, np.full(u.size, offset))
    y = np.zeros(u.size)
    y[:k0] = np.asarray(y0, dtype=float)[:k0]
    # from k0 on: the recursion with the first k0 samples as its past (lfiltic), plus the
    # constant offset's response from rest (superposition)
    zi = signal.lfiltic(num, den, y[k0 - 1 :: -1], u[k0 - 1 :: -1])
    rest = np.full(u.size - k0, offset)
    y[k0:] = signal.lfilter(num, den, u[k0:], zi=zi)[0] + signal.lfilter([1.0], den, rest)
    return y


def select_arx(
    u: Float1D,
    y: Float1D,
    orders: Iterable[tuple[int, int]] | None = None,
    criterion: str = "holdout",
    holdout: float = 0.5,
) -> ArxFit:
    """Fit every (n, m) in ``orders`` on half the data; choose the best; refit on all data.

    The data are cut into 20 blocks; even blocks are fitted, odd blocks (their first
    ``holdout / 0.5`` part) are held out.  criterion "holdout": smallest free-run NRMSE on the
    held-out blocks, each simulated from its measured start (a simulation score, not a one-step
    R^2), smallest model within 5 % of the best; "aic": smallest N log(var) + 2 (n + m + 1).
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        msg = "select_arx: command and position must be equal-length 1-D arrays"
        raise IdentificationError(msg)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        msg = "select_arx: command or position contains NaN/inf"
        raise IdentificationError(msg)
    if criterion not in ("holdout", "aic"):
        msg = f"select_arx: criterion = {criterion!r}, must be holdout or aic"
        raise IdentificationError(msg)
    if not 0.05 <= holdout <= 0.5:
        msg = f"select_arx: holdout = {holdout!r}, must be in [0.05, 0.5]"
        raise IdentificationError(msg)
    grid = (
        list(orders)
        if orders is not None
        else [(n, m) for n in range(1, 7) for m in range(1, n + 1)]
    )
    # Interleaved blocks: fit on even blocks, free-run validate on odd blocks.  A contiguous
    # tail would hold other frequencies than the fit span for a swept sine.
    n_blocks = 20
    edges = np.linspace(0, u.size, n_blocks + 1).astype(int)
    fit_rows = np.concatenate([np.arange(edges[i], edges[i + 1]) for i in range(0, n_blocks, 2)])
    val_blocks = [(edges[i], edges[i + 1]) for i in range(1, n_blocks, 2)]
    if holdout != 0.5:
        # holdout fraction: shrink the validation blocks from their start
        keep = holdout / 0.5
        val_blocks = [(lo, lo + max(int((hi - lo) * keep), 8)) for lo, hi in val_blocks]
    spread = float(np.std(y)) or 1.0
    cands: list[ArxCandidate] = []
    for n, m in grid:
        try:
            a, b, off, var = fit_arx(u, y, n, m, rows=fit_rows)
        except IdentificationError:
            continue
        k = n + m + 1
        aic = fit_rows.size * math.log(max(var, 1e-300)) + 2.0 * k
        k0 = max(n, m)
        sq = 0.0
        cnt = 0
        stable = True
        for lo, hi in val_blocks:
            lo = max(lo, k0)
            if hi - lo <= k0:
                continue
            with np.errstate(over="ignore", invalid="ignore"):  # unstable candidates
                sim = simulate_arx(a, b, u[lo - k0 : hi], y0=y[lo - k0 : lo], offset=off)[k0:]
            if not np.all(np.isfinite(sim)) or np.max(np.abs(sim)) > 1e3 * (
                np.max(np.abs(y)) + 1e-30
            ):
                stable = False
                break
            sq += float(np.sum((sim - y[lo:hi]) ** 2))
            cnt += hi - lo
        nrmse = float(np.sqrt(sq / max(cnt, 1)) / spread) if stable and cnt else math.inf
        cands.append(ArxCandidate(n=n, m=m, aic=aic, holdout_nrmse=nrmse))
    if not cands:
        msg = "select_arx: no order could be fitted (too few samples)"
        raise IdentificationError(msg)
    if criterion == "holdout":
        finite = [c for c in cands if math.isfinite(c.holdout_nrmse)]
        if not finite:
            msg = "select_arx: every candidate model is unstable on the held-out data"
            raise IdentificationError(msg)
        best_score = min(c.holdout_nrmse for c in finite)
        # Parsimony: the smallest model within 5 % of the best score.
        ok = [c for c in finite if c.holdout_nrmse <= best_score * 1.05 + 1e-12]
        best = min(ok, key=lambda c: (c.n + c.m, c.holdout_nrmse))
    else:
        best = min(cands, key=lambda c: c.aic)
    a, b, off, _ = fit_arx(u, y, best.n, best.m)
    return ArxFit(
        a=a,
        b=b,
        offset=off,
        n=best.n,
        m=best.m,
        criterion=criterion,
        holdout_nrmse=best.holdout_nrmse,
        aic=best.aic,
        candidates=tuple(cands),
    )
