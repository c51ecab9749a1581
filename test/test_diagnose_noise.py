"""The noise floor comes from the data (repetition / out-of-band), never from a model's misfit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from piezo_ros.diagnose import ChainModel, DiscreteLinear, Recording, diagnose
from piezo_ros.diagnose.noise import detect_period, estimate_noise

T = 2e-4


def _plant() -> ChainModel:
    w = 2 * np.pi * 300.0
    return ChainModel(
        DiscreteLinear.from_tf([2e-7 * w * w], [1, 2 * 0.3 * w, w * w], T), amp_gain=10.0
    )


def _coloured(rng: np.random.Generator, n: int, white: float, col: float) -> np.ndarray:
    """White plus AR(1) (pole 0.9) noise; total RMS sqrt(white^2 + col^2)."""
    c = signal.lfilter([np.sqrt(1 - 0.81)], [1, -0.9], rng.standard_normal(n)) * col
    return rng.standard_normal(n) * white + c


def test_period_is_found_exactly_and_not_in_a_broadband_command(rng: np.random.Generator) -> None:
    """A command repeated every 3001 samples gives P = 3001; band-limited noise gives 0."""
    base = signal.lfilter(*signal.butter(2, 0.05), rng.standard_normal(3001))
    ok = np.ones(4 * 3001, bool)
    assert detect_period(np.tile(base, 4)[:, None], ok) == 3001
    assert detect_period(rng.standard_normal((ok.size, 1)), ok) == 0


def test_floor_from_repetition_is_the_sensor_noise_not_the_misfit(rng: np.random.Generator) -> None:
    """Periodic command, coloured noise of known RMS and a nominal model 20 % off: the floor
    equals the true noise within 8 %, although the model's error is ~50x larger."""
    p = 4000
    base = signal.lfilter(*signal.butter(2, 0.02), rng.standard_normal(p))
    u = np.tile(base / np.std(base), 4)[:, None]
    m = _plant()
    noise = _coloured(rng, u.shape[0], 3e-9, 4e-9)
    y = m.simulate(u) + noise
    e = y - m.replace(amp_gain=8.0).simulate(u)
    est = estimate_noise(y, e, u, np.ones(y.size, bool), T, skip=200)
    assert est.method == "repetition"
    assert est.period_samples == p
    assert est.rms == pytest.approx(np.std(noise), rel=0.08)
    assert np.std(e) > 20 * est.rms


def test_floor_out_of_band_when_the_command_does_not_repeat(rng: np.random.Generator) -> None:
    """Low-pass command, white noise, poor model: the out-of-band floor is the true noise
    within 10 % (the misfit lives where the command excites the plant)."""
    n = 30_000
    u = signal.lfilter(*signal.butter(6, 0.04), rng.standard_normal(n))[:, None]
    u = u / np.std(u)
    m = _plant()
    noise = rng.standard_normal(n) * 5e-9
    y = m.simulate(u) + noise
    e = y - m.replace(amp_gain=8.5).simulate(u)
    est = estimate_noise(y, e, u, np.ones(n, bool), T)
    assert est.method == "out_of_band"
    assert est.rms == pytest.approx(5e-9, rel=0.1)
    assert np.std(e) > 20 * est.rms


def test_diagnosis_reports_the_misfit_beside_a_data_floor(rng: np.random.Generator) -> None:
    """A given nominal model 15 % off in gain, a real plant with that gain error only: the floor
    stays the sensor noise (not the misfit), the misfit is reported loudly in the JSON and the
    warnings, and the gain error is found."""
    n = 12_000
    u = signal.lfilter(*signal.butter(4, 0.03), rng.standard_normal(n))[:, None]
    u = 0.5 * u / np.std(u)
    true = _plant()
    t = np.arange(n) * T
    ok = np.ones(n, bool)
    sim = Recording(t, u, true.simulate(u) + rng.normal(0, 4e-9, n), ok, T, name="sim")
    real = Recording(t, u, true.simulate(u) + rng.normal(0, 4e-9, n), ok, T, name="real")
    poor = true.replace(amp_gain=8.5)
    res = diagnose(sim, real, model=poor)
    assert res.noise_floor == pytest.approx(4e-9, rel=0.15)
    data = res.to_json()
    assert data["nominal"]["sim_misfit_rms"] > 20 * data["noise"]["rms"]
    assert any("NOMINAL MODEL MISFIT" in w for w in res.warnings)
    # the same gain error is in the sim: it is the nominal misfit, not a sim/real difference
    assert res.names == []
    assert res.summary.holdout_rmse_after < 1.5 * res.noise_floor
