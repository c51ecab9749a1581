"""A hysteretic stiffness in feedback around the linear part: the feedback form of `hysteresis`.

    y = G(q) x + D(q)/A(q) w(y),   w_j(y) = P_rj(y) - y (play operators),  w_m = y |y| / s

A stiffness that depends on the deflection and its history (a piezo stack's softening and its
hysteresis) acts on the structure from the output side, through the structure's own modes, so
the loop shares the linear part's poles A(q) and its resonances move with the amplitude (what
an input-side loop, x -> x - h(x), cannot do).  D(q) is strictly proper (d_0 = 0): sample k of
y needs w up to k - 1 only, so the time-domain loop has no algebraic loop.

Fitting uses periodic records (multisines repeated over whole periods): the loop is solved in
periodic steady state by fixed-point iteration, and the numerators D are refined on the output
simulated with the loop closed by pseudo-linear Gauss-Newton steps (the loop's regressors at
the simulated output; each step one least-squares solve).  The regressors of a coefficient are
circular shifts of one filtered feature, so the normal equations are built from FFT cross
correlations: no regressor matrix, O(m^2 N log N) a step for m features.
"""

from __future__ import annotations

import dataclasses
import hashlib
import pickle
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import MappingProxyType

import numpy as np
from scipy import signal

from piezo_ros.diagnose.align import Recording
from piezo_ros.diagnose.candidates import Evidence, _Described, format_quantity
from piezo_ros.diagnose.ident import periodic_blocks
from piezo_ros.diagnose.model import ChainModel, play_operators
from piezo_ros.diagnose.select import CandidateFit, Scorer, SelectionSettings
from piezo_ros.ident import frequency as fq
from piezo_ros.memo import BoundedMemo
from piezo_ros.physics.output_loop import OutputLoop, close_output_loop, input_feature_rows

__all__ = [
    "ML_PASSES",
    "RADII_OF_RMS",
    "FeedbackFit",
    "FeedbackHysteresis",
    "FrozenFeedback",
    "OutputFeedback",
    "PeriodicData",
    "fit_feedback",
    "own_response_options",
    "periodic_data",
]

RADII_OF_RMS = (0.3, 0.8, 1.5)  # play radii in units of the output's RMS
ML_PASSES = 3  # reweighting passes of the candidate's fit (``fit_feedback(reweight=)``)


_RELAX_MIN = 0.05  # smallest step of ``OutputFeedback.close_periodic``'s fixed point
# corrections grown in a row at that step after which it gives up: in the mirror pair's fits
# the 8 trial loops that ran the 200 iterations without converging grew at it in every
# iteration from their 9th or 10th on (191 in a row); the 50 that converged, or ended
# below 1e-4, never grew at it once
_DIVERGING = 20


