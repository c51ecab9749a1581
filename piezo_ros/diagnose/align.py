"""Ingest and align: selected series -> one uniform time base with a mask for dropped samples.

Why here and not in bag/: the alignment rules are the diagnosis's assumptions (commands are held
between messages; a missing measurement is a hole, never interpolated into a fit), and the same
function must serve bags, arrays and the case generator.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from piezo_ros.errors import DiagnosisError

__all__ = ["MIN_SAMPLES", "Recording", "TimeSeries", "align", "resample"]

MIN_SAMPLES = 200


@dataclass(frozen=True, eq=False)
class TimeSeries:
    """One selected channel: ``t`` [s] (header stamps where present), ``values``, ``t_log`` [s]."""

    t: np.ndarray
    values: np.ndarray
    t_log: np.ndarray | None = None
    name: str = ""


@dataclass(frozen=True, eq=False)
class Recording:
    """A run on a uniform grid: ``t`` [s] from 0, ``u`` (N, n_inputs) [V], ``y`` (N,) [m].

    ``valid`` marks samples whose measurement arrived (False = dropped, y there is a fill for
    plots only); ``n_dropped`` counts them; ``t0`` is the removed start time [s].
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    valid: np.ndarray
    sample_time: float
    t0: float = 0.0
    n_dropped: int = 0
    name: str = ""

    @property
    def n(self) -> int:
        return int(self.y.size)

    @property
    def n_inputs(self) -> int:
        return int(self.u.shape[1])

    def duration(self) -> float:
        return self.n * self.sample_time

    def slice(self, start: int, stop: int) -> Recording:
        """Samples [start, stop) with time restarted at 0."""
        return Recording(
            self.t[start:stop] - self.t[start],
            self.u[start:stop],
            self.y[start:stop],
            self.valid[start:stop],
            self.sample_time,
            self.t0 + self.t[start],
            int(np.sum(~self.valid[start:stop])),
            self.name,
        )


def _clean(ts: TimeSeries, what: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(ts.t, dtype=float).ravel()
    v = np.asarray(ts.values, dtype=float).ravel()
    if t.size != v.size:
        msg = f"{what} {ts.name!r}: {t.size} stamps but {v.size} values"
        raise DiagnosisError(msg)
    keep = np.isfinite(t) & np.isfinite(v)
    t, v = t[keep], v[keep]
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def _clock_offset(ts: TimeSeries) -> float:
    """Median (log time - stamp) [s]: maps log-timed series onto the stamp clock."""
    if ts.t_log is None:
        return 0.0
    t = np.asarray(ts.t, dtype=float).ravel()
    tl = np.asarray(ts.t_log, dtype=float).ravel()
    if t.size != tl.size or t.size == 0:
        return 0.0
    return float(np.median(tl - t))


def align(
    inputs: Sequence[TimeSeries], output: TimeSeries, name: str = "", hold_fraction: float = 0.75
) -> Recording:
    """Put the commands and the measurement of one run on the measurement's uniform grid.

    The grid spacing is the median stamp interval of the output; each output sample goes to its
    nearest grid point, grid points without one are marked invalid.  Commands without header
    stamps (std_msgs/Float64) are moved onto the output's clock by the median difference between
    the output's log times and stamps, then held: u_k is the newest command logged before
    t_k + hold_fraction * T (the command computed from y_k acts over [t_k, t_k + T)).

    Raises
    ------
    DiagnosisError
        Too few samples, a non-increasing time base, or an input that never arrives.
    """
    where = f"{name}: " if name else ""
    ty, vy = _clean(output, "output")
    if ty.size < MIN_SAMPLES:
        msg = f"{where}output {output.name!r} has {ty.size} finite samples, need >= {MIN_SAMPLES}"
        raise DiagnosisError(msg)
    dts = np.diff(ty)
    dts = dts[dts > 0]
    if dts.size == 0:
        msg = f"{where}output {output.name!r}: all stamps are equal, cannot estimate a sample rate"
        raise DiagnosisError(msg)
    T = float(np.median(dts))
    T_ns = round(T * 1e9)
    if T_ns > 0 and abs(T_ns * 1e-9 - T) < 1e-6 * T:
        T = T_ns * 1e-9  # stamps are int nanoseconds: snap the rate to them
    t0 = float(ty[0])
    n = round((ty[-1] - t0) / T) + 1
    if n > 50 * ty.size:
        msg = f"{where}output {output.name!r}: stamps span {n} samples for {ty.size} messages"
        raise DiagnosisError(msg)
    idx = np.clip(np.round((ty - t0) / T).astype(np.int64), 0, n - 1)
    y = np.full(n, np.nan)
    y[idx] = vy
    valid = np.isfinite(y)
    grid = np.arange(n) * T
    y_fill = np.interp(grid, grid[valid], y[valid])
    out_offset = _clock_offset(output)
    cols = []
    for ts in inputs:
        tu, vu = _clean(ts, "input")
        if tu.size == 0:
            msg = f"{where}input {ts.name!r} has no finite samples"
            raise DiagnosisError(msg)
        has_stamps = ts.t_log is not None and not np.allclose(ts.t, ts.t_log)
        if not has_stamps:
            tu = tu - out_offset
        pos = np.searchsorted(tu, t0 + grid + hold_fraction * T, side="left") - 1
        if np.mean(pos < 0) > 0.5:
            msg = f"{where}input {ts.name!r} starts after most of the output: no common span"
            raise DiagnosisError(msg)
        cols.append(np.where(pos >= 0, vu[np.clip(pos, 0, None)], vu[0]))
    if not cols:
        msg = f"{where}need at least one input series"
        raise DiagnosisError(msg)
    u = np.column_stack(cols)
    return Recording(grid, u, y_fill, valid, T, t0, int(np.sum(~valid)), name)


def resample(rec: Recording, sample_time: float) -> Recording:
    """The recording on another grid: commands held (ZOH), measurements interpolated.

    Used only when a model cannot be re-discretised; validity is carried to the nearest sample.
    """
    n = int(np.floor(rec.duration() / sample_time))
    grid = np.arange(n) * sample_time
    k = np.clip(np.floor(grid / rec.sample_time + 1e-9).astype(np.int64), 0, rec.n - 1)
    y = np.interp(grid, rec.t, rec.y)
    near = np.clip(np.round(grid / rec.sample_time).astype(np.int64), 0, rec.n - 1)
    valid = rec.valid[near]
    return Recording(grid, rec.u[k], y, valid, sample_time, rec.t0, int(np.sum(~valid)), rec.name)
