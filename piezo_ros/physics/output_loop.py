"""A stiffness loop around a plant's linear part: y = v + E/A q(x) + D/A w(y).

Why in the physics core: a deflection-dependent (softening, hysteretic) stiffness acts on the
structure from the output side, through the structure's own modes, so its resonances move with
the amplitude.  ``piezo-diagnose`` identifies such a loop (its feedback form of hysteresis) and
writes it into a multi-input plant file as ``output_feedback``::

    output_feedback:
      den: [1.0, a1, ...]                 # A(q^-1), the linear part's poles
      num: [[0.0, d11, ...], ...]         # D_j: one row per output feature, d_j0 = 0
      radii: [r1, r2, ...]                # [m] play operators w_j = P_rj(y) - y
      scale: 2.5e-6                       # [m] last output feature y |y| / scale (absq)
      absq: true
      input_num: [[0.0, e11, ...], ...]   # E: one row per input feature, or null
      input_scale: [0.2, ...]             # [V] input features x_i |x_i| / input_scale_i
      input_cube: false                   # then x_i^3 / input_scale_i^2
      partial_num: [[0.0, b11, ...], ...] # B_i: v_i = B_i/A x_i, the response to input i alone
      partial_scale: [1.1e-6, ...]        # [m] then v_i |v_i| / s_i, v_i^3 / s_i^2
      partial_radii: [[r11, ...], ...]    # [m] then P_r(v_i) - v_i, per input
      input_linear: false                 # then x_i / input_scale_i (a linear path)

The input features' rows of ``input_num`` follow that order (per feature kind, then per input;
the plays per input, then per radius; the linear rows last).  Why features of v_i: a stack's
own deflection (its input's response through the structure) is what softens and hysteretes,
and its amplitude, not the command's, sets how much.  Why the linear rows: a linear part
identified at one amplitude holds the nonlinearity's describing function there, so the loop
re-estimates its numerators beside the amplitude-dependent paths.  D is strictly proper, so
sample k of y needs w up to k - 1: no algebraic loop.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal

from piezo_ros.memo import BoundedMemo
from piezo_ros.validation import check_keys, config_error, get_float, get_mapping, require

__all__ = [
    "BLOCK",
    "OutputLoop",
    "close_output_loop",
    "input_feature_rows",
    "lfilter_from_rest",
    "lfilter_sum_from_rest",
    "output_loop_from_mapping",
    "play_operators",
]

_KEYS = (
    "den",
    "num",
    "radii",
    "scale",
    "absq",
    "input_num",
    "input_scale",
    "input_cube",
    "partial_num",
    "partial_scale",
    "partial_radii",
    "input_linear",
)


BLOCK = 32  # samples a block of ``close_output_loop``
_INPUT_PARTS: BoundedMemo[np.ndarray] = BoundedMemo(4)  # memo of ``OutputLoop.input_part``
# and of its feature rows (a loop's fit changes E often, the inputs rarely)
_INPUT_ROWS: BoundedMemo[np.ndarray] = BoundedMemo(2)


def _block_matrices(
    a_tail: np.ndarray, d_tail: np.ndarray, block: int
) -> tuple[np.ndarray, np.ndarray, list[np.ndarray], np.ndarray]:
    """State space of the loop filter over one block of ``block`` samples.

    Filter state s (transposed direct form II, z_k = s_k[0]): s_{k+1} = F s_k + G w_k.  Over a
    block from state s with features w_0..w_{L-1} (flattened, sample-major):
    z_i = O[i] s + C[i] w (C[i] holds the impulse response h_{i-l} = e_0 F^(i-l-1) G, l < i),
    s_L = F^L s + Gam w.  Returns (O, F^L, rows of C, Gam)."""
    order, m = d_tail.shape
    f = np.zeros((order, order))
    f[:-1, 1:] = np.eye(order - 1)
    f[:, 0] -= a_tail
    powers = [np.eye(order)]
    for _ in range(block):
        powers.append(f @ powers[-1])
    obs = np.array([pw[0] for pw in powers[:block]])  # e_0 F^i: (L, order)
    h = [obs[t] @ d_tail for t in range(block)]  # h_{t+1}: (m,)
    conv = np.zeros((block, block * m))
    for i in range(block):
        for lag in range(i):
            conv[i, lag * m : (lag + 1) * m] = h[i - lag - 1]
    gam = np.hstack([powers[block - 1 - lag] @ d_tail for lag in range(block)])
    return obs, powers[block], list(conv), gam


def close_output_loop(
    v: np.ndarray,
    a: np.ndarray,
    d: np.ndarray,
    radii: np.ndarray,
    scale: float,
    absq: bool,
    block: int = BLOCK,
) -> np.ndarray:
    """y = v + sum_j D_j/A w_j(y) sample by sample, from rest at v[0] (play states at v[0], the
    filter state zero); w = (P_r(y) - y for each radius, then y|y| / scale if ``absq``).

    Why in blocks: the features need each sample in turn, but the filter between them is
    linear, so a block's free response and its end state are matrix products (``_block_
    matrices``) and each sample costs one dot product with the block's earlier features,
    not a full state update (d_0 = 0: sample k needs features up to k - 1 only)."""
    v = np.asarray(v, dtype=float)
    a = np.asarray(a, dtype=float)
    d = np.atleast_2d(np.asarray(d, dtype=float))
    order = max(a.size, d.shape[1]) - 1
    if order == 0 or v.size == 0:
        return v.copy()  # d_0 = 0 and no state: the loop adds nothing
    a_pad = np.zeros(order + 1)
    a_pad[: a.size] = a / a[0]
    d_pad = np.zeros((d.shape[0], order + 1))
    d_pad[:, : d.shape[1]] = d / a[0]
    m = d.shape[0]
    obs, f_block, conv, gam = _block_matrices(a_pad[1:], d_pad[:, 1:].T, block)
    n_blocks = -(-v.size // block)
    vp = np.concatenate([v, np.full(n_blocks * block - v.size, v[-1])])
    rs = [float(r) for r in np.ravel(radii)]
    n_play = len(rs)
    play = [float(v[0])] * n_play
    inv_scale = 1.0 / scale
    s = np.zeros(order)
    w = np.zeros(block * m)
    wv = w.data  # item stores through the buffer (a memoryview): ~half an ndarray item store
    dots = [row.dot for row in conv]  # bound methods: the cheapest call per sample
    slots = [(i, i * m, dots[i]) for i in range(block)]
    last = m - 1
    y: list[float] = []
    for b0 in range(0, n_blocks * block, block):
        start = (vp[b0 : b0 + block] + obs @ s).tolist()  # v plus the free response
        for i, base, dot in slots:
            yk = start[i] + (float(dot(w)) if i else 0.0)
            y.append(yk)
            for j in range(n_play):
                r = rs[j]
                pj = play[j]
                pj = yk - r if pj < yk - r else (yk + r if pj > yk + r else pj)
                play[j] = pj
                wv[base + j] = pj - yk
            if absq:
                wv[base + last] = yk * abs(yk) * inv_scale
        s = f_block @ s + gam @ w
    return np.array(y[: v.size])


def play_operators(x: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Backlash (play) operators of the given radii on x, shape (len(radii), N).

    y_k = clip(y_{k-1}, x_k - r, x_k + r), y_{-1} = 0 (Prandtl-Ishlinskii operators, ch. 2).
    A composition of clips is a clip (clip(clip(y, l1, h1), l2, h2) = clip(y, clip(l1, l2,
    h2), clip(h1, l2, h2))), and min / max do not round, so any order of composing gives the
    recursion's values exactly. Here in blocks of B samples: the clips composed along each
    block (B numpy steps over all blocks at once), the blocks' totals composed by a log-depth
    scan, then each sample clipped from its block's entry value: O(N) work in ~B + log2(N / B)
    numpy passes instead of a Python loop over samples.
    """
    x = np.asarray(x, dtype=float)
    r = np.asarray(radii, dtype=float)[:, None]
    n = x.size
    if n == 0 or r.size == 0:
        return np.zeros((r.size, n))
    block = max(1, min(32, int(np.sqrt(n))))
    n_blocks = -(-n // block)
    pad = n_blocks * block - n
    # (B, rows, blocks): step i of every block at once; padding clips nothing. Updated in
    # place (slab buffers only): large temporaries cost more in page faults than in work
    xp = np.concatenate([x, np.zeros(pad)]).reshape(n_blocks, block).T
    lo = xp[:, None, :] - r[None, :, :]
    hi = xp[:, None, :] + r[None, :, :]
    if pad:
        lo[block - pad :, :, -1] = -np.inf
        hi[block - pad :, :, -1] = np.inf
    # composed clips from each block's start: (L_i, H_i) = clip((L_{i-1}, H_{i-1}), l_i, h_i)
    b_lo, b_hi = np.empty_like(lo[0]), np.empty_like(hi[0])
    for i in range(1, block):
        np.minimum(np.maximum(lo[i - 1], lo[i], out=b_lo), hi[i], out=b_lo)
        np.minimum(np.maximum(hi[i - 1], lo[i], out=b_hi), hi[i], out=b_hi)
        lo[i] = b_lo
        hi[i] = b_hi
    # each block's total, composed over the blocks (inclusive scan, later block outside)
    t_lo, t_hi = lo[-1].copy(), hi[-1].copy()  # (rows, blocks)
    shift = 1
    while shift < n_blocks:
        m = n_blocks - shift
        a_lo = np.minimum(np.maximum(t_lo[:, :m], t_lo[:, shift:]), t_hi[:, shift:])
        a_hi = np.minimum(np.maximum(t_hi[:, :m], t_lo[:, shift:]), t_hi[:, shift:])
        t_lo[:, shift:] = a_lo
        t_hi[:, shift:] = a_hi
        shift *= 2
    entry = np.zeros((r.size, n_blocks))  # y before each block: y_{-1} = 0, then totals
    entry[:, 1:] = np.minimum(np.maximum(0.0, t_lo[:, :-1]), t_hi[:, :-1])
    np.minimum(np.maximum(entry[None, :, :], lo, out=lo), hi, out=lo)  # y, (B, rows, blocks)
    return lo.transpose(1, 2, 0).reshape(r.size, n_blocks * block)[:, :n]


def input_feature_rows(
    x: np.ndarray,
    input_scale: np.ndarray,
    cube: bool = False,
    partial: np.ndarray | None = None,
    partial_scale: np.ndarray | None = None,
    partial_radii: np.ndarray | Sequence[np.ndarray] | None = None,
    periodic: bool = False,
    linear: bool = False,
) -> np.ndarray:
    """The loop's input features for inputs x (N, n_in, R) and the partial responses
    v (N, n_in, R) (None: no partial features): (N, rows, R), rows in the plant file's order.

    ``periodic``: each column is one period in steady state, so the plays run over two copies
    and the second is kept (it has forgotten the start); otherwise from rest at v[0].
    ``linear``: last the rows x_i / input_scale_i."""
    s = np.asarray(input_scale, dtype=float)[None, :, None]
    rows = [x * np.abs(x) / s]
    # cubes as products: numpy's power takes a slow path for negative bases (~20x the
    # product's time here); the two differ by at most an ulp or two
    if cube:
        rows.append(x * x * x / s**2)
    if partial is not None and partial_scale is not None:
        sv = np.asarray(partial_scale, dtype=float)[None, :, None]
        rows += [partial * np.abs(partial) / sv, partial * partial * partial / sv**2]
        radii = np.zeros((partial.shape[1], 0)) if partial_radii is None else partial_radii
        n = partial.shape[0]
        for i in range(partial.shape[1]):
            r_i = np.asarray(radii[i], dtype=float)
            if r_i.size == 0:
                continue
            col = np.empty((n, r_i.size, partial.shape[2]))
            for k in range(partial.shape[2]):
                v = partial[:, i, k]
                run = np.concatenate([v, v]) if periodic else v
                p = play_operators(run - run[0], r_i) + run[0]  # from rest at run[0]
                col[:, :, k] = (p[:, -n:] - v).T
            rows.append(col)
    if linear:
        rows.append(x / s)
    return np.concatenate(rows, axis=1)


@dataclass(frozen=True, kw_only=True)
class OutputLoop:
    """The loop of a plant file (see the module docstring); SI units."""

    den: tuple[float, ...]
    num: tuple[tuple[float, ...], ...]
    radii: tuple[float, ...] = ()
    scale: float = 1.0
    absq: bool = True
    input_num: tuple[tuple[float, ...], ...] | None = None
    input_scale: tuple[float, ...] | None = None
    input_cube: bool = False
    partial_num: tuple[tuple[float, ...], ...] | None = None
    partial_scale: tuple[float, ...] | None = None
    partial_radii: tuple[tuple[float, ...], ...] | None = None
    input_linear: bool = False

    @property
    def n_input_features(self) -> int:
        """Rows ``input_num`` must have."""
        if self.input_scale is None:
            return 0
        n_in = len(self.input_scale)
        n = n_in * (1 + int(self.input_cube) + int(self.input_linear))
        if self.partial_num is not None:
            n += 2 * n_in + sum(len(r) for r in self.partial_radii or ())
        return n

    def __post_init__(self) -> None:
        where = "<python>"
        den = np.asarray(self.den, dtype=float)
        require(
            den.size >= 1 and den[0] != 0.0 and bool(np.all(np.isfinite(den))),
            where,
            "output_feedback.den",
            list(self.den),
            "must be finite with den[0] != 0",
        )
        n_feat = len(self.radii) + int(self.absq)
        require(
            len(self.num) == n_feat,
            where,
            "output_feedback.num",
            len(self.num),
            f"must have one row per feature ({n_feat}: the radii, then y|y| if absq)",
        )
        for name, rows in (("num", self.num), ("input_num", self.input_num or ())):
            for j, row in enumerate(rows):
                r = np.asarray(row, dtype=float)
                require(
                    r.size >= 1 and bool(np.all(np.isfinite(r))) and r[0] == 0.0,
                    where,
                    f"output_feedback.{name}[{j}]",
                    list(row),
                    "must be finite with the first entry 0 (strictly proper: no algebraic loop)",
                )
        require(
            self.scale > 0 and all(r >= 0 for r in self.radii),
            where,
            "output_feedback.scale",
            self.scale,
            "must be > 0 (and the radii >= 0)",
        )
        if self.input_num is not None:
            require(
                self.input_scale is not None
                and len(self.input_scale) >= 1
                and all(s > 0 for s in self.input_scale),
                where,
                "output_feedback.input_scale",
                self.input_scale,
                "must give one positive scale per input",
            )
            require(
                len(self.input_num) == self.n_input_features,
                where,
                "output_feedback.input_num",
                len(self.input_num),
                f"must have one row per input feature ({self.n_input_features})",
            )
        if self.partial_num is not None:
            n_in = len(self.input_scale or ())
            require(
                len(self.partial_num) == n_in
                and self.partial_scale is not None
                and len(self.partial_scale) == n_in
                and all(s > 0 for s in self.partial_scale)
                and len(self.partial_radii or [()] * n_in) == n_in,
                where,
                "output_feedback.partial_num",
                len(self.partial_num),
                "must give one row, one positive partial_scale and one partial_radii row per input",
            )

    def input_part(self, x: np.ndarray) -> np.ndarray:
        """E/A applied to the input features of x (N, n_in), from rest at x[0]: (N,).

        Memoised (last few inputs): a fit that changes only the output loop's numerators
        simulates the same inputs again and again, and the plays of v_i cost more than the
        loop's own filter."""
        if self.input_num is None or self.input_scale is None:
            return np.zeros(x.shape[0])
        x = np.ascontiguousarray(x, dtype=float)
        key = (
            hashlib.blake2b(x.tobytes(), digest_size=16).digest(),
            x.shape,
            self.den,
            self.input_num,
            self.input_scale,
            self.input_cube,
            self.partial_num,
            self.partial_scale,
            self.partial_radii,
            self.input_linear,
        )
        hit = _INPUT_PARTS.get(key)
        if hit is None:
            rows_key = key[:3] + key[4:]  # the features do not depend on E (input_num)
            rows = _INPUT_ROWS.get(rows_key)
            if rows is None:
                rows = self._feature_rows(x)
                _INPUT_ROWS.put(rows_key, rows)
            hit = self._filtered_rows(rows)
            _INPUT_PARTS.put(key, hit)
        return hit.copy()

    def _input_part(self, x: np.ndarray) -> np.ndarray:
        return self._filtered_rows(self._feature_rows(x))

    def _filtered_rows(self, rows: np.ndarray) -> np.ndarray:
        """sum_j E_j/A of the feature rows (N, n_rows), from rest."""
        den = np.asarray(self.den, dtype=float)
        assert self.input_num is not None
        return lfilter_sum_from_rest(np.array(self.input_num, dtype=float), den, rows)

    def _feature_rows(self, x: np.ndarray) -> np.ndarray:
        """The input features of x (N, n_in): (N, n_rows), the plant file's row order."""
        den = np.asarray(self.den, dtype=float)
        assert self.input_num is not None and self.input_scale is not None
        x3 = np.asarray(x, dtype=float)[:, :, None]
        partial = None
        if self.partial_num is not None:
            partial = np.stack(
                [lfilter_from_rest(np.asarray(b, float), den, x3[:, i, 0]) for i, b in
                 enumerate(self.partial_num)], axis=1,
            )[:, :, None]  # fmt: skip
        return input_feature_rows(
            x3,
            np.asarray(self.input_scale),
            self.input_cube,
            partial,
            None if self.partial_scale is None else np.asarray(self.partial_scale),
            None
            if self.partial_radii is None
            else [np.asarray(r, dtype=float) for r in self.partial_radii],
            linear=self.input_linear,
        )[:, :, 0]

    def close(self, v: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Output for the linear part's output v (N,) and its inputs x (N, n_in), from rest."""
        den = np.asarray(self.den, dtype=float)
        v = np.asarray(v, dtype=float) + self.input_part(np.asarray(x, dtype=float))
        return close_output_loop(
            v, den, np.asarray(self.num, dtype=float), np.asarray(self.radii), self.scale, self.absq
        )

    def to_mapping(self) -> dict[str, Any]:
        def row(r: Any) -> list[float] | None:
            return None if r is None else [float(x) for x in r]

        def rows(rs: Any) -> list[list[float]] | None:
            return None if rs is None else [[float(x) for x in r] for r in rs]

        return {
            "den": row(self.den),
            "num": rows(self.num),
            "radii": row(self.radii),
            "scale": float(self.scale),
            "absq": bool(self.absq),
            "input_num": rows(self.input_num),
            "input_scale": row(self.input_scale),
            "input_cube": bool(self.input_cube),
            "partial_num": rows(self.partial_num),
            "partial_scale": row(self.partial_scale),
            "partial_radii": rows(self.partial_radii),
            "input_linear": bool(self.input_linear),
        }


def lfilter_from_rest(b: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """lfilter started in the steady state of x[0] (the plant at rest there)."""
    try:
        zi = signal.lfilter_zi(b, a) * x[0]
    except (ValueError, np.linalg.LinAlgError):
        zi = np.zeros(max(len(a), len(b)) - 1)
    return signal.lfilter(b, a, x, zi=zi)[0]


def lfilter_sum_from_rest(b: np.ndarray, a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """sum_j B_j/A x_j, each started in the steady state of x_j[0]: b (n, nb), x (N, n).

    Why one recursion: the signals share the denominator, so the sum is (1/A) sum_j B_j
    (x_j - x_j[0]) + sum_j B_j(1) x_j[0] / A(1): the numerators as convolutions (vectorised)
    and one recursive filter instead of one per signal (0.64x the time for three at order
    32, 24 feature rows ~3x faster; the same output as ``lfilter_from_rest`` summed to
    rounding, ~1e-11 of its RMS)."""
    b = np.atleast_2d(np.asarray(b, dtype=float))
    a = np.asarray(a, dtype=float)
    n = x.shape[0]
    a_dc = float(np.sum(a))
    if b.shape[0] == 1 or a_dc == 0.0 or n == 0:
        out = np.zeros(n)
        for j in range(b.shape[0]):
            out += lfilter_from_rest(b[j], a, x[:, j])
        return out
    x0 = x[0]
    s = np.zeros(n)
    for j in range(b.shape[0]):
        s += np.convolve(b[j], x[:, j] - x0[j])[:n]
    dc = float(np.sum(np.sum(b, axis=1) * x0)) / a_dc
    return signal.lfilter([1.0], a, s) + dc


def _rows(value: Any, source: str, key: str) -> tuple[tuple[float, ...], ...]:
    if not isinstance(value, list) or not all(isinstance(r, list) for r in value):
        raise config_error(source, key, value, "must be a list of rows of numbers")
    try:
        return tuple(tuple(float(x) for x in r) for r in value)
    except (TypeError, ValueError):
        raise config_error(source, key, value, "must be numbers") from None


def output_loop_from_mapping(mapping: Any, source: str, prefix: str) -> OutputLoop:
    """The ``output_feedback`` mapping of a plant file (unknown keys rejected)."""
    data: Mapping[str, Any] = get_mapping(mapping, source, prefix)
    check_keys(data, _KEYS, source, prefix)
    den = data.get("den")
    if not isinstance(den, list):
        raise config_error(source, f"{prefix}.den", den, "must be a list of numbers")
    inputs = data.get("input_num")
    scales = data.get("input_scale")
    return OutputLoop(
        den=tuple(float(x) for x in den),
        num=_rows(data.get("num"), source, f"{prefix}.num"),
        radii=tuple(float(x) for x in data.get("radii") or ()),
        scale=get_float(data, "scale", source, prefix),
        absq=bool(data.get("absq", True)),
        input_num=None if inputs is None else _rows(inputs, source, f"{prefix}.input_num"),
        input_scale=None if scales is None else tuple(float(x) for x in scales),
        input_cube=bool(data.get("input_cube", False)),
        partial_num=None
        if data.get("partial_num") is None
        else _rows(data["partial_num"], source, f"{prefix}.partial_num"),
        partial_scale=None
        if data.get("partial_scale") is None
        else tuple(float(x) for x in data["partial_scale"]),
        partial_radii=None
        if data.get("partial_radii") is None
        else _rows(data["partial_radii"], source, f"{prefix}.partial_radii"),
        input_linear=bool(data.get("input_linear", False)),
    )
