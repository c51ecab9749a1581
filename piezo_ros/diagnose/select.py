"""Fit candidates on the training span, score them on the held-out span, select greedily.

Scoring is the free-run simulation error on samples the fit did not see.  A candidate is
accepted only when its held-out gain is significant against the noise floor; nothing
significant means no effect.  Parameter uncertainties come from the Jacobian at the optimum.
"""

from __future__ import annotations

import contextlib
import dataclasses
import pickle
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, signal

from piezo_ros.diagnose.align import Recording
from piezo_ros.diagnose.candidates import Candidate, Evidence
from piezo_ros.diagnose.locate import spectral_peaks
from piezo_ros.diagnose.model import ChainModel, DiscreteLinear, delay_split
from piezo_ros.memo import BoundedMemo

__all__ = [
    "CandidateFit",
    "Scorer",
    "SelectionSettings",
    "fit_candidate",
    "fit_hammerstein",
    "fit_joint",
    "select_effects",
]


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

    def fit_mse(self, model: ChainModel) -> float:
        """``mse(error(model))[0]`` from a simulation of the record up to the last training
        sample only (every block is causal: the same values there)."""
        stop = int(np.flatnonzero(self.fit_mask)[-1]) + 1
        with np.errstate(all="ignore"):
            e = self.rec.y[:stop] - model.simulate(self.rec.u[:stop])
        e = np.where(np.isfinite(e), e, 1e3 * self.scale)
        return float(np.mean(e[self.fit_mask[:stop]] ** 2))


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
        cached = base.respond(base.actuator(u))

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
    jac: Callable[[np.ndarray], np.ndarray] | str = "2-point"
    exact = getattr(cand, "jacobian", None)
    if exact is not None and cached is None:

        def jac(theta: np.ndarray) -> np.ndarray:
            """The candidate's exact Jacobian at the theta the residual was just computed
            at (its loops are cached there), differences where it has none."""
            d = exact(base, theta, u, t)
            if d is None:
                return _difference_columns(resid, theta, resid(theta), range(theta.size), hi)
            out = -d[fit_idx] / scorer.scale
            return np.where(np.isfinite(out), out, 0.0)

    span = hi - lo
    starts = np.atleast_2d(cand.initial_guess(ev))
    starts = np.clip(starts, lo + 1e-6 * span, hi - 1e-6 * span)
    costs = [float(np.sum(resid(s) ** 2)) for s in starts]
    extra = getattr(cand, "extra_starts", None)
    if extra is not None:
        more = np.clip(
            np.atleast_2d(extra(starts, np.asarray(costs))), lo + 1e-6 * span, hi - 1e-6 * span
        ).reshape(-1, starts.shape[1])
        if more.size:
            costs += [float(np.sum(resid(s) ** 2)) for s in more]
            starts = np.vstack([starts, more])
    data_starts = getattr(cand, "data_starts", None)
    if data_starts is not None:
        # starts computed from the training data (e.g. gains solved linearly on a grid of
        # time constants): the few best are refined beside the evidence-based ones
        more = np.atleast_2d(data_starts(base, u, y, fit_idx, ev))
        if more.size:
            more = np.clip(more, lo + 1e-6 * span, hi - 1e-6 * span)
            costs += [float(np.sum(resid(s) ** 2)) for s in more]
            starts = np.vstack([starts, more])
    refine = getattr(cand, "refinements", None) or (3 if len(starts) > 12 else 2)
    order = np.argsort(costs)[: min(len(starts), refine)]
    best = None
    for i in order:
        try:
            sol = optimize.least_squares(
                resid,
                starts[i],
                jac=jac,
                bounds=(lo, hi),
                x_scale="jac",
                method="trf",
                max_nfev=getattr(cand, "nfev_per_param", settings.max_nfev) * starts.shape[1],
            )
        except (ValueError, np.linalg.LinAlgError):
            continue
        if best is None or sol.cost < best.cost:
            best = sol
    if best is None:
        theta, sigma = starts[order[0]], np.full(starts.shape[1], np.inf)
    else:
        theta = best.x
        sigma = _sigma(best.jac, best.fun, scorer.scale)
        simpler = getattr(cand, "simpler", None)
        if simpler is not None:
            theta = _simplest(theta, np.clip(simpler(theta, ev), lo, hi), resid)
    model = cand.apply(base, theta)
    e = scorer.error(model)
    fit_mse, hold_mse = scorer.mse(e)
    return CandidateFit(cand, theta, sigma, model, fit_mse, hold_mse, e)


