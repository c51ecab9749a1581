"""ARX least squares and order selection recover known models."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from piezo_ros.errors import IdentificationError
from piezo_ros.ident import fit_arx, select_arx, simulate_arx, swept_sine

A_TRUE = (-1.5562779821616266, 0.9639267237193218)  # ZOH of (4.76) at 5 kHz
B_TRUE = (1.1199929659255799e-06, 1.10616317317012e-06)


def data(rng, noise, n=20000):
    u = rng.normal(0.0, 0.5, n)
    y = signal.lfilter(np.concatenate([[0.0], B_TRUE]), np.concatenate([[1.0], A_TRUE]), u)
    return u, y + rng.normal(0.0, noise, n)


def test_fit_arx_exact_without_noise(rng):
    u, y = data(rng, 0.0)
    a, b, off, var = fit_arx(u, y, 2, 2)
    np.testing.assert_allclose(a, A_TRUE, rtol=1e-8)
    np.testing.assert_allclose(b, B_TRUE, rtol=1e-8)
    assert abs(off) < 1e-15 and var < 1e-30


def test_select_arx_picks_the_true_order(rng):
    u, y = data(rng, 2e-9)
    fit = select_arx(u, y)
    assert (fit.n, fit.m) == (2, 2)
    np.testing.assert_allclose(fit.a, A_TRUE, rtol=2e-3)
    np.testing.assert_allclose(fit.b, B_TRUE, rtol=2e-2)
    assert fit.dc_gain == pytest.approx(5.461e-6, rel=1e-2)
    # the under-fitted (1, 1) candidate scores clearly worse on the held-out blocks
    c11 = next(c for c in fit.candidates if (c.n, c.m) == (1, 1))
    assert c11.holdout_nrmse > 10 * fit.holdout_nrmse


def test_select_arx_on_a_swept_sine(rng):
    """A chirp holds different frequencies in each span: the interleaved hold-out copes."""
    dt = 2e-4
    _, u = swept_sine(1.0, 2000.0, 4.0, dt, 0.1)
    y = signal.lfilter(np.concatenate([[0.0], B_TRUE]), np.concatenate([[1.0], A_TRUE]), u)
    fit = select_arx(u, y + rng.normal(0.0, 2e-10, u.size))
    assert (fit.n, fit.m) == (2, 2)


def test_aic_criterion_scores_every_candidate(rng):
    u, y = data(rng, 2e-9, n=5000)
    fit = select_arx(u, y, orders=[(1, 1), (2, 1), (2, 2)], criterion="aic")
    assert fit.aic == min(c.aic for c in fit.candidates)
    assert (fit.n, fit.m) == (2, 2)


def test_simulate_arx_matches_lfilter(rng):
    u = rng.normal(size=300)
    ref = signal.lfilter(np.concatenate([[0.0], B_TRUE]), np.concatenate([[1.0], A_TRUE]), u)
    np.testing.assert_allclose(simulate_arx(A_TRUE, B_TRUE, u), ref, rtol=1e-12, atol=1e-20)
    seeded = simulate_arx(A_TRUE, B_TRUE, u, y0=ref[:2])
    np.testing.assert_allclose(seeded, ref, rtol=1e-9, atol=1e-18)


def test_bad_input_is_reported():
    with pytest.raises(IdentificationError, match="NaN"):
        select_arx(np.array([1.0, np.nan] * 100), np.zeros(200))
    with pytest.raises(IdentificationError, match="criterion"):
        select_arx(np.zeros(200), np.zeros(200), criterion="bic")


@pytest.mark.parametrize(
    ("preset", "dt", "expected"),
    [
        ("ch4_stage", 5e-4, 0),  # no delay block
        ("ch7_stage", 5e-4, 1),  # 0.5 ms pipeline delay = 1 sample at 2 kHz
        ("ch7_stage", 2.5e-4, 2),  # = 2 samples at the preset's 4 kHz
    ],
)
def test_estimate_delay_on_the_plant_presets(preset, dt, expected):
    import dataclasses

    from piezo_ros.ident import estimate_delay
    from piezo_ros.physics import Plant, load_preset

    desc = dataclasses.replace(load_preset(preset), sample_time=dt)
    # 1 V: the ch. 7 strain gauge's 0.113 um noise needs a larger sweep than the book's 0.1 V
    _, u = swept_sine(1.0, 0.45 / dt, 4.0, dt, 1.0, offset=2.0)
    y = Plant(desc, seed=2).simulate(u).position
    assert estimate_delay(u, y) == expected


def test_estimate_delay_refuses_a_noise_dominated_record(rng):
    from piezo_ros.errors import IdentificationError
    from piezo_ros.ident import estimate_delay

    u = rng.normal(size=4000)
    with pytest.raises(IdentificationError, match="too little excitation"):
        estimate_delay(u, rng.normal(size=4000))
