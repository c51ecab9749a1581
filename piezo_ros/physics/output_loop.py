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
      input_num: [[0.0, e11, ...], ...]   # E_i: one row per input, or null
      input_scale: [0.2, ...]             # [V] input features x_i |x_i| / input_scale_i

D is strictly proper, so sample k of y needs w up to k - 1: no algebraic loop.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal

from piezo_ros.validation import check_keys, config_error, get_float, get_mapping, require

__all__ = ["BLOCK", "OutputLoop", "close_output_loop", "output_loop_from_mapping"]

_KEYS = ("den", "num", "radii", "scale", "absq", "input_num", "input_scale")


BLOCK = 32  # samples a block of ``close_output_loop``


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
                w[base + j] = pj - yk
            if absq:
                w[base + last] = yk * abs(yk) * inv_scale
        s = f_block @ s + gam @ w
    return np.array(y[: v.size])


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
                and len(self.input_scale) == len(self.input_num)
                and all(s > 0 for s in self.input_scale),
                where,
                "output_feedback.input_scale",
                self.input_scale,
                "must give one positive scale per input_num row",
            )

    def close(self, v: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Output for the linear part's output v (N,) and its inputs x (N, n_in), from rest."""
        den = np.asarray(self.den, dtype=float)
        v = np.asarray(v, dtype=float)
        if self.input_num is not None and self.input_scale is not None:
            for i, (row, s) in enumerate(zip(self.input_num, self.input_scale, strict=True)):
                xi = x[:, i]
                v = v + signal.lfilter(np.asarray(row, dtype=float), den, xi * np.abs(xi) / s)
        return close_output_loop(
            v, den, np.asarray(self.num, dtype=float), np.asarray(self.radii), self.scale, self.absq
        )

    def to_mapping(self) -> dict[str, Any]:
        return {
            "den": [float(x) for x in self.den],
            "num": [[float(x) for x in r] for r in self.num],
            "radii": [float(x) for x in self.radii],
            "scale": float(self.scale),
            "absq": bool(self.absq),
            "input_num": None
            if self.input_num is None
            else [[float(x) for x in r] for r in self.input_num],
            "input_scale": None
            if self.input_scale is None
            else [float(x) for x in self.input_scale],
        }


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
    )