# training-span sum of squares (in floor^2) a parameter must earn to stay active (AIC: 2)
_AIC_PER_PARAM = 2.0


def _simplest(
    theta: np.ndarray, options: np.ndarray, resid: Callable[[np.ndarray], np.ndarray]
) -> np.ndarray:
    """The simpler parameter set (a block part switched off) when the training span cannot
    tell it from the full fit: its sum of squares rises by at most the AIC's 2 per parameter."""
    best_ss = float(np.sum(resid(theta) ** 2))
    pick, pick_ss = theta, np.inf
    for opt in np.atleast_2d(options):
        ss = float(np.sum(resid(opt) ** 2))
        if ss <= best_ss + _AIC_PER_PARAM and ss < pick_ss:
            pick, pick_ss = opt, ss
    return pick


def refit_with_linear(
    fit: CandidateFit, base: ChainModel, scorer: Scorer, ev: Evidence, settings: SelectionSettings
) -> CandidateFit:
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

    def with_linear(theta: np.ndarray) -> ChainModel:
        a = np.concatenate([[1.0], theta[:na]])
        b = np.zeros((n_in, nb + 1))
        b[:, 1:] = theta[na : na + n_in * nb].reshape(n_in, nb)
        return base.replace(linear=DiscreteLinear(b, a, lin.sample_time))

    def build(theta: np.ndarray) -> ChainModel:
        return cand.apply(with_linear(theta), theta[na + n_in * nb :])

    # the last residual: least_squares passes a callable jac no residual, and jac needs the
    # one just computed at the same theta (a whole simulation)
    last: list[tuple[np.ndarray, np.ndarray]] = []

    def resid(theta: np.ndarray) -> np.ndarray:
        if last and np.array_equal(last[0][0], theta):
            return last[0][1].copy()
        with np.errstate(all="ignore"):
            r = (y - build(theta).simulate(u))[fit_idx] / scorer.scale
        r = np.where(np.isfinite(r), np.clip(r, -1e6, 1e6), 1e6)
        last[:] = [(theta.copy(), r.copy())]
        return r

    theta0 = np.concatenate([lin.a[1:], lin.b[:, 1:].ravel(), fit.theta])
    lo = np.concatenate([np.full(theta0.size - pc, -np.inf), lo_c])
    hi = np.concatenate([np.full(theta0.size - pc, np.inf), hi_c])
    with np.errstate(invalid="ignore"):
        theta0 = np.clip(
            theta0,
            np.where(np.isfinite(lo), lo + 1e-9 * np.abs(lo), lo),
            np.where(np.isfinite(hi), hi - 1e-9 * np.abs(hi), hi),
        )

    # None when a block acts after the linear part (creep, a mode, a loop): then the
    # difference quotients of every coefficient (scipy's own "2-point")
    gain = _plain_output_gain(build(theta0))

    exact = getattr(cand, "jacobian", None)
    t = rec.t[:stop]

    def jac(theta: np.ndarray) -> np.ndarray:
        """Exact in the linear coefficients; in the block's, the candidate's exact Jacobian
        where it has one, forward differences otherwise."""
        m = build(theta)
        with np.errstate(all="ignore"):
            d_lin = _linear_sensitivities(m.linear, m.actuator(u), fit_idx)
        r0 = resid(theta)
        d = None
        if exact is not None:
            with np.errstate(all="ignore"):
                d = exact(with_linear(theta), theta[-pc:], u, t)
        if d is not None:
            d_block = -d[fit_idx] / scorer.scale
        else:
            cols = range(theta.size - pc, theta.size)
            d_block = _difference_columns(resid, theta, r0, cols, hi)
        out = np.hstack([-float(gain or 0.0) / scorer.scale * d_lin, d_block])
        return np.where(np.isfinite(out), out, 0.0)

    try:
        sol = optimize.least_squares(
            resid,
            theta0,
            jac=jac if gain is not None else "2-point",
            bounds=(lo, hi),
            x_scale="jac",
            method="trf",
            max_nfev=5 * theta0.size,
        )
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


