"""Reference trajectories as pure functions of time (SI: seconds -> metres).

``make_reference(kind, **params)`` returns a callable ``r(t)`` that accepts a float or an array.
The book's trajectories are "0 -> A" swings: ch. 4 ``x_d = 10 - 10 cos(2 pi 2 t)`` um (2 Hz,
20 um), ch. 7 ``A/2 (1 - cos 2 pi f t)`` (5 Hz, 40 um).  ``sine`` therefore has an offset and a
phase: r = offset + amplitude * sin(2 pi f t + phase); ``book_sine(range_m, f)`` gives the
cosine swing from 0.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

from piezo_ros.control._base import check_finite, check_positive
from piezo_ros.errors import ConfigError

__all__ = [
    "REFERENCE_KINDS",
    "Reference",
    "book_sine",
    "make_reference",
    "multisine",
    "ramp",
    "sine",
    "step",
    "table",
    "triangle",
]

Reference = Callable[[Any], Any]


def _num(name: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    """A finite float (> 0 with ``positive``, >= 0 with ``nonneg``); errors name the reference."""
    label = f"reference: {name}"
    if positive or nonneg:
        return check_positive(label, value, allow_zero=not positive)
    return check_finite(label, value)


def _wrap(f: Callable[[np.ndarray], np.ndarray]) -> Reference:
    def r(t: Any) -> Any:
        arr = np.asarray(t, dtype=float)
        out = f(arr)
        return float(out) if arr.ndim == 0 else out

    return r


def sine(amplitude: float, frequency: float, offset: float = 0.0, phase: float = 0.0) -> Reference:
    """offset + amplitude sin(2 pi f t + phase) [m]."""
    a = _num("amplitude", amplitude)
    f = _num("frequency", frequency, positive=True)
    o = _num("offset", offset)
    ph = _num("phase", phase)
    return _wrap(lambda t: o + a * np.sin(2.0 * np.pi * f * t + ph))


def book_sine(range_m: float, frequency: float, offset: float = 0.0) -> Reference:
    """The book's 0 -> range swing: offset + range/2 (1 - cos 2 pi f t)  (ch. 4, 5, 7)."""
    rng = _num("range", range_m, positive=True)
    return sine(rng / 2.0, frequency, offset + rng / 2.0, -math.pi / 2.0)


def triangle(amplitude: float, frequency: float, offset: float = 0.0) -> Reference:
    """Symmetric triangle between offset - amplitude and offset + amplitude, starting at offset."""
    a = _num("amplitude", amplitude)
    f = _num("frequency", frequency, positive=True)
    o = _num("offset", offset)

    def tri(t: np.ndarray) -> np.ndarray:
        # sawtooth(width=0.5) rises from -1 at phase 0 to +1 at pi: start a quarter in, at 0
        return o + a * signal.sawtooth(2.0 * math.pi * f * t + 0.5 * math.pi, width=0.5)

    return _wrap(tri)


def step(amplitude: float, time: float = 0.0, offset: float = 0.0) -> Reference:
    """offset for t < time, offset + amplitude from time on."""
    a = _num("amplitude", amplitude)
    t0 = _num("time", time)
    o = _num("offset", offset)
    return _wrap(lambda t: np.where(t >= t0, o + a, o))


def ramp(
    slope: float, start: float = 0.0, offset: float = 0.0, stop: float | None = None
) -> Reference:
    """offset until start, then slope [m/s] * (t - start), held after stop [s] when given."""
    k = _num("slope", slope)
    t0 = _num("start", start)
    o = _num("offset", offset)
    t1 = math.inf if stop is None else _num("stop", stop)
    if t1 < t0:
        msg = f"reference: stop = {stop!r}, must be >= start = {start!r}"
        raise ConfigError(msg)
    return _wrap(lambda t: o + k * (np.clip(t, t0, t1) - t0))


def multisine(
    amplitudes: Sequence[float],
    frequencies: Sequence[float],
    phases: Sequence[float] | None = None,
    offset: float = 0.0,
) -> Reference:
    """offset + sum_i a_i sin(2 pi f_i t + phi_i) [m] (phases default to Schroeder phases)."""
    a = np.array([_num("amplitudes[i]", v) for v in amplitudes])
    f = np.array([_num("frequencies[i]", v, positive=True) for v in frequencies])
    if a.size == 0 or a.size != f.size:
        msg = "reference: amplitudes and frequencies must be non-empty and of equal length"
        raise ConfigError(msg)
    if phases is None:
        n = a.size
        ph = np.array([-math.pi * k * (k - 1) / n for k in range(1, n + 1)])
    else:
        ph = np.array([_num("phases[i]", v) for v in phases])
        if ph.size != a.size:
            msg = "reference: phases must have the length of amplitudes"
            raise ConfigError(msg)
    o = _num("offset", offset)

    def ms(t: np.ndarray) -> np.ndarray:
        return o + np.sum(
            a[:, None] * np.sin(2.0 * np.pi * f[:, None] * t.reshape(1, -1) + ph[:, None]), axis=0
        ).reshape(t.shape)

    return _wrap(ms)


