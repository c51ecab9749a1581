"""Frequency-domain identification for periodic excitation (multisines, repeated periods).

Why: with a periodic input the DFT of one steady-state period holds the response exactly at the
excited lines, free of leakage and transients, so (Pintelon & Schoukens, "System
Identification: A Frequency Domain Approach"):

- averaging the periods of one realisation removes noise, and their differences measure it
  directly (the noise floor of the data, never a model's misfit);
- the nonparametric frequency response (MIMO: least squares over realisations at each line) is
  cheap and exact at the excited lines;
- a rational model of high order (the mirror data need ~30) is fitted by linear least squares
  (Sanathanan-Koerner iterations) refined by Gauss-Newton on the output error, the periodic
  steady-state simulation error, in a fraction of a second per order.

Arrays follow the data files: time series (samples, channel, realisation, period).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "FrequencyFit",
    "OrderSearch",
    "PeriodicSpectra",
    "excited_lines",
    "find_period",
    "fit_miso",
    "frf_mimo",
    "miso_error",
    "miso_response",
    "period_noise_std",
    "periodic_predict",
    "periodic_spectra",
    "select_order",
]


@dataclass(frozen=True, eq=False)
class PeriodicSpectra:
    """Period-averaged DFT lines of a periodic experiment.

    ``u`` (lines, n_in, R), ``y`` (lines, n_out, R): spectra at the excited ``lines`` (DFT bin
    indices of one period of ``period`` samples); ``noise_var`` (lines, n_out): variance of the
    period mean at each line from the period differences (NaN with one period).
    """

    u: np.ndarray
    y: np.ndarray
    lines: np.ndarray
    period: int
    sample_time: float
    noise_var: np.ndarray

    @property
    def z_inv(self) -> np.ndarray:
        """q^-1 on the unit circle at the lines."""
        return np.exp(-2j * np.pi * self.lines / self.period)

    def select(self, realisations: np.ndarray | slice) -> PeriodicSpectra:
        """The same lines for a subset of the realisations."""
        return PeriodicSpectra(
            self.u[:, :, realisations],
            self.y[:, :, realisations],
            self.lines,
            self.period,
            self.sample_time,
            self.noise_var,
        )


def excited_lines(u: np.ndarray, rel: float = 1e-3) -> np.ndarray:
    """DFT bins (not DC) where any input of any realisation has > ``rel`` of the peak amplitude.

    ``u``: (period, n_in, R) time samples of one period.
    """
    mag = np.abs(np.fft.rfft(u, axis=0))
    peak = np.max(mag, axis=0, keepdims=True)
    hit = np.any(mag > rel * np.maximum(peak, 1e-300), axis=(1, 2))
    hit[0] = False
    if u.shape[0] % 2 == 0:
        hit[-1] = False  # Nyquist line: real-valued, carries no phase
    return np.flatnonzero(hit)


def periodic_spectra(
    u: np.ndarray, y: np.ndarray, sample_time: float, lines: np.ndarray | None = None
) -> PeriodicSpectra:
    """Spectra of periodic data ``u`` (N, n_in, R, P), ``y`` (N, n_out, R, P) or (N, R, P).

    The periods of one realisation are averaged; the noise variance of that mean is
    var(period - mean) * P / (P - 1) / P per line, pooled over the realisations.
    """
    if y.ndim == 3:
        y = y[:, None]
    n, _, _r, p = u.shape
    uf = np.fft.rfft(u, axis=0)
    yf = np.fft.rfft(y, axis=0)
    if lines is None:
        lines = excited_lines(u.mean(axis=3))
    um = uf[lines].mean(axis=3)
    ym = yf[lines].mean(axis=3)
    if p > 1:
        dev = yf[lines] - ym[..., None]
        var = np.sum(np.abs(dev) ** 2, axis=3) / (p - 1) / p  # variance of the mean
        noise_var = var.mean(axis=2)
    else:
        noise_var = np.full(ym.shape[:2], np.nan)
    return PeriodicSpectra(um, ym, np.asarray(lines), n, sample_time, noise_var)


def period_noise_std(y: np.ndarray) -> np.ndarray:
    """Per-channel noise std of one sample from repeated periods, ``y`` (N, ch, R, P >= 2).

    The deviation of each period from the realisation's mean has variance sigma^2 (P-1)/P.
    Why here: the floor of the data themselves, independent of any model.
    """
    if y.ndim == 3:
        y = y[:, None]
    p = y.shape[3]
    if p < 2:
        msg = "need at least two periods per realisation to measure the noise"
        raise ValueError(msg)
    dev = y - y.mean(axis=3, keepdims=True)
    return np.sqrt(np.mean(dev**2, axis=(0, 2, 3)) * p / (p - 1))


def find_period(u: np.ndarray, min_period: int = 16, rel_tol: float = 1e-3) -> int | None:
    """The shortest lag P at which the record repeats itself over whole blocks, or None.

    ``u`` (N,) or (N, n_in).  A lag counts when at least two consecutive blocks of P samples
    agree to ``rel_tol`` of the signal's range (realisations may change between pairs).
    """
    x = np.asarray(u, dtype=float).reshape(len(u), -1)
    n = x.shape[0]
    if n < 2 * min_period:
        return None
    x0 = x[:, 0] - np.mean(x[:, 0])
    spec = np.fft.rfft(x0, 2 * n)
    ac = np.fft.irfft(np.abs(spec) ** 2)[: n // 2 + 1]
    if ac[0] <= 0:
        return None
    overlap = n - np.arange(ac.size)
    score = ac / ac[0] * n / np.maximum(overlap, 1)
    low = np.flatnonzero(score < 0.2)
    first = max(min_period, int(low[0]) if low.size else score.size)  # past the main lobe
    inner = score[first:-1]
    peak = (inner > 0.2) & (inner >= score[first - 1 : -2]) & (inner >= score[first + 1 :])
    cands = np.flatnonzero(peak) + first
    span = float(np.ptp(x)) or 1.0
    for lag in cands[np.argsort(-score[cands], kind="stable")][:20]:
        blocks = n // lag
        if blocks < 2:
            continue
        b = x[: blocks * lag].reshape(blocks, lag, -1)
        same = np.max(np.abs(b[1:] - b[:-1]), axis=(1, 2)) < rel_tol * span
        if np.any(same):
            return int(lag)
    return None


def frf_mimo(sp: PeriodicSpectra) -> np.ndarray:
    """Nonparametric MIMO frequency response (lines, n_out, n_in): Y U^+ per line.

    Needs at least n_in realisations with independent input spectra (orthogonal multisines).
    """
    if sp.u.shape[2] < sp.u.shape[1]:
        msg = f"{sp.u.shape[2]} realisations cannot separate {sp.u.shape[1]} inputs"
        raise ValueError(msg)
    return sp.y @ np.linalg.pinv(sp.u)


@dataclass(frozen=True, eq=False)
class FrequencyFit:
    """A MISO rational model B_j(q)/A(q), ``b`` (n_in, nb+1) with b[:, 0] = 0, ``a`` [1, ...].

    ``rms_error``: RMS of the periodic time-domain simulation error on the fitted lines [units
    of y]; ``order``: denominator degree.
    """

    b: np.ndarray
    a: np.ndarray
    order: int
    rms_error: float


def _poly_at(coef: np.ndarray, zi: np.ndarray) -> np.ndarray:
    """sum_m coef[..., m] q^-m at q^-1 = zi (last axis of coef = power)."""
    powers = zi[:, None] ** np.arange(coef.shape[-1])[None, :]
    return powers @ coef.T if coef.ndim == 2 else powers @ coef


def miso_response(b: np.ndarray, a: np.ndarray, zi: np.ndarray) -> np.ndarray:
    """(lines, n_in) frequency response of B_j/A at q^-1 = ``zi``."""
    return _poly_at(b, zi) / _poly_at(a, zi)[:, None]


def _time_rms(err: np.ndarray, period: int, n_real: int) -> float:
    """RMS over time of a periodic signal given by its one-sided lines (Parseval)."""
    return float(np.sqrt(2.0 * np.sum(np.abs(err) ** 2) / n_real) / period)


def miso_error(b: np.ndarray, a: np.ndarray, sp: PeriodicSpectra, out: int = 0) -> float:
    """RMS periodic simulation error of B/A on output ``out`` of ``sp`` [units of y]."""
    g = miso_response(b, a, sp.z_inv)
    e = sp.y[:, out, :] - np.einsum("ki,kir->kr", g, sp.u)
    return _time_rms(e, sp.period, sp.u.shape[2])


def fit_miso(
    sp: PeriodicSpectra, order: int, out: int = 0, sk_iter: int = 4, gn_iter: int = 8
) -> FrequencyFit:
    """Common-denominator MISO model of ``order`` for output ``out`` (strictly proper).

    Sanathanan-Koerner: minimise sum |A Y - sum_j B_j U_j|^2 / |A_prev|^2 (linear least
    squares), then Levenberg-Marquardt on the output error Y - sum_j B_j/A U_j.  Unstable poles
    of the result are reflected into the unit circle and refined again.
    """
    zi = sp.z_inv
    n_in = sp.u.shape[1]
    y = sp.y[:, out, :]  # (L, R)
    u = sp.u  # (L, n_in, R)
    nl, r = y.shape
    pw = zi[:, None] ** np.arange(order + 1)[None, :]  # (L, order+1)
    w_prev = np.ones(nl)
    a = np.concatenate([[1.0], np.zeros(order)])
    b = np.zeros((n_in, order + 1))
    for _ in range(sk_iter):
        # unknowns: a_1..a_n, b_j1..b_jn; A Y - B U = 0 -> sum a_m q^-m Y - B U = -Y
        cols = [pw[:, 1:, None] * y[:, None, :]]
        cols += [-pw[:, 1:, None] * u[:, None, j, :] for j in range(n_in)]
        phi = np.concatenate(cols, axis=1)  # (L, n_par, R)
        wt = (1.0 / w_prev)[:, None, None]
        m = (phi * wt).transpose(0, 2, 1).reshape(nl * r, -1)
        rhs = (-y * wt[:, 0, :]).reshape(-1)
        theta = _real_lstsq(m, rhs)
        a = np.concatenate([[1.0], theta[:order]])
        b = np.zeros((n_in, order + 1))
        b[:, 1:] = theta[order:].reshape(n_in, order)
        w_prev = np.maximum(np.abs(_poly_at(a, zi)), 1e-12)
    a, b = _refine_output_error(a, b, sp, out, gn_iter)
    if np.any(np.abs(np.roots(a)) >= 1.0):
        a = _reflect(a)
        a, b = _refine_output_error(a, b, sp, out, gn_iter)
    return FrequencyFit(b, a, order, miso_error(b, a, sp, out))


def _real_lstsq(m: np.ndarray, rhs: np.ndarray, ridge: float = 1e-12) -> np.ndarray:
    """Real theta minimising |m theta - rhs|^2 for complex m: scaled normal equations.

    Re(m^H m) is small (parameters x parameters), so this is one complex product instead of
    an SVD of the stacked real system (100x faster at the mirror data's size).
    """
    mtm, mtr = _normal(m, rhs)
    return _solve_scaled(mtm, mtr, ridge)


def _normal(m: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mh = m.conj().T
    return np.real(mh @ m), np.real(mh @ rhs)


def _solve_scaled(mtm: np.ndarray, mtr: np.ndarray, ridge: float) -> np.ndarray:
    d = np.sqrt(np.maximum(np.diag(mtm), 1e-300))
    ms = mtm / d[:, None] / d[None, :]
    return np.linalg.solve(ms + ridge * np.eye(ms.shape[0]), mtr / d) / d


def _reflect(a: np.ndarray) -> np.ndarray:
    roots = np.roots(a)
    roots = np.where(np.abs(roots) >= 1.0, 0.995 / np.conj(roots), roots)
    return np.real(np.poly(roots))


def _refine_output_error(
    a: np.ndarray, b: np.ndarray, sp: PeriodicSpectra, out: int, n_iter: int
) -> tuple[np.ndarray, np.ndarray]:
    """Levenberg-Marquardt on the periodic output error (analytic Jacobian)."""
    zi = sp.z_inv
    n_in, nb1 = b.shape
    na = a.size - 1
    y = sp.y[:, out, :]
    u = sp.u
    pa = zi[:, None] ** np.arange(1, na + 1)[None, :]
    pb = zi[:, None] ** np.arange(1, nb1)[None, :]

    def resid(a_: np.ndarray, b_: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        av = _poly_at(a_, zi)
        yh = np.einsum("ki,kir->kr", _poly_at(b_, zi), u) / av[:, None]
        return y - yh, yh, av

    e, yh, av = resid(a, b)
    cost = float(np.sum(np.abs(e) ** 2))
    lam = 1e-3
    for _ in range(n_iter):
        # de/da_m = q^-m yh / A ; de/db_jm = -q^-m U_j / A
        ja = pa[:, :, None] * (yh / av[:, None])[:, None, :]
        jb = [-pb[:, :, None] * (u[:, j, :] / av[:, None])[:, None, :] for j in range(n_in)]
        n_par = na + n_in * (nb1 - 1)
        jac = np.concatenate([ja, *jb], axis=1).transpose(0, 2, 1).reshape(-1, n_par)
        jtj, g = _normal(jac, e.ravel())
        d = np.sqrt(np.maximum(np.diag(jtj), 1e-300))
        js = jtj / d[:, None] / d[None, :]
        gs = g / d
        improved = False
        for _ in range(8):
            step = -np.linalg.solve(js + lam * np.eye(js.shape[0]), gs) / d
            a_new = a.copy()
            a_new[1:] += step[:na]
            b_new = b.copy()
            b_new[:, 1:] += step[na:].reshape(n_in, nb1 - 1)
            e_new, yh_new, av_new = resid(a_new, b_new)
            c_new = float(np.sum(np.abs(e_new) ** 2))
            if np.isfinite(c_new) and c_new < cost:
                a, b, e, yh, av, cost = a_new, b_new, e_new, yh_new, av_new, c_new
                lam = max(lam / 5, 1e-9)
                improved = True
                break
            lam *= 10
        if not improved or cost == 0.0:
            break
    return a, b


@dataclass
class OrderSearch:
    """Held-out errors of increasing model orders: when to stop and which order to take.

    Stop after ``patience`` orders without a relative gain of ``tolerance``, or once an error
    is within ``floor`` (the noise: nothing left to explain).  Choose the smallest order within
    ``tolerance`` of the best error (or within ``floor``).
    """

    tolerance: float = 0.03
    patience: int = 3
    floor: float = 0.0
    tried: dict[int, float] = field(default_factory=dict)
    _best: float = np.inf
    _stale: int = 0

    def add(self, order: int, error: float) -> bool:
        """Record a held-out error; True when the search should stop."""
        self.tried[order] = error
        if error <= self.floor:
            return True
        if error < self._best * (1.0 - self.tolerance):
            self._best, self._stale = error, 0
            return False
        self._stale += 1
        return self._stale >= self.patience

    def choice(self) -> int:
        best = min(self.tried.values())
        limit = max(best * (1.0 + self.tolerance), self.floor)
        return min(o for o, e in self.tried.items() if e <= limit)


def select_order(
    fit_sp: PeriodicSpectra,
    hold_sp: PeriodicSpectra,
    orders: list[int],
    out: int = 0,
    tolerance: float = 0.03,
    patience: int = 3,
    floor: float = 0.0,
) -> tuple[FrequencyFit, dict[int, float]]:
    """Fit each order on ``fit_sp``; choose by the periodic simulation error on ``hold_sp``.

    Stops after ``patience`` orders without a relative improvement of ``tolerance``, or at the
    first order whose held-out error is within ``floor`` (the noise: nothing left to explain);
    the smallest stable order within ``tolerance`` of the best (or within ``floor``) wins.
    """
    search = OrderSearch(tolerance, patience, floor)
    fits: dict[int, FrequencyFit] = {}
    for order in orders:
        f = fit_miso(fit_sp, order, out)
        if np.any(np.abs(np.roots(f.a)) >= 1.0) or not np.all(np.isfinite(f.b)):
            continue
        fits[order] = f
        if search.add(order, miso_error(f.b, f.a, hold_sp, out)):
            break
    if not fits:
        msg = f"no stable rational model for orders {orders}"
        raise ValueError(msg)
    return fits[search.choice()], search.tried


def periodic_predict(b: np.ndarray, a: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Periodic steady-state output of B_j/A for inputs ``u`` (N, n_in, ...) over axis 0."""
    n = u.shape[0]
    zi = np.exp(-2j * np.pi * np.arange(n // 2 + 1) / n)
    g = miso_response(b, a, zi)  # (F, n_in)
    uf = np.fft.rfft(u, axis=0)
    yf = np.einsum("ki,ki...->k...", g, uf)
    return np.fft.irfft(yf, n=n, axis=0)