def _bins(n: int) -> np.ndarray:
    """q^-1 at the rfft bins of a period of n samples."""
    return np.exp(-2j * np.pi * np.arange(n // 2 + 1) / n)


def _poly(coef: np.ndarray, zi: np.ndarray) -> np.ndarray:
    """sum_k coef[..., k] q^-k at q^-1 = zi: (bins, ...)."""
    return np.asarray(np.tensordot(zi[:, None] ** np.arange(coef.shape[-1]), coef, (1, -1)))


def _strictly_proper(c: np.ndarray, a0: float) -> np.ndarray:
    c = np.atleast_2d(np.asarray(c, dtype=float)).copy()
    c[:, 0] = 0.0  # d_0 = 0: no algebraic loop (e_0 = 0 like the linear part's b_0)
    return c / a0


# memo of ``fit_feedback`` (whole fits, by their arguments' content)
_FITS: BoundedMemo[FeedbackFit] = BoundedMemo(4)
# memo of ``OutputFeedback.input_features`` (periodic data of one fit)
_INPUT_FEATURES: BoundedMemo[np.ndarray] = BoundedMemo(4)


@dataclass(frozen=True, eq=False)
class OutputFeedback:
    """The loop block: poles ``a`` (na + 1,), numerators ``d`` (m, nd + 1) of the output
    features (play radii [m], then y|y| / ``scale`` [m] if ``absq``), and ``e`` (rows, nd + 1)
    of the input features (None: none): x_i |x_i| / ``input_scale``_i [V], then x_i^3 / s_i^2
    if ``input_cube``, then with ``partial_b`` (n_in, nb + 1) the features of each input's own
    response v_i = B_i/A x_i: v_i |v_i| / s_i, v_i^3 / s_i^2 (``partial_scale`` [m]) and the
    plays P_r(v_i) - v_i (``partial_radii`` (n_in, k) [m]), then x_i / s_i if ``input_linear``
    (the linear part's numerators re-estimated with the loop); d[:, 0] = e[:, 0] = 0.
    """

    a: np.ndarray
    d: np.ndarray
    radii: np.ndarray
    scale: float = 1.0
    absq: bool = True
    e: np.ndarray | None = None
    input_scale: np.ndarray | None = None
    input_cube: bool = False
    partial_b: np.ndarray | None = None
    partial_scale: np.ndarray | None = None
    partial_radii: np.ndarray | None = None
    input_linear: bool = False

    def __post_init__(self) -> None:
        a = np.asarray(self.a, dtype=float).ravel()
        object.__setattr__(self, "a", a / a[0])
        object.__setattr__(self, "d", _strictly_proper(self.d, a[0]))
        object.__setattr__(self, "radii", np.asarray(self.radii, dtype=float).ravel())
        if self.d.shape[0] != self.n_features:
            msg = f"feedback: d has {self.d.shape[0]} rows for {self.n_features} features"
            raise ValueError(msg)
        if self.e is not None:
            object.__setattr__(self, "e", _strictly_proper(self.e, a[0]))
            scale = np.ones(self.e.shape[0]) if self.input_scale is None else self.input_scale
            object.__setattr__(self, "input_scale", np.asarray(scale, dtype=float).ravel())
        if self.partial_b is not None:
            n_in = np.atleast_2d(self.partial_b).shape[0]
            radii = np.zeros((n_in, 0)) if self.partial_radii is None else self.partial_radii
            object.__setattr__(self, "partial_radii", np.asarray(radii, dtype=float))
        if self.e is not None and self.e.shape[0] != self.n_input_features:
            msg = f"feedback: e has {self.e.shape[0]} rows for the input features"
            raise ValueError(msg)

    @property
    def n_features(self) -> int:
        return int(self.radii.size + int(self.absq))

    @property
    def n_input_features(self) -> int:
        """Rows of ``e``: as ``physics.output_loop.OutputLoop.n_input_features`` counts them."""
        if self.input_scale is None:
            return 0
        n_in = int(np.asarray(self.input_scale).size)
        n = n_in * (1 + int(self.input_cube) + int(self.input_linear))
        if self.partial_b is not None:
            n += 2 * n_in + int(np.asarray(self.partial_radii).size)
        return n

    def features(self, y: np.ndarray) -> np.ndarray:
        """Features of a periodic output y (N, R) in steady state: (N, m, R)."""
        n, n_real = y.shape
        out = np.empty((n, self.n_features, n_real))
        if self.radii.size:
            # every realisation twice in one record: the second copy has forgotten the play
            # states' start (the output swings more than twice the largest radius)
            two = np.concatenate([np.concatenate([y[:, r], y[:, r]]) for r in range(n_real)])
            p = play_operators(two, self.radii).reshape(self.radii.size, n_real, 2 * n)[:, :, n:]
            out[:, : self.radii.size, :] = p.transpose(2, 0, 1) - y[:, None, :]
        if self.absq:
            out[:, -1, :] = y * np.abs(y) / self.scale
        return out

    def input_features(self, x: np.ndarray) -> np.ndarray:
        """The input features of periodic inputs x (N, n_in, R) in steady state: (N, rows, R).

        Memoised (last few inputs, read-only result): a loop's fit asks for the features of
        the same data at every step, and only the numerators change between steps."""
        assert self.input_scale is not None
        xc = np.ascontiguousarray(x, dtype=float)
        key = (
            hashlib.blake2b(xc.tobytes(), digest_size=16).digest(),
            xc.shape,
            *(
                None if v is None else np.asarray(v, dtype=float).tobytes()
                for v in (self.a, self.input_scale, self.partial_b, self.partial_scale,
                          self.partial_radii)
            ),
            None if self.partial_radii is None else np.shape(self.partial_radii),
            None if self.partial_b is None else np.shape(self.partial_b),
            self.input_cube,
            self.input_linear,
        )  # fmt: skip
        hit = _INPUT_FEATURES.get(key)
        if hit is None:
            hit = self._input_features(xc)
            hit.setflags(write=False)
            _INPUT_FEATURES.put(key, hit)
        return hit

    def _input_features(self, x: np.ndarray) -> np.ndarray:
        assert self.input_scale is not None
        partial = None
        if self.partial_b is not None:
            partial = np.stack(
                [fq.periodic_predict(b[None, :], self.a, x[:, i : i + 1])
                 for i, b in enumerate(self.partial_b)], axis=1,
            )  # fmt: skip
        return input_feature_rows(
            x,
            self.input_scale,
            self.input_cube,
            partial,
            self.partial_scale,
            self.partial_radii,
            periodic=True,
            linear=self.input_linear,
        )

    def _input_part_periodic(self, v: np.ndarray, x: np.ndarray | None) -> np.ndarray:
        if self.e is None or x is None:
            return v
        return v + fq.periodic_predict(self.e, self.a, self.input_features(x))

    def loop(self, n: int) -> np.ndarray:
        """D_j/A at the rfft bins of an n-sample period: (bins, m)."""
        zi = _bins(n)
        return _poly(self.d, zi) / _poly(self.a, zi)[:, None]

    def close_periodic(
        self, v: np.ndarray, x: np.ndarray | None = None, iters: int = 200, tol: float = 1e-10
    ) -> np.ndarray | None:
        """Periodic steady state of y = v + E/A q(x) + D/A w(y) for the linear part's output
        v (N, R) and its input x (N, n_in, R).

        Fixed-point iteration with a step that halves when the correction grows (a stiff loop)
        and recovers when it shrinks; None if it does not converge, or once the correction
        has grown ``_DIVERGING`` times in a row at the smallest step (the iteration moves
        away from the orbit even so: such trial loops of a fit never came back within
        ``iters``, they ran all 200 iterations to be refused)."""
        v = self._input_part_periodic(v, x)
        n = v.shape[0]
        lp = self.loop(n)
        y = v.copy()
        size = float(np.std(v)) or 1.0
        relax, last, growing = 1.0, np.inf, 0
        for _ in range(iters):
            f = np.fft.rfft(self.features(y), axis=0)
            step = np.fft.irfft(np.einsum("km,kmr->kr", lp, f), n=n, axis=0) + v - y
            norm = float(np.sqrt(np.mean(step**2)))
            if not np.isfinite(norm) or norm > 1e3 * size:
                return None
            if norm < tol * size:
                return y + step
            growing = growing + 1 if norm > last and relax == _RELAX_MIN else 0
            if growing >= _DIVERGING:
                return None
            relax = max(relax * 0.5, _RELAX_MIN) if norm > last else min(relax * 1.5, 1.0)
            last = norm
            y = y + relax * step
        return y if last < 1e-4 * size else None

    def close(self, v: np.ndarray, x: np.ndarray | None = None) -> np.ndarray:
        """The loop in the time domain, sample by sample, from rest at v[0] (play states at
        v[0], the loop filter's state zero; the input part started steady at x[0]): y (N,)
        for the linear part's output v (N,) and its input x (N, n_in).

        Why not whole-record passes (y <- v + D/A w(y) with play scans and lfilter): on the
        mirror data they contract by ~0.3 a pass and need ~20 passes, slower than this loop
        (``physics.output_loop.close_output_loop``, the one the plant file's loop runs)."""
        v = np.asarray(v, dtype=float)
        if self.e is None or x is None:
            return close_output_loop(v, self.a, self.d, self.radii, self.scale, self.absq)
        return self.to_plant_loop().close(v, np.asarray(x, dtype=float).reshape(v.size, -1))

    def frozen_at(self, model: ChainModel, u: np.ndarray) -> ChainModel:
        """``model`` (whose loop this is) linearised about its trajectory for the commands
        u (N, n_in): a surrogate for fitting a further block on that record.

        y = y0 + L (z - z0), z = v + E/A q(x) the loop's input, L = A / (A - sum_j s_j D_j)
        the loop closed with each feature's mean slope s_j along y0 (plays: -1 while stuck,
        0 while dragged; y|y| / s: 2 |y| / s).  Why: a further block changes the loop's
        input by a few percent; the loop's response to that change is mostly its mean
        small-signal gain, and the surrogate costs vectorised filters instead of the sample-
        by-sample loop.  The input part stays exact.  Simulations of a prefix of u only; the
        caller scores the fits again with the real loop (``select.select_effects``)."""
        x = model.actuator(np.asarray(u, dtype=float).reshape(u.shape[0], -1))
        z = model.linear.simulate(x) + self._input_part(x)
        y = close_output_loop(z, self.a, self.d, self.radii, self.scale, self.absq)
        slopes = []
        if self.radii.size:
            p = play_operators(y - y[0], self.radii) + y[0]  # from rest at y[0], as the loop
            stuck = np.abs(np.diff(p, axis=1, prepend=p[:, :1])) < 1e-12 * (np.std(y) or 1.0)
            slopes += list(-np.mean(stuck, axis=1))
        if self.absq:
            slopes.append(float(np.mean(2.0 * np.abs(y) / self.scale)))
        num = np.asarray(slopes) @ self.d
        width = max(num.size, self.a.size)
        closed = np.pad(self.a, (0, width - self.a.size)) - np.pad(num, (0, width - num.size))
        if np.any(np.abs(np.roots(closed)) >= 1.0):
            closed = self.a  # the mean-slope loop is unstable: the loop's part frozen as is
        own = {f.name: getattr(self, f.name) for f in dataclasses.fields(OutputFeedback)}
        frozen = FrozenFeedback(**own, trajectory=(y, z), closed=closed)
        return model.replace(feedback=frozen)

    def _input_part(self, x: np.ndarray) -> np.ndarray:
        """E/A q(x) in the time domain, from rest at x[0] (zeros without input features)."""
        if self.e is None:
            return np.zeros(x.shape[0])
        return self.to_plant_loop().input_part(x)

    @classmethod
    def from_plant_loop(cls, loop: OutputLoop) -> OutputFeedback:
        """The block of a plant file's ``output_feedback``."""

        def arr(rows: Sequence[Sequence[float]] | Sequence[float] | None) -> np.ndarray | None:
            return None if rows is None else np.array(rows, dtype=float)

        return cls(
            np.array(loop.den, dtype=float),
            np.array(loop.num, dtype=float),
            np.array(loop.radii, dtype=float),
            loop.scale,
            loop.absq,
            arr(loop.input_num),
            arr(loop.input_scale),
            loop.input_cube,
            arr(loop.partial_num),
            arr(loop.partial_scale),
            arr(loop.partial_radii),
            loop.input_linear,
        )

    def to_plant_loop(self) -> OutputLoop:
        """The physics core's form (``output_feedback`` of a multi-input plant file)."""

        def rows(x: np.ndarray | None) -> tuple[tuple[float, ...], ...] | None:
            return None if x is None else tuple(tuple(map(float, r)) for r in x)

        e = rows(self.e)
        scales = None if self.input_scale is None else tuple(map(float, self.input_scale))
        partial = self.partial_b is not None and e is not None
        return OutputLoop(
            den=tuple(map(float, self.a)),
            num=rows(self.d) or (),
            radii=tuple(map(float, self.radii)),
            scale=float(self.scale),
            absq=self.absq,
            input_num=e,
            input_scale=scales if e is not None else None,
            input_cube=self.input_cube,
            partial_num=rows(self.partial_b) if partial else None,
            partial_scale=tuple(map(float, self.partial_scale))  # type: ignore[arg-type]  # set with partial_b
            if partial
            else None,
            partial_radii=rows(self.partial_radii) if partial else None,
            input_linear=self.input_linear and e is not None,
        )


@dataclass(frozen=True, eq=False)
class FrozenFeedback(OutputFeedback):
    """The loop linearised about one trajectory (``OutputFeedback.frozen_at``): y = y0 +
    L (z - z0) for the loop's input z = v + E/A q(x), L = A / ``closed``.  A fitting surrogate
    only, never a result: it holds for prefixes of the record it was made on."""

    trajectory: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros(0))  # (y0, z0)
    closed: np.ndarray = field(default_factory=lambda: np.ones(1))

    def close(self, v: np.ndarray, x: np.ndarray | None = None) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        y0, z0 = self.trajectory
        if v.size > y0.size:
            msg = f"frozen loop: {v.size} samples, frozen for {y0.size}"
            raise ValueError(msg)
        xin = np.zeros((v.size, 1)) if x is None else np.asarray(x, float).reshape(v.size, -1)
        dz = v + self._input_part(xin) - z0[: v.size]
        return y0[: v.size] + signal.lfilter(self.a, self.closed, dz)


@dataclass(frozen=True)
class PeriodicData:
    """Steady-state periods: the linear part's output v (N, R), the measurement y (N, R), and
    the linear part's input x (N, n_in, R) (for the input features; None: none).  ``weight``:
    one for all columns or one per column (R,), each column's residual scaled by it (1 / the
    column's RMS: relative error, the start of ``fit_feedback(reweight=)``)."""

    v: np.ndarray
    y: np.ndarray
    weight: float | np.ndarray = 1.0
    x: np.ndarray | None = None

    @property
    def rms(self) -> float:
        """The measurement's RMS over all columns (the features' scale)."""
        return float(np.std(self.y)) or 1.0


@dataclass(frozen=True, eq=False)
class FeedbackFit:
    """The fitted loop and the cost (weighted sum of squares) after each closed-loop step."""

    block: OutputFeedback
    costs: tuple[float, ...] = field(default=())
    equation_error: OutputFeedback | None = None
    path: tuple[OutputFeedback, ...] = field(default=())  # the start, then each accepted step


def _filtered(block: OutputFeedback, y: np.ndarray, x: np.ndarray | None = None) -> np.ndarray:
    """rfft of the features / A: (bins, m [+ n_in], R), the input features last."""
    f = np.fft.rfft(block.features(y), axis=0)
    if block.e is not None and x is not None:
        f = np.concatenate([f, np.fft.rfft(block.input_features(x), axis=0)], axis=1)
    return f / _poly(block.a, _bins(y.shape[0]))[:, None, None]


def _normal_equations(
    zf: np.ndarray, ef: np.ndarray, n: int, nd: int
) -> tuple[np.ndarray, np.ndarray]:
    """Gram matrix and right side of the regressors q^-k z_j (k = 1..nd) from their spectra.

    zf (bins, m, R): spectra of z_j; ef (bins, R): of the target.  Column (j, k) is z_j
    shifted by k samples (periodic), so every inner product is a circular correlation:
    <q^-k z_j, q^-k' z_l> = c_jl[k - k'],  <q^-k z_j, e> = c_je[k],  c = irfft(conj(F) G)."""
    m = zf.shape[1]
    # lags last: the inverse transforms run along contiguous rows (half the time of the
    # same transforms along the first axis, the same values)
    cross = np.fft.irfft(np.einsum("kjr,klr->jlk", np.conj(zf), zf), n=n, axis=-1)  # (m, m, n)
    rhs_c = np.fft.irfft(np.einsum("kjr,kr->kj", np.conj(zf), ef), n=n, axis=0)  # (n, m)
    k = np.arange(1, nd + 1)
    # <q^-k z_j, q^-k' z_l> = sum_s z_j[s] z_l[s + k - k'] = cross[j, l, (k - k') % n]
    g = cross[:, :, (k[:, None] - k[None, :]) % n]  # (m, m, nd, nd) indexed [j, l, k, k']
    gram = g.transpose(0, 2, 1, 3).reshape(m * nd, m * nd)
    rhs = rhs_c[k].T.reshape(m * nd)  # [j, k]
    return gram, rhs


def _solve(gram: np.ndarray, rhs: np.ndarray, ridge: float) -> np.ndarray:
    scale = np.sqrt(np.maximum(np.diag(gram), 1e-300))
    gs = gram / scale[:, None] / scale[None, :]
    reg = ridge * np.trace(gs) / gs.shape[0]
    return np.linalg.solve(gs + reg * np.eye(gs.shape[0]), rhs / scale) / scale


def _ls_step(
    block: OutputFeedback, data: Sequence[PeriodicData], ys: Sequence[np.ndarray], ridge: float
) -> OutputFeedback:
    """Numerators that best explain y - v with the features of the given outputs ys."""
    nd = block.d.shape[1] - 1
    m = block.n_features
    m_all = m + (0 if block.e is None else block.e.shape[0])
    gram = np.zeros((m_all * nd, m_all * nd))
    rhs = np.zeros(m_all * nd)
    for dat, y_in in zip(data, ys, strict=True):
        w = np.broadcast_to(np.asarray(dat.weight, dtype=float), (y_in.shape[1],))
        zf = _filtered(block, y_in, dat.x) * w
        ef = np.fft.rfft(dat.y - dat.v, axis=0) * w
        g, r = _normal_equations(zf, ef, y_in.shape[0], nd)
        gram += g
        rhs += r
    coef = np.zeros((m_all, nd + 1))
    coef[:, 1:] = _solve(gram, rhs, ridge).reshape(m_all, nd)
    return replace(block, d=coef[:m], e=None if block.e is None else coef[m:])


def _cost(block: OutputFeedback, data: Sequence[PeriodicData]) -> tuple[float, list[np.ndarray]]:
    total, ys = 0.0, []
    for dat in data:
        y = block.close_periodic(dat.v, dat.x)
        if y is None:
            return np.inf, []
        ys.append(y)
        w2 = np.asarray(dat.weight, dtype=float) ** 2
        total += float(np.sum(w2 * np.sum((dat.y - y) ** 2, axis=0)))
    return total, ys


def _blend(block: OutputFeedback, target: OutputFeedback, mu: float) -> OutputFeedback:
    e = None if block.e is None or target.e is None else block.e + mu * (target.e - block.e)
    return replace(block, d=block.d + mu * (target.d - block.d), e=e)


def fit_feedback(
    a: np.ndarray,
    data: Sequence[PeriodicData],
    radii: Sequence[float] | np.ndarray,
    nd: int,
    scale: float,
    absq: bool = True,
    input_scale: np.ndarray | None = None,
    steps: int = 12,
    ridge: float = 1e-9,
    input_cube: bool = False,
    partial_b: np.ndarray | None = None,
    partial_scale: np.ndarray | None = None,
    partial_radii: np.ndarray | None = None,
    input_linear: bool = False,
    reweight: int = 0,
) -> FeedbackFit:
    """Equation-error start (measured y in the loop), then closed-loop refinement.

    ``input_scale`` (n_in,) [V]: also fit input features x_i |x_i| / input_scale_i (and the
    further input features of ``OutputFeedback``) through E/A (an amplitude-dependent actuator
    gain with the structure's dynamics); the data need x.
    Each step: the loop's regressors at the closed-loop output, one least-squares solve, and
    a step length halved until the closed-loop cost falls (Gauss-Newton with the pseudo-linear
    sensitivity, which leaves out the loop's own feedback of the change).

    ``reweight``: that many maximum-likelihood passes with an unknown error variance per
    realisation (column): each column's weight is set to 1 / its closed-loop residual RMS
    and the fit repeated (iteratively reweighted least squares for sum_r log SSE_r, the
    Gaussian likelihood with the variances concentrated out).  Why: the loop's residual is
    mostly model error, several times the measured noise, so the noise floor does not say how
    much a realisation's error scatters, and a weight of 1 / the output RMS (the data's own)
    is a choice of relative error, not a noise model.  None with a single column in all the
    data (one realisation): a weight that is one scalar cannot change the fit.

    Memoised (the last few argument sets, by content): a branch of the effect selection
    whose first block acts after the loop (a mode, creep) offers the loop the same periodic
    data as the first round, and the fit is a deterministic function of them."""
    args = (a, list(data), radii, nd, scale, absq, input_scale, steps, ridge, input_cube,
            partial_b, partial_scale, partial_radii, input_linear, reweight)  # fmt: skip
    key = hashlib.blake2b(pickle.dumps(args, protocol=5), digest_size=20).digest()
    hit = _FITS.get(key)
    if hit is not None:
        return hit

    def run(dats: Sequence[PeriodicData]) -> FeedbackFit:
        return _fit_feedback(
            a, dats, radii, nd, scale, absq, input_scale, steps, ridge, input_cube, partial_b,
            partial_scale, partial_radii, input_linear,
        )  # fmt: skip

    fit = run(data)
    # one column in all the data: its weight is one scalar, which scales the cost and leaves
    # the least-squares steps and the line search's choices as they are (the passes would
    # repeat the fit to rounding)
    if sum(np.shape(dat.y)[1] for dat in data) == 1:
        reweight = 0
    for _ in range(reweight):
        weighted = _ml_weights(fit.block, data)
        if weighted is None:
            break
        data = weighted
        fit = run(data)
    _FITS.put(key, fit)
    return fit


def _ml_weights(block: OutputFeedback, data: Sequence[PeriodicData]) -> list[PeriodicData] | None:
    """The data with each column weighted by 1 / its closed-loop residual RMS under the loop
    (None if the loop does not close on some data)."""
    weighted = []
    for dat in data:
        y = block.close_periodic(dat.v, dat.x)
        if y is None:
            return None
        rms = np.sqrt(np.mean((dat.y - y) ** 2, axis=0))
        weighted.append(replace(dat, weight=1.0 / np.maximum(rms, 1e-300)))
    return weighted


def _fit_feedback(
    a: np.ndarray,
    data: Sequence[PeriodicData],
    radii: Sequence[float] | np.ndarray,
    nd: int,
    scale: float,
    absq: bool,
    input_scale: np.ndarray | None,
    steps: int,
    ridge: float,
    input_cube: bool,
    partial_b: np.ndarray | None,
    partial_scale: np.ndarray | None,
    partial_radii: np.ndarray | None,
    input_linear: bool,
) -> FeedbackFit:
    m = len(radii) + int(absq)
    block = OutputFeedback(
        np.asarray(a, float), np.zeros((m, nd + 1)), np.asarray(radii), scale, absq, None,
        input_scale, input_cube, partial_b, partial_scale, partial_radii, input_linear,
    )  # fmt: skip
    if input_scale is not None:
        block = replace(block, e=np.zeros((block.n_input_features, nd + 1)))
    start = _ls_step(block, data, [dat.y for dat in data], ridge)
    cost, ys = _cost(start, data)
    block, costs = start, [cost]
    if not np.isfinite(cost):  # the equation-error loop is unstable closed: start from no loop
        e = None if start.e is None else np.zeros_like(start.e)
        block = replace(start, d=np.zeros_like(start.d), e=e)
        cost, ys = _cost(block, data)
        costs = [cost]
    path = [block]
    for _ in range(steps):
        target = _ls_step(block, data, ys, ridge)
        mu, better = 1.0, False
        while mu > 1e-3:
            trial = _blend(block, target, mu)
            c, y_new = _cost(trial, data)
            if c < cost:
                block, cost, ys, better = trial, c, y_new, True
                path.append(block)
                break
            mu *= 0.5
        costs.append(cost)
        if not better or costs[-2] - cost < 1e-4 * costs[-2]:
            break
    return FeedbackFit(block, tuple(costs), start, tuple(path))


def own_response_options(
    b: np.ndarray, a: np.ndarray, x: np.ndarray, radii_of_rms: Sequence[float] = RADII_OF_RMS
) -> dict[str, object]:
    """``fit_feedback`` options for the own-response features of periodic inputs x (N, n_in, R)
    through the linear part B/A: x^3, v_i |v_i|, v_i^3 and plays of v_i with radii in units
    of each v_i's RMS (the scales), and the linear paths x_i: the nominal linear part was
    identified at one amplitude and holds the nonlinearity's describing function there, so
    its numerators are re-estimated with the loop."""
    v = [fq.periodic_predict(bi[None, :], a, x[:, i : i + 1]) for i, bi in enumerate(b)]
    v_rms = np.array([float(np.std(vi)) or 1.0 for vi in v])
    return {
        "input_cube": True,
        "partial_b": b,
        "partial_scale": v_rms,
        "partial_radii": np.outer(v_rms, radii_of_rms),
        "input_linear": True,
    }


def periodic_data(
    model: ChainModel, rec: Recording, mask: np.ndarray | None = None
) -> PeriodicData | None:
    """Steady-state period means of a periodic record (within ``mask``) and the model's linear
    part's periodic response to them; None when the command does not repeat there."""
    sub = rec if mask is None else dataclasses.replace(rec, valid=rec.valid & mask)
    layout = periodic_blocks(sub)
    if layout is None:
        return None
    u, y = layout.arrays(sub)  # (N, n_in, R, P), (N, R, P)
    n = layout.period
    x = np.empty(u.shape[:3])
    for r in range(u.shape[2]):
        two = np.concatenate([u[:, :, r, 0], u[:, :, r, 0]])
        x[:, :, r] = model.actuator(two)[n:]  # the actuator's memory (a loop) in steady state
    lin = model.linear
    v = fq.periodic_predict(lin.b, lin.a, x)
    ym = y.mean(axis=2)
    col_rms = np.std(ym, axis=0)
    weight = 1.0 / np.where(col_rms > 0, col_rms, float(np.max(col_rms)) or 1.0)
    return PeriodicData(v, ym, weight, x)


class FeedbackHysteresis(_Described):
    """`hysteresis` in feedback form: a hysteretic, softening stiffness acting on the output.

    y = G x + D(q)/A(q) w(y), w = (P_r(y) - y for the play radii, y|y| / s); the radii and the
    scale s follow the output's RMS, D (degree of A, d_0 = 0) is fitted on the periodic
    periods of the training span (``fit_feedback``, maximum likelihood with an unknown error
    variance per realisation: ``reweight`` passes), the held-out span is scored by the
    time-domain chain.  Offered for periodic records with several inputs (the case where the
    input-side loop cannot move the structure's resonances); other records get no fit.
    ``theta`` = (loop scale, index of the fitted loop): the scale lets a pair be refitted
    jointly, the index names the loop this candidate fitted.
    """

    name = "hysteresis"
    param_names: tuple[str, ...] = ("loop_scale", "loop_index")
    units: tuple[str, ...] = ("1", "1")
    stage = "linear"
    derived_units: Mapping[str, str] = MappingProxyType(
        {
            "feature_scale": "Y",
            "static_softening": "1",
            "resonance_shift": "Hz",
            "resonance": "Hz",
        }
    )

    def __init__(
        self,
        radii_of_rms: Sequence[float] = RADII_OF_RMS,
        absq: bool = True,
        input_features: bool = True,
        own_response_features: bool = True,
        reweight: int = ML_PASSES,
    ) -> None:
        self.radii_of_rms = tuple(float(r) for r in radii_of_rms)
        self.reweight = reweight
        self.absq = absq
        self.input_features = input_features
        self.own_response_features = own_response_features and input_features
        self._loops: list[OutputFeedback] = []
        self.derived_units = MappingProxyType(
            {
                **dict(type(self).derived_units),
                **{f"radius_{j}": "Y" for j in range(len(self.radii_of_rms))},
                **{f"input_gain_change_{i}": "1" for i in range(8)},
            }
        )

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        return np.array([0.0, -0.5]), np.array([2.0, 1e9])

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        return np.array([[1.0, max(len(self._loops) - 1, 0)]])

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        if not self._loops:
            return model
        loop = self._loops[min(max(round(float(theta[1])), 0), len(self._loops) - 1)]
        return model.replace(feedback=replace(loop, d=loop.d * float(theta[0])))

    def fit(
        self, base: ChainModel, scorer: Scorer, ev: Evidence, settings: SelectionSettings
    ) -> CandidateFit:
        """The loop's numerators from the training span's periods (own fit: ``fit_feedback``)."""
        data = None
        if base.n_inputs > 1 and base.feedback is None:
            data = periodic_data(base, scorer.rec, scorer.fit_mask)
        if data is None:
            model = base  # not offered: no gain, never accepted
            theta = np.array([0.0, -0.5])
        else:
            rms = data.rms
            assert data.x is not None
            x_rms = np.sqrt(np.mean(data.x**2, axis=(0, 2)))
            own = (
                own_response_options(base.linear.b, base.linear.a, data.x, self.radii_of_rms)
                if self.own_response_features
                else {}
            )
            theta = np.array([0.0, -0.5])
            model = base
            nominal = best = scorer.fit_mse(base)
            # the periodic fit may settle on an orbit the time-domain loop does not hold
            # (unstable sample by sample, or bursts): of the loops on the fit's path, the one
            # with the lowest time-domain error on the training span, if below the nominal's;
            # if none halves it, the loop without y|y| (whose unbounded slope can destabilise
            # it) is fitted too and the better kept
            for absq in dict.fromkeys((self.absq, False)):
                found = fit_feedback(
                    base.linear.a,
                    [data],
                    rms * np.asarray(self.radii_of_rms),
                    base.linear.a.size - 1,
                    rms,
                    absq=absq,
                    input_scale=np.where(x_rms > 0, x_rms, 1.0) if self.input_features else None,
                    reweight=self.reweight,
                    **own,  # type: ignore[arg-type]  # the own-response feature options
                )
                for loop in found.path:
                    self._loops.append(loop)
                    th = np.array([1.0, len(self._loops) - 1.0])
                    trial = self.apply(base, th)
                    with np.errstate(over="ignore", invalid="ignore"):
                        mse = scorer.fit_mse(trial)
                    if np.isfinite(mse) and mse < best:
                        theta, model, best = th, trial, mse
                if theta[0] > 0 and (not absq or best < 0.5 * nominal):
                    break
        e = scorer.error(model)
        fit_mse, hold_mse = scorer.mse(e)
        return CandidateFit(self, theta, np.full(2, np.nan), model, fit_mse, hold_mse, e)

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]:
        out = {"loop_scale": float(theta[0]), "loop_index": float(round(float(theta[1])))}
        loop = model.feedback
        if loop is None:
            return out
        out["feature_scale"] = float(loop.scale)
        out.update({f"radius_{j}": float(r) for j, r in enumerate(loop.radii)})
        # the loop's small-signal effect at the output RMS: the play operators' slopes are 0
        # (inside the play) to -1; y|y| / s has slope 2 |y| / s ~ 1.6 at the RMS (Gaussian)
        a_dc = float(np.sum(loop.a))
        if loop.absq and a_dc != 0.0:
            out["static_softening"] = float(1.6 * np.sum(loop.d[loop.radii.size]) / a_dc)
        if loop.e is not None:  # x|x| / s_x: slope ~1.6 at the RMS, against the linear gain
            b_dc = np.sum(model.linear.b, axis=1)
            for i, (e_i, b_i) in enumerate(zip(loop.e[: b_dc.size], b_dc, strict=True)):
                if b_i != 0.0:
                    out[f"input_gain_change_{i}"] = float(1.6 * np.sum(e_i) / b_i)
        shift = _resonance_shift(model, loop)
        if shift is not None:
            out["resonance"], out["resonance_shift"] = shift
        return out

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        radii = ", ".join(
            format_quantity(v, ev.unit) for k, v in p.items() if k.startswith("radius_")
        )
        txt = (
            "the error grows with the amplitude at the structure's resonances, not only in "
            "the static gain: a hysteretic, softening stiffness in feedback around the linear "
            f"part (play radii {radii or 'none'}"
        )
        if "static_softening" in p:
            txt += f", static gain change {100 * p['static_softening']:+.2f} % at the RMS"
        gains = [v for k, v in p.items() if k.startswith("input_gain_change_")]
        if gains:
            txt += ", actuator gain change " + "/".join(f"{100 * g:+.1f}" for g in gains) + " %"
        if "resonance_shift" in p:
            txt += (
                f", the dominant resonance {p['resonance']:.0f} Hz moves by "
                f"{p['resonance_shift']:+.1f} Hz"
            )
        return txt + ")"


