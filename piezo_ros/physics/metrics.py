"""Loop metrics of the book: hysteresis width h/H (Fig. 4.2; ch. 3 definition)."""

from __future__ import annotations

import numpy as np

from piezo_ros._typing import Float1D

__all__ = ["hysteresis_loop_width"]


def hysteresis_loop_width(u: Float1D, y: Float1D, n_grid: int = 400) -> float:
    """h / H: max |descending - ascending| output at equal input over the output range.

    Xu & Tan (2016): "max ascending/descending deviation" h over the peak-to-peak output H
    (ch. 4: 11.3 um / 78.4 um = 14.4 %). Pass one or more whole periods of a periodic input;
    samples with du > 0 form the ascending branch, du < 0 the descending one, each averaged
    over cycles by interpolation on a common input grid inside both branches' ranges.
    Returns a fraction (0.144, not 14.4).
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1 or u.size < 4:
        msg = f"u and y must be 1-D of equal length >= 4, got {u.shape} and {y.shape}"
        raise ValueError(msg)
    du = np.diff(u)
    uu, yy = u[1:], y[1:]
    up, dn = du > 0, du < 0
    if not up.any() or not dn.any():
        msg = "the input must both rise and fall to form a loop"
        raise ValueError(msg)
    lo = max(uu[up].min(), uu[dn].min())
    hi = min(uu[up].max(), uu[dn].max())
    if not hi > lo:
        msg = "ascending and descending branches do not overlap in u"
        raise ValueError(msg)
    grid = np.linspace(lo, hi, n_grid)
    branches = []
    for sel in (up, dn):
        order = np.argsort(uu[sel], kind="stable")
        branches.append(np.interp(grid, uu[sel][order], yy[sel][order]))
    h = float(np.max(np.abs(branches[1] - branches[0])))
    span = float(np.max(y) - np.min(y))
    if span <= 0:
        msg = "the output does not move (zero peak-to-peak range)"
        raise ValueError(msg)
    return h / span
