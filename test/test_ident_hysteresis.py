"""Identification of the hysteresis models (ch. 2-3) from recordings of known plants."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from piezo_ros.control.feedforward import make_feedforward
from piezo_ros.errors import ModelError
from piezo_ros.ident.hysteresis import (
    first_reversal,
    fit_bouc_wen,
    fit_lssvm_inverse,
    fit_mpi,
    floor_command,
    hysteresis_target,
    midpoints,
    prefilter,
    simulate_bouc_wen,
)
from piezo_ros.physics import Plant, plant_from_mapping
from piezo_ros.physics.hysteresis import play_operator

DT = 5e-4
WN = 2 * np.pi * 400.0


def _plant(hysteresis: dict, mode: tuple[float, float] = (400.0, 0.1)) -> Plant:
    """The test plant: ``hysteresis``, one mode (natural frequency [Hz], damping ratio)."""
    desc = plant_from_mapping(
        {
            "name": "ident-test",
            "sample_time": DT,
            "amplifier": {"gain": 1.0, "v_min": -200.0, "v_max": 200.0},
            "hysteresis": hysteresis,
            "dynamics": {
                "modes": [{"dc_gain": 1e-6, "natural_frequency": mode[0], "damping_ratio": mode[1]}]
            },
            "sensor": {"noise_std": 0.0},
        }
    )
    return Plant(desc)


def _bouc_wen_response(u: np.ndarray, alpha: float) -> np.ndarray:
    """True position of the test plant with a Bouc-Wen loop (beta 0.03, gamma 0.01) for u."""
    hyst = {"type": "bouc_wen", "alpha": alpha, "beta": 0.03, "gamma": 0.01}
    return _plant(hyst).simulate(u).position_true


def _excitation(n: int = 8000, scale: float = 100.0) -> np.ndarray:
    t = np.arange(n) * DT
    env = 0.55 + 0.45 * np.sin(2 * np.pi * 0.3 * t)
    return 0.5 * scale * env * (1 - np.cos(2 * np.pi * 1.5 * t))


def test_bouc_wen_fit_recovers_the_plant_parameters():
    u = _excitation()
    y = _bouc_wen_response(u, 0.3)
    fit = fit_bouc_wen(u, y, DT, a1=2 * 0.1 * WN, a0=WN * WN)
    assert fit.rmse < 1e-4 * np.ptp(y)
    assert fit.hysteresis.alpha == pytest.approx(0.3, rel=1e-3)
    assert fit.hysteresis.beta == pytest.approx(0.03, rel=1e-3)
    assert fit.hysteresis.gamma == pytest.approx(0.01, rel=1e-2)
    assert fit.gain == pytest.approx(1e-6, rel=1e-4)
    # the fitted forward model is the plant's (second, vectorised implementation)
    sim = simulate_bouc_wen(
        u,
        DT,
        fit.gain,
        fit.hysteresis.alpha,
        fit.hysteresis.beta,
        fit.hysteresis.gamma,
        fit.a1,
        fit.a0,
    )
    assert np.max(np.abs(sim - y)) < 1e-3 * np.ptp(y)


def test_bouc_wen_fit_with_identify_dynamics_recovers_the_mode_from_a_wrong_start():
    """ch. 2's seven parameters: started from a wrong second-order model (8 Hz, zeta 0.5),
    the joint fit finds the plant's 5 Hz, zeta 0.3 mode and its loop (the plant's own
    ZOH simulation is the reference); the fixed-dynamics fit from that start cannot."""
    wn = 2 * np.pi * 5.0
    hyst = {"type": "bouc_wen", "alpha": 0.3, "beta": 0.03, "gamma": 0.01}
    u = _excitation(n=4000)
    y = _plant(hyst, (5.0, 0.3)).simulate(u).position_true
    w0 = 2 * np.pi * 8.0
    fixed = fit_bouc_wen(u, y, DT, a1=2 * 0.5 * w0, a0=w0 * w0, starts=2)
    fit = fit_bouc_wen(u, y, DT, a1=2 * 0.5 * w0, a0=w0 * w0, starts=2, identify_dynamics=True)
    assert fixed.rmse > 1e-3 * np.ptp(y)
    assert fit.rmse < 1e-4 * np.ptp(y)
    assert fit.a0 == pytest.approx(wn * wn, rel=1e-3)
    assert fit.a1 == pytest.approx(2 * 0.3 * wn, rel=1e-3)
    assert fit.hysteresis.alpha == pytest.approx(0.3, rel=1e-3)
    assert fit.gain == pytest.approx(1e-6, rel=1e-3)
    spec = fit.to_mapping()
    assert (spec["a1"], spec["a0"]) == (fit.a1, fit.a0)


def test_mpi_fit_generalises_on_a_pi_plant_to_a_new_input():
    hyst = {
        "type": "modified_pi",
        "thresholds": [0.0, 10.0, 25.0, 45.0],
        "weights": [0.6, 0.2, 0.15, 0.1],
        "dz_thresholds": [0.0, 40.0],
        "dz_weights": [1.0, 0.3],
    }
    u = _excitation()
    y = _plant(hyst).simulate(u).position_true
    model = fit_mpi(u, y)
    t = np.arange(6000) * DT
    u2 = 45.0 * (1 - np.cos(2 * np.pi * 0.8 * t)) * (0.7 + 0.3 * np.cos(2 * np.pi * 0.2 * t))
    y2 = _plant(hyst).simulate(u2).position_true
    z = model.apply(u2[:-1])
    ym = 0.5 * (y2[:-1] + y2[1:])
    rel = np.sqrt(np.mean((z - ym) ** 2)) / np.ptp(y2)
    assert rel < 0.01
    # the identified operator must invert analytically (positive cumulative slopes)
    inv = model.inverse()
    np.testing.assert_allclose(model.apply(inv.apply(ym)), ym, atol=1e-9 * np.ptp(ym))


def test_inverse_lssvm_maps_position_and_velocity_back_to_the_command():
    u = _excitation(6000)
    y = _bouc_wen_response(u, 0.3)
    model, info = fit_lssvm_inverse(u, y, DT, gammas=(1e3, 1e5), sigmas=(0.1, 0.3))
    # 6000 samples, at most 500 kept: every 12th, so (2.41) runs over 12 samples (default:
    # the book's one training spacing)
    assert info["velocity_interval"] == pytest.approx(12 * DT, rel=1e-12)
    ym = midpoints(y, DT)[0]
    vel = (ym[12:] - ym[:-12]) / (12 * DT)  # (2.41) at the training spacing, every sample
    pred = model.predict(np.column_stack([ym[12:], vel]))
    # it trains from the first reversal (the command's first peak, 0.35 s: 1.5 Hz under a
    # rising envelope) and maps the loops after it, not the initial loading curve before it
    k_peak = int(np.argmax(u[: round(0.6 / DT)]))
    assert info["train_start"] == pytest.approx(k_peak * DT, abs=12 * DT)
    k0 = k_peak - 12
    assert np.sqrt(np.mean((pred[k0:] - u[12:-1][k0:]) ** 2)) < 0.02 * np.ptp(u)
    assert info["loo_rmse"] < 0.02 * np.ptp(u)


def _brute_force_loo(x: np.ndarray, t: np.ndarray, gamma: float, sigma: float) -> float:
    """LOO RMSE by refitting (2.27) N times without each sample (full-set min-max scaling)."""
    lo, span = x.min(axis=0), np.ptp(x, axis=0)
    xn = (x - lo) / span
    tn = (t - t.min()) / np.ptp(t)
    n = t.size
    res = np.empty(n)
    for i in range(n):
        keep = np.arange(n) != i
        xk = xn[keep]
        d2 = ((xk[:, None, :] - xk[None, :, :]) ** 2).sum(axis=2)
        c = np.zeros((n, n))
        c[0, 1:] = c[1:, 0] = 1.0
        c[1:, 1:] = np.exp(-d2 / sigma**2) + np.eye(n - 1) / gamma
        sol = np.linalg.solve(c, np.concatenate(([0.0], tn[keep])))
        k_i = np.exp(-((xk - xn[i]) ** 2).sum(axis=1) / sigma**2)
        res[i] = tn[i] - (k_i @ sol[1:] + sol[0])
    return float(np.sqrt(np.mean(res * res)) * np.ptp(t))


def test_inverse_lssvm_velocity_interval_is_the_brute_force_leave_one_out_choice():
    # hysteresis behind a 400 Hz mode: the (2.41) interval changes what (y, y') tell apart
    u = _excitation(4000)
    y = _bouc_wen_response(u, 0.4)
    steps, grid = (1, 2, 4), {"gammas": (1e2, 1e4), "sigmas": (0.2, 0.5)}
    kw = {"n_max": 80, "velocity_steps": steps, "skip_virgin": False, "folds": None}
    _, info = fit_lssvm_inverse(u, y, DT, **kw, **grid)
    # independent construction of the training set: 4000 samples, every 50th kept, the
    # first ones dropped so that every candidate has its 4 spacings of history
    ym = midpoints(prefilter(y, DT), DT)[0]
    idx = np.arange(4 * 50, ym.size, 50)
    scores = {}
    for j in steps:
        x = np.column_stack([ym[idx], (ym[idx] - ym[idx - 50 * j]) / (50 * j * DT)])
        scores[j] = min(
            _brute_force_loo(x, u[idx], g, s) for g in grid["gammas"] for s in grid["sigmas"]
        )
    best = min(scores, key=scores.__getitem__)
    assert sorted(scores.values())[1] > 1.01 * scores[best]  # a clear choice, not a tie
    assert info["velocity_interval"] == pytest.approx(best * 50 * DT, rel=1e-12)
    assert info["loo_rmse"] == pytest.approx(scores[best], rel=1e-7)
    for j in steps:
        assert info["velocity_loo"][j * 50 * DT] == pytest.approx(scores[j], rel=1e-7)


def test_hysteresis_target_vanishes_for_a_linear_plant():
    """(3.6) with the plant's own G(s): h = y'' + a1 y' + a0 y - b0 u ~ 0 without hysteresis."""
    a1, a0 = 2 * 0.1 * WN, WN * WN
    u = _excitation(4000)
    y = (
        _plant({"type": "bouc_wen", "alpha": 0.0, "beta": 0.01, "gamma": 0.0})
        .simulate(u)
        .position_true
    )
    h = hysteresis_target(u, y, DT, a1, a0, 1e-6 * a0, cutoff=None)
    assert np.max(np.abs(h[5:-5])) < 2e-3 * a0 * np.ptp(y)


def test_piezo_ident_hysteresis_writes_a_feedforward_the_factory_loads(tmp_path, capsys):
    from piezo_ros.cli.ident import main
    from piezo_ros.control import ControllerModel, make_controller, save_controller_model

    u = _excitation(3000)
    plant = _plant({"type": "bouc_wen", "alpha": 0.3, "beta": 0.03, "gamma": 0.01})
    y = plant.simulate(u).position_true
    t = np.arange(u.size) * DT
    csv = tmp_path / "rec.csv"
    csv.write_text(
        "t,command,position\n"
        + "\n".join(f"{a:.17g},{b:.17g},{c:.17g}" for a, b, c in zip(t, u, y, strict=True))
        + "\n"
    )
    cm = tmp_path / "model.yaml"
    model = ControllerModel.from_plant(plant.desc)
    save_controller_model(model, cm)
    out = tmp_path / "ff.yaml"
    rc = main(
        [
            "hysteresis",
            str(csv),
            "--model",
            "bouc_wen",
            "--controller-model",
            str(cm),
            "-o",
            str(out),
        ]
    )
    assert rc == 0
    fixed_text = capsys.readouterr().out
    assert "alpha = 0.3" in fixed_text
    # the seven-parameter fit starts from G(s) and can only lower the fit error; its file
    # carries the identified dynamics, which the feed-forward then uses
    joint = tmp_path / "ff_joint.yaml"
    base = ["hysteresis", str(csv), "--model", "bouc_wen", "--identify-dynamics"]
    assert main([*base, "--controller-model", str(cm), "-o", str(joint)]) == 0
    joint_text = capsys.readouterr().out
    assert "(identified)" in joint_text
    rmse = [float(t.split("RMSE ")[1].split(" um")[0]) for t in (fixed_text, joint_text)]
    assert rmse[1] <= rmse[0] * (1.0 + 1e-6)
    spec = yaml.safe_load(joint.read_text())
    fixed = yaml.safe_load(out.read_text())
    assert spec["dynamic"] is True and spec["a0"] > 0.0 and spec["a1"] > 0.0
    assert (spec["a1"], spec["a0"]) != (fixed["a1"], fixed["a0"])  # fitted, not copied
    assert main(base) == 1  # no G(s) to start from
    ctrl = make_controller("pid", model, {"ki": 1e3, "feedforward": {"file": str(out)}})
    ctrl.reset(0.0, 0.0)
    assert np.isfinite(ctrl.update(1e-6, 0.0, 1e-6).u)
    assert main(["hysteresis", str(csv), "--model", "lssvm_h"]) == 1  # needs the G(s)
    # the inverse LSSVM file carries the (2.41) interval it was trained with: 3000 samples,
    # at most 500 kept, every 6th; here over two of those spacings
    inv = tmp_path / "inv.yaml"
    args = ["hysteresis", str(csv), "--model", "lssvm_inverse", "-o", str(inv)]
    capsys.readouterr()
    assert main([*args, "--velocity-steps", "2"]) == 0
    spec = yaml.safe_load(inv.read_text())
    assert spec["velocity_interval"] == pytest.approx(12 * DT, rel=1e-12)
    assert "velocity interval 6 ms" in capsys.readouterr().out
    assert main([*args, "--velocity-steps", "0"]) == 1
    assert main([*args, "--velocity-steps", "x"]) == 1
    # with play fractions the file is an lssvm_play whose thresholds scale the largest position
    assert main([*args, "--play-fractions", "0.1,0.3"]) == 0
    spec = yaml.safe_load(inv.read_text())
    assert spec["type"] == "lssvm_play"
    np.testing.assert_allclose(spec["play_thresholds"], [0.1 * y.max(), 0.3 * y.max()], rtol=1e-2)
    ctrl = make_controller("ff", model, {"feedforward": {"file": str(inv)}})
    ctrl.reset(0.0, 0.0)
    assert np.isfinite(ctrl.update(1e-6, 0.0, 1e-6).u)
    assert main([*args, "--play-fractions", "1.5"]) == 1


def _turning_points(points: list[float], half_period: float, n: int) -> np.ndarray:
    """Raised-cosine half swings between consecutive turning points [V], then held."""
    t = np.arange(n) * DT
    seg = np.minimum((t / half_period).astype(int), len(points) - 2)
    frac = np.clip(t / half_period - seg, 0.0, 1.0)
    a, b = np.asarray(points)[seg], np.asarray(points)[seg + 1]
    return a + (b - a) * 0.5 * (1.0 - np.cos(np.pi * frac))


def test_inverse_lssvm_with_play_states_follows_a_pi_plant_through_new_reversals():
    """A PI plant y = 0.6 u + 0.4 P_20[u] (through the test plant's mode) has the exact
    inverse u = w0* y + w1* P_r*[y] (2.11)-(2.14), r* = 0.6 * 20 V: a function of y and one
    play state of y.  Trained on swings that turn at many levels, the memoryless (y, y')
    inverse must blend the branches through each (y, y'); with a play state of y among its
    inputs (threshold near r*) it maps a new run's position back to its command."""
    hyst = {"type": "prandtl_ishlinskii", "thresholds": [0.0, 20.0], "weights": [0.6, 0.4]}
    pts = [0, 100, 10, 85, 35, 95, 0, 60, 25, 75, 50, 100, 20, 90, 5, 70, 40, 80, 0]
    u = _turning_points([float(v) for v in pts], 0.25, 9000)
    y = _plant(hyst).simulate(u).position_true
    pts2 = [0, 70, 15, 90, 45, 65, 5, 95, 30, 80, 10, 55, 0]
    u2 = _turning_points([float(v) for v in pts2], 0.3, 7000)
    y2 = _plant(hyst).simulate(u2).position_true
    grid = {"gammas": (1e3, 1e5), "sigmas": (0.2, 0.5)}
    errs = {}
    for fracs in ((), (0.12,)):
        m, info = fit_lssvm_inverse(u, y, DT, play_fractions=fracs, **grid)
        kind = "lssvm_play" if fracs else "lssvm_inverse"
        spec = {
            "type": kind,
            "velocity_interval": info["velocity_interval"],
            "lssvm": m.to_mapping(),
        }
        if fracs:
            # threshold (2.38) on the training's largest (filtered) position
            assert info["play_thresholds"][0] == pytest.approx(0.12 * np.max(y), rel=1e-2)
            spec["play_thresholds"] = info["play_thresholds"]
        ff = make_feedforward(spec, SimpleNamespace(sample_time=DT))
        out = np.empty(y2.size - 1)
        for k in range(y2.size - 1):  # the recorded position as the reference
            out[k] = ff.peek(y2[k], y2[k + 1])
            ff.commit()
        k0 = round(0.3 / DT)
        errs[kind] = float(np.sqrt(np.mean((out[k0:] - u2[k0:-1]) ** 2)))
    assert errs["lssvm_play"] < 0.02 * np.ptp(u2)
    assert errs["lssvm_play"] < 0.3 * errs["lssvm_inverse"]


def test_first_reversal_is_the_first_turning_point_not_noise_at_rest():
    rng = np.random.default_rng(0)
    t = np.arange(3000) * DT
    # 0.2 s at rest with noise (1e-3 of the swing), then 0 -> 1 -> 0.3 -> 0.8: peak at 0.7 s
    y = np.interp(t, [0.0, 0.2, 0.7, 1.1, 1.5], [0.0, 0.0, 1.0, 0.3, 0.8])
    y_noisy = y + 1e-3 * rng.standard_normal(t.size)
    assert first_reversal(y) == round(0.7 / DT)
    assert abs(first_reversal(y_noisy) - round(0.7 / DT)) <= 40  # within the noise's plateau
    assert first_reversal(-y) == round(0.7 / DT)  # a first motion downwards
    assert first_reversal(t) == 0  # never comes back: nothing to skip
    assert first_reversal(np.zeros(10)) == 0


def test_inverse_lssvm_trains_from_the_first_reversal_where_the_virgin_curve_ends():
    """A PI plant y = 0.6 u + 0.4 P_20[u] from rest: its initial loading curve (P from 0)
    lies 8 um below the later rising branches from 0 V (P held at 20 V until u > 40 V) for
    the same (y, y'); a memoryless map cannot fit both, so leave-one-out flags them."""
    hyst = {"type": "prandtl_ishlinskii", "thresholds": [0.0, 20.0], "weights": [0.6, 0.4]}
    pts = [0, 100, 0, 80, 0, 95, 0, 60, 0, 90, 0, 70, 0, 85, 0]
    u = _turning_points([float(v) for v in pts], 0.25, 7000)
    y = _plant(hyst).simulate(u).position_true
    grid = {"gammas": (1e3, 1e5), "sigmas": (0.2, 0.5), "folds": None}  # leave-one-out
    m_all, all_info = fit_lssvm_inverse(u, y, DT, skip_virgin=False, **grid)
    m_skip, info = fit_lssvm_inverse(u, y, DT, **grid)
    spacing = all_info["velocity_interval"]  # 7000 samples, at most 500: every 14th
    assert spacing == pytest.approx(14 * DT, rel=1e-12)
    assert all_info["train_start"] == pytest.approx(spacing, rel=1e-12)
    # the first command peak at 0.25 s, seen through the 400 Hz mode (well under a spacing)
    assert info["train_start"] == pytest.approx(0.25, abs=spacing)
    # the samples before it are dropped, no others
    assert m_skip.support.shape[0] == pytest.approx(
        m_all.support.shape[0] - (0.25 / spacing - 1.0), abs=1.0
    )
    assert info["loo_rmse"] < 0.8 * all_info["loo_rmse"]


def test_floor_command_reads_the_descending_branch_not_the_rising_one():
    """A play (backlash) y = k P_r[u]: on the way down y = k (u + r), on the way up
    k (u - r), so the command where the falling branches pass y_f is y_f / k - r exactly
    (the rising crossings, y_f / k + r, must not count)."""
    k, r, y_f = 1e-6, 8.0, 30e-6
    t = np.arange(12000) * DT
    u = 50.0 + 45.0 * np.sin(2 * np.pi * 1.0 * t) * (0.8 + 0.2 * np.cos(2 * np.pi * 0.25 * t))
    y = k * play_operator(u, r, 50.0)
    assert floor_command(u, y, DT, y_f) == pytest.approx(y_f / k - r, abs=0.05)
    with pytest.raises(ModelError, match="no descending branch"):
        floor_command(u, y, DT, 2.0 * np.max(y))


def test_inverse_lssvm_acceleration_is_the_second_backward_difference_over_t_v():
    """A command that is an exact function of the filtered mid-interval position and its
    second backward difference over T_v: with ``acceleration`` the map fits it to well
    under 1 % of its range; with (y, y') alone it cannot (the curvature is not in them)."""
    t = np.arange(8000) * DT
    y = 40e-6 * (1 - np.cos(2 * np.pi * 1.0 * t)) * (0.6 + 0.4 * np.sin(2 * np.pi * 0.7 * t))
    ym = midpoints(prefilter(y, DT), DT)[0]
    lag = 16  # 7999 mid-interval samples, at most 500 kept: every 16th
    acc = np.zeros_like(ym)
    acc[2 * lag :] = (ym[2 * lag :] - 2 * ym[lag:-lag] + ym[: -2 * lag]) / (lag * DT) ** 2
    u = np.append(ym / 1e-6 + 2e4 * acc * 1e-6 / 40e-6, 0.0)
    grid = {"gammas": (1e4, 1e6), "sigmas": (0.5, 1.0)}
    m_acc, info = fit_lssvm_inverse(u, y, DT, acceleration=True, skip_virgin=False, **grid)
    m_two, _ = fit_lssvm_inverse(u, y, DT, skip_virgin=False, **grid)
    assert info["velocity_interval"] == pytest.approx(lag * DT, rel=1e-12)
    assert info["acceleration"] is True and m_acc.dim == 3 and m_two.dim == 2
    assert info["train_start"] == pytest.approx(2 * lag * DT, rel=1e-12)
    idx = np.arange(2 * lag, ym.size, lag)
    vel = (ym[idx] - ym[idx - lag]) / (lag * DT)
    err_acc = m_acc.predict(np.column_stack([ym[idx], vel, acc[idx]])) - u[idx]
    err_two = m_two.predict(np.column_stack([ym[idx], vel])) - u[idx]
    span = np.ptp(u[idx])
    assert np.sqrt(np.mean(err_acc**2)) < 0.005 * span
    assert np.sqrt(np.mean(err_two**2)) > 4 * np.sqrt(np.mean(err_acc**2))
