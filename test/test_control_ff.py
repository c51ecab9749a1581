"""Hysteresis feed-forward (ch. 2-3) and the LSSVM core against independent references."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from piezo_ros.control import ControllerModel, make_controller, switch_controller
from piezo_ros.control.feedforward import (
    BoucWenFF,
    FeedforwardFeedback,
    FeedforwardOnly,
    HysteresisRegressor,
    LSSVMHysteresisFF,
    LSSVMInverseFF,
    ModifiedPIFF,
    make_feedforward,
)
from piezo_ros.control.lssvm import (
    LSSVM,
    blocked_cv_residuals,
    fit_lssvm,
    loo_residuals,
    select_lssvm,
)
from piezo_ros.errors import ConfigError, ModelError
from piezo_ros.physics.hysteresis import BoucWen, ModifiedPI, play_operator

T = 5e-4
MODEL = ControllerModel.from_transfer_function(
    [1.0e-5 * 6.9e6], [1.0, 250.0, 6.9e6], T, u_min=0.0, u_max=8.0, name="ff-test"
)


def _data(n: int = 60, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 2.0, (n, 2))
    y = np.sin(2.0 * x[:, 0]) + 0.3 * x[:, 1] ** 2 + 0.01 * rng.standard_normal(n)
    return x, y


def _dual_solve(xn: np.ndarray, yn: np.ndarray, gamma: float, sigma: float) -> np.ndarray:
    """(2.27) built entry by entry (a second implementation of the LSSVM system)."""
    n = xn.shape[0]
    c = np.zeros((n + 1, n + 1))
    c[0, 1:] = c[1:, 0] = 1.0
    for i in range(n):
        for j in range(n):
            c[i + 1, j + 1] = np.exp(-np.sum((xn[i] - xn[j]) ** 2) / sigma**2)
        c[i + 1, i + 1] += 1.0 / gamma
    return np.linalg.solve(c, np.concatenate(([0.0], yn)))


def test_lssvm_solves_the_dual_system_and_its_optimality_conditions():
    x, y = _data()
    m = fit_lssvm(x, y, 100.0, 0.8)
    xn = (x - x.min(0)) / np.ptp(x, 0)
    yn = (y - y.min()) / np.ptp(y)
    sol = _dual_solve(xn, yn, 100.0, 0.8)
    assert m.bias == pytest.approx(sol[0], abs=1e-10)
    np.testing.assert_allclose(m.alpha, sol[1:], atol=1e-9)
    assert abs(np.sum(m.alpha)) < 1e-9  # (2.24)
    fit_n = (m.predict(x) - y.min()) / np.ptp(y)
    np.testing.assert_allclose(m.alpha, 100.0 * (yn - fit_n), atol=1e-8)  # (2.25)
    assert m.predict_one(x[3]) == pytest.approx(float(m.predict(x[3:4])[0]), rel=1e-12)


def test_loo_residuals_equal_refitting_without_each_sample():
    x, y = _data(40)
    gamma, sigma = 50.0, 0.7
    r = loo_residuals(x, y, gamma, sigma)
    xn = (x - x.min(0)) / np.ptp(x, 0)
    yn = (y - y.min()) / np.ptp(y)
    for i in (0, 7, 23, 39):
        keep = np.arange(len(y)) != i
        sol = _dual_solve(xn[keep], yn[keep], gamma, sigma)
        k = np.exp(-np.sum((xn[keep] - xn[i]) ** 2, axis=1) / sigma**2)
        pred = (k @ sol[1:] + sol[0]) * np.ptp(y) + y.min()
        assert r[i] == pytest.approx(y[i] - pred, rel=1e-7, abs=1e-10)


def test_blocked_cv_predicts_each_contiguous_block_from_a_model_of_the_rest():
    """Blocked cross-validation against refits built by hand (each block's model on the other
    samples, scaled on them), and select_lssvm(folds=...) picks its grid minimum."""
    x, y = _data(40)
    res = blocked_cv_residuals(x, y, 100.0, 0.8, 4)
    for b in range(4):
        blk = np.arange(10 * b, 10 * b + 10)
        rest = np.setdiff1d(np.arange(40), blk)
        lo, span = x[rest].min(axis=0), np.ptp(x[rest], axis=0)
        ylo, yspan = y[rest].min(), np.ptp(y[rest])
        sol = _dual_solve((x[rest] - lo) / span, (y[rest] - ylo) / yspan, 100.0, 0.8)
        xb = (x[blk] - lo) / span
        k = np.exp(
            -(((xb[:, None, :] - (x[rest] - lo)[None, :, :] / span) ** 2).sum(axis=2)) / 0.64
        )
        want = y[blk] - ((k @ sol[1:] + sol[0]) * yspan + ylo)
        np.testing.assert_allclose(res[blk], want, atol=1e-9)
    grid = {"gammas": (10.0, 1e3), "sigmas": (0.3, 0.8, 2.0)}
    _, info = select_lssvm(x, y, folds=4, **grid)
    scores = {
        (g, s): float(np.sqrt(np.mean(blocked_cv_residuals(x, y, g, s, 4) ** 2)))
        for g in grid["gammas"]
        for s in grid["sigmas"]
    }
    assert (info["gamma"], info["sigma"]) == min(scores, key=scores.__getitem__)
    assert info["cv_rmse"] == pytest.approx(min(scores.values()), rel=1e-12)
    with pytest.raises(ModelError, match="folds"):
        blocked_cv_residuals(x, y, 100.0, 0.8, 1)


def test_select_lssvm_picks_the_grid_point_of_smallest_loo_error_and_round_trips():
    x, y = _data()
    m, info = select_lssvm(x, y, gammas=(1.0, 1e3), sigmas=(0.05, 0.8))
    scores = {
        (g, s): np.sqrt(np.mean(loo_residuals(x, y, g, s) ** 2))
        for g in (1.0, 1e3)
        for s in (0.05, 0.8)
    }
    assert (info["gamma"], info["sigma"]) == min(scores, key=scores.get)
    again = LSSVM.from_mapping(m.to_mapping())
    np.testing.assert_allclose(again.predict(x), m.predict(x), rtol=1e-12)


def _run_ff(ff, r: np.ndarray) -> np.ndarray:
    ff.reset()
    out = []
    for k in range(len(r) - 1):
        out.append(ff.peek(r[k], r[k + 1]))
        ff.commit()
    return np.asarray(out)


def _ref(n: int = 3000) -> np.ndarray:
    t = np.arange(n) * T
    return 40e-6 * (1 - np.cos(2 * np.pi * 1.3 * t)) * (0.6 + 0.4 * np.cos(2 * np.pi * 0.4 * t))


def test_inverse_bouc_wen_composed_with_the_forward_model_is_the_identity():
    bw = BoucWen(0.35, 0.4, 0.15)
    gain = 1.2e-5
    r = _ref()
    v = _run_ff(BoucWenFF(bw, gain, T), r)
    w = bw.apply(v, v_prev=0.0)  # vectorised forward model (physics)
    target = 0.5 * (r[:-1] + r[1:]) / gain  # the mid-interval reference
    assert np.max(np.abs(w - target)) < 1e-9


def test_inverse_bouc_wen_with_its_own_dynamics_solves_3_4_exactly():
    """A mapping with identified (a1, a0) (ch. 2's seven parameters): the factory uses them,
    not the model's G(s), and the forward loop applied to the commands gives (3.4)'s target
    (y_d'' + a1 y_d' + a0 y_d) / (a0 D), built here from the reference, to 1e-9 V."""
    bw = BoucWen(0.35, 0.4, 0.15)
    gain, a1, a0 = 1.2e-5, 60.0, 4.0e4
    spec = {"type": "bouc_wen", "alpha": 0.35, "beta": 0.4, "gamma": 0.15, "gain": gain}
    r = _ref()
    v = _run_ff(make_feedforward({**spec, "dynamic": True, "a1": a1, "a0": a0}, MODEL), r)
    rm, dr = 0.5 * (r[:-1] + r[1:]), np.diff(r) / T
    ddr = np.concatenate(([0.0], (r[2:] - 2.0 * r[1:-1] + r[:-2]) / T**2))  # none at k = 0
    target = (ddr + a1 * dr + a0 * rm) / (a0 * gain)
    assert np.max(np.abs(bw.apply(v, v_prev=0.0) - target)) < 1e-9
    v_model = _run_ff(make_feedforward({**spec, "dynamic": True}, MODEL), r)  # G(s)'s a1, a0
    assert np.max(np.abs(v_model - v)) > 1e-3


def test_inverse_mpi_composed_with_the_forward_model_is_the_identity():
    mpi = ModifiedPI(
        (0.0, 5e-7, 1.2e-6, 2.5e-6), (4e-6, 1.5e-6, 1e-6, 5e-7), (0.0, 3e-5, 6e-5), (1.0, 0.2, 0.15)
    )
    r = _ref()
    u = _run_ff(ModifiedPIFF(mpi), r)
    z = mpi.apply(u)
    assert np.max(np.abs(z - 0.5 * (r[:-1] + r[1:]))) < 1e-9 * np.max(r)


def test_inverse_lssvm_feedforward_takes_the_2_41_velocity_over_its_interval():
    """The feed-forward's inputs are (y_d, (y_d(t) - y_d(t - T_v)) / T_v) at mid-interval,
    T_v = 8 samples: its output equals the model at those inputs, computed here in closed form
    from the sine (a one-sample derivative would differ by the 3.5-sample lag)."""
    x, y = _data()
    m = fit_lssvm(x, y, 100.0, 0.8)
    dt = 0.02  # inputs of the order of the training data's
    ff = LSSVMInverseFF(m, dt, velocity_interval=8 * dt)
    w, a = 2.0, 0.8
    k = np.arange(60)
    r = a * np.sin(w * k * dt)
    mid = a * (np.sin(w * k * dt) + np.sin(w * (k + 1) * dt)) / 2.0
    out = []
    for i in range(59):
        out.append(ff.peek(r[i], r[i + 1]))
        ff.commit()
    for i in range(8, 59):
        want = m.predict_one((mid[i], (mid[i] - mid[i - 8]) / (8 * dt)))
        assert out[i] == pytest.approx(want, abs=1e-12)
    one_sample = m.predict_one((mid[30], (r[31] - r[30]) / dt))
    assert abs(out[30] - one_sample) > 1e-3


def test_inverse_lssvm_feedforward_with_acceleration_takes_the_second_difference():
    """``acceleration: true``: inputs (y_d, y_d' over T_v, (y_d(t) - 2 y_d(t - T_v) +
    y_d(t - 2 T_v)) / T_v^2) at mid-interval, computed here in closed form from the sine."""
    rng = np.random.default_rng(5)
    x = rng.uniform(-1.0, 1.0, (80, 3))
    m = fit_lssvm(x, np.sin(x @ np.array([1.0, 0.5, 0.8])), 100.0, 0.8)
    dt, lag = 0.02, 4
    spec = {"type": "lssvm_inverse", "velocity_interval": lag * dt, "acceleration": True}
    ff = make_feedforward({**spec, "lssvm": m.to_mapping()}, SimpleNamespace(sample_time=dt))
    w, a, k = 3.0, 0.8, np.arange(80)
    r = a * np.sin(w * k * dt)
    mid = a * (np.sin(w * k * dt) + np.sin(w * (k + 1) * dt)) / 2.0
    out = _run_ff(ff, r)
    span = lag * dt
    for i in range(2 * lag, 79):
        vel = (mid[i] - mid[i - lag]) / span
        acc = (mid[i] - 2.0 * mid[i - lag] + mid[i - 2 * lag]) / span**2
        assert out[i] == pytest.approx(m.predict_one((mid[i], vel, acc)), abs=1e-12)
    with pytest.raises(ConfigError, match=r"needs 3 inputs \(position, velocity, acceleration\)"):
        LSSVMInverseFF(fit_lssvm(x[:, :2], x[:, 0], 100.0, 0.8), dt, span, acceleration=True)


def test_lssvm_play_feedforward_adds_the_play_states_of_the_reference():
    """lssvm_play: inputs (y_d, y_d' over T_v, y_d - P_r[y_d] per threshold) at mid-interval,
    P_r the play (2.4) from 0; the plays here come from the physics core's operator on the
    closed-form mid-interval sine (reversals every half period)."""
    rng = np.random.default_rng(3)
    x = rng.uniform(-1.0, 1.0, (80, 4))
    m = fit_lssvm(x, np.sin(x @ np.array([1.0, 0.5, 2.0, -1.5])), 100.0, 0.8)
    dt, lag, rs = 0.02, 4, (0.1, 0.35)
    spec = {"type": "lssvm_play", "velocity_interval": lag * dt, "play_thresholds": list(rs)}
    ff = make_feedforward({**spec, "lssvm": m.to_mapping()}, SimpleNamespace(sample_time=dt))
    w, a = 3.0, 0.8
    k = np.arange(120)
    r = a * np.sin(w * k * dt)
    mid = a * (np.sin(w * k * dt) + np.sin(w * (k + 1) * dt)) / 2.0
    states = [mid[:119] - play_operator(mid[:119], rr, 0.0) for rr in rs]
    assert np.ptp(states[0]) == pytest.approx(0.2, abs=1e-9)  # the small play reverses
    out = []
    for i in range(119):
        out.append(ff.peek(r[i], r[i + 1]))
        ff.commit()
    for i in range(lag, 119):
        vel = (mid[i] - mid[i - lag]) / (lag * dt)
        want = m.predict_one((mid[i], vel, states[0][i], states[1][i]))
        assert out[i] == pytest.approx(want, abs=1e-12)
    with pytest.raises(ConfigError, match="play_thresholds"):
        make_feedforward({**spec, "play_thresholds": [], "lssvm": m.to_mapping()}, MODEL)
    with pytest.raises(ConfigError, match=r"needs 3 inputs .*got 4"):
        LSSVMInverseFF(m, dt, lag * dt, rs[:1])


def test_lssvm_h_feedforward_is_3_7_on_its_own_recursive_histories():
    """(3.7) re-implemented: u_k = (y_d'' + a1 y_d' + a0 y_d - h_k)/b0, h_k = f(u, h lags)."""
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, (30, 3))
    model = fit_lssvm(x, np.sin(x @ np.array([1.0, -0.5, 0.3])), 100.0, 1.0)
    a1, a0, b0 = 250.0, 6.9e6, 69.0
    ff = LSSVMHysteresisFF(model, HysteresisRegressor(2, 1), a1, a0, b0, T)
    r = _ref(60)
    u = _run_ff(ff, r)
    us, hs = [0.0, 0.0], [0.0]
    for k in range(len(r) - 1):
        h = model.predict_one([us[-1], us[-2], hs[-1]])
        ym = 0.5 * (r[k] + r[k + 1])
        dr = (r[k + 1] - r[k]) / T
        ddr = 0.0 if k == 0 else (r[k + 1] - 2 * r[k] + r[k - 1]) / T**2
        us.append((ddr + a1 * dr + a0 * ym - h) / b0)
        hs.append(h)
    np.testing.assert_allclose(u, us[2:], rtol=1e-12, atol=1e-12)


def test_factory_builds_ff_and_any_law_with_a_feedforward():
    spec = {"type": "bouc_wen", "alpha": 0.35, "beta": 0.4, "gamma": 0.15, "gain": 1.2e-5}
    assert isinstance(make_controller("ff", MODEL, {"feedforward": spec}), FeedforwardOnly)
    c = make_controller("pid", MODEL, {"ki": 1000.0, "feedforward": spec})
    assert isinstance(c, FeedforwardFeedback)
    assert c.kind.value == "pid"
    lin = make_controller("ff", MODEL, {"blend_time": 0.0})  # no model: inverse linear G
    lin.reset(0.0, 0.0)
    lin.update(2e-6, 0.0, 2e-6)
    assert lin.update(2e-6, 0.0, 2e-6).u == pytest.approx(2e-6 / MODEL.dc_gain, rel=1e-6)
    with pytest.raises(ConfigError):
        make_controller("pid", MODEL, {"feedforward": {"type": "nope"}})


def test_switch_to_feedforward_has_no_jump_and_ff_plus_fb_adds_the_parts():
    spec = {"type": "bouc_wen", "alpha": 0.35, "beta": 0.4, "gamma": 0.15, "gain": 1.2e-5}
    pid = make_controller("pid", MODEL, {"ki": 2000.0})
    r = _ref(400)
    y = 0.9 * r
    for k in range(200):
        pid.update(r[k], y[k], r[k + 1])
    u_last = pid.u_last
    for name in ("ff", "pid"):
        new = make_controller(
            name,
            MODEL,
            {"ki": 2000.0, "feedforward": spec} if name == "pid" else {"feedforward": spec},
        )
        switch_controller(pid, new, y[200])
        o = new.update(r[200], y[200], r[201])
        assert abs(o.u - u_last) < 0.02  # continues from the last command
    # FF + FB = u_ff + the feedback's own increments
    c = make_controller("pid", MODEL, {"ki": 2000.0, "feedforward": spec})
    ff = BoucWenFF(BoucWen(0.35, 0.4, 0.15), 1.2e-5, T)
    c.reset(0.0, 0.0)
    fb_u, prev_ff = 0.0, None
    for k in range(1, 100):
        o = c.update(r[k], y[k], r[k + 1])
        uff = ff.peek(r[k], r[k + 1])
        ff.commit()
        if prev_ff is None:
            fb_u = 0.0 - uff  # first sample: the feedback part takes the difference
        fb_u += 2000.0 * (r[k] - y[k])
        prev_ff = uff
        assert o.u == pytest.approx(min(max(uff + fb_u, 0.0), 8.0), abs=1e-9)


def test_feedforward_on_a_delayed_model_runs_inside_the_delay_compensator():
    from piezo_ros.control.delay import DelayCompensated

    delayed = MODEL.replace(delay_steps=2)
    spec = {"type": "bouc_wen", "alpha": 0.35, "beta": 0.4, "gamma": 0.15, "gain": 1.2e-5}
    for name in ("ff", "pid"):
        c = make_controller(name, delayed, {"feedforward": spec})
        assert isinstance(c, DelayCompensated)
        c.reset(0.0, 0.0)
        r = _ref(50)
        outs = [c.update(r[k], 0.0, r[k + 1]).u for k in range(49)]
        assert np.all(np.isfinite(outs))