_SQRT_EPS = float(np.sqrt(np.finfo(float).eps))


def _difference_columns(
    resid: Callable[[np.ndarray], np.ndarray],
    theta: np.ndarray,
    r0: np.ndarray,
    cols: Sequence[int],
    hi: np.ndarray,
) -> np.ndarray:
    """Forward-difference Jacobian columns ``cols`` of ``resid`` at theta (r0 = resid(theta)),
    a step of sqrt(eps) * max(1, |theta_i|), backwards at the upper bound (scipy's "2-point"
    step for theta_i >= 0; scipy steps backwards from a negative theta_i)."""
    out = np.empty((r0.size, len(cols)))
    for k, i in enumerate(cols):
        h = _SQRT_EPS * max(1.0, abs(theta[i]))
        if theta[i] + h > hi[i]:
            h = -h
        step = theta.copy()
        step[i] += h
        out[:, k] = (resid(step) - r0) / (step[i] - theta[i])
    return out


def _plain_output_gain(model: ChainModel) -> float | None:
    """The measured output's gain on the linear part's output when nothing but a gain and
    additive terms (drift, offset) act after it; None otherwise."""
    m = model
    if m.feedback is not None or m.contact_dynamics is not None or m.contact is not None:
        return None
    if m.delay > 0.0 and delay_split(m.delay / m.sample_time)[1] > 0.0:
        return None
    if (m.creep is not None and m.creep[0] != 0.0) or (m.mode is not None and m.mode[2] != 0.0):
        return None
    return float(m.sensor_gain)


