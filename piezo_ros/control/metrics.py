"""Tracking metrics of the book: RMSE (4.79), max error (4.80)/(6.32), PPE, hysteresis, chatter."""

from __future__ import annotations

import numpy as np

from piezo_ros._typing import Float1D

__all__ = [
    "hysteresis_width",
    "max_abs_error",
    "peak_to_peak_error",
    "rmse",
    "total_variation",
]


def rmse(e: Float1D) -> float:
    """sqrt(mean(e^2))  (4.79), (6.33)."""
    e = np.asarray(e, dtype=float)
    return float(np.sqrt(np.mean(e * e)))


def max_abs_error(e: Float1D) -> float:
    """max |e|  (4.80), (6.32) before scaling by the range."""
    return float(np.max(np.abs(np.asarray(e, dtype=float))))


def peak_to_peak_error(e: Float1D) -> float:
    """max(e) - min(e): the PPE of ch. 5 and ch. 7."""
    e = np.asarray(e, dtype=float)
    return float(np.max(e) - np.min(e))


def total_variation(u: Float1D) -> float:
    """sum |u_k - u_{k-1}|: the chattering measure used to compare controllers."""
    return float(np.sum(np.abs(np.diff(np.asarray(u, dtype=float)))))


def hysteresis_width(x_in: Float1D, y_out: Float1D, bins: int = 50) -> float:
    """Maximal vertical width of the loop y(x) as a fraction of the output range (ch. 4: h/H).

    Ascending and descending branches (by the sign of dx) are interpolated on a common grid of
    the input; the largest |y_up - y_down| is divided by max(y) - min(y).
    """
    x = np.asarray(x_in, dtype=float)
    y = np.asarray(y_out, dtype=float)
    dx = np.gradient(x)
    up = dx > 0
    down = dx < 0
    if up.sum() < 3 or down.sum() < 3:
        return 0.0
    lo = max(x[up].min(), x[down].min())
    hi = min(x[up].max(), x[down].max())
    span = hi - lo
    grid = np.linspace(lo + 0.02 * span, hi - 0.02 * span, bins)
    edges = np.linspace(lo, hi, 2 * bins + 1)

    def branch(mask: np.ndarray) -> np.ndarray:
        xs, ys = x[mask], y[mask]
        idx = np.digitize(xs, edges)
        cx = np.array([xs[idx == i].mean() for i in np.unique(idx)])
        cy = np.array([ys[idx == i].mean() for i in np.unique(idx)])
        order = np.argsort(cx)
        return np.interp(grid, cx[order], cy[order])

    width = float(np.max(np.abs(branch(up) - branch(down))))
    return width / float(np.max(y) - np.min(y))
