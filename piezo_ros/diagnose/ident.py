"""Nominal linear model from the sim recording: ARX start, output-error (free-run) refinement.

Why output error: the diagnosis compares free-run simulations, so the nominal model must be good
in simulation, not one step ahead (an ARX fit on noisy data is biased in exactly that sense).
The order is chosen by free-run error on the held-out span; the smallest order within a few
percent of the best wins.  The search stops once a few orders in a row bring no gain, so a high
``max_order`` (real plants need ~30) costs only what the data ask for.

Periodic input (a multisine repeated over whole periods): the model is fitted in the frequency
domain instead (``piezo_ros.ident.frequency``: exact at the excited lines, no transients, a
30th-order three-input model in seconds), and the noise is measured from the period differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg, optimize

from piezo_ros.diagnose.align import Recording
from piezo_ros.diagnose.model import DiscreteLinear
from piezo_ros.errors import IdentificationError
from piezo_ros.ident import frequency as fq

__all__ = [
    "LinearFit",
    "PeriodicLayout",
    "fit_arx",
    "identify_linear",
    "periodic_blocks",
    "solve_tall",
    "split_index",
]

_MAX_OE_SAMPLES = 40_000
_MAX_OE_PARAMS = 40  # beyond this the time-domain refinement (numerical Jacobian) is too slow
_PATIENCE = 3  # orders in a row without a held-out gain of ``tolerance`` end the search
_REPRODUCES = 1.5  # held-out RMSE / noise RMS up to which the model "reproduces" the recording
FREQUENCY_ORDERS = (2, 4, 6, 8, 10, 12, 14, 16, 20, 24, 28, 32, 36, 40, 48, 56, 64)
_NORMAL_RCOND = 1e-10  # reciprocal condition of the scaled Gram matrix the fast route accepts


def solve_tall(phi: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Least-squares theta of phi theta = y for a tall phi (rows >> columns), columns scaled
    to unit RMS spread as ``np.linalg.lstsq(phi / s, y) / s`` does.

    Why not lstsq itself: its SVD costs ~10x the scaled normal equations at the diagnosis's
    sizes (16k x 128).  The normal equations square the condition number, so the Cholesky
    solution gets two steps of iterative refinement on the true residual (each step shrinks
    the error by ~cond^2 eps); a Gram matrix with a reciprocal condition below 1e-10 (cond of
    phi above ~1e5), a column without spread or a failed factorisation go to lstsq, whose
    rank truncation then decides."""
    scale = np.std(phi, axis=0)
    if np.all(scale > 1e-300) and phi.shape[0] >= phi.shape[1]:
        gram = phi.T @ phi / scale[:, None] / scale[None, :]
        try:
            chol = linalg.cho_factor(gram, check_finite=False)
            uplo = "L" if chol[1] else "U"
            rcond = linalg.lapack.dpocon(chol[0], np.linalg.norm(gram, 1), uplo=uplo)[0]
        except (linalg.LinAlgError, ValueError):
            rcond = 0.0
        if np.isfinite(rcond) and rcond >= _NORMAL_RCOND:
            theta = linalg.cho_solve(chol, phi.T @ y / scale, check_finite=False) / scale
            for _ in range(2):
                r = y - phi @ theta
                theta = (
                    theta + linalg.cho_solve(chol, phi.T @ r / scale, check_finite=False) / scale
                )
            return theta
    scale = np.maximum(scale, 1e-300)
    theta, *_ = np.linalg.lstsq(phi / scale, y, rcond=None)
    return theta / scale


def split_index(n: int, start: int, fraction: float) -> int:
    """First held-out sample: ``fraction`` of the span after ``start`` is used for fitting."""
    return start + round((n - start) * fraction)


