"""Frequency-domain identification from periodic data, checked against scipy's lfilter."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from piezo_ros.diagnose.align import Recording
from piezo_ros.diagnose.ident import identify_linear, periodic_blocks
from piezo_ros.ident import frequency as fq

T = 1.0 / 6400.0
N = 1024  # samples per period


def _plant() -> tuple[np.ndarray, np.ndarray]:
    """Two-input 3rd-order plant: a mode at 800 Hz (zeta 0.02) and a real pole, ZOH."""
    w = 2 * np.pi * 800.0
    den_c = np.polymul([1.0, 2 * 0.02 * w, w * w], [1.0, 2 * np.pi * 150.0])
    gains = (1e-6 * w * w * 2 * np.pi * 150.0, -0.4e-6 * w * w * 2 * np.pi * 150.0)
    rows = []
    den = None
    for g in gains:
        num, den, _ = signal.cont2discrete(([g], den_c), T, method="zoh")
        rows.append(np.ravel(num))
    assert den is not None
    b = np.array([np.pad(r, (4 - r.size, 0)) for r in rows])
    assert np.allclose(b[:, 0], 0.0)
    b[:, 0] = 0.0
    return b, np.ravel(den)


def _multisine(rng: np.random.Generator, r: int, p: int, n_in: int = 2) -> np.ndarray:
    """Random-phase multisines on lines 1..N/3, (N, n_in, R, P)."""
    u = np.zeros((N, n_in, r))
    k = np.arange(1, N // 3)
    t = np.arange(N)
    for j in range(n_in):
        for i in range(r):
            ph = rng.uniform(0, 2 * np.pi, k.size)
            u[:, j, i] = np.cos(2 * np.pi * np.outer(t, k) / N + ph).sum(axis=1)
    u /= np.std(u)
    return np.repeat(u[..., None], p, axis=3)


def _lfilter_periodic(b: np.ndarray, a: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Independent reference: lfilter over many periods, the last one kept."""
    reps = 40
    out = np.zeros((N, u.shape[2]))
    for i in range(u.shape[2]):
        long = np.tile(u[:, :, i, 0], (reps, 1))
        y = sum(signal.lfilter(b[j], a, long[:, j]) for j in range(u.shape[1]))
        out[:, i] = y[-N:]
    return out


def test_periodic_predict_matches_lfilter_steady_state() -> None:
    b, a = _plant()
    u = _multisine(np.random.default_rng(1), 2, 1)
    ref = _lfilter_periodic(b, a, u)
    got = fq.periodic_predict(b, a, u[..., 0])
    assert np.max(np.abs(got - ref)) < 1e-9 * np.max(np.abs(ref))


def test_frf_noise_and_fit_recover_the_plant() -> None:
    rng = np.random.default_rng(2)
    b, a = _plant()
    u = _multisine(rng, 3, 3)
    y0 = _lfilter_periodic(b, a, u)
    sigma = 0.01 * np.std(y0)
    y = np.repeat(y0[..., None], 3, axis=2) + rng.normal(0, sigma, (N, 3, 3))
    sp = fq.periodic_spectra(u, y, T)
    # nonparametric FRF against the true response at the lines: exact without noise
    g_true = fq.miso_response(b, a, sp.z_inv)
    g_clean = fq.frf_mimo(fq.periodic_spectra(u, np.repeat(y0[..., None], 3, axis=2), T))
    assert np.max(np.abs(g_clean[:, 0, :] - g_true)) < 1e-8 * np.max(np.abs(g_true))
    g = fq.frf_mimo(sp)[:, 0, :]
    assert np.max(np.abs(g - g_true)) < 0.05 * np.max(np.abs(g_true))
    # noise from period differences
    assert fq.period_noise_std(y)[0] == pytest.approx(sigma, rel=0.1)
    # parametric fit at the true order: the response within the noise of the period means
    fit = fq.fit_miso(sp, 3)
    err = np.abs(fq.miso_response(fit.b, fit.a, sp.z_inv) - g_true)
    assert np.max(err) < 3e-3 * np.max(np.abs(g_true))
    assert fit.rms_error == pytest.approx(sigma / np.sqrt(3), rel=0.2)


def test_select_order_stops_at_the_true_order_without_noise() -> None:
    b, a = _plant()
    u = _multisine(np.random.default_rng(3), 3, 1)
    y = _lfilter_periodic(b, a, u)[..., None]
    sp = fq.periodic_spectra(u, y, T)
    fit, tried = fq.select_order(
        sp.select(slice(0, 2)),
        sp.select(slice(2, 3)),
        [1, 2, 3, 4, 6],
        floor=1e-6 * float(np.std(y)),
    )
    assert fit.order == 3
    assert tried[3] < 1e-6 * np.std(y) < tried[2]


def test_find_period_and_blocks_on_a_concatenated_record() -> None:
    rng = np.random.default_rng(4)
    b, a = _plant()
    u = _multisine(rng, 3, 2)
    uu = np.concatenate([u[:, :, i, p] for i in range(3) for p in range(2)])
    assert fq.find_period(uu) == N
    assert fq.find_period(rng.normal(size=(6 * N, 2))) is None
    # time-domain simulation across the realisations: transients at each change
    y = sum(signal.lfilter(b[j], a, uu[:, j]) for j in range(2))
    rec = Recording(np.arange(uu.shape[0]) * T, uu, y, np.ones(y.size, bool), T, name="t")
    lay = periodic_blocks(rec)
    assert lay is not None and lay.period == N
    assert lay.starts == (N, 3 * N, 5 * N) and lay.n_periods == 1


def test_identify_linear_takes_the_periodic_route_and_flags_a_nonlinear_record() -> None:
    rng = np.random.default_rng(5)
    b, a = _plant()
    u = _multisine(rng, 3, 3)
    uu = np.concatenate([u[:, :, i, p] for i in range(3) for p in range(3)])
    y_lin = sum(signal.lfilter(b[j], a, uu[:, j]) for j in range(2))
    sigma = 0.002 * np.std(y_lin)
    noise = rng.normal(0, sigma, y_lin.size)
    ok = np.ones(y_lin.size, bool)
    rec = Recording(np.arange(uu.shape[0]) * T, uu, y_lin + noise, ok, T, name="lin")
    fit = identify_linear(rec, max_order=12, fraction=0.6)
    assert fit.method.startswith("frequency domain")
    assert fit.order == 4  # the first order of the search grid (2, 4, ...) that holds 3
    assert fit.noise_rmse == pytest.approx(sigma, rel=0.15)
    assert fit.reproduces is True and fit.note == ""
    # a cubic sensor: no linear model reproduces it, and the fit says so
    y_nl = y_lin + 0.3 * y_lin**3 / np.std(y_lin) ** 2
    rec_nl = Recording(rec.t, uu, y_nl + noise, ok, T, name="cubic")
    fit_nl = identify_linear(rec_nl, max_order=12, fraction=0.6)
    assert fit_nl.reproduces is False
    assert "misses the recording" in fit_nl.note
