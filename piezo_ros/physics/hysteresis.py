"""Rate-independent hysteresis operators of Xu & Tan (2016) ch. 2, in volts -> volts.

All three map the actuator voltage v to an equivalent voltage w that drives the linear
dynamics (the Hammerstein cascade of Fig. 1.5b):

* Bouc-Wen, n = 1: w = v - h with (2.2) divided by d (h = h_book / d, in volts):
  dh = alpha dv - beta |dv| h - gamma dv |h|. Between samples the command is held, so v
  jumps at the sample instants; because (2.2) is rate-independent, h after a jump is the exact
  solution along the jump (piecewise exponential in the path length |dv|), not an Euler step.
* Prandtl-Ishlinskii: w = sum_i weights[i] * play_{r_i}[v] with the play operator (2.4)-(2.5).
* Modified PI (2.10): w = sum_j dz_weights[j] S_{d_j}[ PI[v] ] with the one-sided dead-zone
  (2.8); its analytic inverse is (2.11)-(2.18).
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from piezo_ros._typing import Float1D
from piezo_ros.errors import ConfigError
from piezo_ros.physics.preisach import Preisach, preisach_from_mapping
from piezo_ros.validation import (
    as_tuples,
    check_keys,
    checked,
    config_error,
    get_float,
    get_float_tuple,
    get_mapping,
    rebuild,
    require,
)

__all__ = [
    "BoucWen",
    "BoucWenRuns",
    "Hysteresis",
    "InverseModifiedPI",
    "ModifiedPI",
    "PrandtlIshlinskii",
    "bouc_wen_h",
    "bouc_wen_update",
    "dead_zone_superposition",
    "hysteresis_from_mapping",
    "hysteresis_to_mapping",
    "play_operator",
]

_CODE = "<python>"


class _MappingIO:
    """``from_mapping`` / ``to_mapping`` for the hysteresis blocks (``type`` key optional)."""

    __slots__ = ()

    @classmethod
    def from_mapping(cls, data: Any, source: str = _CODE, prefix: str = "hysteresis") -> Any:
        """Read this operator from a mapping; a ``type`` key, if given, must name it."""
        mapping = dict(get_mapping(data, source, prefix))
        name = _NAMES[cls]
        mapping.setdefault("type", name)
        if mapping["type"] != name:
            raise config_error(source, f"{prefix}.type", mapping["type"], f"must be {name!r}")
        return hysteresis_from_mapping(mapping, source, prefix)

    def to_mapping(self) -> dict[str, Any]:
        """The inverse of :meth:`from_mapping` (with the ``type`` key)."""
        return hysteresis_to_mapping(self)  # type: ignore[arg-type]  # self is one of the Hysteresis classes


# --------------------------------------------------------------------------- Bouc-Wen


def _bw_segment(h0: float, p: float, s: float, alpha: float, beta: float, gamma: float) -> float:
    """h after a monotone path of length p >= 0 in direction s (+1/-1), exact for n = 1."""
    sigma = s if h0 == 0.0 else math.copysign(1.0, h0)
    if sigma == s or alpha == 0.0:
        lam = beta + gamma * s * sigma
        hs = s * alpha / lam
        return hs + (h0 - hs) * math.exp(-lam * p)
    lam1 = beta - gamma  # h opposite to the motion: relaxes towards s*alpha/(beta-gamma)
    hs1 = s * alpha / lam1
    p0 = math.log((h0 - hs1) / (-hs1)) / lam1  # path length at which h crosses 0
    if p <= p0:
        return hs1 + (h0 - hs1) * math.exp(-lam1 * p)
    lam2 = beta + gamma
    hs2 = s * alpha / lam2
    return hs2 * (1.0 - math.exp(-lam2 * (p - p0)))


def bouc_wen_update(h: float, dv: float, alpha: float, beta: float, gamma: float) -> float:
    """Exact h after the input jumps by ``dv`` [V] (the ZOH step of (2.2), n = 1)."""
    if dv == 0.0:
        return h
    s = 1.0 if dv > 0 else -1.0
    return _bw_segment(h, abs(dv), s, alpha, beta, gamma)


def bouc_wen_h(
    v: Float1D, v_prev: float, h0: float, alpha: float, beta: float, gamma: float
) -> Float1D:
    """h_k after each input sample v_k (vectorised over time).

    Within a monotone run of v, h is closed form in the cumulative path length P:
    h = A + B exp(-L (P - O)) on each of at most two segments per run (before and after h
    crosses zero). Python visits only the runs (two per period of a sine); numpy evaluates
    the samples with one exp. Zero increments form runs of their own that leave h unchanged.
    """
    v = np.asarray(v, dtype=float)
    if v.size == 0:
        return np.empty(0)
    return BoucWenRuns.of(v, v_prev, h0, alpha, beta, gamma).h()


@dataclass(frozen=True, eq=False)
class BoucWenRuns:
    """The exact n = 1 loop along one input sequence: closed-form segments per monotone run.

    Why a value of its own: h and its parameter sensitivities are both cheap numpy passes
    over these segments, while finding them is the Python loop over the runs; a fit that
    needs both (a least-squares residual and its Jacobian) runs that loop once.
    Segment i of run r (i = 2r, 2r + 1): h = seg_a + seg_b exp(-seg_l (P - seg_o)); the
    second segment starts at path ``thr[r]`` (inf: none). ``h_start`` is h before each run.
    """

    alpha: float
    beta: float
    gamma: float
    path: np.ndarray  # cumulative path length P_k after sample k
    run_id: np.ndarray  # run of each sample
    starts: np.ndarray  # first sample of each run
    s_runs: np.ndarray  # direction of each run (+1, -1; 0 held)
    h_start: np.ndarray
    seg_a: np.ndarray
    seg_b: np.ndarray
    seg_l: np.ndarray
    seg_o: np.ndarray
    thr: np.ndarray

    @classmethod
    def of(
        cls, v: Float1D, v_prev: float, h0: float, alpha: float, beta: float, gamma: float
    ) -> BoucWenRuns:
        """The runs of ``v`` (at least one sample) from h0 at v_prev."""
        v = np.asarray(v, dtype=float)
        n = v.size
        dv = np.diff(v, prepend=v_prev)
        sgn = np.sign(dv)
        change = np.empty(n, dtype=bool)
        change[0] = True
        np.not_equal(sgn[1:], sgn[:-1], out=change[1:])
        starts = np.flatnonzero(change)
        run_id = np.cumsum(change)
        run_id -= 1
        path = np.cumsum(np.abs(dv))
        base = np.concatenate(([0.0], path))[starts]  # path before each run
        run_end = np.append(path[starts[1:] - 1], path[-1]) if starts.size > 1 else path[-1:]
        n_runs = starts.size
        # two segments per run: (A, B, L, O) with h = A + B exp(-L (P - O)); thr = switch
        # path. The loop over runs is the cost (a multisine changes direction every 1-3
        # samples): it works on Python lists and constants per direction, the same float
        # operations as ``_bw_segment`` in the same order (bit-identical to it).
        # C doubles (array.array): item stores as cheap as a list's, and numpy takes the
        # buffer without a conversion
        seg_a = array("d", bytes(16 * n_runs))
        seg_b = array("d", bytes(16 * n_runs))
        seg_l = array("d", bytes(16 * n_runs))
        seg_o = array("d", bytes(16 * n_runs))
        thr = array("d", [math.inf]) * n_runs
        h_start = array("d", bytes(8 * n_runs))
        s_np = sgn[starts]
        s_runs = s_np.tolist()
        bases = base.tolist()
        lengths = (run_end - base).tolist()
        exp, log, copysign = math.exp, math.log, math.copysign
        lam_same = beta + gamma  # h moving away from zero: beta + gamma s sigma, s sigma = 1
        lam1, lam2 = beta - gamma, beta + gamma
        # per direction s = +1 / -1: the asymptotes s alpha / lambda of the three segment kinds
        consts = {
            s: (s * alpha / lam_same, s * alpha / lam1, s * alpha / lam2) if alpha != 0.0 else None
            for s in (1.0, -1.0)
        }
        h = float(h0)
        # the first segment's origin is the run's start: stored at once (the same values)
        np.frombuffer(seg_o, dtype=float)[0::2] = base
        i = -2
        for r, s, b0, length in zip(range(n_runs), s_runs, bases, lengths, strict=True):
            i += 2
            h_start[r] = h
            if s == 0.0:  # held input: h constant
                seg_a[i] = h
                continue
            c = consts.get(s)
            if c is None:  # alpha == 0 or a non-finite step: the general form
                sigma = s if h == 0.0 else copysign(1.0, h)
                if sigma == s or alpha == 0.0:
                    lam = beta + gamma * s * sigma
                    hs = s * alpha / lam
                    seg_a[i], seg_b[i], seg_l[i] = hs, h - hs, lam
                else:
                    hs1 = s * alpha / lam1
                    p0 = log((h - hs1) / (-hs1)) / lam1
                    hs2 = s * alpha / lam2
                    seg_a[i], seg_b[i], seg_l[i] = hs1, h - hs1, lam1
                    seg_a[i + 1], seg_b[i + 1], seg_l[i + 1] = hs2, -hs2, lam2
                    seg_o[i + 1] = b0 + p0
                    thr[r] = b0 + p0
                h = _bw_segment(h, length, s, alpha, beta, gamma)
                continue
            sigma = s if h == 0.0 else copysign(1.0, h)
            if sigma == s:
                hs = c[0]
                seg_a[i], seg_b[i], seg_l[i] = hs, h - hs, lam_same
                h = hs + (h - hs) * exp(-lam_same * length)
                continue
            hs1, hs2 = c[1], c[2]
            p0 = log((h - hs1) / (-hs1)) / lam1
            seg_a[i], seg_b[i], seg_l[i] = hs1, h - hs1, lam1
            seg_a[i + 1], seg_b[i + 1], seg_l[i + 1] = hs2, -hs2, lam2
            seg_o[i + 1] = b0 + p0
            thr[r] = b0 + p0
            p = length
            if p <= p0:
                h = hs1 + (h - hs1) * exp(-lam1 * p)
            else:
                h = hs2 * (1.0 - exp(-lam2 * (p - p0)))

        def buf(a: array[float]) -> np.ndarray:
            return np.frombuffer(a, dtype=float)

        return cls(
            float(alpha),
            float(beta),
            float(gamma),
            path,
            run_id,
            starts,
            s_np,
            buf(h_start),
            buf(seg_a),
            buf(seg_b),
            buf(seg_l),
            buf(seg_o),
            buf(thr),
        )

    def _segments(self) -> np.ndarray:
        """The segment index of each sample."""
        seg = 2 * self.run_id
        seg += self.path > self.thr[self.run_id]
        return seg

    def h(self) -> Float1D:
        """h_k after each sample (what ``bouc_wen_h`` returns)."""
        seg = self._segments()
        return self.seg_a[seg] + self.seg_b[seg] * np.exp(
            -self.seg_l[seg] * (self.path - self.seg_o[seg])
        )

    def sensitivities(self) -> np.ndarray:
        """d h_k / d (alpha, beta, gamma), shape (N, 3), exact (h0 and v held fixed).

        Inside a segment h = A + B exp(-L p) is differentiated in closed form; the run-start
        value h0 carries the earlier runs' sensitivities, d h = G d h0 + D, so across runs
        they follow the affine recursion d h0_{r+1} = G_r d h0_r + D_r (G_r, D_r at the run's
        end), solved by a log-depth scan of affine maps instead of a loop over the runs.
        """
        seg = self._segments()
        r = self.run_id
        n = self.path.size
        g = np.ones(n)  # d h / d h0: 1 while held
        d = np.zeros((n, 3))
        sr, h0 = self.s_runs, self.h_start  # per run
        a1, b1, l1, o1 = (x[0::2] for x in (self.seg_a, self.seg_b, self.seg_l, self.seg_o))
        a2, o2 = self.seg_a[1::2], self.seg_o[1::2]
        beta, gamma = self.beta, self.gamma
        lam2 = beta + gamma
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            # first segment: L = beta + gamma s sigma, A = s alpha / L, B = h0 - A, O = base;
            # d A = (s / L, -A / L, -A s sigma / L), d L = (0, 1, s sigma)
            ssig = np.where((h0 == 0.0) | (np.sign(h0) == sr), 1.0, -1.0)
            da1 = (sr / l1, -a1 / l1, -a1 * ssig / l1)
            i1 = np.flatnonzero((seg == 2 * r) & (sr[r] != 0.0))
            k1 = r[i1]
            p = self.path[i1] - o1[k1]
            e1 = np.exp(-l1[k1] * p)
            g[i1] = e1
            bpe = b1[k1] * p * e1
            om = 1.0 - e1
            d[i1, 0] = da1[0][k1] * om
            d[i1, 1] = da1[1][k1] * om - bpe
            d[i1, 2] = da1[2][k1] * om - bpe * ssig[k1]
            # second segment (h crossed zero at p0 = log(1 - h0 / A1) / L1): A = s alpha /
            # lam2, B = -A, O = base + p0; d p0 = -p0 d L1 / L1 + (h0 d A1 / A1 - d h0) /
            # (L1 (A1 - h0))
            i2 = np.flatnonzero(seg != 2 * r)
            if i2.size:
                k2 = r[i2]
                den = l1 * (a1 - h0)
                p0 = o2 - o1
                dl1 = (0.0, 1.0, ssig)
                dp0 = [
                    -p0 * dl / l1 + h0 * da / (a1 * den) for da, dl in zip(da1, dl1, strict=True)
                ]
                da2 = (sr / lam2, -a2 / lam2, -a2 / lam2)
                q = self.path[i2] - o2[k2]
                e2 = np.exp(-lam2 * q)
                ale = a2[k2] * e2 * lam2
                g[i2] = ale / den[k2]
                om2 = 1.0 - e2
                d[i2, 0] = da2[0][k2] * om2 - ale * dp0[0][k2]
                for c in (1, 2):  # d lam2 / d beta = d lam2 / d gamma = 1
                    d[i2, c] = da2[c][k2] * om2 + a2[k2] * q * e2 - ale * dp0[c][k2]
        # the run-end maps, scanned: after the scan, (m_r, c_r) maps d h0 of run 0 (zero)
        # to d h at the end of run r, so c_r is d h0 of run r + 1
        ends = np.append(self.starts[1:] - 1, self.path.size - 1)
        m = g[ends].copy()
        c = d[ends].copy()
        shift = 1
        while shift < m.size:
            c[shift:] = m[shift:, None] * c[:-shift] + c[shift:]
            m[shift:] = m[shift:] * m[:-shift]
            shift *= 2
        dh0 = np.zeros_like(c)
        dh0[1:] = c[:-1]
        return g[:, None] * dh0[r] + d


@dataclass(frozen=True, slots=True)
class BoucWen(_MappingIO):
    """Bouc-Wen hysteresis (2.1)-(2.2), n = 1, in actuator volts: w = v - h.

    ``alpha`` is dimensionless, ``beta`` and ``gamma`` are per volt; bounded loops need
    beta > |gamma|. Map from the book: alpha, beta, gamma unchanged, h = h_book / d.
    """

    alpha: float
    beta: float
    gamma: float

    @checked("hysteresis")
    def __post_init__(self) -> None:
        require(self.alpha >= 0, _CODE, "alpha", self.alpha, "must be >= 0")
        require(
            self.beta > abs(self.gamma),
            _CODE,
            "beta",
            self.beta,
            f"must be > |gamma| = {abs(self.gamma)!r} (bounded loop)",
        )

    def bound(self) -> float:
        """Largest |h| reachable from h = 0 [V]: alpha / (beta - |gamma|) (the outer limit)."""
        return self.alpha / (self.beta - abs(self.gamma))

    def apply(self, v: Float1D, v_prev: float | None = None, h0: float = 0.0) -> Float1D:
        """w = v - h for an input sequence starting from rest at ``v_prev`` (default v[0])."""
        v = np.asarray(v, dtype=float)
        start = float(v[0]) if v_prev is None and v.size else float(v_prev or 0.0)
        return v - bouc_wen_h(v, start, h0, self.alpha, self.beta, self.gamma)


# --------------------------------------------------------------------------- PI family


def play_operator(v: Sequence[float] | Float1D, r: float, y0: float) -> Float1D:
    """Play (backlash) operator (2.4)-(2.5): y_k = max(v_k - r, min(v_k + r, y_{k-1}))."""
    vals = np.asarray(v, dtype=float).tolist()
    out = [0.0] * len(vals)
    y = float(y0)
    for k, vk in enumerate(vals):
        lo = vk - r
        if y < lo:
            y = lo
        else:
            hi = vk + r
            if y > hi:
                y = hi
        out[k] = y
    return np.asarray(out)


def dead_zone_superposition(y: Any, thresholds: Sequence[float], weights: Sequence[float]) -> Any:
    """(2.9): z = sum_j w_j S_{d_j}[y] with S_0[y] = y and S_d[y] = max(y - d, 0), d > 0."""
    arr = np.asarray(y, dtype=float)
    z = np.zeros_like(arr)
    for d, w in zip(thresholds, weights, strict=False):
        z = z + w * (arr if d == 0.0 else np.maximum(arr - d, 0.0))
    return float(z) if np.ndim(z) == 0 else z


def _check_increasing_from_zero(values: tuple[float, ...], key: str) -> None:
    require(len(values) >= 1, _CODE, key, list(values), "must have >= 1 entry")
    require(values[0] == 0.0, _CODE, f"{key}[0]", values[0], "must be 0 (the linear term)")
    for i in range(1, len(values)):
        require(
            values[i] > values[i - 1],
            _CODE,
            f"{key}[{i}]",
            values[i],
            f"must be > {key}[{i - 1}] = {values[i - 1]!r} (strictly increasing)",
        )


def _check_initial_states(states: tuple[float, ...], n: int) -> None:
    """Play-operator start states: none (all zero) or one per threshold."""
    require(
        not states or len(states) == n,
        _CODE,
        "initial_states",
        list(states),
        f"must be empty or have {n} entries",
    )


def _check_cumsum(weights: tuple[float, ...], key: str, n: int, n_key: str) -> None:
    require(
        len(weights) == n, _CODE, key, list(weights), f"must have as many entries as {n_key} ({n})"
    )
    acc = 0.0
    for i, w in enumerate(weights):
        acc += w
        require(
            acc > 0,
            _CODE,
            f"{key}[{i}]",
            w,
            "makes a cumulative weight sum <= 0 (slopes must stay positive, (2.13)/(2.17))",
        )


def _inverse_weights(w: tuple[float, ...]) -> tuple[float, ...]:
    """(2.12)-(2.13) and (2.16)-(2.17): weights of the inverse operator."""
    out = [1.0 / w[0]]
    acc_prev = w[0]
    for i in range(1, len(w)):
        acc = acc_prev + w[i]
        out.append(-w[i] / (acc * acc_prev))
        acc_prev = acc
    return tuple(out)


def _inverse_thresholds(r: tuple[float, ...], w: tuple[float, ...]) -> tuple[float, ...]:
    """(2.14) and (2.18): r*_i = sum_{j<=i} w_j (r_i - r_j)."""
    return tuple(sum(w[j] * (r[i] - r[j]) for j in range(i + 1)) for i in range(len(r)))


@dataclass(frozen=True, slots=True)
class PrandtlIshlinskii(_MappingIO):
    """Prandtl-Ishlinskii operator: w = sum_i weights[i] play_{thresholds[i]}[v, y0_i].

    ``thresholds`` [V] start at 0 and increase; ``initial_states`` [V] default to zeros.
    """

    thresholds: tuple[float, ...]
    weights: tuple[float, ...]
    initial_states: tuple[float, ...] = ()

    @checked("hysteresis")
    def __post_init__(self) -> None:
        as_tuples(self, "thresholds", "weights", "initial_states")
        _check_increasing_from_zero(self.thresholds, "thresholds")
        _check_cumsum(self.weights, "weights", len(self.thresholds), "thresholds")
        _check_initial_states(self.initial_states, len(self.thresholds))

    def states0(self) -> list[float]:
        """Initial play outputs (zeros when not given)."""
        return list(self.initial_states) if self.initial_states else [0.0] * len(self.thresholds)

    def plays(self, v: Float1D, states: Sequence[float] | None = None) -> np.ndarray:
        """Play outputs, shape (len(v), n_thresholds)."""
        y0 = self.states0() if states is None else list(states)
        cols = [play_operator(v, r, y) for r, y in zip(self.thresholds, y0, strict=False)]
        return np.column_stack(cols) if cols else np.zeros((len(v), 0))

    def apply(self, v: Float1D, states: Sequence[float] | None = None) -> Float1D:
        """Operator output for an input sequence."""
        return self.plays(v, states) @ np.asarray(self.weights)

    def inverse(self) -> PrandtlIshlinskii:
        """The analytic inverse (2.12)-(2.15), itself a PI operator."""
        r, w = self.thresholds, self.weights
        y0 = self.states0()
        n = len(r)
        y0s = tuple(
            sum(w[j] for j in range(i + 1)) * y0[i] + sum(w[j] * y0[j] for j in range(i + 1, n))
            for i in range(n)
        )
        return PrandtlIshlinskii(_inverse_thresholds(r, w), _inverse_weights(w), y0s)


@dataclass(frozen=True, slots=True)
class ModifiedPI(_MappingIO):
    """Modified PI (2.10): w = sum_j dz_weights[j] S_{dz_thresholds[j]}[ PI[v] ].

    The one-sided dead-zone superposition makes loops asymmetric; see :meth:`inverse`.
    """

    thresholds: tuple[float, ...]
    weights: tuple[float, ...]
    dz_thresholds: tuple[float, ...]
    dz_weights: tuple[float, ...]
    initial_states: tuple[float, ...] = ()

    @checked("hysteresis")
    def __post_init__(self) -> None:
        as_tuples(self, "thresholds", "weights", "initial_states", "dz_thresholds", "dz_weights")
        _check_increasing_from_zero(self.thresholds, "thresholds")
        _check_cumsum(self.weights, "weights", len(self.thresholds), "thresholds")
        _check_increasing_from_zero(self.dz_thresholds, "dz_thresholds")
        _check_cumsum(self.dz_weights, "dz_weights", len(self.dz_thresholds), "dz_thresholds")
        _check_initial_states(self.initial_states, len(self.thresholds))

    @property
    def pi(self) -> PrandtlIshlinskii:
        """The play-operator part."""
        return PrandtlIshlinskii(self.thresholds, self.weights, self.initial_states)

    def states0(self) -> list[float]:
        """Initial play outputs."""
        return self.pi.states0()

    def dead_zone(self, y: Any) -> Any:
        """The dead-zone superposition (2.9) applied to the PI output."""
        return dead_zone_superposition(y, self.dz_thresholds, self.dz_weights)

    def apply(self, v: Float1D, states: Sequence[float] | None = None) -> Float1D:
        """Operator output (2.10) for an input sequence."""
        return self.dead_zone(self.pi.apply(v, states))

    def inverse(self) -> InverseModifiedPI:
        """The analytic inverse (2.11): PI^-1 applied after the inverse dead-zone (2.16)-(2.18)."""
        return InverseModifiedPI(
            pi=self.pi.inverse(),
            dz_thresholds=_inverse_thresholds(self.dz_thresholds, self.dz_weights),
            dz_weights=_inverse_weights(self.dz_weights),
        )


@dataclass(frozen=True, slots=True)
class InverseModifiedPI:
    """(2.11): v = PI*[ sum_j dz_weights[j] S_{dz_thresholds[j]}[w] ] (feedforward use)."""

    pi: PrandtlIshlinskii
    dz_thresholds: tuple[float, ...]
    dz_weights: tuple[float, ...]

    def apply(self, w: Float1D, states: Sequence[float] | None = None) -> Float1D:
        """Voltage sequence that makes the forward operator output ``w``."""
        y = dead_zone_superposition(np.asarray(w, dtype=float), self.dz_thresholds, self.dz_weights)
        return self.pi.apply(y, states)


Hysteresis = BoucWen | PrandtlIshlinskii | ModifiedPI | Preisach

_TYPES: dict[str, type] = {
    "bouc_wen": BoucWen,
    "prandtl_ishlinskii": PrandtlIshlinskii,
    "modified_pi": ModifiedPI,
}
_NAMES: dict[type, str] = {v: k for k, v in _TYPES.items()}
_FLOATS = {"alpha", "beta", "gamma"}


def hysteresis_from_mapping(
    data: Any, source: str = _CODE, prefix: str = "hysteresis"
) -> Hysteresis:
    """Read ``{type: bouc_wen|prandtl_ishlinskii|modified_pi|preisach, ...}``."""
    mapping = get_mapping(data, source, prefix)
    kind = mapping.get("type")
    if kind == "preisach":
        return preisach_from_mapping(mapping, source, prefix)
    if kind not in _TYPES:
        names = sorted([*_TYPES, "preisach"])
        raise config_error(source, f"{prefix}.type", kind, f"must be one of {names}")
    cls = _TYPES[kind]
    names = list(cls.__dataclass_fields__)  # type: ignore[attr-defined]  # cls is a dataclass (a TypeVar cannot say so)
    check_keys(mapping, ["type", *names], source, prefix)
    kwargs: dict[str, Any] = {}
    for name in names:
        f = cls.__dataclass_fields__[name]  # type: ignore[attr-defined]  # cls is a dataclass (a TypeVar cannot say so)
        if name in _FLOATS:
            kwargs[name] = get_float(mapping, name, source, prefix)
        elif f.default == ():
            kwargs[name] = get_float_tuple(mapping, name, source, prefix, ())
        else:
            kwargs[name] = get_float_tuple(mapping, name, source, prefix)
    try:
        return cls(**kwargs)
    except ConfigError as err:
        raise rebuild(err, source, prefix) from None


def hysteresis_to_mapping(h: Hysteresis) -> dict[str, Any]:
    """The inverse of :func:`hysteresis_from_mapping`."""
    if isinstance(h, Preisach):
        return h.to_mapping()
    kind = _NAMES[type(h)]
    out: dict[str, Any] = {"type": kind}
    for name in type(h).__dataclass_fields__:
        value = getattr(h, name)
        out[name] = [float(x) for x in value] if isinstance(value, tuple) else float(value)
    return out
