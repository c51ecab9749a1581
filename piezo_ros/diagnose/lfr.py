"""A hysteretic stiffness in feedback around a fixed linear model (an LFR), periodic steady state.

    y = B(q)/A(q) u + sum_j D_j(q)/A(q) w_j(y),   w_j = P_rj(y) - y (play operator of radius r_j)

The loop shares the linear model's poles A(q) (a stiffness change acts through the structure's
own modes); its numerators D_j and the radii r_j are fitted.  The equation-error start puts the
*measured* output into w (one linear least-squares problem); the output-error refinement
(``scipy.optimize.least_squares``) scores the output *simulated with the loop closed*, which is
what a simulator built from the model gives.  All records are periodic (random-phase
multisines): the loop is solved in periodic steady state by relaxed fixed-point iteration.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from piezo_ros.diagnose.model import play_operators
from piezo_ros.ident import frequency as fq

__all__ = [
    "FeedbackHysteresis",
    "PeriodicSet",
    "fit_equation_error",
    "fit_output_error",
    "nrmse_pct",
]


@dataclass(frozen=True)
class PeriodicSet:
    """One period of steady-state data per realisation: u (N, n_in, R), y (N, R)."""

    u: np.ndarray
    y: np.ndarray


@dataclass(frozen=True)
class FeedbackHysteresis:
    """Linear part b (n_in, nb) / a (na,) in q^-1, feedback numerators d (n_radii, nd + 1)."""

    b: np.ndarray
    a: np.ndarray
    radii: np.ndarray
    d: np.ndarray
    scale: float = 1.0  # output scale of the y|y| feature [m]
    absq: bool = False  # add w = y |y| / scale (a softening / stiffening spring)
    e: np.ndarray | None = None  # input-side numerator correction (n_in, nd + 1) over A(q)

    @property
    def n_features(self) -> int:
        return self.radii.size + int(self.absq)

    def linear(self, u: np.ndarray) -> np.ndarray:
        """Periodic steady-state output of the linear part alone, (N, R)."""
        y = fq.periodic_predict(self.b, self.a, u)
        if self.e is not None:
            y = y + fq.periodic_predict(self.e, self.a, u)
        return y

    def features(self, y: np.ndarray) -> np.ndarray:
        """Play operators of a periodic y (N, R) in steady state (and y|y|), (N, n_features, R)."""
        n = y.shape[0]
        out = np.empty((n, self.n_features, y.shape[1]))
        for r in range(y.shape[1]):
            two = np.concatenate([y[:, r], y[:, r]])  # the second period has forgotten y_-1 = 0
            out[:, : self.radii.size, r] = (play_operators(two, self.radii)[:, n:] - y[:, r]).T
        if self.absq:
            out[:, -1, :] = y * np.abs(y) / self.scale
        return out

    def _loop(self, n: int) -> np.ndarray:
        zi = np.exp(-2j * np.pi * np.arange(n // 2 + 1) / n)
        return fq._poly_at(self.d, zi) / fq._poly_at(self.a, zi)[:, None]

    def branch(self, y: np.ndarray) -> np.ndarray:
        """The feedback's contribution for a given output y (N, R)."""
        f = np.fft.rfft(self.features(y), axis=0)
        return np.fft.irfft(
            np.einsum("km,kmr->kr", self._loop(y.shape[0]), f), n=y.shape[0], axis=0
        )

    def simulate(
        self, u: np.ndarray, iters: int = 60, relax: float = 0.5, tol: float = 1e-9
    ) -> np.ndarray:
        """Output with the loop closed (periodic steady state), (N, R); NaN if it diverges."""
        yl = self.linear(u)
        y = yl.copy()
        scale = float(np.std(yl)) or 1.0
        for _ in range(iters):
            y_new = yl + self.branch(y)
            if not np.all(np.isfinite(y_new)) or np.max(np.abs(y_new)) > 1e3 * scale:
                return np.full_like(yl, np.nan)
            step = y_new - y
            y = y + relax * step
            if np.sqrt(np.mean(step**2)) < tol * scale:
                break
        return y


def nrmse_pct(y: np.ndarray, y_hat: np.ndarray) -> float:
    """Normalised RMS error in % of the measurement's standard deviation."""
    return float(100.0 * np.sqrt(np.mean((y - y_hat) ** 2)) / np.std(y))