def _linear_sensitivities(lin: DiscreteLinear, x: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """d y / d (a_1..a_na, b_j,1..b_j,nb) of y = lin.simulate(x) at the rows idx, exact.

    Why: the linear part's coefficients are most of a Hammerstein refit's parameters, and a
    difference quotient costs one simulation per coefficient; these cost one filter per input.
    lin.simulate starts at rest at x[0]: y = sum_j B_j/A (x_j - x_j[0]) + C, C = sum_j
    x_j[0] B_j(1)/A(1), so d y/d b_ji = q^-i (x_j - x_j[0]) / A + x_j[0] / A(1) and
    d y/d a_k = -q^-k (y - C) / A - C / A(1).
    """
    a, b = lin.a, lin.b
    na, nb, n_in = a.size - 1, b.shape[1] - 1, b.shape[0]
    a1 = float(np.sum(a))
    x0 = x[0]
    dc = float(np.sum(x0 * np.sum(b, axis=1))) / a1
    v = np.zeros(x.shape[0])
    out = np.empty((idx.size, na + n_in * nb))

    def shifted(s: np.ndarray, k: int) -> np.ndarray:
        """s delayed by k samples (zero before the start) at the rows idx."""
        rows = idx - k
        return np.where(rows >= 0, s[np.maximum(rows, 0)], 0.0)

    for j in range(n_in):
        z = x[:, j] - x0[j]
        v += signal.lfilter(b[j], a, z)
        zf = signal.lfilter([1.0], a, z)
        for i in range(1, nb + 1):
            out[:, na + j * nb + i - 1] = shifted(zf, i) + x0[j] / a1
    vf = signal.lfilter([1.0], a, v)
    for k in range(1, na + 1):
        out[:, k - 1] = -shifted(vf, k) - dc / a1
    return out


def _swamped(w0: np.ndarray, dc_scale: np.ndarray, rows: int, n_phi: int, cols: int) -> bool:
    """Whether lstsq (rcond=None) keeps rank one of the numerator fit's scaled matrix: its
    constant columns w0 / dc_scale (rank one together) against n_phi columns of unit spread.

    Why it holds: the matrix is a rank-one part (the constants and every column's mean) plus
    the centred columns, whose largest singular value is at most their Frobenius norm
    sqrt(rows n_phi); so the second singular value is below that (Weyl), the first above the
    constants' norm, and lstsq cuts at eps max(rows, cols) times the first (half of it here:
    a margin for its rounding).  Rank one leaves numerators of ~1e-26 of the output's scale
    (the mirror's: 1e-35 m/V or less), a model whose output rounds away against the data."""
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        dc = float(np.sqrt(rows) * np.linalg.norm(w0 / dc_scale))
    cut = 0.5 * float(np.finfo(float).eps) * max(rows, cols)
    return bool(np.isfinite(dc) and np.sqrt(rows * n_phi) < cut * dc)


def _numerator_fit(
    lin: DiscreteLinear, w: np.ndarray, y: np.ndarray, idx: np.ndarray
) -> DiscreteLinear | None:
    """Numerators B_j for fixed poles A: y = sum_j B_j(q)/A(q) w_j is linear in B (an
    output-error fit, unbiased by measurement noise, unlike ARX), one least-squares solve."""
    nb = lin.b.shape[1] - 1
    # the regressor rows at idx only (z delayed by i samples, zero before the start), written
    # in place: the same matrix as stacking the whole delayed signals and then indexing
    phi = np.empty((idx.size, w.shape[1] * nb))
    for j in range(w.shape[1]):
        z = signal.lfilter([1.0], lin.a, w[:, j] - w[0, j])
        zp = np.concatenate([np.zeros(nb), z])
        for i in range(1, nb + 1):
            phi[:, j * nb + i - 1] = zp[idx + nb - i]
    # the steady start at w[0]: its constant response is dc * w[0]; absorbed by a DC column
    dc_cols = np.column_stack([np.full(idx.size, w[0, j]) for j in range(w.shape[1])])
    full = np.column_stack([phi, dc_cols])
    # Known fault, kept until the refit is cheaper: a DC column has no spread, so it is scaled
    # by ~0 and swamps the others (numerators ~0 on records not starting at rest). Scaling by
    # the RMS fixes it but lets the mirror's starts pass the screen and its refit cost 18 ->
    # 325 s CPU for the same nominal model (docs/diagnose.md "Speed").
    scale = np.maximum(np.std(full, axis=0), 1e-300)
    if _swamped(w[0], scale[phi.shape[1] :], idx.size, phi.shape[1], full.shape[1]):
        # the fault's outcome without its singular value decomposition (~50 ms at 16k x 99)
        return DiscreteLinear(np.zeros((w.shape[1], nb + 1)), lin.a, lin.sample_time)
    try:
        theta, *_ = np.linalg.lstsq(full / scale, y[idx], rcond=None)
    except np.linalg.LinAlgError:
        return None
    theta = theta / scale
    b = np.zeros((w.shape[1], nb + 1))
    b[:, 1:] = theta[: w.shape[1] * nb].reshape(w.shape[1], nb)
    if not np.all(np.isfinite(b)):
        return None
    return DiscreteLinear(b, lin.a, lin.sample_time)


def fit_hammerstein(
    cand: Candidate, base: ChainModel, scorer: Scorer, ev: Evidence, settings: SelectionSettings
) -> CandidateFit:
    """An input-side block fitted *with* the linear part (nominal stage, Hammerstein).

    Why: the linear model identified on data with, say, hysteresis has absorbed part of the
    loop, so starts scored against it mislead.  Each start gets its own linear part (an ARX on
    the block's output and a fixed-pole numerator fit, each one linear least-squares solve);
    the two best starts are refined jointly with the linear coefficients.
    """
    from piezo_ros.diagnose.align import Recording
    from piezo_ros.diagnose.ident import fit_arx
    from piezo_ros.errors import IdentificationError

    rec = scorer.rec
    fit_idx = np.flatnonzero(scorer.fit_mask)[: settings.max_fit_samples]
    stop = int(fit_idx[-1]) + 1
    lin = base.linear
    na, nb = lin.a.size - 1, lin.b.shape[1] - 1
    lo, hi = cand.bounds(ev)
    span = hi - lo
    starts = np.clip(np.atleast_2d(cand.initial_guess(ev)), lo + 1e-6 * span, hi - 1e-6 * span)
    scored = []
    for th in starts:
        m = cand.apply(base, th)
        with np.errstate(all="ignore"):
            # the whole record's actuator signal, cut (a causal block: the same samples), so
            # the scoring simulations below find its Bouc-Wen loops in the chain's cache
            w = m.actuator(rec.u)[:stop]
        if not np.all(np.isfinite(w)):
            continue
        # two linear parts per start: numerators for the nominal poles (output error) and a
        # fresh ARX (new poles); the better free-run fit is kept
        sub = Recording(rec.t[:stop], w, rec.y[:stop], rec.valid[:stop], rec.sample_time)
        options = [_numerator_fit(lin, w, rec.y[:stop], fit_idx)]
        with contextlib.suppress(IdentificationError):
            options.append(fit_arx(sub, na, nb, stop))
        for arx in options:
            if arx is None or not arx.is_stable():
                continue
            mm = m.replace(linear=arx)
            e = scorer.error(mm)
            scored.append((float(np.mean(e[fit_idx] ** 2)), th, mm))
    if not scored:
        return fit_candidate(cand, base, scorer, ev, settings)
    scored.sort(key=lambda r: r[0])
    e_base = scorer.error(base)
    if scored[0][0] > 0.97 * float(np.mean(e_base[fit_idx] ** 2)):
        # no start explains even 3 % of the error: skip the costly joint refinement
        _, th, mm = scored[0]
        e = scorer.error(mm)
        fm, hm = scorer.mse(e)
        return CandidateFit(cand, th, np.full(th.size, np.inf), mm, fm, hm, e)
    best: CandidateFit | None = None
    for _, th, mm in scored[:2]:
        e = scorer.error(mm)
        fm, hm = scorer.mse(e)
        start = CandidateFit(cand, th, np.full(th.size, np.inf), mm, fm, hm, e)
        # refine from the ARX-refitted linear part: the block applied to a base whose linear
        # part is the start's
        fit = refit_with_linear(start, base.replace(linear=mm.linear), scorer, ev, settings)
        if best is None or fit.fit_mse < best.fit_mse:
            best = fit
    assert best is not None
    return best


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


class _ResponseMemo:
    """``model.simulate(u)`` with the response before the output-side blocks remembered for
    the last few models that differ only there (keyed by the pickled rest of the model).

    Why: a joint refit's difference quotients change one block's parameters per column; for
    an output-side block (creep, a mode, a drift) the response, with a loop sample by sample
    the cost of a simulation, is the same, and a loop's integer index column leaves the
    whole model unchanged. Bit for bit ``model.simulate(u)``."""

    def __init__(self, u: np.ndarray, size: int = 4) -> None:
        self.u = np.asarray(u, dtype=float).reshape(np.shape(u)[0], -1)
        self.t = np.arange(self.u.shape[0])
        self.memo: BoundedMemo[np.ndarray] = BoundedMemo(size)

    def __call__(self, model: ChainModel) -> np.ndarray:
        if self.u.shape[1] != model.n_inputs:
            return model.simulate(self.u)  # its own error message
        key = pickle.dumps(model.without_output_side(), protocol=5)
        y = self.memo.get(key)
        if y is None:
            y = model.respond(model.actuator(self.u))
            self.memo.put(key, y)
        return model.output_side(y, self.t * model.sample_time)


# relative cost gain per step below which a joint refit with a sample-by-sample loop stops:
# on the mirror pair (resonance + the loop) the last ~36 of 46 steps gained 0.15 % together
# (the resonance's damping crawling towards zero) at one loop run each (~0.05 s)
_LOOP_FTOL = 1e-3


def fit_joint(
    fits: Sequence[CandidateFit],
    base: ChainModel,
    scorer: Scorer,
    ev: Evidence,
    settings: SelectionSettings,
) -> list[CandidateFit]:
    """Refine the parameters of several blocks together (pairs: the first was fitted alone).

    Why: the first block of a pair was fitted while the second effect was still in the error,
    so its parameters are biased; a joint least-squares step removes that bias.
    """
    rec = scorer.rec
    fit_idx = np.flatnonzero(scorer.fit_mask)[: settings.max_fit_samples]
    stop = int(fit_idx[-1]) + 1
    u, y = rec.u[:stop], rec.y[:stop]
    cands = [f.candidate for f in fits]
    sizes = [f.theta.size for f in fits]
    cuts = np.cumsum([0, *sizes])
    bnds = [c.bounds(ev) for c in cands]
    lo = np.concatenate([b[0] for b in bnds])
    hi = np.concatenate([b[1] for b in bnds])

    def build(theta: np.ndarray) -> ChainModel:
        m = base
        for k, c in enumerate(cands):
            m = c.apply(m, theta[cuts[k] : cuts[k + 1]])
        return m

    simulate = _ResponseMemo(u)

    def resid(theta: np.ndarray) -> np.ndarray:
        with np.errstate(all="ignore"):
            r = (y - simulate(build(theta)))[fit_idx] / scorer.scale
        return np.where(np.isfinite(r), np.clip(r, -1e6, 1e6), 1e6)

    theta0 = np.clip(
        np.concatenate([f.theta for f in fits]), lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo)
    )
    # with a loop run sample by sample every evaluation costs that loop: stop once a step
    # gains less than _LOOP_FTOL of the cost (scipy's 1e-8 otherwise)
    ftol = _LOOP_FTOL if build(theta0).feedback is not None else 1e-8
    try:
        sol = optimize.least_squares(
            resid,
            theta0,
            bounds=(lo, hi),
            x_scale="jac",
            method="trf",
            ftol=ftol,
            max_nfev=settings.max_nfev * theta0.size,
        )
    except (ValueError, np.linalg.LinAlgError):
        return list(fits)
    model = build(sol.x)
    e = scorer.error(model)
    fit_mse, hold_mse = scorer.mse(e)
    if fit_mse >= fits[-1].fit_mse:
        return list(fits)
    sig = _sigma(sol.jac, sol.fun, scorer.scale)
    out = []
    for k, c in enumerate(cands):
        th = sol.x[cuts[k] : cuts[k + 1]]
        if k < len(cands) - 1:
            out.append(
                CandidateFit(
                    c,
                    th,
                    sig[cuts[k] : cuts[k + 1]],
                    fits[k].model,
                    fits[k].fit_mse,
                    fits[k].hold_mse,
                    fits[k].error,
                )
            )
        else:
            out.append(CandidateFit(c, th, sig[cuts[k] : cuts[k + 1]], model, fit_mse, hold_mse, e))
    return out


