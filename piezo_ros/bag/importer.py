"""Lab data (CSV, NPY, NPZ) into a rosbag2 with standard message types.

Why: data measured outside ROS (a mirror, a stage on a DAQ) becomes a bag the same tools read,
so simulated runs and measurements are compared with one set of selectors. A mapping names, for
each selector, the column it comes from::

    /fsm/joint_states.position[0]=y_100mV_train[:,0,0,:]

Column references are a CSV header name, an NPZ key or an NPY file's stem, optionally indexed
numpy-style (ints and slices); a multi-dimensional result is flattened with axis 0 fastest
(``order="F"``: all samples of period 0, then period 1, ...).
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from piezo_ros.bag.selector import Selector, parse_selector
from piezo_ros.bag.writer import write_series_bag
from piezo_ros.errors import BagError, ConfigError
from piezo_ros.timebase import s_to_ns

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from rosbags.typesys.store import Typestore

    from piezo_ros._typing import Float1D

__all__ = ["ImportResult", "import_to_bag", "load_sources", "parse_column_ref", "parse_mapping"]

_REF_RE = re.compile(r"([A-Za-z0-9_.\-]+)(\[[^\]]*\])?")
_SLICE_RE = re.compile(r"(-?\d+)?(?::(-?\d+)?)?(?::(-?\d+)?)?")


@dataclass(frozen=True, slots=True)
class ImportResult:
    """What ``import_to_bag`` wrote: samples, duration and per-topic message counts."""

    path: Path
    samples: int
    duration_s: float
    counts: dict[str, int]


def _parse_index(text: str, ref: str) -> tuple[Any, ...]:
    parts: list[Any] = []
    for item in text.split(","):
        item = item.strip()
        if item == "":
            msg = f"column {ref!r}: empty index"
            raise ConfigError(msg)
        if ":" not in item:
            try:
                parts.append(int(item))
            except ValueError:
                msg = f"column {ref!r}: index {item!r} must be an int or a slice a:b:c"
                raise ConfigError(msg) from None
            continue
        match = _SLICE_RE.fullmatch(item)
        if match is None:
            msg = f"column {ref!r}: index {item!r} must be an int or a slice a:b:c"
            raise ConfigError(msg)
        a, b, c = (int(x) if x is not None else None for x in match.groups())
        if c == 0:
            msg = f"column {ref!r}: slice step must not be 0"
            raise ConfigError(msg)
        parts.append(slice(a, b, c))
    return tuple(parts)


def parse_column_ref(text: str) -> tuple[str, tuple[Any, ...]]:
    """``NAME`` or ``NAME[i, a:b, ...]`` -> (name, index tuple)."""
    match = _REF_RE.fullmatch(text.strip())
    if match is None:
        msg = f"column {text!r}: must be NAME or NAME[INDEX,...] (numpy-style ints and slices)"
        raise ConfigError(msg)
    name, index = match.group(1), match.group(2)
    return name, (_parse_index(index[1:-1], text) if index else ())


def parse_mapping(items: Sequence[str]) -> dict[str, str]:
    """``["SELECTOR=COLUMN", ...]`` -> {selector: column}; selectors are checked."""
    out: dict[str, str] = {}
    for item in items:
        sel_text, eq, col = item.partition("=")
        if not eq or not col.strip():
            msg = f"mapping {item!r}: must be SELECTOR=COLUMN, e.g. /stage/command.data=u"
            raise ConfigError(msg)
        sel = str(parse_selector(sel_text))
        if sel in out:
            msg = f"mapping {item!r}: {sel} is mapped twice"
            raise ConfigError(msg)
        out[sel] = col.strip()
    return out


def _load_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        msg = f"{path}: empty CSV"
        raise ConfigError(msg)
    header = [h.strip() for h in rows[0]]
    data: list[list[float]] = []
    for lineno, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(header):
            msg = f"{path}:{lineno}: {len(row)} fields, header has {len(header)}"
            raise ConfigError(msg)
        try:
            data.append([float(x) if x.strip() else math.nan for x in row])
        except ValueError:
            msg = f"{path}:{lineno}: a field is not a number"
            raise ConfigError(msg) from None
    arr = np.asarray(data, dtype=np.float64).reshape(-1, len(header))
    return {name: arr[:, j] for j, name in enumerate(header)}


def load_sources(paths: Sequence[str | Path]) -> dict[str, np.ndarray]:
    """Named arrays from CSV (columns by header), NPZ (keys) and NPY (file stem).

    Raises
    ------
    ConfigError
        Unreadable file, unknown suffix, or a name defined twice.
    """
    named: dict[str, np.ndarray] = {}
    for raw in paths:
        path = Path(raw)
        if not path.is_file():
            msg = f"{path}: no such file"
            raise ConfigError(msg)
        suffix = path.suffix.lower()
        try:
            if suffix == ".csv":
                arrays = _load_csv(path)
            elif suffix == ".npy":
                arrays = {path.stem: np.load(path, allow_pickle=False)}
            elif suffix == ".npz":
                with np.load(path, allow_pickle=False) as npz:
                    arrays = {k: npz[k] for k in npz.files}
            else:
                msg = f"{path}: unknown data file type (use .csv, .npy or .npz)"
                raise ConfigError(msg)
        except (OSError, ValueError, EOFError) as err:
            if isinstance(err, ConfigError):
                raise
            msg = f"{path}: cannot read: {err}"
            raise ConfigError(msg) from None
        for name, arr in arrays.items():
            if name in named:
                msg = f"{path}: column {name!r} is defined by two sources"
                raise ConfigError(msg)
            named[name] = arr
    return named


def _column(named: Mapping[str, np.ndarray], ref: str) -> np.ndarray:
    name, index = parse_column_ref(ref)
    if name not in named:
        known = ", ".join(sorted(named)) or "none"
        msg = f"column {ref!r}: no such column (known: {known})"
        raise ConfigError(msg)
    arr = named[name]
    try:
        sub = arr[index] if index else arr
    except IndexError as err:
        msg = f"column {ref!r}: {err} (array shape {arr.shape})"
        raise ConfigError(msg) from None
    if not np.issubdtype(np.asarray(sub).dtype, np.number):
        msg = f"column {ref!r}: not numeric (dtype {np.asarray(sub).dtype})"
        raise ConfigError(msg)
    return np.asarray(sub, dtype=np.float64).ravel(order="F")


def import_to_bag(
    out: str | Path,
    sources: Sequence[str | Path],
    mapping: Mapping[str, str],
    *,
    rate_hz: float | None = None,
    time_column: str | None = None,
    start_s: float = 0.0,
    types: Mapping[str, str] | None = None,
    storage: str = "mcap",
    typestore: Typestore | None = None,
) -> ImportResult:
    """Write the mapped columns of ``sources`` into a new bag at ``out``.

    Parameters
    ----------
    mapping : mapping selector -> column reference
    rate_hz : float > 0 [Hz], optional
        Sample rate: sample k is at ``start_s + k / rate_hz``.
    time_column : str, optional
        Column holding the sample times [s] (instead of ``rate_hz``).
    start_s : float [s]
        Added to every time (header stamp and log time).

    Raises
    ------
    ConfigError
        Bad mapping, unknown column, lengths that differ, neither or both time options.
    BagError
        The output exists or cannot be written.
    """
    if (rate_hz is None) == (time_column is None):
        msg = "give exactly one of rate_hz (--rate) or time_column (--time)"
        raise ConfigError(msg)
    if not mapping:
        msg = "no mapping given (--map SELECTOR=COLUMN)"
        raise ConfigError(msg)
    if not math.isfinite(start_s) or start_s < 0:
        msg = f"start = {start_s!r}, must be a finite time >= 0 [s]"
        raise ConfigError(msg)
    named = load_sources(sources)
    cols: dict[str | Selector, Float1D] = {sel: _column(named, ref) for sel, ref in mapping.items()}
    lengths = {sel: c.size for sel, c in cols.items()}
    n = min(lengths.values())
    if len(set(lengths.values())) != 1:
        shown = ", ".join(f"{k}: {v}" for k, v in lengths.items())
        msg = f"columns differ in length ({shown})"
        raise ConfigError(msg)
    if rate_hz is not None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            msg = f"rate = {rate_hz!r}, must be a finite number > 0 [Hz]"
            raise ConfigError(msg)
        t = np.arange(n, dtype=np.float64) / float(rate_hz)
    else:
        t = _column(named, str(time_column))
        if t.size != n:
            msg = f"time column {time_column!r}: {t.size} samples, the data has {n}"
            raise ConfigError(msg)
        if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
            msg = f"time column {time_column!r}: must be finite and non-decreasing [s]"
            raise ConfigError(msg)
        t = t - min(0.0, float(t[0]))
    out = Path(out)
    if out.exists():
        msg = f"{out}: exists already, not overwriting"
        raise BagError(msg)
    counts = write_series_bag(
        out, t, cols, types=types, storage=storage, typestore=typestore, t0_ns=s_to_ns(start_s)
    )
    return ImportResult(out, n, float(t[-1] - t[0]) if n else 0.0, counts)
