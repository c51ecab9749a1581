"""PNG plots of bag series: against time, X-Y (hysteresis loops), and two bags compared.

Why here and not in the CLI: tests and the demo draw the same figures. Axes are in display
units (um, mN, V) chosen from the field; the data stays SI.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from piezo_ros.errors import BagError, ConfigError

if TYPE_CHECKING:
    from collections.abc import Mapping

    from piezo_ros.bag.reader import Series

__all__ = ["compare_series", "display_unit", "plot_time", "plot_xy"]

_LENGTH = ("position", "reference", "measurement", "error", "sliding_variable",
           "disturbance_estimate", "position_target")  # fmt: skip
_VOLT = ("command", "equivalent_control", "switching_control")
_FORCE = ("force", "model_force", "sensor_force", "force_target", "effort")


def display_unit(series: Series) -> tuple[float, str]:
    """(scale, unit) turning the SI value into the plotted one, from the field's name."""
    parts = [p for p in series.field.split("/")[-1].replace("[", ".").split(".") if p]
    names = [p for p in parts if not p.rstrip("]").lstrip("-").isdigit()]
    if not names:
        return 1.0, ""
    leaf = names[-1]
    if series.msgtype == "geometry_msgs/msg/WrenchStamped":
        return (1e3, "mN") if "force" in names else (1.0, "N m")
    if leaf == "velocity":
        return 1e6, "um/s"
    if leaf == "variance":
        return 1e6, "mN^2"
    if leaf in _LENGTH:
        return 1e6, "um"
    if leaf in _FORCE:
        return 1e3, "mN"
    if leaf in _VOLT or (leaf == "data" and "command" in series.selector):
        return 1.0, "V"
    return 1.0, ""


def _label(series: Series) -> str:
    _, unit = display_unit(series)
    return f"{series.selector} [{unit}]" if unit else series.selector


def _figure(rows: int, cols: int = 1):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, cols, sharex=True, figsize=(9, 2.4 * rows + 0.8), squeeze=False)
    return plt, fig, axes


def _save(plt, fig, out: str | Path) -> None:
    out = Path(out)
    if out.suffix.lower() != ".png":
        plt.close(fig)
        msg = f"{out}: plot output must end in .png"
        raise ConfigError(msg)
    try:
        fig.tight_layout()
        fig.savefig(out, dpi=110)
    except OSError as err:
        msg = f"{out}: cannot write: {err.strerror}"
        raise BagError(msg) from None
    finally:
        plt.close(fig)


def _t0(series: Mapping[str, Series]) -> float:
    starts = [s.t[0] for s in series.values() if s.t.size]
    return min(starts) if starts else 0.0


def plot_time(series: Mapping[str, Series], out: str | Path, *, title: str = "") -> None:
    """One panel per selector against time since the first sample [s]."""
    plt, fig, axes = _figure(len(series))
    t0 = _t0(series)
    for ax, s in zip(axes[:, 0], series.values(), strict=True):
        scale, _ = display_unit(s)
        ax.plot(s.t - t0, s.values * scale, lw=0.8)
        ax.set_ylabel(_label(s), fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    if title:
        axes[0, 0].set_title(title, fontsize=9)
    _save(plt, fig, out)


def xy_pairs(x: Series, y: Series) -> tuple[np.ndarray, np.ndarray]:
    """x at its own times and y linearly interpolated there, over the common span."""
    ok_y = np.isfinite(y.values)
    ty, vy = y.t[ok_y], y.values[ok_y]
    order = np.argsort(ty, kind="stable")
    ty, vy = ty[order], vy[order]
    if ty.size < 2:
        msg = f"{y.selector}: fewer than 2 finite samples, cannot plot against {x.selector}"
        raise ConfigError(msg)
    inside = (x.t >= ty[0]) & (x.t <= ty[-1]) & np.isfinite(x.values)
    return x.values[inside], np.interp(x.t[inside], ty, vy)


def plot_xy(series: Mapping[str, Series], out: str | Path, *, title: str = "") -> None:
    """The second and later selectors against the first (e.g. position against command)."""
    items = list(series.values())
    if len(items) < 2:
        msg = "--xy needs at least two selectors: X then Y..."
        raise ConfigError(msg)
    plt, fig, axes = _figure(1)
    ax = axes[0, 0]
    x = items[0]
    sx, _ = display_unit(x)
    for y in items[1:]:
        xv, yv = xy_pairs(x, y)
        sy, _ = display_unit(y)
        ax.plot(xv * sx, yv * sy, lw=0.6, label=_label(y))
    ax.set_xlabel(_label(x))
    ax.set_ylabel(_label(items[1]) if len(items) == 2 else "value")
    ax.grid(alpha=0.3)
    if len(items) > 2:
        ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    _save(plt, fig, out)


def compare_series(
    a: Mapping[str, Series],
    b: Mapping[str, Series],
    out: str | Path,
    *,
    labels: tuple[str, str] = ("A", "B"),
) -> dict[str, float]:
    """Overlay A and B per selector with A - B below; returns the RMS difference (SI)."""
    rows = len(a)
    plt, fig, axes = _figure(2 * rows)
    rms: dict[str, float] = {}
    t0a, t0b = _t0(a), _t0(b)
    for i, key in enumerate(a):
        sa, sb = a[key], b[key]
        scale, _ = display_unit(sa)
        top, bottom = axes[2 * i, 0], axes[2 * i + 1, 0]
        top.plot(sa.t - t0a, sa.values * scale, lw=0.8, label=labels[0])
        top.plot(sb.t - t0b, sb.values * scale, lw=0.8, label=labels[1], alpha=0.8)
        top.set_ylabel(_label(sa), fontsize=8)
        top.legend(fontsize=7, loc="upper right")
        shifted_a = _shift(sa, t0a)
        shifted_b = _shift(sb, t0b)
        td, d = difference_aligned(shifted_a, shifted_b)
        rms[key] = float(np.sqrt(np.nanmean(d**2))) if d.size else float("nan")
        bottom.plot(td, d * scale, lw=0.8, color="C3")
        bottom.set_ylabel(f"{labels[0]} - {labels[1]}", fontsize=8)
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time since each bag's first sample [s]")
    _save(plt, fig, out)
    return rms


def _shift(s: Series, t0: float) -> tuple[np.ndarray, np.ndarray]:
    return s.t - t0, s.values


def difference_aligned(
    a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """(t, a - b) with b interpolated at a's times (both already on one time axis)."""
    ta, va = a
    tb, vb = b
    ok = np.isfinite(vb)
    tb, vb = tb[ok], vb[ok]
    order = np.argsort(tb, kind="stable")
    tb, vb = tb[order], vb[order]
    if tb.size < 2:
        return ta[:0], ta[:0]
    inside = (ta >= tb[0]) & (ta <= tb[-1])
    return ta[inside], va[inside] - np.interp(ta[inside], tb, vb)
