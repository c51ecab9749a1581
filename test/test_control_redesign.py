"""Controller design from a plant description (control.redesign, control.creep, the CLI)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from piezo_ros.cli.ident import main as ident_main
from piezo_ros.control import load_controller_config, make_controller, rmse
from piezo_ros.control.closed_loop import run_closed_loop
from piezo_ros.control.redesign import (
    controller_model_for,
    design_controller,
    design_parameters,
    feedforward_spec,
    split_plant,
)
from piezo_ros.physics import (
    Creep,
    Delay,
    Plant,
    Sensor,
    load_preset,
    plant_from_mapping,
    plant_to_mapping,
)


def _linear_ch4() -> object:
    return dataclasses.replace(load_preset("ch4_stage"), hysteresis=None)


def _smooth_step(level: float, t0: float = 0.02, rise: float = 0.02):
    def ref(t: np.ndarray) -> np.ndarray:
        x = np.clip((np.asarray(t, dtype=float) - t0) / rise, 0.0, 1.0)
        return level * (0.5 - 0.5 * np.cos(np.pi * x))

    return ref


def test_split_recovers_physics_creep_in_command_volts() -> None:
    base = _linear_ch4()
    desc = dataclasses.replace(
        base,
        creep=Creep(gains=(3e-8, 1e-8), time_constants=(0.4, 0.05)),
        sensor=dataclasses.replace(base.sensor, gain=1.1),
    )
    sp = split_plant(desc)
    # per command volt: x amplifier gain 10 x sensor gain 1.1
    got = dict(zip(np.round(sp.creep_time_constants, 9), sp.creep_gains, strict=True))
    assert got[0.4] == pytest.approx(3e-8 * 11.0, rel=1e-9)
    assert got[0.05] == pytest.approx(1e-8 * 11.0, rel=1e-9)
    num2, den2 = sp.second_order
    assert den2 == pytest.approx((1.0, 183.7, 1.076e7), rel=1e-9)
    assert num2[0] / den2[2] == pytest.approx(5.876 / 1.076e7 * 11.0, rel=1e-9)  # (4.76) x 1.1


def test_split_finds_creep_folded_into_the_transfer_function() -> None:
    """The diagnosis may write creep as a slow pole of the dynamics; the split is the same."""
    k, tau = 4e-8, 0.3
    g_num, g_den = [5.876], [1.0, 183.7, 1.076e7]
    # G + k/(tau s + 1) over a common denominator (per actuator volt)
    num = np.polyadd(np.polymul(g_num, [tau, 1.0]), np.polymul([k], g_den))
    den = np.polymul(g_den, [tau, 1.0])
    m = plant_to_mapping(_linear_ch4())
    m["dynamics"] = {"num": [float(v) for v in num], "den": [float(v) for v in den]}
    sp = split_plant(plant_from_mapping(m))
    assert sp.creep_time_constants == pytest.approx((tau,), rel=1e-6)
    assert sp.creep_gains == pytest.approx((k * 10.0,), rel=1e-6)
    assert sp.second_order[0][0] / sp.second_order[1][2] == pytest.approx(58.76 / 1.076e7, rel=1e-6)


def test_creep_feedforward_removes_the_creep_overshoot() -> None:
    """FF alone on a creeping stage: without the creep terms the static error is k / D of the
    set-point (closed form); with them it vanishes."""
    base = _linear_ch4()
    k = 6e-8  # per actuator volt, ~11 % of the 5.461e-7 fast gain
    real = dataclasses.replace(
        base,
        creep=Creep(gains=(k,), time_constants=(0.05,)),
        sensor=Sensor(),  # noise-free: the error is the law's
    )
    level = 20e-6
    ref = _smooth_step(level)
    errs = {}
    for name, design_on in (("fast only", dataclasses.replace(real, creep=None)), ("with", real)):
        c, _, _ = design_controller(design_on, "ff")
        res = run_closed_loop(Plant(real), c, ref, 0.6)
        errs[name] = float(np.mean(res.error_true[-200:]))
    assert errs["fast only"] == pytest.approx(level * k / 5.461e-7, rel=0.02)
    assert abs(errs["with"]) < 1e-3 * abs(errs["fast only"])


def test_bouc_wen_feedforward_is_in_command_volts() -> None:
    """The physics loop acts on actuator volts (x 10); the feed-forward must invert it exactly."""
    real = dataclasses.replace(load_preset("ch4_stage"), sensor=Sensor())
    spec = feedforward_spec(real, controller_model_for(real))
    assert (spec["beta"], spec["gamma"]) == pytest.approx((0.3, 0.1))  # 0.03, 0.01 x 10
    c, _, _ = design_controller(real, "ff")
    t_ref = 0.5 * 20e-6
    res = run_closed_loop(
        Plant(real),
        c,
        lambda t: t_ref * (1 - np.cos(2 * np.pi * 2.0 * np.asarray(t, dtype=float))),
        1.0,
    )
    # loop half-width of the uncompensated stage is ~14 % of 20 um (~2.8 um)
    assert rmse(res.error_true[200:]) < 20e-9


def test_redesign_on_the_true_plant_beats_the_nominal_design_with_a_delay() -> None:
    nominal = _linear_ch4()
    real = dataclasses.replace(nominal, delay=Delay(time=3 * nominal.sample_time))
    ref = _smooth_step(10e-6, rise=0.05)
    out = []
    for d in (nominal, real):
        c, model, _ = design_controller(d, "pid")
        out.append(rmse(run_closed_loop(Plant(real, seed=2), c, ref, 0.5).error_true[100:]))
    assert model.delay_steps == 3
    assert out[1] < 0.3 * out[0]


def test_design_refuses_a_multi_input_plant() -> None:
    from piezo_ros.errors import ConfigError

    class TwoInputs:
        name = "two"
        inputs = ((), ())

    with pytest.raises(ConfigError, match="several inputs"):
        split_plant(TwoInputs())


def test_cli_writes_a_config_the_controller_node_reads(tmp_path: Path, capsys) -> None:
    out = tmp_path / "controller.yaml"
    real = dataclasses.replace(
        load_preset("ch4_stage"), creep=Creep(gains=(2e-8,), time_constants=(0.2,))
    )
    from piezo_ros.physics import save_plant

    plant = tmp_path / "patched.yaml"
    save_plant(real, plant)
    assert ident_main(["redesign", "--plant", str(plant), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "creep 0.2 um/V @ 0.2 s" in text
    model, gains = load_controller_config(out)
    want = design_parameters(real, "pid")
    assert gains["pid"]["feedforward"]["creep"]["gains"] == pytest.approx(
        want["feedforward"]["creep"]["gains"]
    )
    assert gains["pid"]["ki"] == pytest.approx(want["ki"])
    assert model.dc_gain == pytest.approx(5.461e-6, rel=1e-3)
    ctrl = make_controller("pid", model, gains["pid"])
    assert math.isfinite(ctrl.update(0.0, 0.0, 1e-7).u)
