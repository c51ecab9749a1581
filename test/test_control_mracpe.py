"""MRACPE (ch. 9): the law against its expanded form (9.31), (9.15), dead zone, boundedness."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_ros.control import ControllerModel, make_controller
from piezo_ros.control.mracpe import MRACPE

T = 2e-4
WN = 2 * np.pi * 470.0
MODEL = ControllerModel.from_transfer_function(
    [1.18e-5 * WN**2], [1.0, 2 * 0.03 * WN, WN**2], T, u_min=0.0, u_max=10.0, name="ch9"
)


def _plant_arx():
    from scipy import signal

    num, den, _ = signal.cont2discrete(
        ([1.18e-5 * WN**2], [1.0, 2 * 0.03 * WN, WN**2]), T, method="zoh"
    )
    return np.ravel(num), np.ravel(den)


def _run(ctrl, r, gain=1.0):
    b, a = _plant_arx()
    ys, us = [0.0, 0.0], [0.0, 0.0]
    ctrl.reset(0.0, 0.0)
    out_u, out_y = [], []
    for k in range(len(r) - 1):
        y = ys[-1]
        o = ctrl.update(r[k], y, r[k + 1])
        us.append(o.u)
        ys.append(gain * (b[1] * us[-1] + b[2] * us[-2]) - a[1] * ys[-1] - a[2] * ys[-2])
        out_u.append(o.u)
        out_y.append(y)
    return np.array(out_y), np.array(out_u)


def _ref(n):
    t = np.arange(n) * T
    ramp = np.clip(t / 0.05, 0, 1)
    return ramp * (20e-6 + 5e-6 * np.sin(2 * np.pi * 10 * t))


def test_lyapunov_matrix_and_matching_gains():
    c = make_controller("mracpe", MODEL, {})
    assert isinstance(c, MRACPE)
    a = np.array([[0.0, 1.0], [-c.a0, -c.a1]])
    p = np.array([[np.nan, c.p12], [c.p12, c.p22]])
    # (9.15) row 2: 2 p12 - 2 a1 p22 = -q22 and row 1/2: p11 - a1 p12 - a0 p22 = 0 give p12, p22
    q = np.diag([c.a0**2, c.params.q_ratio * c.a0])
    p[0, 0] = c.a1 * c.p12 + c.a0 * c.p22
    np.testing.assert_allclose(a.T @ p + p @ a, -q, rtol=1e-9, atol=1e-6 * c.a0**2)
    beta0 = MODEL.second_order()[0][0]
    np.testing.assert_allclose(
        c.k_star,
        [c.b0 / beta0, (WN**2 - c.a0) / beta0, (2 * 0.03 * WN - c.a1) / beta0, -1 / beta0],
        rtol=1e-9,
    )


def test_without_adaptation_the_law_is_the_expanded_form_9_31():
    c = make_controller("mracpe", MODEL, {"adapt_rate": 0.0})
    r = _ref(600)
    y, u = _run(c, r)
    beta0 = MODEL.second_order()[0][0]
    for k in range(3, 500, 37):
        xd = (y[k] - y[k - 1]) / T
        xdd = (y[k] - 2 * y[k - 1] + y[k - 2]) / T**2
        rd_n = (r[k + 1] - r[k]) / T
        rdd = (r[k + 1] - 2 * r[k] + r[k - 1]) / T**2
        bud = rdd + c.a1 * rd_n + c.a0 * r[k + 1]  # b0 u_d (9.32)
        expect = u[k - 1] + (bud - xdd - c.a1 * xd - c.a0 * y[k]) / beta0
        assert u[k] == pytest.approx(min(max(expect, 0.0), 10.0), rel=1e-9, abs=1e-12)


def test_dead_zone_freezes_the_gains_and_adaptation_stays_bounded():
    c = make_controller("mracpe", MODEL, {"eps": 1.0})  # |e| never exceeds 1 m
    _run(c, _ref(2000), gain=0.7)
    np.testing.assert_array_equal(c.k, c.k_star)
    c = make_controller("mracpe", MODEL, {})
    y, _ = _run(c, _ref(20000), gain=0.7)  # 30 % gain error, 4 s
    assert np.all(np.isfinite(c.k))
    assert np.all(c.k >= c.k_lo) and np.all(c.k <= c.k_hi)
    assert not np.allclose(c.k, c.k_star)  # it did adapt
    r = _ref(20000)[:-1]
    assert np.sqrt(np.mean((y[-5000:] - r[-5000:]) ** 2)) < 0.5e-6


def test_ch9_config_builds_the_book_pid_and_mracpe():
    from pathlib import Path

    from piezo_ros.control import load_controller_config

    model, gains = load_controller_config(
        Path(__file__).resolve().parents[1] / "config" / "controller_ch9.yaml"
    )
    assert gains["pid"] == {"kp": 1e4, "ki": 2.3e3, "kd": 2.9e4}  # (9.33) in V/m
    assert isinstance(make_controller("mracpe", model, gains["mracpe"]), MRACPE)
    assert model.sample_time == pytest.approx(2e-4)
