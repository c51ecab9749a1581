"""Closed loop on the physics core's Plant: the book's trajectories, hysteresis, chattering,
bumpless switching, NaN references and anti-windup.  Bounds come from the book's numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from piezo_ros.bench.control import hysteresis_case, run_case
from piezo_ros.control import (
    ControllerKind,
    book_sine,
    load_controller_config,
    make_controller,
    rmse,
    total_variation,
)
from piezo_ros.control._base import ControllerBase
from piezo_ros.control.closed_loop import run_closed_loop
from piezo_ros.control.references import table
from piezo_ros.physics import Plant, load_preset

from conftest import CONFIG

CH4 = CONFIG / "controller_ch4.yaml"
SM = {"dsmc", "iodsmc", "mpoidsmc", "oidsmc", "mpdtsmc", "dtsmc", "dsmpc"}


@pytest.fixture(scope="module")
def cases():
    return {
        name: run_case(CONFIG / name)
        for name in (
            "controller_ch4.yaml",
            "controller_ch5.yaml",
            "controller_ch6.yaml",
            "controller_ch7.yaml",
        )
    }


@pytest.fixture(scope="module")
def ch4():
    model, gains = load_controller_config(CH4)
    return load_preset("ch4_stage"), model, gains


@pytest.mark.parametrize(
    "name",
    ["controller_ch4.yaml", "controller_ch5.yaml", "controller_ch6.yaml", "controller_ch7.yaml"],
)
def test_errors_within_twice_the_book_and_beat_pid_by_its_factor(cases, name):
    rows = {r["controller"]: r for r in cases[name]}
    pid = rows["pid"]
    book_sm = [r["book_rmse_m"] for k, r in rows.items() if k != "pid" and r["book_rmse_m"]]
    # ch. 6: PID 0.319 vs DSMC 0.049 um -> 6.5; ch. 7: PID 5.882 vs IODSMC 0.802 um -> 7.33;
    # elsewhere the book has no PID
    factor = pid["book_rmse_m"] / max(book_sm) if pid["book_rmse_m"] else 1.0
    for k, r in rows.items():
        if k not in SM:
            continue
        assert np.isfinite(r["rmse_m"]) and r["_saturated"] == 0, k
        assert pid["rmse_m"] / r["rmse_m"] >= factor, (k, pid["rmse_m"], r["rmse_m"])
        if r["book_rmse_m"]:
            assert r["rmse_m"] <= 2.0 * r["book_rmse_m"], (k, r["rmse_m"])
        if r["_book_ppe_m"]:
            assert r["_ppe_m"] <= 2.0 * r["_book_ppe_m"], (k, r["_ppe_m"])


def test_ch7_pid_baseline_is_near_the_books(cases):
    """The PID chosen by the book's step criterion lands near the book's 5.882 um RMSE."""
    pid = next(r for r in cases["controller_ch7.yaml"] if r["controller"] == "pid")
    assert 0.5 * 5.882e-6 < pid["rmse_m"] < 2.0 * 5.882e-6


def test_mpoidsmc_improves_on_oidsmc_as_in_the_book(cases):
    """ch. 5: MPOIDSMC RMS 0.0288 um vs OIDSMC 0.0731 um (-60 %): at least a -40 % reduction."""
    rows = {r["controller"]: r for r in cases["controller_ch5.yaml"]}
    assert rows["mpoidsmc"]["rmse_m"] < 0.6 * rows["oidsmc"]["rmse_m"]


def test_closed_loop_hysteresis_under_one_percent():
    """ch. 4: 14.4 % open loop -> 0.56 % closed loop (MPDTSMC, 0.5 Hz sine within reach)."""
    h = hysteresis_case(quick=True)
    assert h["open_loop_width"] == pytest.approx(0.144, abs=0.01)
    assert h["closed_loop_saturated_samples"] == 0  # tracking, not sitting on a limit
    assert h["closed_loop_rmse_m"] < 0.01 * h["closed_loop_range_m"]
    assert h["closed_loop_width"] < 0.01


def test_model_predictive_variants_chatter_less_than_plain_dsmc(ch4):
    """Total variation of the command on the ch. 4 trajectory (same plant, noise, reference)."""
    desc, model, gains = ch4
    ref = book_sine(20e-6, 2.0)
    tv = {}
    for name, kind, params in [
        ("dsmc", "dsmc", gains["dsmc"]),
        ("mpdtsmc", "mpdtsmc", gains["mpdtsmc"]),
        ("mpoidsmc", "mpoidsmc", gains["mpoidsmc"]),
        # the book's DTSMC with delta = 1e6 um-units (= 1 SI): "slight oscillations" (Fig. 4.4)
        ("dtsmc_thin", "mpdtsmc", {**gains["mpdtsmc"], "predictive": False, "delta": 1.0}),
    ]:
        res = run_closed_loop(Plant(desc, seed=1), make_controller(kind, model, params), ref, 2.0)
        tv[name] = total_variation(res.u[500:])
    assert tv["mpdtsmc"] < tv["dsmc"]
    assert tv["mpoidsmc"] < tv["dsmc"]
    assert tv["mpdtsmc"] < 0.5 * tv["dtsmc_thin"]


@pytest.mark.parametrize("new", ["pid", "dsmc", "mpoidsmc", "mpdtsmc", "dsmpc"])
def test_switching_algorithm_mid_run_gives_no_jump(ch4, new):
    """IODSMC for 1 s, then ``new``: |du| at the switch <= the largest |du| of the 50 samples
    on either side (the command continues from the last applied value)."""
    desc, model, gains = ch4
    ref = book_sine(20e-6, 2.0)
    old = make_controller("iodsmc", model, gains["iodsmc"])
    res = run_closed_loop(
        Plant(desc, seed=2), old, ref, 1.5, switch=(1.0, make_controller(new, model, gains[new]))
    )
    k = round(1.0 / desc.sample_time)
    du = np.abs(np.diff(res.u))
    at_switch = du[k - 1]  # u_k - u_{k-1}
    nearby = np.concatenate([du[k - 51 : k - 1], du[k : k + 50]])
    assert at_switch <= nearby.max()
    assert rmse(res.error[k + 200 :]) < 1e-6  # and the new controller tracks


@pytest.mark.parametrize("kind", ["pid", "dsmc", "iodsmc", "mpoidsmc", "mpdtsmc", "dsmpc"])
def test_nan_reference_holds_command_and_flags(ch4, kind):
    desc, model, gains = ch4
    k_bad = set(range(1000, 1010))
    res = run_closed_loop(
        Plant(desc, seed=3),
        make_controller(kind, model, gains[kind]),
        book_sine(20e-6, 2.0),
        1.0,
        reference_override=lambda k, r: math.nan if k in k_bad else r,
    )
    assert res.holding[999] == 0 and all(res.holding[k] == 1 for k in k_bad)
    np.testing.assert_array_equal(res.u[1000:1010], res.u[999])
    assert res.holding[1010] == 0
    assert abs(res.u[1010] - res.u[1009]) < 0.5  # resumes without a kick
    assert rmse(res.error_true[1200:]) < 1e-6


WINDUP_REF = table(
    [0.0, 0.1, 0.1001, 0.4, 0.4001, 1.0], [10e-6, 10e-6, 80e-6, 80e-6, 45e-6, 45e-6]
)  # 80 um is out of reach


def _recovery(desc, model, kind, params):
    res = run_closed_loop(
        Plant(desc, seed=1), make_controller(kind, model, params), WINDUP_REF, 1.0
    )
    k0 = round(0.4001 / desc.sample_time) + 1
    assert res.saturated[k0 - 100 : k0].sum() > 50  # the episode really saturated
    inside = np.flatnonzero(res.saturated[k0:] == 0)
    leave = int(inside[0]) if inside.size else 10**6
    late = np.abs(res.position_true[k0 + 400 :] - 45e-6).max()
    return leave, late


@pytest.mark.parametrize("kind", ["pid", "dsmc", "iodsmc", "mpoidsmc", "mpdtsmc", "dsmpc"])
def test_anti_windup_recovers_after_saturation(ch4, kind):
    """0.3 s against the 10 V limit, then 45 um: off the limit within 3 samples, and within
    5 % of the 7 um final step 200 ms later."""
    desc, model, gains = ch4
    leave, late = _recovery(desc, model, kind, gains[kind])
    assert leave <= 3
    assert late < 0.05 * 7e-6


def test_without_conditional_integration_iodsmc_winds_up(ch4, monkeypatch):
    """The same episode with the anti-windup switched off keeps IODSMC on the limit."""
    desc, model, gains = ch4
    monkeypatch.setattr(ControllerBase, "_integrate_allowed", lambda self, push: True)
    leave, _ = _recovery(desc, model, "iodsmc", gains["iodsmc"])
    assert leave > 3


def test_every_kind_runs_on_the_ch7_plant_with_delay():
    """ch7 has a pipeline delay: the Smith-predicted law keeps every kind stable at 2 kHz."""
    import dataclasses

    model, gains = load_controller_config(CONFIG / "controller_ch7.yaml")
    desc = dataclasses.replace(load_preset("ch7_stage"), sample_time=5e-4)
    assert model.delay_steps == 1
    for kind in ("pid", "dsmc", "iodsmc", "mpoidsmc", "dsmpc"):
        res = run_closed_loop(
            Plant(desc, seed=1),
            make_controller(kind, model, gains[kind]),
            book_sine(40e-6, 5.0),
            0.5,
        )
        assert res.saturated.sum() == 0, kind
        assert rmse(res.error[400:]) < 8e-6, kind
    assert ControllerKind.parse("iodsmc") is ControllerKind.IODSMC


def test_loop_width_metric_agrees_with_the_physics_metric():
    """Two implementations of h/H on the open-loop ch. 4 loop (0.5 Hz, 0-10 V)."""
    from piezo_ros.control import hysteresis_width
    from piezo_ros.physics import hysteresis_loop_width

    desc = load_preset("ch4_stage")
    t = np.arange(8000) * desc.sample_time
    u = 5.0 - 5.0 * np.cos(np.pi * t)
    y = Plant(desc, seed=0).simulate(u).position_true
    assert hysteresis_width(u[4000:], y[4000:]) == pytest.approx(
        hysteresis_loop_width(u[4000:], y[4000:]), rel=0.03
    )
