"""Least-squares support vector machine regression (Xu & Tan 2016, (2.19)-(2.32), (3.10)-(3.15)).

An LSSVM is kernel ridge regression with a bias: training solves one linear system (2.27)

    [ 0    1^T           ] [b]   [0]
    [ 1    Omega + I/gam ] [a] = [y],      Omega_ij = K(x_i, x_j) = exp(-|x_i - x_j|^2 / sigma^2)

and a prediction is y(x) = sum_i a_i K(x, x_i) + b (2.30)-(2.32).  Inputs and output are
min-max normalised to [0, 1] with the training ranges (2.42).

The book tunes (gamma, sigma) by Bayesian inference; here they are chosen on a grid by the
exact leave-one-out error, which for an LSSVM costs one matrix inverse per grid point
(r_i = a_i / (C^-1)_ii, Cawley & Talbot 2004), or by blocked cross-validation (contiguous
folds), the score for samples along one record (neighbours on the same path).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import linalg

from piezo_ros.errors import ModelError

__all__ = ["LSSVM", "blocked_cv_residuals", "fit_lssvm", "loo_residuals", "select_lssvm"]


def _kernel(a: np.ndarray, b: np.ndarray, sigma: float) -> np.ndarray:
    """RBF kernel matrix (2.31): exp(-|a_i - b_j|^2 / sigma^2)."""
    d2 = np.sum(a * a, axis=1)[:, None] + np.sum(b * b, axis=1)[None, :] - 2.0 * a @ b.T
    return np.exp(-np.maximum(d2, 0.0) / (sigma * sigma))


def _system(xn: np.ndarray, gamma: float, sigma: float) -> np.ndarray:
    """The coefficient matrix of (2.27), bias first."""
    n = xn.shape[0]
    c = np.empty((n + 1, n + 1))
    c[0, 0] = 0.0
    c[0, 1:] = 1.0
    c[1:, 0] = 1.0
    c[1:, 1:] = _kernel(xn, xn, sigma) + np.eye(n) / gamma
    return c


@dataclass(frozen=True)
class LSSVM:
    """A trained LSSVM (normalised support vectors, support values, bias and the scalings)."""

    support: np.ndarray  # (N, d) normalised training inputs
    alpha: np.ndarray  # (N,) support values
    bias: float
    gamma: float
    sigma: float
    x_min: np.ndarray  # (d,) training input minima (2.42)
    x_span: np.ndarray  # (d,) training input ranges
    y_min: float
    y_span: float

    @property
    def dim(self) -> int:
        """Number of inputs."""
        return int(self.support.shape[1])

    def _norm(self, x: Any) -> np.ndarray:
        arr = np.atleast_2d(np.asarray(x, dtype=float))
        return (arr - self.x_min) / self.x_span

    def predict(self, x: Any) -> np.ndarray:
        """y(x) (2.32) for inputs of shape (M, d) (or one input of shape (d,))."""
        k = _kernel(self._norm(x), self.support, self.sigma)
        return (k @ self.alpha + self.bias) * self.y_span + self.y_min

    def predict_one(self, x: Sequence[float]) -> float:
        """y(x) for one input vector (the per-sample call of the controllers)."""
        xn = (np.asarray(x, dtype=float) - self.x_min) / self.x_span
        d = self.support - xn
        k = np.exp(-np.einsum("ij,ij->i", d, d) / (self.sigma * self.sigma))
        return float((k @ self.alpha + self.bias) * self.y_span + self.y_min)

    def to_mapping(self) -> dict[str, Any]:
        """YAML/JSON-ready mapping (floats)."""
        return {
            "gamma": self.gamma,
            "sigma": self.sigma,
            "bias": self.bias,
            "x_min": self.x_min.tolist(),
            "x_span": self.x_span.tolist(),
            "y_min": self.y_min,
            "y_span": self.y_span,
            "alpha": self.alpha.tolist(),
            "support": self.support.tolist(),
        }

    @classmethod
    def from_mapping(cls, data: Any) -> LSSVM:
        """The inverse of :meth:`to_mapping`."""
        try:
            support = np.atleast_2d(np.asarray(data["support"], dtype=float))
            alpha = np.asarray(data["alpha"], dtype=float)
            out = cls(
                support=support,
                alpha=alpha,
                bias=float(data["bias"]),
                gamma=float(data["gamma"]),
                sigma=float(data["sigma"]),
                x_min=np.asarray(data["x_min"], dtype=float),
                x_span=np.asarray(data["x_span"], dtype=float),
                y_min=float(data["y_min"]),
                y_span=float(data["y_span"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            msg = f"LSSVM mapping: {exc}"
            raise ModelError(msg) from None
        if out.alpha.shape[0] != out.support.shape[0] or out.x_min.shape[0] != out.dim:
            msg = "LSSVM mapping: support, alpha and x_min sizes do not agree"
            raise ModelError(msg)
        return out


def _scales(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    x_min = x.min(axis=0)
    x_span = x.max(axis=0) - x_min
    x_span[x_span == 0.0] = 1.0
    y_min = float(y.min())
    y_span = float(y.max() - y_min) or 1.0
    return x_min, x_span, y_min, y_span


def _check(x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
    xa = np.asarray(x, dtype=float)
    if xa.ndim == 1:
        xa = xa[:, None]
    ya = np.asarray(y, dtype=float).ravel()
    if xa.ndim != 2 or xa.shape[0] != ya.shape[0] or ya.size < 3:
        msg = f"LSSVM: inputs {xa.shape} and targets {ya.shape} must pair up (>= 3 samples)"
        raise ModelError(msg)
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(ya))):
        msg = "LSSVM: training data must be finite"
        raise ModelError(msg)
    return xa, ya


def fit_lssvm(x: Any, y: Any, gamma: float, sigma: float) -> LSSVM:
    """Train on inputs ``x`` (N, d) and targets ``y`` (N,): min-max scaling (2.42), then (2.27)."""
    if not (gamma > 0 and sigma > 0 and math.isfinite(gamma) and math.isfinite(sigma)):
        msg = f"LSSVM: gamma = {gamma!r} and sigma = {sigma!r} must be finite and > 0"
        raise ModelError(msg)
    xa, ya = _check(x, y)
    x_min, x_span, y_min, y_span = _scales(xa, ya)
    xn = (xa - x_min) / x_span
    yn = (ya - y_min) / y_span
    rhs = np.concatenate(([0.0], yn))
    sol = linalg.solve(_system(xn, gamma, sigma), rhs, assume_a="sym")
    return LSSVM(
        support=xn,
        alpha=sol[1:],
        bias=float(sol[0]),
        gamma=float(gamma),
        sigma=float(sigma),
        x_min=x_min,
        x_span=x_span,
        y_min=y_min,
        y_span=y_span,
    )


def loo_residuals(x: Any, y: Any, gamma: float, sigma: float) -> np.ndarray:
    """Exact leave-one-out residuals y_i - y^(-i)(x_i) in the units of ``y``.

    With C the matrix of (2.27), r_i = a_i / (C^-1)_ii (the bias row excluded): one inverse
    instead of N refits.  Scaling is the full set's (as when the model is refitted on N - 1).
    """
    xa, ya = _check(x, y)
    x_min, x_span, y_min, y_span = _scales(xa, ya)
    xn = (xa - x_min) / x_span
    yn = (ya - y_min) / y_span
    cinv = linalg.inv(_system(xn, gamma, sigma))
    sol = cinv @ np.concatenate(([0.0], yn))
    return sol[1:] / np.diag(cinv)[1:] * y_span


def blocked_cv_residuals(x: Any, y: Any, gamma: float, sigma: float, folds: int) -> np.ndarray:
    """Residuals y_i - y^(-B)(x_i) of ``folds`` contiguous blocks B, each predicted by the
    model trained on the rest (its own min-max scaling), in the units of ``y``.

    For samples along one record, whose neighbours lie on the same path: a left-out block
    is a stretch of path the model did not see, as a new reference is."""
    xa, ya = _check(x, y)
    if not 2 <= folds <= ya.size // 2:
        msg = f"LSSVM: {folds} folds for {ya.size} samples (2 .. N/2)"
        raise ModelError(msg)
    out = np.empty_like(ya)
    for block in np.array_split(np.arange(ya.size), folds):
        keep = np.ones(ya.size, dtype=bool)
        keep[block] = False
        out[block] = ya[block] - fit_lssvm(xa[keep], ya[keep], gamma, sigma).predict(xa[block])
    return out


def select_lssvm(
    x: Any,
    y: Any,
    gammas: Sequence[float] = (10.0, 100.0, 741.57, 1e4, 1e5),
    sigmas: Sequence[float] = (0.1, 0.2, 0.5, 1.0, 2.72, 7.39),
    folds: int | None = None,
) -> tuple[LSSVM, dict[str, float]]:
    """Fit with the (gamma, sigma) of smallest leave-one-out RMSE on the grid, or with
    ``folds`` the smallest blocked cross-validation RMSE (:func:`blocked_cv_residuals`).

    The defaults include the book's initial (100, 1) and optimum (741.57, 7.39 read as sigma
    and as sigma^2 = 7.39, i.e. sigma = 2.72).  Returns the model and the grid's best score
    (``loo_rmse``; with ``folds`` also ``cv_rmse``, the score chosen by, and ``loo_rmse`` at
    the chosen point)."""
    best: tuple[float, float, float] | None = None
    for g in gammas:
        for s in sigmas:
            if folds is None:
                r = loo_residuals(x, y, g, s)
            else:
                r = blocked_cv_residuals(x, y, g, s, folds)
            score = float(np.sqrt(np.mean(r * r)))
            if best is None or score < best[0]:
                best = (score, g, s)
    if best is None:
        msg = "select_lssvm: empty grid"
        raise ModelError(msg)
    score, g, s = best
    if folds is None:
        return fit_lssvm(x, y, g, s), {"loo_rmse": score, "gamma": g, "sigma": s}
    loo = loo_residuals(x, y, g, s)
    info = {"cv_rmse": score, "loo_rmse": float(np.sqrt(np.mean(loo * loo)))}
    return fit_lssvm(x, y, g, s), {**info, "gamma": g, "sigma": s, "folds": float(folds)}