@dataclass(frozen=True, eq=False)
class LinearFit:
    """A chosen linear model and how well it simulates the held-out span [m]."""

    model: DiscreteLinear
    order: int
    holdout_rmse: float
    orders_tried: dict[int, float]
    method: str = "time-domain ARX + output error"
    noise_rmse: float = float("nan")  # from repeated periods when the input is periodic [m]
    note: str = ""  # a loud sentence when the model does not reproduce the recording

    @property
    def reproduces(self) -> bool | None:
        """Held-out error within 1.5x the measured noise (None: noise not measurable)."""
        if not np.isfinite(self.noise_rmse) or self.noise_rmse <= 0.0:
            return None
        return bool(self.holdout_rmse <= _REPRODUCES * self.noise_rmse)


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
    phi = np.empty((k.size, na + nb * rec.n_inputs))  # written column by column in place
    for i in range(1, na + 1):
        np.negative(y[k - i], out=phi[:, i - 1])
    for j in range(rec.n_inputs):
        for i in range(1, nb + 1):
            phi[:, na + j * nb + i - 1] = u[k - i, j]
    theta = solve_tall(phi, y[k])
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
        sol = optimize.least_squares(
            resid, theta0, method="lm", x_scale="jac", max_nfev=60 * theta0.size
        )
    except (ValueError, np.linalg.LinAlgError):
        return start
    cand = build(sol.x)
    return cand if cand.is_stable() else start


def identify_linear(
    rec: Recording,
    max_order: int = 40,
    fraction: float = 0.6,
    burn: int = 0,
    tolerance: float = 0.03,
    periodic: bool | None = None,
) -> LinearFit:
    """Choose and fit the linear model of ``rec`` by held-out free-run error.

    ``periodic``: None detects a periodic input (whole repeated periods), True requires one,
    False forces the time-domain route.

    Raises
    ------
    IdentificationError
        No order gives a stable model.
    """
    layout = periodic_blocks(rec) if periodic is not False else None
    if periodic and layout is None:
        msg = f"{rec.name}: the input does not repeat over whole periods"
        raise IdentificationError(msg)
    if layout is not None:
        return _identify_periodic(rec, layout, max_order, fraction, tolerance)
    return _identify_time(rec, max_order, fraction, burn, tolerance)


def _identify_time(
    rec: Recording, max_order: int, fraction: float, burn: int, tolerance: float
) -> LinearFit:
    stop = split_index(rec.n, burn, fraction)
    search = fq.OrderSearch(tolerance, _PATIENCE)
    fits: dict[int, DiscreteLinear] = {}
    for order in range(1, max_order + 1):
        try:
            arx = fit_arx(rec, order, order, stop)
        except IdentificationError:
            break
        cand = arx if arx.is_stable() else None
        b0 = burn
        if order * (1 + rec.n_inputs) <= _MAX_OE_PARAMS:
            refined = _refine_oe(rec, arx if cand else _stabilised(arx), b0, stop)
        else:
            refined = arx if cand else _stabilised(arx)
        best = refined
        if cand is not None and _rmse(rec, cand, b0, stop) < _rmse(rec, refined, b0, stop):
            best = cand
        if not best.is_stable():
            continue
        fits[order] = best
        if search.add(order, _rmse(rec, best, stop, rec.n)):
            break
    if not fits:
        msg = f"{rec.name}: no stable linear model up to order {max_order}"
        raise IdentificationError(msg)
    order = search.choice()
    return LinearFit(fits[order], order, search.tried[order], search.tried)


@dataclass(frozen=True)
class PeriodicLayout:
    """Where a periodic input sits in a record: realisations starting at ``starts``, each with
    ``n_periods`` steady-state periods of ``period`` samples."""

    period: int
    starts: tuple[int, ...]
    n_periods: int

    def arrays(self, rec: Recording) -> tuple[np.ndarray, np.ndarray]:
        """u (period, n_in, R, P) and y (period, R, P) in the data files' layout."""
        n, p = self.period, self.n_periods
        u = np.stack(
            [rec.u[f : f + p * n].reshape(p, n, -1).transpose(1, 2, 0) for f in self.starts], axis=2
        )
        y = np.stack([rec.y[f : f + p * n].reshape(p, n).T for f in self.starts], axis=1)
        return u, y


