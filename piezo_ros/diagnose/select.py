"""Fit candidates on the training span, score them on the held-out span, select greedily.

Scoring is the free-run simulation error on samples the fit did not see.  A candidate is
accepted only when its held-out gain is significant against the noise floor; nothing
significant means no effect.  Parameter uncertainties come from the Jacobian at the optimum.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from piezo_ros.diagnose.align import Recording
from piezo_ros.diagnose.candidates import Candidate, Evidence
from piezo_ros.diagnose.model import ChainModel, DiscreteLinear

__all__ = ["CandidateFit", "Scorer", "SelectionSettings", "fit_candidate", "select_effects"]


@dataclass(frozen=True)
class SelectionSettings:
    """Thresholds of the greedy selection (fractions of the noise floor squared)."""

    max_effects: int = 2
    accept_abs: float = 0.3
    accept_rel: float = 0.25
    second_rel_initial: float = 0.04
    penalty_per_param: float = 0.015
    max_fit_samples: int = 120_000
    max_nfev: int = 60


@dataclass(eq=False)
class Scorer:
    """Simulation errors of a model on one recording's fit and held-out spans."""

    rec: Recording
    fit_mask: np.ndarray
    hold_mask: np.ndarray
    scale: float

    def error(self, model: ChainModel) -> np.ndarray:
        with np.errstate(all="ignore"):
            e = self.rec.y - model.simulate(self.rec.u)
        return np.where(np.isfinite(e), e, 1e3 * self.scale)

    def mse(self, e: np.ndarray) -> tuple[float, float]:
        return float(np.mean(e[self.fit_mask] ** 2)), float(np.mean(e[self.hold_mask] ** 2))


@dataclass(eq=False)
class CandidateFit:
    """One fitted candidate: parameters, their 1-sigma uncertainty, and the errors [m^2]."""

    candidate: Candidate
    theta: np.ndarray
    sigma: np.ndarray
    model: ChainModel
    fit_mse: float
    hold_mse: float
    error: np.ndarray = field(repr=False)


