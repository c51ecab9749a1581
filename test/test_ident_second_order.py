"""Second-order identification recovers known models from simulated swept-sine data."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from piezo_ros.errors import IdentificationError
from piezo_ros.ident import estimate_frf, fit_second_order, identify, swept_sine
from piezo_ros.physics import Plant, load_preset


def zoh_response(num, den, dt, u):
    numd, dend, _ = signal.cont2discrete((num, den), dt, method="zoh")
    return signal.lfilter(np.ravel(numd), np.ravel(dend), u)


@pytest.mark.parametrize(
    ("num", "den", "dt", "fn", "zeta"),
    [
        # (4.76): 522.07 Hz, zeta 0.028, DC 5.461 um/V, identified from 5 kHz data as in the book
        ([58.76], [1.0, 183.7, 1.076e7], 2e-4, 522.07, 0.028001),
        # (6.30): 388.0 Hz, zeta 0.0260, DC 19.20 um/V
        ([114.1], [1.0, 126.8, 5.943e6], 2e-4, 388.0, 0.0260),
    ],
)
def test_fit_recovers_book_models(num, den, dt, fn, zeta, rng):
    _t, u = swept_sine(1.0, 2000.0, 8.0, dt, 0.1)
    y = zoh_response(num, den, dt, u) + rng.normal(0.0, 1e-9, u.size)
    fit = fit_second_order(estimate_frf(u, y, dt), dt)
    assert fit.natural_frequency_hz == pytest.approx(fn, rel=5e-3)
    assert fit.damping == pytest.approx(zeta, rel=0.08)
    assert fit.gain == pytest.approx(num[0] / den[2], rel=1e-2)


def test_frf_matches_the_analytic_response(rng):
    """H1 estimate at 100 Hz equals the ZOH-sampled G(e^{jwT}) within 1 %."""
    dt = 2e-4
    _t, u = swept_sine(1.0, 2000.0, 8.0, dt, 0.1)
    num, den = [58.76], [1.0, 183.7, 1.076e7]
    y = zoh_response(num, den, dt, u)
    frf = estimate_frf(u, y, dt)
    numd, dend, _ = signal.cont2discrete((num, den), dt, method="zoh")
    k = np.argmin(np.abs(frf.freq - 100.0))
    z = np.exp(2j * np.pi * frf.freq[k] * dt)
    h = np.polyval(np.ravel(numd), z) / np.polyval(np.ravel(dend), z)
    assert abs(frf.h[k] - h) / abs(h) < 0.01


def test_identify_the_ch4_plant_preset():
    """Open-loop swept sine on the physics plant (small amplitude: hysteresis nearly linear)."""
    desc = load_preset("ch4_stage")
    dt = desc.sample_time
    _t, u = swept_sine(1.0, 900.0, 6.0, dt, 0.1, offset=2.0)
    sim = Plant(desc, seed=4).simulate(u)
    res = identify(u, sim.position, dt)
    assert res.second_order.natural_frequency_hz == pytest.approx(522.07, rel=0.02)
    # small-signal gain of Bouc-Wen input hysteresis: (1 - alpha) * DC of the linear part
    assert res.second_order.gain == pytest.approx(5.461e-6 * (1 - 0.3403), rel=0.1)


def test_no_excitation_is_reported():
    with pytest.raises(IdentificationError, match="constant"):
        estimate_frf(np.ones(1000), np.ones(1000), 1e-3)
    with pytest.raises(IdentificationError, match="too few"):
        estimate_frf(np.arange(10.0), np.arange(10.0), 1e-3)


def test_controller_model_at_another_rate_uses_the_zoh_of_the_fit(rng):
    """An ARX model is tied to its rate: at a new sample time the ARX part is the ZOH of G(s)."""
    from piezo_ros.control import zoh_arx

    dt = 2e-4
    _, u = swept_sine(1.0, 2000.0, 4.0, dt, 0.1)
    y = zoh_response([58.76], [1.0, 183.7, 1.076e7], dt, u) + rng.normal(0.0, 1e-9, u.size)
    res = identify(u, y, dt, arx_orders=[(2, 2)])
    same = res.to_controller_model(u_min=-2.0, u_max=10.0)
    assert same.arx_a == res.arx.a and same.arx_b == res.arx.b
    other = res.to_controller_model(sample_time=5e-4)
    a, b = zoh_arx(res.second_order.num, res.second_order.den, 5e-4)
    np.testing.assert_allclose(other.arx_a, a)
    np.testing.assert_allclose(other.arx_b, b)
    assert other.sample_time == 5e-4
