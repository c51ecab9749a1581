"""Noise floor and locating: where, in time, frequency and operating point, e leaves the noise.

Why before naming: an effect can be small in RMS but large locally (a mode rung by steps) or
visible only as a statistic (a branch split, a trend), so the evidence is measured first and the
candidates start from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from piezo_ros.diagnose.candidates import format_quantity

__all__ = ["Location", "lag_estimate", "locate", "spectral_peaks", "welch"]


@dataclass(frozen=True)
class Location:
    """An interval [s] (and band [Hz]) where the simulation error exceeds the noise floor."""

    t_start: float
    t_end: float
    band_hz: tuple[float, float]
    description: str
    excess: float = 0.0

    def to_json(self) -> dict[str, object]:
        return {
            "t_start": self.t_start,
            "t_end": self.t_end,
            "band_hz": [self.band_hz[0], self.band_hz[1]],
            "description": self.description,
        }


def welch(x: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """Welch PSD of a 1-D signal (mean removed), segment length ~N/16 within [64, 4096]."""
    nper = int(min(max(64, 2 ** int(np.log2(max(x.size // 16, 64)))), 4096, x.size))
    return signal.welch(x - np.mean(x), fs=fs, nperseg=nper)


def spectral_peaks(e: np.ndarray, fs: float, noise_rms: float, n: int = 3) -> tuple[float, ...]:
    """Frequencies [Hz] of the strongest peaks of the error PSD above the white-noise level."""
    f, p = welch(e, fs)
    level = max(noise_rms**2 / (fs / 2.0), 1e-300)
    idx, _ = signal.find_peaks(p, prominence=level)
    idx = [i for i in idx if f[i] > 0 and p[i] > 3.0 * level]
    idx.sort(key=lambda i: -p[i] * f[i])
    return tuple(float(f[i]) for i in idx[:n])


def lag_estimate(
    y_real: np.ndarray, y_model: np.ndarray, valid: np.ndarray, T: float, max_lag: int = 60
) -> float:
    """Delay [s] of y_real behind y_model: parabolic peak of their cross-correlation."""
    a = np.where(valid, y_real, 0.0) - np.mean(y_real[valid])
    b = y_model - np.mean(y_model)
    n = a.size
    lags = np.arange(0, min(max_lag, n // 4) + 1)
    c = np.array([np.dot(a[k:], b[: n - k]) for k in lags])
    k = int(np.argmax(c))
    frac = 0.0
    if 0 < k < lags.size - 1:
        den = c[k - 1] - 2 * c[k] + c[k + 1]
        frac = 0.5 * (c[k - 1] - c[k + 1]) / den if den != 0 else 0.0
    return max(0.0, (k + frac) * T)


def _intervals(mask: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate([[0], mask.astype(int), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=False))


def _describe(
    sl: slice,
    e: np.ndarray,
    x: np.ndarray,
    valid: np.ndarray,
    floor: float,
    since_step: np.ndarray,
    T: float,
    unit: str = "m",
) -> str:
    ee, xx, vv = e[sl], x[sl], valid[sl]
    rms = float(np.sqrt(np.mean(ee[vv] ** 2))) if np.any(vv) else 0.0
    parts = [f"error RMS {rms / max(floor, 1e-300):.1f}x noise"]
    dx = np.diff(x, prepend=x[0])[sl]
    up, down = vv & (dx > 0), vv & (dx < 0)
    if np.sum(up) > 10 and np.sum(down) > 10:
        mu, md = float(np.mean(ee[up])), float(np.mean(ee[down]))
        if abs(mu - md) > 2 * floor:
            parts.append(
                f"rising-branch mean {format_quantity(mu, unit)} vs falling "
                f"{format_quantity(md, unit)}"
            )
    near_step = vv & (since_step[sl] < 0.02)
    if np.sum(near_step) > 5 and np.any(vv):
        share = float(np.sum(ee[near_step] ** 2) / max(np.sum(ee[vv] ** 2), 1e-300))
        if share > 0.5:
            parts.append(f"{share:.0%} of the error energy within 20 ms after command steps")
    lo, hi = float(np.min(x)), float(np.max(x))
    span = max(hi - lo, 1e-12)
    big = vv & (np.abs(ee) > 2 * floor)
    if np.sum(big) > 5:
        level = float(np.median(xx[big]))
        where = (
            "near the upper command level"
            if level > hi - 0.2 * span
            else "near the lower command level"
            if level < lo + 0.2 * span
            else "around zero command"
            if abs(level) < 0.1 * span
            else "at mid command"
        )
        parts.append(f"large errors {where} (median {level:.3g} V)")
    return "; ".join(parts)


def locate(
    e: np.ndarray,
    x: np.ndarray,
    valid: np.ndarray,
    T: float,
    floor: float,
    start: int = 0,
    max_locations: int = 6,
    unit: str = "m",
) -> list[Location]:
    """Time intervals (windowed RMS against the floor) with the band and operating region.

    ``e`` simulation error [``unit``], ``x`` the first actuator signal [V], ``start`` the first
    sample used.
    """
    n = e.size
    win = int(max(20, (n - start) // 100))
    nwin = (n - start) // win
    if nwin < 1:
        return []
    ee = np.where(valid, e, 0.0)[start : start + nwin * win].reshape(nwin, win)
    cnt = valid[start : start + nwin * win].reshape(nwin, win).sum(axis=1)
    ms = (ee**2).sum(axis=1) / np.maximum(cnt, 1)
    thresh = floor**2 * (1.0 + 5.0 * np.sqrt(2.0 / win)) * 1.5
    hot = ms > thresh
    steps = np.abs(np.diff(x, prepend=x[0])) > 0.02 * max(np.ptp(x), 1e-12)
    last = np.maximum.accumulate(np.where(steps, np.arange(n), 0))
    since = (np.arange(n) - last) * T
    fs = 1.0 / T
    out: list[Location] = []
    for a, b in _intervals(hot):
        i0, i1 = start + a * win, start + b * win
        seg = np.where(valid[i0:i1], e[i0:i1], 0.0)
        band = (0.0, fs / 2.0)
        if seg.size >= 64:
            f, p = welch(seg, fs)
            level = floor**2 / (fs / 2.0)
            over = p > 4.0 * level
            if np.any(over):
                k = int(np.argmax(p))
                lo_k, hi_k = k, k
                while lo_k > 0 and over[lo_k - 1]:
                    lo_k -= 1
                while hi_k < over.size - 1 and over[hi_k + 1]:
                    hi_k += 1
                band = (float(f[lo_k]), float(f[hi_k]))
        excess = float(np.sum(ms[a:b] - floor**2) * win)
        desc = _describe(slice(i0, i1), e, x, valid, floor, since, T, unit)
        out.append(Location(i0 * T, i1 * T, band, desc, excess))
    out.sort(key=lambda loc: -loc.excess)
    return out[:max_locations]
