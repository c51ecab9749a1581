"""Checks that decide whether a recording can identify the plant, and the closed-loop estimate.

Why: a running lab records its stage under feedback, tracking a slow reference.  There the
command is computed from the measured output, so the command carries the output noise, and
the H1 estimate P_yu / P_uu tends to the inverse of the controller wherever the noise, not the
command, dominates; an input with no content above a few hertz says nothing about the
resonance.  Fitting anyway gives a confident, wrong model.  So:

* :func:`feedback_test` -- does the command react to the output noise?  The innovations of
  command and output (what the past of both cannot predict) are correlated under feedback
  only: in open loop the command is made without the measurement.
* :func:`coherence_bands` -- the (multiple) coherence per octave: where the data carry
  information about the plant.  The model is valid only in the coherent band.
* :func:`closed_loop_frf` -- with the reference recorded, the reference is the instrument:
  G = P_yr / P_ur (r is independent of the noise, so the noise averages out of both
  cross-spectra; Ljung 1999 sec. 13.5, Pintelon & Schoukens 2012 ch. 9).
* :func:`suggest_multisine` -- the experiment that fixes poor excitation: a multisine
  reference (the reference node's ``multisine`` kind) on whole hertz up to 2x the resonance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from piezo_ros._typing import Float1D
from piezo_ros.errors import IdentificationError
from piezo_ros.ident.second_order import FrequencyResponse, estimate_frf

__all__ = [
    "Band",
    "FeedbackTest",
    "IdentificationRefused",
    "closed_loop_frf",
    "coherence_bands",
    "coherent_band",
    "feedback_test",
    "suggest_multisine",
]

FEEDBACK_LEVEL = 1e-3  # false-alarm probability of the feedback test
MIN_COHERENCE = 0.6
# share of the command's fresh part the output noise must explain to count as feedback: a rich
# deterministic command on a hysteretic stage leaves up to ~20 % of spurious correlation in the
# two linear predictions (a 0-10 V chirp on ch4_stage), a controller tracking a smooth
# reference 90-100 %
FEEDBACK_SHARE = 0.3
BACKGROUND_LAGS = 20  # lags of the innovation cross-correlation that set its background


class IdentificationRefused(IdentificationError):
    """The data cannot identify the plant: ``reason``, and the experiment that fixes it."""

    def __init__(self, reason: str, suggestion: dict[str, object]) -> None:
        super().__init__(reason)
        self.reason = reason
        self.suggestion = suggestion


@dataclass(frozen=True, slots=True)
class FeedbackTest:
    """Correlation test of "the command's fresh part carries the output noise" (feedback)."""

    closed_loop: bool
    z_statistic: float
    p_value: float
    lags: int
    explained: float  # share of the command's innovation variance the output noise explains

    def summary(self) -> str:
        kind = "closed loop" if self.closed_loop else "open loop"
        return (
            f"{kind}: the output noise explains {100 * self.explained:.1f} % of the command's "
            f"unpredictable part (z = {self.z_statistic:.3g}, p = {self.p_value:.2g})"
        )


def _lagged(x: np.ndarray, lags: range, n0: int, n1: int) -> np.ndarray:
    return np.column_stack([x[n0 - k : n1 - k] for k in lags])


def feedback_test(
    u: Float1D, y: Float1D, lags: int = 40, max_samples: int = 20_000
) -> FeedbackTest:
    """Does the command react to the output's noise (feedback)?

    The innovations of both signals -- what the past of u and y cannot predict of u_k and of
    y_k (least squares on ``lags`` past samples of each) -- are compared at lag 0 and 1.  In
    open loop the fresh part of u_k is made without y, so it is uncorrelated with y_k's fresh
    part (the sensor noise); a controller computes u_k (or u_{k+1}, with a latency) from y_k,
    so its fresh part carries that noise.  Fisher z test of the larger correlation, corrected
    for the two lags, at ``FEEDBACK_LEVEL``; the correlation must also stand 3x above its
    background at lags |l| >= 3 (the leftovers of a deterministic input correlate at every lag,
    white sensor noise the controller reacts to only at the feedback lag), and explain at least
    ``FEEDBACK_SHARE`` of the command's fresh part (below that, the command's own content
    dominates and H1 is nearly unbiased).
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        msg = "feedback_test: command and output must be equal-length 1-D arrays"
        raise IdentificationError(msg)
    n = min(u.size, max_samples)
    u = u[-n:] - np.mean(u[-n:])
    y = y[-n:] - np.mean(y[-n:])
    p = int(lags)
    if n < 20 * p:
        msg = f"feedback_test: {n} samples are too few for {p} lags"
        raise IdentificationError(msg)
    su = float(np.std(u)) or 1.0
    sy = float(np.std(y)) or 1.0
    past = np.column_stack(
        [_lagged(u / su, range(1, p + 1), p, n), _lagged(y / sy, range(1, p + 1), p, n)]
    )
    eu = _residual(past, u[p:n] / su)
    ey = _residual(past, y[p:n] / sy)
    if float(eu @ eu) <= 1e-20 * eu.size:  # the past predicts the command exactly
        return FeedbackTest(False, 0.0, 1.0, p, 0.0)
    rho = {lag: _corr(eu[lag:], ey[: ey.size - lag]) for lag in range(0, BACKGROUND_LAGS + 1)}
    rho.update({-lag: _corr(eu[:-lag], ey[lag:]) for lag in range(1, BACKGROUND_LAGS + 1)})
    # u_k with y_k (lock-step) or u_{k+1} with y_k (one sample of latency)
    r = max((rho[0], rho[1]), key=abs)
    # what is left of a deterministic input is correlated over many lags; noise the
    # controller reacts to only at the feedback lag
    background = float(np.sqrt(np.mean([v * v for k, v in rho.items() if abs(k) >= 3])))
    z = abs(math.atanh(min(abs(r), 1 - 1e-12))) * math.sqrt(eu.size - 3)
    pv = min(1.0, 2 * 2 * float(stats.norm.sf(z)))
    closed = pv < FEEDBACK_LEVEL and abs(r) > 3.0 * background and r * r >= FEEDBACK_SHARE
    return FeedbackTest(closed, float(z), pv, p, float(r * r))


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    den = math.sqrt(float(a @ a) * float(b @ b))
    return float(a @ b) / den if den > 0 else 0.0