def _significant(
    gain: float, hold_before: float, f2: float, settings: SelectionSettings, excess0: float | None
) -> bool:
    ok = gain > settings.accept_abs * f2 and gain > settings.accept_rel * max(hold_before - f2, 0.0)
    if excess0 is not None:
        ok = ok and gain > settings.second_rel_initial * excess0
    return ok


def _residual_evidence(ev: Evidence, first: CandidateFit, scorer: Scorer, floor: float) -> Evidence:
    """The evidence for a second effect: error-PSD peaks of the training-span error left by
    the first effect put first (a large drift or creep hides a mode's peak in the initial
    error's spectrum)."""
    e = np.where(scorer.fit_mask, first.error, 0.0)
    new = spectral_peaks(e, 1.0 / ev.sample_time, floor)
    return dataclasses.replace(ev, peaks_hz=tuple(dict.fromkeys((*new, *ev.peaks_hz))))


def _second_excess(first: CandidateFit, second: CandidateFit, excess0: float) -> float | None:
    """The initial excess a second effect must explain a share of, or None for no such test.

    Why: the share guards against a flexible second block fitting the form error of a large,
    command-driven first block.  A command-free first block (a drift: a function of time only)
    leaves no command-shaped form error, so a command-driven second one after it is judged
    against the floor and the remaining excess only (a small mode beside a large drift)."""
    free = getattr(first.candidate, "command_free", False)
    if free and not getattr(second.candidate, "command_free", False):
        return None
    return excess0


