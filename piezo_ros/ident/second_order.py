"""Second-order model from a swept-sine recording: FRF estimate, then a ZOH-exact fit.

The book identifies its stages from a swept sine (ch. 4: 0.1 V, 1-2000 Hz at 5 kHz; ch. 8:
0.1 V, 1-500 Hz at 4 kHz) and fits G(s) = K wn^2 / (s^2 + 2 zeta wn s + wn^2) to the frequency
response, (4.76).  Here the FRF is the H1 estimate P_yu/P_uu (Welch), and the model's response
is evaluated through its exact ZOH discretisation, so the sampling (the ZOH phase lag) does not
bias the fitted damping.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, signal

from piezo_ros._typing import Float1D
from piezo_ros.errors import IdentificationError

__all__ = [
    "FrequencyResponse",
    "SecondOrderFit",
    "default_nperseg",
    "estimate_frf",
    "fit_second_order",
    "swept_sine",
    "zoh_frequency_response",
]


@dataclass(frozen=True, slots=True)
class FrequencyResponse:
    """Measured frequency response: ``freq`` [Hz], complex ``h`` [m/V], ``coherence`` in [0, 1]."""

    freq: Float1D
    h: Float1D
    coherence: Float1D


@dataclass(frozen=True, slots=True)
class SecondOrderFit:
    """G(s) = gain wn^2 / (s^2 + 2 zeta wn s + wn^2); ``num``/``den`` in SI (m/V)."""

    gain: float
    natural_frequency_hz: float
    damping: float
    num: tuple[float, float] | tuple[float, ...]
    den: tuple[float, float, float] | tuple[float, ...]
    band_hz: tuple[float, float]
    fit_error: float

    def summary(self) -> str:
        """One line in lab units."""
        return (
            f"G(s) = {self.num[0]:.4g} / (s^2 + {self.den[1]:.4g} s + {self.den[2]:.4g}); "
            f"K = {self.gain * 1e6:.4g} um/V, fn = {self.natural_frequency_hz:.2f} Hz, "
            f"zeta = {self.damping:.4f}, rel. FRF error {self.fit_error:.3g}"
        )


def swept_sine(
    f0: float, f1: float, duration: float, dt: float, amplitude: float, offset: float = 0.0
) -> tuple[Float1D, Float1D]:
    """Logarithmic chirp command (t [s], u [V]) for identification (book: 0.1 V, 1-2000 Hz)."""
    if not (0.0 < f0 < f1 < 0.5 / dt) or duration <= 0.0:
        msg = f"swept_sine: need 0 < f0 < f1 < Nyquist ({0.5 / dt:g} Hz) and duration > 0"
        raise IdentificationError(msg)
    t = np.arange(round(duration / dt), dtype=float) * dt
    u = offset + amplitude * signal.chirp(t, f0, t[-1], f1, method="logarithmic", phi=-90.0)
    return t, u


def default_nperseg(n: int) -> int:
    """Welch segment length: a power of two near n / 8 (>= 256, <= n): ~15 averages."""
    return int(min(n, max(256, 2 ** int(math.log2(max(n // 8, 256))))))


def estimate_frf(
    u: Float1D, y: Float1D, dt: float, nperseg: int | None = None
) -> FrequencyResponse:
    """H1 estimate P_yu / P_uu with Welch averaging (Hann, 50 % overlap), means removed."""
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.shape != y.shape or u.ndim != 1:
        msg = (
            f"estimate_frf: command and position must be equal-length 1-D ({u.shape} vs {y.shape})"
        )
        raise IdentificationError(msg)
    if u.size < 64:
        msg = f"estimate_frf: {u.size} samples are too few (need >= 64)"
        raise IdentificationError(msg)
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        msg = "estimate_frf: command or position contains NaN/inf"
        raise IdentificationError(msg)
    if np.std(u) == 0.0:
        msg = "estimate_frf: the command is constant (no excitation)"
        raise IdentificationError(msg)
    fs = 1.0 / dt
    nps = nperseg or default_nperseg(u.size)
    f, puu = signal.welch(u - u.mean(), fs=fs, nperseg=nps)
    _, pyu = signal.csd(u - u.mean(), y - y.mean(), fs=fs, nperseg=nps)
    _, coh = signal.coherence(u - u.mean(), y - y.mean(), fs=fs, nperseg=nps)
    keep = (f > 0) & (puu > 1e-12 * np.max(puu))
    return FrequencyResponse(freq=f[keep], h=(pyu / puu)[keep], coherence=coh[keep])


def zoh_frequency_response(
    num: tuple[float, ...], den: tuple[float, ...], dt: float, freq: Float1D
) -> Float1D:
    """Response of the ZOH-sampled G(s) at ``freq`` [Hz] (what sampled data measures)."""
    numd, dend, _ = signal.cont2discrete((np.asarray(num), np.asarray(den)), dt, method="zoh")
    _, h = signal.freqz(
        np.ravel(numd), np.ravel(dend), worN=np.asarray(freq, dtype=float), fs=1.0 / dt
    )
    return h


def _model(params: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]]:
    k, wn, zeta = math.exp(params[0]), math.exp(params[1]), math.exp(params[2])
    return (k * wn * wn,), (1.0, 2.0 * zeta * wn, wn * wn)


def fit_second_order(
    frf: FrequencyResponse,
    dt: float,
    band_hz: tuple[float, float] | None = None,
    min_coherence: float = 0.6,
) -> SecondOrderFit:
    """Fit gain, natural frequency and damping to the FRF in ``band_hz`` (default: up to 1.4 fn).

    The residual is the complex log-ratio log(H_measured / H_model), weighted by coherence, so
    that magnitude (in decades) and phase (in radians) count alike across the band.
    """
    f = frf.freq
    h = frf.h
    good = frf.coherence >= min_coherence
    if good.sum() < 8:
        msg = (
            f"fit_second_order: only {int(good.sum())} frequencies with coherence >= "
            f"{min_coherence} (need 8): too little excitation or too much noise"
        )
        raise IdentificationError(msg)
    # Initial guess: DC gain from the lowest good frequencies, fn at the magnitude peak.
    idx = np.flatnonzero(good)
    k0 = float(np.median(np.abs(h[idx[:5]])))
    ipk = idx[np.argmax(np.abs(h[idx]))]
    fn0 = float(f[ipk])
    peak = float(np.abs(h[ipk]))
    zeta0 = min(0.7, max(1e-3, k0 / (2.0 * peak))) if peak > k0 else 0.5
    if band_hz is None:
        band_hz = (float(f[idx[0]]), min(1.4 * fn0, 0.45 / dt))
    sel = good & (f >= band_hz[0]) & (f <= band_hz[1])
    if sel.sum() < 6:
        msg = f"fit_second_order: fewer than 6 usable frequencies in {band_hz} Hz"
        raise IdentificationError(msg)
    fs, hs, w = f[sel], h[sel], np.sqrt(frf.coherence[sel])

    def resid(p: np.ndarray) -> np.ndarray:
        num, den = _model(p)
        hm = zoh_frequency_response(num, den, dt, fs)
        lr = np.log(hs / hm)
        # unwrap-safe phase residual
        ph = np.angle(np.exp(1j * lr.imag))
        return np.concatenate([w * lr.real, w * ph])

    p0 = np.log([k0, 2.0 * math.pi * fn0, zeta0])
    best = None
    for zs in (1.0, 0.3, 3.0):
        p_try = p0.copy()
        p_try[2] = math.log(min(1.0, zeta0 * zs))
        sol = optimize.least_squares(resid, p_try, method="lm", max_nfev=2000)
        if best is None or sol.cost < best.cost:
            best = sol
    assert best is not None
    num, den = _model(best.x)
    hm = zoh_frequency_response(num, den, dt, fs)
    err = float(np.sqrt(np.mean(np.abs(hs - hm) ** 2) / np.mean(np.abs(hs) ** 2)))
    k, wn, zeta = (math.exp(v) for v in best.x)
    return SecondOrderFit(
        gain=k,
        natural_frequency_hz=wn / (2.0 * math.pi),
        damping=zeta,
        num=num,
        den=den,
        band_hz=(float(band_hz[0]), float(band_hz[1])),
        fit_error=err,
    )