def _residual(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    coef, *_ = np.linalg.lstsq(x, t, rcond=None)
    return np.asarray(t - x @ coef)


@dataclass(frozen=True, slots=True)
class Band:
    """One octave: [low, high) Hz, the median coherence and the share of the input power."""

    low: float
    high: float
    coherence: float
    power_share: float


def coherence_bands(freq: Float1D, coherence: Float1D, power: Float1D) -> list[Band]:
    """Median coherence and input-power share per octave from the lowest frequency up."""
    f = np.asarray(freq, dtype=float)
    c = np.asarray(coherence, dtype=float)
    pw = np.asarray(power, dtype=float)
    keep = f > 0
    f, c, pw = f[keep], c[keep], pw[keep]
    total = float(np.sum(pw)) or 1.0
    out: list[Band] = []
    lo = float(f[0])
    top = float(f[-1])
    while lo < top:
        hi = min(2.0 * lo, top * (1 + 1e-12))
        sel = (f >= lo) & (f < hi) if hi < top else (f >= lo)
        if np.any(sel):
            out.append(Band(lo, hi, float(np.median(c[sel])), float(np.sum(pw[sel]) / total)))
        lo = hi
    return out


def coherent_band(
    freq: Float1D, coherence: Float1D, min_coherence: float = MIN_COHERENCE
) -> tuple[float, float] | None:
    """The widest run of consecutive frequencies with coherence >= ``min_coherence`` (Hz)."""
    f = np.asarray(freq, dtype=float)
    ok = np.asarray(coherence, dtype=float) >= min_coherence
    best: tuple[float, float] | None = None
    best_n = 0
    start = None
    for i, flag in enumerate([*ok.tolist(), False]):
        if flag and start is None:
            start = i
        elif not flag and start is not None:
            if i - start > best_n:
                best_n, best = i - start, (float(f[start]), float(f[i - 1]))
            start = None
    return best if best_n >= 3 else None


def closed_loop_frf(
    r: Float1D, u: Float1D, y: Float1D, dt: float, nperseg: int | None = None
) -> FrequencyResponse:
    """G = P_yr / P_ur with the reference as instrument; coherence = min(coh_ru, coh_ry).

    Only frequencies where the reference has power are kept (``estimate_frf``'s rule).
    """
    # P_yr / P_ur = (P_yr / P_rr) / (P_ur / P_rr): two H1 estimates from the reference
    ry = estimate_frf(r, y, dt, nperseg)
    ru = estimate_frf(r, u, dt, nperseg)
    if ry.freq.shape != ru.freq.shape:
        msg = "closed_loop_frf: reference, command and output must be equal-length 1-D arrays"
        raise IdentificationError(msg)
    ok = np.abs(ru.h) > 0
    return FrequencyResponse(
        freq=ry.freq[ok],
        h=(ry.h / np.where(ok, ru.h, 1.0))[ok],
        coherence=np.minimum(ry.coherence, ru.coherence)[ok],
    )


def suggest_multisine(
    f_top: float,
    span: float,
    offset: float,
    dt: float,
    f_res: float | None = None,
    lines: int = 24,
) -> dict[str, object]:
    """A multisine reference (whole hertz, log-spaced to ``f_top``) for the reference node.

    With a resonance estimate ``f_res`` eight more lines lie in 0.8-1.25 f_res (the peak is
    what fixes fn and the damping).  Amplitudes fall as 1/sqrt(f) so the slow lines carry the
    range and the fast ones stay inside the command limits; the RMS is about ``span`` / 4 [m]
    around ``offset``.
    """
    top = max(2.0, min(float(f_top), 0.4 / dt))
    freqs = np.geomspace(1.0, top, lines)
    if f_res is not None and 0.0 < f_res < top:
        freqs = np.concatenate([freqs, np.linspace(0.8 * f_res, min(1.25 * f_res, top), 8)])
    freqs = np.unique(np.round(freqs))
    amps = 1.0 / np.sqrt(freqs)
    amps *= 0.25 * span / float(np.sqrt(0.5 * np.sum(amps**2)))
    return {
        "kind": "multisine",
        "params": {
            "amplitudes": [float(f"{a:.3g}") for a in amps],
            "frequencies": [float(v) for v in freqs],
            "offset": float(f"{offset:.4g}"),
        },
    }
