"""Align series onto one time base and write them as CSV or NPZ.

Why: identification and spreadsheets want one table; topics arrive at different instants, so
either keep each topic's own stamps (union of times, blanks elsewhere) or resample linearly
onto a uniform grid over the span all series cover.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from piezo_ros.errors import BagError, ConfigError

if TYPE_CHECKING:
    from collections.abc import Mapping

    from piezo_ros._typing import Float1D, Float2D
    from piezo_ros.bag.reader import Series

__all__ = ["Table", "align_union", "resample", "write_csv", "write_npz", "write_table"]


@dataclass(frozen=True, slots=True, eq=False)
class Table:
    """Time column ``t`` [s] and one value column per selector (NaN where a series is absent)."""

    t: Float1D
    names: list[str]
    columns: Float2D

    def column(self, name: str) -> Float1D:
        """The values of one selector."""
        return self.columns[:, self.names.index(name)]

    def relative(self) -> Table:
        """The same table with time counted from its first row."""
        start = self.t[0] if self.t.size else 0.0
        return Table(self.t - start, list(self.names), self.columns)


def resample(series: Mapping[str, Series], rate_hz: float) -> Table:
    """Linear interpolation of every series onto ``t0 + k / rate_hz`` over their common span.

    ``t0`` is the latest first sample; the grid ends at the earliest last sample. Samples are
    ordered by ``t`` first; NaN values are kept out of the interpolation.

    Raises
    ------
    ConfigError
        ``rate_hz`` not finite and > 0; series with fewer than 2 samples or no common span.
    """
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
        msg = f"resample rate = {rate_hz!r}, must be a finite number > 0 [Hz]"
        raise ConfigError(msg)
    if not series:
        msg = "nothing to resample"
        raise ConfigError(msg)
    cleaned: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, s in series.items():
        ok = np.isfinite(s.values) & np.isfinite(s.t)
        t, v = s.t[ok], s.values[ok]
        order = np.argsort(t, kind="stable")
        t, v = t[order], v[order]
        if t.size < 2:
            msg = f"{name}: {t.size} finite sample(s), need 2 to resample"
            raise ConfigError(msg)
        cleaned[name] = (t, v)
    start = max(t[0] for t, _ in cleaned.values())
    end = min(t[-1] for t, _ in cleaned.values())
    if end < start:
        msg = f"the series do not overlap in time ({start:.6f} s > {end:.6f} s)"
        raise ConfigError(msg)
    n = math.floor((end - start) * rate_hz + 1e-9) + 1
    grid = start + np.arange(n, dtype=np.float64) / rate_hz
    cols = np.column_stack([np.interp(grid, t, v) for t, v in cleaned.values()])
    return Table(grid, list(cleaned), cols)


def align_union(series: Mapping[str, Series]) -> Table:
    """All distinct times of all series; each column holds its value at its own times, else NaN."""
    if not series:
        msg = "nothing to export"
        raise ConfigError(msg)
    times = np.unique(np.concatenate([s.t for s in series.values()]))
    cols = np.full((times.size, len(series)), np.nan)
    for j, s in enumerate(series.values()):
        idx = np.searchsorted(times, s.t)
        cols[idx, j] = s.values
    return Table(times, list(series), cols)


def write_csv(table: Table, path: str | Path) -> None:
    """CSV: header ``t,<selector>...``; first column time [s]; NaN cells left empty."""
    path = Path(path)
    try:
        with path.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(["t", *table.names])
            for k in range(table.t.size):
                row = [repr(float(table.t[k]))]
                row += ["" if not np.isfinite(x) else repr(float(x)) for x in table.columns[k]]
                writer.writerow(row)
    except OSError as err:
        msg = f"{path}: cannot write: {err.strerror}"
        raise BagError(msg) from None


def write_npz(table: Table, path: str | Path) -> None:
    """NPZ with ``t`` (N,), ``values`` (N, k) and ``selectors`` (k,) strings."""
    path = Path(path)
    try:
        np.savez(
            path, t=table.t, values=table.columns, selectors=np.asarray(table.names, dtype=str)
        )
    except OSError as err:
        msg = f"{path}: cannot write: {err.strerror}"
        raise BagError(msg) from None


def write_table(table: Table, path: str | Path) -> None:
    """By suffix: ``.csv`` or ``.npz``."""
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        write_csv(table, path)
    elif suffix == ".npz":
        write_npz(table, path)
    else:
        msg = f"{path}: output must end in .csv or .npz"
        raise ConfigError(msg)