def _regressors(model: FeedbackHysteresis, y_in: np.ndarray, nd: int) -> np.ndarray:
    """Time-domain regressors of the output for each coefficient of d: (N * R, n_radii * (nd+1))."""
    n = y_in.shape[0]
    f = np.fft.rfft(model.features(y_in), axis=0)  # (K, m, R)
    zi = np.exp(-2j * np.pi * np.arange(n // 2 + 1) / n)
    base = f / fq._poly_at(model.a, zi)[:, None, None]
    cols = []
    for j in range(model.n_features):
        for k in range(nd + 1):
            cols.append(np.fft.irfft(base[:, j, :] * zi[:, None] ** k, n=n, axis=0).ravel())
    return np.stack(cols, axis=1)


def _input_regressors(a: np.ndarray, u: np.ndarray, nd: int) -> np.ndarray:
    """Regressors of an input-side numerator correction over A(q): (N * R, n_in * (nd + 1))."""
    cols = []
    for i in range(u.shape[1]):
        for k in range(nd + 1):
            e = np.zeros((u.shape[1], nd + 1))
            e[i, k] = 1.0
            cols.append(fq.periodic_predict(e, a, u).ravel())
    return np.stack(cols, axis=1)


def fit_equation_error(
    b: np.ndarray,
    a: np.ndarray,
    radii: Sequence[float] | np.ndarray,
    nd: int,
    sets: Sequence[PeriodicSet],
    absq: bool = False,
    scale: float = 1.0,
    input_correction: bool = False,
    ridge: float = 1e-10,
) -> FeedbackHysteresis:
    """Numerators d (and e) by linear least squares with the measured output in the loop."""
    n_in = sets[0].u.shape[1]
    model = FeedbackHysteresis(
        np.asarray(b, float),
        np.asarray(a, float),
        np.asarray(radii, float),
        np.zeros((0, nd + 1)),
        scale,
        absq,
    )
    model = replace(model, d=np.zeros((model.n_features, nd + 1)))
    rows, rhs = [], []
    for s in sets:
        blocks = [_regressors(model, s.y, nd)]
        if input_correction:
            blocks.append(_input_regressors(model.a, s.u, nd))
        rows.append(np.hstack(blocks))
        rhs.append((s.y - model.linear(s.u)).ravel())
    theta = _ridge_solve(np.vstack(rows), np.concatenate(rhs), ridge)
    n_d = model.n_features * (nd + 1)
    e = theta[n_d:].reshape(n_in, nd + 1) if input_correction else None
    return replace(model, d=theta[:n_d].reshape(model.n_features, nd + 1), e=e)


def _ridge_solve(m: np.ndarray, rhs: np.ndarray, ridge: float) -> np.ndarray:
    scale = np.linalg.norm(m, axis=0)
    scale[scale == 0] = 1.0
    ms = m / scale
    mtm = ms.T @ ms
    sol = np.linalg.solve(
        mtm + ridge * np.trace(mtm) / mtm.shape[0] * np.eye(mtm.shape[0]), ms.T @ rhs
    )
    return sol / scale


def fit_output_error(
    start: FeedbackHysteresis,
    sets: Sequence[PeriodicSet],
    fit_radii: bool = True,
    max_nfev: int = 30,
    verbose: int = 0,
) -> FeedbackHysteresis:
    """Refine d (and the radii, as log-scales) on the closed-loop simulated output.

    Jacobian: for d the loop's regressors at the simulated output (the pseudo-linear part of
    the sensitivity; exact when the loop gain is small), for the radii finite differences of
    the closed-loop simulation.  Each set is weighted by its output's RMS so both amplitudes
    count alike in relative terms.
    """
    nd = start.d.shape[1] - 1
    n_r = start.radii.size
    n_f = start.n_features
    weights = [1.0 / float(np.std(s.y)) for s in sets]

    def unpack(theta: np.ndarray) -> FeedbackHysteresis:
        radii = start.radii * np.exp(theta[:n_r]) if fit_radii else start.radii
        d = theta[n_r : n_r + n_f * (nd + 1)].reshape(n_f, nd + 1) * d_scale
        e = None if start.e is None else theta[n_r + d.size :].reshape(start.e.shape) * e_scale
        return replace(start, radii=radii, d=d, e=e)

    d_scale = float(np.max(np.abs(start.d))) or 1.0
    e_scale = 1.0 if start.e is None else float(np.max(np.abs(start.e))) or 1.0
    theta0 = np.concatenate(
        [
            np.zeros(n_r),
            (start.d / d_scale).ravel(),
            np.zeros(0) if start.e is None else (start.e / e_scale).ravel(),
        ]
    )
    j_e = (
        None
        if start.e is None
        else np.vstack(
            [w * _input_regressors(start.a, s.u, nd) for w, s in zip(weights, sets, strict=True)]
        )
    )
    cache: dict[bytes, tuple[np.ndarray, list[np.ndarray]]] = {}

    def sims(theta: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        key = theta.tobytes()
        if key not in cache:
            model = unpack(theta)
            ys = [model.simulate(s.u) for s in sets]
            res = np.concatenate(
                [w * (yh - s.y).ravel() for w, yh, s in zip(weights, ys, sets, strict=True)]
            )
            cache.clear()
            cache[key] = (np.nan_to_num(res, nan=1e3), ys)
        return cache[key]

    def fun(theta: np.ndarray) -> np.ndarray:
        return sims(theta)[0]

    def jac(theta: np.ndarray) -> np.ndarray:
        res0, ys = sims(theta)
        model = unpack(theta)
        j_d = np.vstack([w * _regressors(model, yh, nd) for w, yh in zip(weights, ys, strict=True)])
        cols = [j_d * d_scale] + ([] if j_e is None else [j_e * e_scale])
        if fit_radii:
            j_r = np.empty((res0.size, n_r))
            for i in range(n_r):
                t = theta.copy()
                t[i] += 1e-3
                j_r[:, i] = (fun(t) - res0) / 1e-3
            sims(theta)
            cols.insert(0, j_r)
        else:
            cols.insert(0, np.zeros((res0.size, n_r)))
        return np.hstack(cols)

    sol = least_squares(
        fun, theta0, jac=jac, method="trf", x_scale="jac", max_nfev=max_nfev, verbose=verbose
    )
    return unpack(sol.x)