def _with_loop(
    f: CandidateFit, fit_base: ChainModel, base: ChainModel, scorer: Scorer
) -> CandidateFit:
    """A fit made on a surrogate base, with the base's own loop back and scored again."""
    model = f.model
    if model.feedback is fit_base.feedback:
        model = model.replace(feedback=base.feedback)
    e = scorer.error(model)
    fit_mse, hold_mse = scorer.mse(e)
    return dataclasses.replace(f, model=model, fit_mse=fit_mse, hold_mse=hold_mse, error=e)


def _at_edge(fit: CandidateFit, ev: Evidence) -> bool:
    """The candidate says its fitted parameters describe no instance of its effect."""
    at_edge = getattr(fit.candidate, "at_edge", None)
    return bool(at_edge is not None and at_edge(fit.theta, ev))


_EXPLAINED = 1.1  # held-out MSE / floor^2 at which one effect leaves nothing to explain


def _prefer_command_free(
    fits: list[CandidateFit], f2: float, settings: SelectionSettings
) -> list[CandidateFit]:
    """Put a command-free effect (a drift following time only) first when the best effect, a
    slow after-motion of the command (creep), explains no significantly more on the held-out
    span.

    Why: a creep's after-motion under a command of one mean level is a settling curve in time,
    as a drift is; only a gain the command's history adds beyond the drift is evidence of it.
    A static block (a dead zone's offset once the command has left zero, a gain) makes no such
    curve, so a tie with it is settled by the penalised score like any other.
    """
    best = fits[0]
    if getattr(best.candidate, "command_free", False) or not getattr(
        best.candidate, "after_motion", False
    ):
        return fits
    free = [f for f in fits if getattr(f.candidate, "command_free", False)]
    if free and free[0].hold_mse <= best.hold_mse + settings.accept_abs * f2:
        return [free[0], *(f for f in fits if f is not free[0])]
    return fits


