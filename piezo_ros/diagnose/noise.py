"""The sensor-noise floor measured from the data, never from a model's misfit.

Why: significance is judged against the noise; a floor that takes in the nominal model's misfit
calls every effect insignificant as soon as the nominal model is poor.  Two estimates that need
no model of the plant:

- repetition: where the command repeats itself exactly (a periodic excitation), the output
  repeats up to the noise, so (y[k+P] - y[k]) / sqrt(2) is noise only (any colour);
- out of band: where the command has no excitation, the simulation error holds noise (and
  harmonics of nonlinearities, which the lowest of several bands avoids); its white level is
  extrapolated to the full band;
- differences: the k-th difference of an oversampled output is mostly noise; an upper bound
  that wins when the command excites the whole band (feedback, broadband noise commands).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from piezo_ros.diagnose.locate import welch

__all__ = ["NoiseEstimate", "detect_period", "difference_bound", "estimate_noise"]

_OUT_OF_BAND_DB = -50.0  # input PSD below this (relative to its peak) counts as no excitation


@dataclass(frozen=True)
class NoiseEstimate:
    """Noise RMS [output unit] with how it was measured (for the JSON and the report)."""

    rms: float
    method: str  # "repetition", "out_of_band", "differences" or "near_nyquist"
    period_samples: int = 0
    n_used: int = 0
    band_hz: tuple[float, float] = (0.0, 0.0)

    def to_json(self) -> dict[str, object]:
        return {
            "rms": self.rms,
            "method": self.method,
            "period_samples": self.period_samples,
            "samples_used": self.n_used,
            "band_hz": list(self.band_hz),
        }


def _repeat_mask(u: np.ndarray, valid: np.ndarray, p: int) -> np.ndarray:
    """Samples k (of the first n - p) whose command equals the one p samples later."""
    scale = max(float(np.max(np.ptp(u, axis=0))), 1e-300)
    same = np.all(np.abs(u[p:] - u[:-p]) <= 1e-9 * scale, axis=1)
    return same & valid[p:] & valid[:-p]


def detect_period(
    u: np.ndarray, valid: np.ndarray, min_share: float = 0.3, min_period: int = 32
) -> int:
    """The shortest lag P at which the command repeats exactly on >= ``min_share`` of the
    samples (at least one repeated period); 0 if none.

    Candidates are the peaks of the command's autocorrelation (FFT), checked exactly.
    """
    u2 = np.asarray(u, dtype=float).reshape(len(u), -1)
    n = u2.shape[0]
    if n < 4 * min_period:
        return 0
    x = u2 - np.mean(u2, axis=0)
    if not np.any(np.ptp(x, axis=0) > 0):
        return 0
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    spec = np.fft.rfft(x, nfft, axis=0)
    acf = np.fft.irfft(np.sum(np.abs(spec) ** 2, axis=1), nfft)[: n // 2 + 1]
    acf = acf / max(acf[0], 1e-300) * n / np.maximum(n - np.arange(acf.size), 1)
    lags = np.arange(acf.size)
    peaks, _ = signal.find_peaks(acf)
    peaks = [int(p) for p in peaks if p >= min_period and acf[p] > 0.5]
    peaks.sort(key=lambda p: -acf[p])
    if lags.size > min_period:  # a broadband command's repeat may not be a local peak
        peaks.append(int(min_period + np.argmax(acf[min_period:])))
    for p0 in sorted(peaks[:9]):
        for p in range(max(p0 - 2, min_period), min(p0 + 3, n // 2 + 1)):  # FFT rounding
            mask = _repeat_mask(u2, valid, p)
            if mask.sum() >= min_share * (n - p) and mask.sum() >= min_period:
                return p
    return 0


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=False))


def _from_repetition(y: np.ndarray, mask: np.ndarray, p: int, skip: int) -> tuple[float, int]:
    """Noise RMS from period differences: runs of repeated command, their first ``skip``
    samples dropped (transients), each run's linear trend removed (drift, slow creep)."""
    parts = []
    for a, b in _runs(mask):
        a2 = a + skip
        if b - a2 < 16:
            continue
        d = y[a2 + p : b + p] - y[a2:b]
        k = np.arange(d.size, dtype=float)
        coef = np.polyfit(k, d, 1)
        parts.append(d - np.polyval(coef, k))
    if not parts:
        return float("nan"), 0
    dd = np.concatenate(parts)
    return float(np.sqrt(np.mean(dd**2) / 2.0)), int(dd.size)