def periodic_blocks(rec: Recording, min_period: int = 64) -> PeriodicLayout | None:
    """The steady-state periods of a periodic input, or None.

    The record is cut into blocks of one period; consecutive equal blocks form a realisation;
    its first block is dropped (it holds the transient from rest or from the previous
    realisation), and so are blocks with dropped samples.  None when the input does not repeat
    or no realisation keeps a period.
    """
    period = fq.find_period(rec.u, min_period=min_period)
    if period is None or rec.n < 2 * period:
        return None
    nb = rec.n // period
    x = rec.u[: nb * period].reshape(nb, period, -1)
    span = float(np.ptp(rec.u)) or 1.0
    same = np.max(np.abs(x[1:] - x[:-1]), axis=(1, 2)) < 1e-3 * span
    groups: list[list[int]] = [[0]]
    for k in range(1, nb):
        if same[k - 1]:
            groups[-1].append(k)
        else:
            groups.append([k])
    ok = np.array([bool(np.all(rec.valid[k * period : (k + 1) * period])) for k in range(nb)])
    kept = [[k for k in g[1:] if ok[k]] for g in groups]
    kept = [g for g in kept if g and g == list(range(g[0], g[0] + len(g)))]
    if not kept:
        return None
    n_per = min(len(g) for g in kept)  # the same number of periods in every realisation
    starts = tuple(g[0] * period for g in kept)
    return PeriodicLayout(period, starts, n_per)


def _identify_periodic(
    rec: Recording, layout: PeriodicLayout, max_order: int, fraction: float, tolerance: float
) -> LinearFit:
    u, y = layout.arrays(rec)
    period = layout.period
    sp = fq.periodic_spectra(u, y, rec.sample_time)
    n_real = sp.u.shape[2]
    n_fit = round(n_real * fraction)
    if 1 <= n_fit < n_real:  # held out: the later realisations, as the time split would
        fit_sp, hold_sp = sp.select(slice(0, n_fit)), sp.select(slice(n_fit, None))
        how = f"{n_real - n_fit} of {n_real} realisations held out"
    else:  # one realisation: every fourth excited line is held out
        hold = np.arange(sp.lines.size) % 4 == 3
        fit_sp, hold_sp = _lines(sp, ~hold), _lines(sp, hold)
        how = "every fourth excited line held out"
    orders = [o for o in FREQUENCY_ORDERS if o <= max_order] or [max_order]
    noise = float(fq.period_noise_std(y)[0]) if y.shape[2] >= 2 else float("nan")
    # the held-out error of period means cannot fall below their noise: stop there
    floor = 1.1 * max(
        noise / np.sqrt(y.shape[2]) if np.isfinite(noise) else 0.0, 1e-6 * float(np.std(y))
    )
    try:
        chosen, tried = fq.select_order(
            fit_sp, hold_sp, orders, tolerance=tolerance, patience=_PATIENCE, floor=floor
        )
    except ValueError as exc:
        raise IdentificationError(f"{rec.name}: {exc}") from None
    final = fq.fit_miso(sp, chosen.order)
    if np.any(np.abs(np.roots(final.a)) >= 1.0):
        final = chosen
    model = DiscreteLinear(final.b, final.a, rec.sample_time)
    stop = split_index(rec.n, 0, fraction)
    hold_rmse = _rmse(rec, model, stop, rec.n)
    fit = LinearFit(
        model,
        final.order,
        hold_rmse,
        tried,
        method=f"frequency domain, period {period} samples, {how}",
        noise_rmse=noise,
    )
    if fit.reproduces is False:
        note = (
            f"the nominal linear model (order {fit.order}) misses the recording by "
            f"{hold_rmse * 1e9:.1f} nm RMS against {noise * 1e9:.1f} nm noise measured "
            f"from the repeated periods: the plant is not linear at this excitation or "
            f"needs a higher order than {max_order}"
        )
        fit = LinearFit(
            model, final.order, hold_rmse, tried, method=fit.method, noise_rmse=noise, note=note
        )
    return fit


def _lines(sp: fq.PeriodicSpectra, keep: np.ndarray) -> fq.PeriodicSpectra:
    return fq.PeriodicSpectra(
        sp.u[keep], sp.y[keep], sp.lines[keep], sp.period, sp.sample_time, sp.noise_var[keep]
    )


def _stabilised(model: DiscreteLinear) -> DiscreteLinear:
    """Reflect unstable poles into the unit circle (a start for the OE refinement)."""
    roots = np.roots(model.a)
    roots = np.where(np.abs(roots) >= 1.0, 0.98 / np.conj(roots), roots)
    a = np.real(np.poly(roots))
    gain = np.sum(model.a) / np.sum(a) if np.sum(a) != 0 else 1.0
    return DiscreteLinear(model.b / gain, a, model.sample_time)
