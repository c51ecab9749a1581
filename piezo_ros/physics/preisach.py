"""A discretised Preisach hysteresis operator (Mayergoyz), in volts -> volts.

Outside the three families of Xu & Tan ch. 2 (Bouc-Wen n = 1, modified Prandtl-Ishlinskii,
LSSVM): a benchmark plant built from it favours none of their inverses.

The output is a superposition of relays R_ab (up when v >= alpha, down when v <= beta,
otherwise unchanged) over the triangle v_min <= beta <= alpha <= v_max, weighted by a
density mu(alpha, beta), plus a reversible part on the diagonal alpha = beta (relays
without hysteresis, a single-valued function of v):

    w = int_{v_min}^{v} rho(a) da + int int_{up relays} mu  -  (the same at rest, v = 0)

The density is a bivariate Gaussian in the coercive c = (alpha - beta)/2 and interaction
m = (alpha + beta)/2 coordinates, held constant on the cells of a square grid (the
discretisation); the diagonal density rho is linear in v.  Because the density is
piecewise constant, the Everett function F(alpha, beta) (the mass of the triangle
beta <= b <= a <= alpha) is exact in closed form for any (alpha, beta): with L_k the length
of cell k inside [beta, alpha], F = L^T D L / 2 for the symmetric cell-density matrix D.
The relays' state is the staircase memory of alternating dominant extrema (wiping-out
property), and the output is exact for any input path, sampled or piecewise linear:
w = sum over the staircase's rising segments of F(M_k, m_{k-1}) minus its falling ones
F(M_k, m_k), with m_0 = v_min.

Rest state: the input came up from v_min (all relays down) to 0 V (or v_min if above).
With v_min = 0 every return to 0 V erases the memory (the loops close there); an input
that stays above a floor m keeps the relays with beta < m up (return-point memory), so its
branches lie above those from rest at the same input.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from piezo_ros._typing import Float1D
from piezo_ros.errors import ConfigError
from piezo_ros.validation import (
    check_keys,
    checked,
    config_error,
    get_float,
    get_float_tuple,
    get_mapping,
    rebuild,
    require,
)

__all__ = ["Preisach", "PreisachMemory"]

_CODE = "<python>"
NAME = "preisach"


@dataclass(frozen=True, slots=True)
class _Tables:
    """Cell densities and their prefix sums, as Python lists (the per-sample path) and arrays."""

    d: list[list[float]]  # symmetric cell density D [1/V]
    p: list[list[float]]  # P[i][j] = sum_{i' < i, j' < j} D (2-D prefix sum)
    c: list[list[float]]  # C[i][j] = sum_{j' < j} D[i][j'] (row prefix sum)
    d_np: np.ndarray
    p_np: np.ndarray
    c_np: np.ndarray


@dataclass(frozen=True, slots=True)
class Preisach:
    """Preisach operator with a cell-wise constant bivariate Gaussian density (volts -> volts).

    ``v_min``/``v_max`` [V]: the relays' threshold range (inputs outside it saturate the
    hysteretic part); ``cells``: grid cells per axis; ``mass`` [V]: output of the
    hysteretic part with every relay up; ``coercive`` = (c0, s_c) and ``interaction`` =
    (m0, s_m) [V]: centre and spread of the Gaussian along c = (alpha - beta)/2 and
    m = (alpha + beta)/2; ``reversible`` = (rho(v_min), rho(v_max)): the diagonal
    density [V/V], linear in between (its integral is the single-valued part).
    """

    v_min: float
    v_max: float
    cells: int
    mass: float
    coercive: tuple[float, float]
    interaction: tuple[float, float]
    reversible: tuple[float, float] = (0.0, 0.0)
    _t: _Tables = field(init=False, repr=False, compare=False)

    @checked("hysteresis")
    def __post_init__(self) -> None:
        for name in ("v_min", "v_max", "mass"):
            object.__setattr__(self, name, float(getattr(self, name)))
        for name in ("coercive", "interaction", "reversible"):
            value = tuple(float(x) for x in getattr(self, name))
            require(len(value) == 2, _CODE, name, list(value), "must have 2 entries")
            object.__setattr__(self, name, value)
        require(self.v_max > self.v_min, _CODE, "v_max", self.v_max, "must be > v_min")
        require(
            float(self.cells) == int(self.cells) and int(self.cells) >= 1,
            _CODE,
            "cells",
            self.cells,
            "must be an integer >= 1",
        )
        object.__setattr__(self, "cells", int(self.cells))
        require(self.mass >= 0.0, _CODE, "mass", self.mass, "must be >= 0")
        require(self.coercive[1] > 0.0, _CODE, "coercive[1]", self.coercive[1], "must be > 0")
        require(
            self.interaction[1] > 0.0, _CODE, "interaction[1]", self.interaction[1], "must be > 0"
        )
        object.__setattr__(self, "_t", self._tables())

    @property
    def step_size(self) -> float:
        """Cell width h [V]."""
        return (self.v_max - self.v_min) / self.cells

    def cell_density(self) -> np.ndarray:
        """The density per cell (i = alpha cell, j = beta cell, j <= i) [1/V], lower triangle.

        Off-diagonal cells take the Gaussian at their centre, diagonal (half) cells at the
        centroid of their triangle; scaled so that the whole triangle holds ``mass``.
        """
        n, h = self.cells, self.step_size
        centre = self.v_min + (np.arange(n) + 0.5) * h
        a, b = np.meshgrid(centre, centre, indexing="ij")
        diag = np.arange(n)
        a[diag, diag] += h / 6.0  # centroid of the half cell below the diagonal
        b[diag, diag] -= h / 6.0
        (c0, sc), (m0, sm) = self.coercive, self.interaction
        g = np.exp(-0.5 * (((a - b) / 2.0 - c0) / sc) ** 2 - 0.5 * (((a + b) / 2.0 - m0) / sm) ** 2)
        g = np.tril(g)
        area = np.full((n, n), h * h)
        area[diag, diag] = 0.5 * h * h
        total = float(np.sum(g * area))
        return g * (self.mass / total) if total > 0.0 else g

    def _tables(self) -> _Tables:
        low = self.cell_density()
        d = low + np.tril(low, -1).T
        n = self.cells
        p = np.zeros((n + 1, n + 1))
        p[1:, 1:] = np.cumsum(np.cumsum(d, axis=0), axis=1)
        c = np.zeros((n, n + 1))
        c[:, 1:] = np.cumsum(d, axis=1)
        return _Tables(d.tolist(), p.tolist(), c.tolist(), d, p, c)

    # ------------------------------------------------------------------ Everett function
    def everett(self, alpha: Any, beta: Any) -> Any:
        """F(alpha, beta) [V]: the density's mass on beta <= b <= a <= alpha (vectorised).

        Arguments are clipped to [v_min, v_max]; F = 0 where alpha <= beta.
        """
        al = np.clip(np.asarray(alpha, dtype=float), self.v_min, self.v_max)
        be = np.clip(np.asarray(beta, dtype=float), self.v_min, self.v_max)
        be = np.minimum(be, al)
        n, h, t = self.cells, self.step_size, self._t
        p = np.minimum(((al - self.v_min) / h).astype(int), n - 1)
        q = np.minimum(((be - self.v_min) / h).astype(int), n - 1)
        lp = al - (self.v_min + p * h)
        lq = (self.v_min + (q + 1) * h) - be
        q1 = np.minimum(q + 1, p)
        d, pp, cc = t.d_np, t.p_np, t.c_np
        block = pp[p, p] - pp[q1, p] - pp[p, q1] + pp[q1, q1]
        rq = cc[q, p] - cc[q, q1]
        rp = cc[p, p] - cc[p, q1]
        far = (
            0.5 * (lq * lq * d[q, q] + lp * lp * d[p, p] + h * h * block)
            + lq * lp * d[q, p]
            + h * (lq * rq + lp * rp)
        )
        out = np.where(p == q, 0.5 * d[p, p] * (al - be) ** 2, far)
        return float(out) if out.ndim == 0 else out

    def _everett1(self, alpha: float, beta: float) -> float:
        """Scalar :meth:`everett` for in-range alpha >= beta (the per-sample path)."""
        n, h, lo, t = self.cells, self.step_size, self.v_min, self._t
        p = min(int((alpha - lo) / h), n - 1)
        q = min(int((beta - lo) / h), n - 1)
        d = t.d
        if p == q:
            x = alpha - beta
            return 0.5 * d[p][p] * x * x
        lp = alpha - (lo + p * h)
        lq = (lo + (q + 1) * h) - beta
        q1 = q + 1
        pp, cc = t.p, t.c
        block = pp[p][p] - pp[q1][p] - pp[p][q1] + pp[q1][q1]
        rq = cc[q][p] - cc[q][q1]
        rp = cc[p][p] - cc[p][q1]
        return (
            0.5 * (lq * lq * d[q][q] + lp * lp * d[p][p] + h * h * block)
            + lq * lp * d[q][p]
            + h * (lq * rq + lp * rp)
        )

    def reversible_part(self, v: Any) -> Any:
        """int_{v_min}^{v} rho(a) da [V] (rho linear from ``reversible[0]`` to ``[1]``)."""
        r0, r1 = self.reversible
        x = np.asarray(v, dtype=float) - self.v_min
        out = r0 * x + 0.5 * (r1 - r0) / (self.v_max - self.v_min) * x * x
        return float(out) if out.ndim == 0 else out

    # ------------------------------------------------------------------ operator
    def memory(self) -> PreisachMemory:
        """A fresh relay state at rest (see the module docstring)."""
        return PreisachMemory(self)

    def apply(self, v: Float1D, memory: PreisachMemory | None = None) -> Float1D:
        """Operator output for an input sequence, from rest (or from a copy of ``memory``)."""
        mem = self.memory() if memory is None else memory.copy()
        update = mem.update
        return np.asarray([update(x) for x in np.asarray(v, dtype=float).tolist()])

    def loop_width(self, lo: float, hi: float) -> float:
        """Largest vertical gap [V] between the branches of the loop lo <-> hi (exact).

        After lo -> hi -> lo the ascending branch from lo is F(v, lo) and the descending
        one from hi is F(hi, lo) - F(hi, v); the gap F(hi, lo) - F(hi, v) - F(v, lo) is
        largest where its derivative in v vanishes (found on a fine grid).
        """
        v = np.linspace(lo, hi, 4001)
        gap = self.everett(hi, lo) - self.everett(hi, v) - self.everett(v, lo)
        return float(np.max(gap))

    # ------------------------------------------------------------------ mappings
    @classmethod
    def from_mapping(cls, data: Any, source: str = _CODE, prefix: str = "hysteresis") -> Preisach:
        """Read ``{type: preisach, v_min, v_max, cells, mass, coercive, interaction,
        reversible}`` (``type`` optional, ``reversible`` defaults to no diagonal part)."""
        mapping = dict(get_mapping(data, source, prefix))
        mapping.setdefault("type", NAME)
        if mapping["type"] != NAME:
            raise config_error(source, f"{prefix}.type", mapping["type"], f"must be {NAME!r}")
        keys = ["v_min", "v_max", "cells", "mass", "coercive", "interaction", "reversible"]
        check_keys(mapping, ["type", *keys], source, prefix)
        kwargs: dict[str, Any] = {
            k: get_float(mapping, k, source, prefix) for k in ("v_min", "v_max", "cells", "mass")
        }
        for k in ("coercive", "interaction"):
            kwargs[k] = get_float_tuple(mapping, k, source, prefix)
        kwargs["reversible"] = get_float_tuple(mapping, "reversible", source, prefix, (0.0, 0.0))
        try:
            return cls(**kwargs)
        except ConfigError as err:
            raise rebuild(err, source, prefix) from None

    def to_mapping(self) -> dict[str, Any]:
        """The inverse of :meth:`from_mapping` (with the ``type`` key)."""
        return {
            "type": NAME,
            "v_min": self.v_min,
            "v_max": self.v_max,
            "cells": self.cells,
            "mass": self.mass,
            "coercive": list(self.coercive),
            "interaction": list(self.interaction),
            "reversible": list(self.reversible),
        }


class PreisachMemory:
    """The relays' state: the staircase of alternating dominant extrema (mutable).

    ``_pts`` = [m_0 = v_min, M_1, m_1, M_2, ...] ends with the current (clipped) input;
    ``_sums[k]`` is the hysteretic output had the input stopped at ``_pts[k]``.
    """

    __slots__ = ("_offset", "_op", "_pts", "_sums")

    def __init__(self, op: Preisach) -> None:
        self._op = op
        self._pts: list[float] = [op.v_min]
        self._sums: list[float] = [0.0]
        self._offset = 0.0
        self._offset = self.update(0.0)  # rest: up from v_min to 0 V

    def copy(self) -> PreisachMemory:
        """An independent copy of this state."""
        out = object.__new__(PreisachMemory)
        out._op, out._offset = self._op, self._offset
        out._pts, out._sums = list(self._pts), list(self._sums)
        return out

    @property
    def turning_points(self) -> tuple[float, ...]:
        """The staircase [v_min, M_1, m_1, ...] ending with the current clipped input [V]."""
        return tuple(self._pts)

    def update(self, v: float) -> float:
        """Apply input ``v`` [V]; return the output w [V] (0 at rest)."""
        op = self._op
        x = min(max(v, op.v_min), op.v_max)
        pts, sums = self._pts, self._sums
        n = len(pts)
        if x != pts[-1]:
            rising = n % 2 == 0  # segment n-1 (from pts[-2]) rises when n-1 is odd
            if n == 1 or (x > pts[-1]) != rising:
                pts.append(x)  # a reversal (or the first rise from v_min)
                sums.append(0.0)
            else:
                pts[-1] = x
            # wiping-out: a segment at least as long as the one before erases both extrema
            while len(pts) >= 3 and abs(pts[-1] - pts[-2]) >= abs(pts[-3] - pts[-2]):
                del pts[-3:-1]
                del sums[-3:-1]
            k = len(pts) - 1
            if k == 0:
                sums[0] = 0.0
            elif k % 2 == 1:  # rising from the minimum pts[k-1]
                sums[k] = sums[k - 1] + op._everett1(pts[k], pts[k - 1])
            else:  # falling from the maximum pts[k-1]
                sums[k] = sums[k - 1] - op._everett1(pts[k - 1], pts[k])
        return op.reversible_part(v) + sums[-1] - self._offset


def preisach_from_mapping(data: Any, source: str = _CODE, prefix: str = "hysteresis") -> Preisach:
    """:meth:`Preisach.from_mapping` (the entry point of ``hysteresis_from_mapping``)."""
    return Preisach.from_mapping(data, source, prefix)