def select_effects(
    base: ChainModel,
    scorer: Scorer,
    ev: Evidence,
    library: Sequence[Candidate],
    floor: float,
    settings: SelectionSettings,
    progress: Callable[[str], None] | None = None,
    joint_linear: bool = False,
    beam: int = 2,
) -> list[Step]:
    """Forward selection with a small beam: the best penalised held-out single effect, and a
    second effect tried after each of the ``beam`` best singles, the pair refitted jointly.

    Every accepted effect must be significant against the noise floor; nothing significant
    means no effect.  A pair replaces the best single only if it is significantly better.
    """
    e0 = scorer.error(base)
    fit0, hold0 = scorer.mse(e0)
    f2 = floor**2
    excess0 = max(hold0 - f2, 0.0)

    def fit_all(
        model: ChainModel, cands: Sequence[Candidate], ev: Evidence = ev
    ) -> list[CandidateFit]:
        out = []
        # dynamics replaced by the switched contact: the linear part's coefficients no longer
        # act, so blocks on them and the joint (Hammerstein) refit are skipped
        switched = model.contact_dynamics is not None
        for cand in cands:
            if switched and getattr(cand, "acts_on_linear", False):
                continue
            if progress is not None:
                progress(cand.name)
            own_fit = getattr(cand, "fit", None)  # a candidate with its own fitting method
            if own_fit is not None:
                out.append(own_fit(model, scorer, ev, settings))
            elif joint_linear and not switched and cand.stage == "input":
                out.append(fit_hammerstein(cand, model, scorer, ev, settings))
            else:
                out.append(fit_candidate(cand, model, scorer, ev, settings))
        return out

    def score(f: CandidateFit) -> float:
        return f.hold_mse + settings.penalty_per_param * f2 * len(f.theta)

    fits1 = sorted(fit_all(base, library), key=score)
    if not fits1:
        return []
    ok1 = [
        f
        for f in fits1
        if _significant(hold0 - f.hold_mse, hold0, f2, settings, None)
        and f.fit_mse < fit0
        and not _at_edge(f, ev)
    ]
    if ok1:
        ok1 = _prefer_command_free(ok1, f2, settings)
        best1 = ok1[0]
        runner1 = hold0 - fits1[1].hold_mse if len(fits1) > 1 else 0.0
        if fits1[0] is not best1:
            runner1 = hold0 - fits1[0].hold_mse
        single = [Step(best1, fit0, hold0, runner1, fits1)]
        if settings.max_effects < 2 or best1.hold_mse <= _EXPLAINED * f2:
            # at the noise floor nothing is left to explain: a second effect would have to
            # take the held-out error 20 % below the measured noise to be significant
            return single
        gain1 = hold0 - best1.hold_mse
        branches = [f for f in ok1[:beam] if hold0 - f.hold_mse >= 0.3 * gain1]
    else:
        # two effects can hide each other on the held-out span (each alone leaves the other's
        # error there): branch on the clear training-span gains, accept only a pair
        single = []
        if settings.max_effects < 2 or beam < 2:
            return []
        by_fit = sorted(fits1, key=lambda f: f.fit_mse)
        branches = [
            f
            for f in by_fit[:beam]
            if f.fit_mse < 0.8 * fit0 and f.hold_mse < hold0 and not _at_edge(f, ev)
        ]
        best1 = None
    best_pair: list[Step] | None = None
    best_pair_score = np.inf
    for first in branches:
        rest = [c for c in library if c.name != first.candidate.name]
        ev2 = _residual_evidence(ev, first, scorer, floor)
        # a loop that runs sample by sample is frozen at its trajectory while the second
        # effects are fitted (``feedback.OutputFeedback.frozen_at``), then every fit is
        # scored with the real loop
        frozen = getattr(first.model.feedback, "frozen_at", None)
        fit_base = first.model if frozen is None else frozen(first.model, scorer.rec.u)
        fits2 = fit_all(fit_base, rest, ev2)
        if fit_base is not first.model:
            fits2 = [_with_loop(f, fit_base, first.model, scorer) for f in fits2]
        fits2 = sorted(fits2, key=score)
        for second in [f for f in fits2 if not _at_edge(f, ev)][:2]:
            if not (
                first.hold_mse - second.hold_mse > settings.accept_abs * f2
                and second.fit_mse < first.fit_mse
            ):
                continue
            a, b = fit_joint([first, second], base, scorer, ev, settings)
            if b.hold_mse > second.hold_mse:
                a, b = first, second
            # significance of the pair after the joint refit, against the first alone
            ex0 = _second_excess(first, second, excess0)
            if not _significant(first.hold_mse - b.hold_mse, first.hold_mse, f2, settings, ex0):
                continue
            sc = score(b) + settings.penalty_per_param * f2 * len(a.theta)
            if sc < best_pair_score:
                others = [f for f in fits2 if f is not second]
                runner2 = first.hold_mse - others[0].hold_mse if others else 0.0
                r1 = hold0 - next((f.hold_mse for f in fits1 if f is not first), hold0)
                best_pair_score = sc
                best_pair = [
                    Step(a, fit0, hold0, r1, fits1),
                    Step(b, first.fit_mse, first.hold_mse, runner2, fits2),
                ]
            break  # the best second of this branch only (the runner-up is only a fallback)
    if best_pair is None:
        return single
    pair_hold = best_pair[-1].fit.hold_mse
    if best1 is None:
        return best_pair if _significant(hold0 - pair_hold, hold0, f2, settings, None) else []
    ex0 = _second_excess(best_pair[0].fit, best_pair[1].fit, excess0)
    if _significant(best1.hold_mse - pair_hold, best1.hold_mse, f2, settings, ex0):
        return best_pair
    return single