def _resonance_shift(model: ChainModel, loop: OutputFeedback) -> tuple[float, float] | None:
    """The dominant mode of the linear part and its shift with the loop linearised at the RMS
    (plays as their mean slope -1/2, y|y| / s as 1.6): (frequency [Hz], shift [Hz])."""
    T = model.sample_time
    slopes = np.concatenate([np.full(loop.radii.size, -0.5), [1.6] if loop.absq else []])
    num = slopes @ loop.d
    width = max(num.size, loop.a.size)
    closed = np.pad(loop.a, (0, width - loop.a.size)) - np.pad(num, (0, width - num.size))
    lin = model.linear
    poles_open = np.roots(lin.a)
    poles_closed = np.roots(closed)
    if poles_open.size == 0 or poles_closed.size == 0:
        return None
    # the dominant mode: the largest peak of the summed input responses
    zi = _bins(4096)
    gain = np.sum(np.abs(_poly(lin.b, zi) / _poly(lin.a, zi)[:, None]), axis=1)
    f_peak = float(np.argmax(gain[1:]) + 1) / (4096 * T)

    def nearest(poles: np.ndarray) -> float:
        f = np.abs(np.angle(poles)) / (2 * np.pi * T)
        return float(f[np.argmin(np.abs(f - f_peak) + 1e9 * (np.imag(poles) <= 0))])

    f0 = nearest(poles_open)
    return f0, nearest(poles_closed) - f0