def fit_candidate(
    cand: Candidate, base: ChainModel, scorer: Scorer, ev: Evidence, settings: SelectionSettings
) -> CandidateFit:
    """Least squares of the candidate's parameters on the training span, from several starts."""
    rec = scorer.rec
    fit_idx = np.flatnonzero(scorer.fit_mask)
    if fit_idx.size > settings.max_fit_samples:
        fit_idx = fit_idx[: settings.max_fit_samples]
    stop = int(fit_idx[-1]) + 1
    u, y, t = rec.u[:stop], rec.y[:stop], rec.t[:stop]
    cached: np.ndarray | None = None
    if cand.stage == "output":
        cached = base.linear.simulate(base.actuator(u))

    def predict(theta: np.ndarray) -> np.ndarray:
        m = cand.apply(base, theta)
        if cached is not None:
            return m.output_side(cached, t)
        return m.simulate(u)

    def resid(theta: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            r = (y - predict(theta))[fit_idx] / scorer.scale
        return np.where(np.isfinite(r), np.clip(r, -1e6, 1e6), 1e6)

    lo, hi = cand.bounds(ev)
    span = hi - lo
    starts = np.atleast_2d(cand.initial_guess(ev))
    starts = np.clip(starts, lo + 1e-6 * span, hi - 1e-6 * span)
    costs = [float(np.sum(resid(s) ** 2)) for s in starts]
    order = np.argsort(costs)[: 2 if len(starts) > 1 else 1]
    best = None
    for i in order:
        try:
            sol = optimize.least_squares(resid, starts[i], bounds=(lo, hi), x_scale="jac",
                                         method="trf", max_nfev=settings.max_nfev * starts.shape[1])
        except (ValueError, np.linalg.LinAlgError):
            continue
        if best is None or sol.cost < best.cost:
            best = sol
    if best is None:
        theta, sigma = starts[order[0]], np.full(starts.shape[1], np.inf)
    else:
        theta = best.x
        sigma = _sigma(best.jac, best.fun, scorer.scale)
    model = cand.apply(base, theta)
    e = scorer.error(model)
    fit_mse, hold_mse = scorer.mse(e)
    return CandidateFit(cand, theta, sigma, model, fit_mse, hold_mse, e)


def refit_with_linear(fit: CandidateFit, base: ChainModel, scorer: Scorer, ev: Evidence,
                      settings: SelectionSettings) -> CandidateFit:
    """Refine the candidate's parameters jointly with the linear coefficients (nominal stage).

    Why: a linear model fitted to data with, say, hysteresis is distorted, and the block alone
    cannot undo that; the free-run error of the joint model is minimised instead.
    """
    cand = fit.candidate
    rec = scorer.rec
    fit_idx = np.flatnonzero(scorer.fit_mask)[: settings.max_fit_samples]
    stop = int(fit_idx[-1]) + 1
    u, y = rec.u[:stop], rec.y[:stop]
    lin = base.linear
    na, nb, n_in = lin.a.size - 1, lin.b.shape[1] - 1, lin.n_inputs
    pc = fit.theta.size
    lo_c, hi_c = cand.bounds(ev)

    def build(theta: np.ndarray) -> ChainModel:
        a = np.concatenate([[1.0], theta[:na]])
        b = np.zeros((n_in, nb + 1))
        b[:, 1:] = theta[na : na + n_in * nb].reshape(n_in, nb)
        m = base.replace(linear=DiscreteLinear(b, a, lin.sample_time))
        return cand.apply(m, theta[na + n_in * nb :])

    def resid(theta: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            r = (y - build(theta).simulate(u))[fit_idx] / scorer.scale
        return np.where(np.isfinite(r), np.clip(r, -1e6, 1e6), 1e6)

    theta0 = np.concatenate([lin.a[1:], lin.b[:, 1:].ravel(), fit.theta])
    lo = np.concatenate([np.full(theta0.size - pc, -np.inf), lo_c])
    hi = np.concatenate([np.full(theta0.size - pc, np.inf), hi_c])
    with np.errstate(invalid="ignore"):
        theta0 = np.clip(theta0, np.where(np.isfinite(lo), lo + 1e-9 * np.abs(lo), lo),
                         np.where(np.isfinite(hi), hi - 1e-9 * np.abs(hi), hi))
    try:
        sol = optimize.least_squares(resid, theta0, bounds=(lo, hi), x_scale="jac",
                                     method="trf", max_nfev=8 * theta0.size)
    except (ValueError, np.linalg.LinAlgError):
        return fit
    model = build(sol.x)
    if not model.linear.is_stable():
        return fit
    e = scorer.error(model)
    fit_mse, hold_mse = scorer.mse(e)
    if fit_mse >= fit.fit_mse:
        return fit
    sigma = _sigma(sol.jac, sol.fun, scorer.scale)[-pc:]
    return CandidateFit(cand, sol.x[-pc:], sigma, model, fit_mse, hold_mse, e)


def _sigma(jac: np.ndarray, fun: np.ndarray, scale: float) -> np.ndarray:
    """1-sigma parameter uncertainty from the Jacobian of the normalised residual."""
    n, p = jac.shape
    s2 = float(np.sum(fun**2)) / max(n - p, 1)
    try:
        cov = np.linalg.pinv(jac.T @ jac) * s2
    except np.linalg.LinAlgError:
        return np.full(p, np.inf)
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


@dataclass(eq=False)
class Step:
    """One accepted effect with the error before and after it and the runner-up's gain."""

    fit: CandidateFit
    fit_mse_before: float
    hold_mse_before: float
    runner_up_gain: float
    all_fits: list[CandidateFit]


def select_effects(
    base: ChainModel, scorer: Scorer, ev: Evidence, library: Sequence[Candidate], floor: float,
    settings: SelectionSettings, progress: Callable[[str], None] | None = None,
    joint_linear: bool = False,
) -> list[Step]:
    """Greedy forward selection: at each step the best penalised held-out candidate, if significant."""
    current = base
    e0 = scorer.error(base)
    fit_mse, hold_mse = scorer.mse(e0)
    excess0 = max(hold_mse - floor**2, 0.0)
    remaining = list(library)
    steps: list[Step] = []
    f2 = floor**2
    for _ in range(settings.max_effects):
        fits = []
        for cand in remaining:
            if progress is not None:
                progress(cand.name)
            fc = fit_candidate(cand, current, scorer, ev, settings)
            if joint_linear and cand.stage == "input":
                fc = refit_with_linear(fc, current, scorer, ev, settings)
            fits.append(fc)
        if not fits:
            break
        scores = [f.hold_mse + settings.penalty_per_param * f2 * len(f.theta) for f in fits]
        order = np.argsort(scores)
        best = fits[int(order[0])]
        gain = hold_mse - best.hold_mse
        runner = hold_mse - fits[int(order[1])].hold_mse if len(fits) > 1 else 0.0
        ok = gain > settings.accept_abs * f2 and gain > settings.accept_rel * max(hold_mse - f2, 0.0)
        ok = ok and best.fit_mse < fit_mse
        if steps:
            ok = ok and gain > settings.second_rel_initial * excess0
        if not ok:
            break
        steps.append(Step(best, fit_mse, hold_mse, runner, fits))
        current = best.model
        fit_mse, hold_mse = best.fit_mse, best.hold_mse
        remaining = [c for c in remaining if c.name != best.candidate.name]
    return steps