def table(times: Sequence[float], values: Sequence[float], repeat: bool = False) -> Reference:
    """Linear interpolation in a (t, r) table, held at the ends (or repeated with its period)."""
    try:
        tt = np.asarray(times, dtype=float)
        vv = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        msg = f"reference: table times and values must be numbers (got {times!r}, {values!r})"
        raise ConfigError(msg) from None
    if tt.ndim != 1 or tt.size < 1 or tt.size != vv.size:
        msg = "reference: table needs equal-length 1-D times and values"
        raise ConfigError(msg)
    if not (np.all(np.isfinite(tt)) and np.all(np.isfinite(vv))):
        msg = "reference: table times and values must be finite"
        raise ConfigError(msg)
    if np.any(np.diff(tt) <= 0.0):
        msg = "reference: table times must be strictly increasing"
        raise ConfigError(msg)
    period = float(tt[-1] - tt[0])

    def tab(t: np.ndarray) -> np.ndarray:
        tq = t
        if repeat and period > 0.0:
            tq = tt[0] + np.mod(t - tt[0], period)
        return np.interp(tq, tt, vv)

    return _wrap(tab)


def _csv(
    path: str | Path,
    column: int | str = 1,
    time_column: int | str = 0,
    scale: float = 1.0,
    repeat: bool = False,
) -> Reference:
    """Table from a CSV file (header optional); ``scale`` converts the values to metres."""
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except FileNotFoundError:
        msg = f"reference: csv file {str(p)!r} not found"
        raise ConfigError(msg) from None
    except UnicodeDecodeError as exc:
        msg = f"reference: {str(p)!r} is not UTF-8 text (byte {exc.start})"
        raise ConfigError(msg) from None
    except OSError as exc:
        msg = f"reference: cannot read {str(p)!r} ({exc.strerror})"
        raise ConfigError(msg) from None
    rows = [ln.split(",") for ln in lines if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        msg = f"reference: {str(p)!r} has no rows"
        raise ConfigError(msg)
    header: list[str] | None = None
    try:
        float(rows[0][0])
    except ValueError:
        header = [h.strip() for h in rows[0]]
        rows = rows[1:]

    def idx(col: int | str) -> int:
        if isinstance(col, int):
            return col
        if header is None or col not in header:
            msg = f"reference: {str(p)!r} has no column {col!r}"
            raise ConfigError(msg)
        return header.index(col)

    ti, vi = idx(time_column), idx(column)
    try:
        tt = [float(r[ti]) for r in rows]
        vv = [float(r[vi]) * float(scale) for r in rows]
    except (ValueError, IndexError):
        msg = f"reference: {str(p)!r} has a malformed row (need numbers in columns {ti}, {vi})"
        raise ConfigError(msg) from None
    try:
        return table(tt, vv, repeat=repeat)
    except ConfigError as exc:
        msg = f"reference: {str(p)!r}: {str(exc).removeprefix('reference: ')}"
        raise ConfigError(msg) from None


_FACTORIES: dict[str, Callable[..., Reference]] = {
    "book_sine": book_sine,
    "csv": _csv,
    "multisine": multisine,
    "ramp": ramp,
    "sine": sine,
    "step": step,
    "table": table,
    "triangle": triangle,
}
REFERENCE_KINDS = tuple(sorted(_FACTORIES))


def make_reference(kind: str, **params: Any) -> Reference:
    """``r = make_reference("sine", amplitude=1e-5, frequency=2.0)``; r(t) -> metres."""
    try:
        factory = _FACTORIES[str(kind)]
    except KeyError:
        msg = f"reference kind {kind!r} unknown; expected one of: {', '.join(REFERENCE_KINDS)}"
        raise ConfigError(msg) from None
    try:
        return factory(**params)
    except TypeError as exc:
        msg = f"reference {kind!r}: bad parameters ({exc})"
        raise ConfigError(msg) from None