def _out_of_band(e: np.ndarray, u: np.ndarray, fs: float) -> tuple[float, str, tuple[float, float]]:
    """White-noise RMS of ``e`` from the bins where ``u`` has no excitation (else near Nyquist).

    The bins are split into up to four contiguous groups; the lowest group median wins, so
    harmonics of a deterministic error in one group do not count.
    """
    f, pe = welch(e, fs)
    pu = np.sum([welch(u[:, j], fs)[1] for j in range(u.shape[1])], axis=0)
    nyq = fs / 2.0
    quiet = (pu <= 10 ** (_OUT_OF_BAND_DB / 10) * max(float(np.max(pu)), 1e-300)) & (f > 0)
    quiet &= f < 0.98 * nyq
    method = "out_of_band"
    if quiet.sum() < 8:
        quiet = (f >= 0.5 * nyq) & (f <= 0.95 * nyq)
        method = "near_nyquist"
    idx = np.flatnonzero(quiet)
    groups = [g for g in np.array_split(idx, min(4, max(1, idx.size // 4))) if g.size]
    levels = [(float(np.median(pe[g])), g) for g in groups]
    level, g = min(levels, key=lambda x: x[0])
    return float(np.sqrt(level * nyq)), method, (float(f[g[0]]), float(f[g[-1]]))


_DIFF_VAR = {1: 2.0, 2: 6.0, 3: 20.0, 4: 70.0}  # var of the k-th difference of white noise / s^2


def difference_bound(y: np.ndarray, valid: np.ndarray) -> float:
    """Upper bound of a white noise's RMS from k-th differences of the measurement itself.

    Why: with no repetition and no quiet band, the simulation error's high band holds the
    model's misfit too; the k-th difference of an oversampled (smooth) output is mostly noise,
    var = C(2k, k) s^2, and any signal left only raises it.  Robust: 1.4826 MAD, lowest k.
    """
    best = np.inf
    ok = np.asarray(valid, dtype=bool)
    for k, factor in _DIFF_VAR.items():
        d = np.diff(y, n=k)
        good = ok[k:].copy()
        for i in range(k):
            good &= ok[i : i + d.size]
        if good.sum() < 64:
            continue
        dd = d[good]
        mad = 1.4826 * float(np.median(np.abs(dd - np.median(dd))))
        best = min(best, mad / np.sqrt(factor))
    return float(best)


def estimate_noise(
    y: np.ndarray,
    e: np.ndarray,
    u: np.ndarray,
    valid: np.ndarray,
    sample_time: float,
    skip: int = 0,
) -> NoiseEstimate:
    """The noise RMS of the measurement ``y`` (``e``: its simulation error, same samples).

    Repetition of the command is used when found (``skip`` samples after each start of a
    repeated stretch are left out for transients); otherwise the out-of-band spectrum of ``e``.
    """
    u2 = np.asarray(u, dtype=float).reshape(len(u), -1)
    p = detect_period(u2, valid)
    if p:
        mask = _repeat_mask(u2, valid, p)
        rms, used = _from_repetition(
            np.asarray(y, dtype=float), mask, p, min(skip, p // 2) if skip else p // 10
        )
        if used >= 64 and np.isfinite(rms):
            return NoiseEstimate(rms, "repetition", p, used)
    ee = np.where(valid, e, 0.0)
    if ee.size < 64:
        return NoiseEstimate(float(np.std(ee)), "near_nyquist", 0, int(ee.size))
    rms, method, band = _out_of_band(ee, u2, 1.0 / sample_time)
    diff = difference_bound(np.asarray(y, dtype=float), np.asarray(valid, dtype=bool))
    if diff < rms:  # both are upper bounds for white noise: the lower one is the better
        return NoiseEstimate(diff, "differences", 0, int(valid.sum()))
    return NoiseEstimate(rms, method, 0, int(valid.sum()), band)
