"""piezo-ident on closed-loop and poorly excited data: detect, identify with the reference, or
refuse (ident.trust, identify(reference=...))."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from piezo_ros.control import ControllerModel, make_controller, references
from piezo_ros.control.closed_loop import run_closed_loop
from piezo_ros.ident import identify
from piezo_ros.ident.trust import IdentificationRefused, feedback_test, suggest_multisine
from piezo_ros.physics import Plant, load_preset

# (4.76): 58.76 / (s^2 + 183.7 s + 1.076e7) m per command volt
K_CH4 = 58.76 / 1.076e7
FN_CH4 = float(np.sqrt(1.076e7) / (2 * np.pi))


def _linear_ch4():
    return dataclasses.replace(load_preset("ch4_stage"), hysteresis=None)


def _closed_loop(kind: str, ref, duration: float = 4.0):
    desc = _linear_ch4()
    model = ControllerModel.from_plant(desc)
    res = run_closed_loop(Plant(desc, seed=5), make_controller(kind, model), ref, duration)
    return res.u_applied, res.position, res.reference, desc.sample_time


def _sweep_reference():
    span = K_CH4 * 10.0
    ms = suggest_multisine(2 * FN_CH4, 0.5 * span, 0.4 * span, 5e-4, FN_CH4)
    return references.multisine(**ms["params"])


def test_feedback_test_tells_open_from_closed_loop(rng) -> None:
    desc = load_preset("ch4_stage")
    u = 4.0 + rng.normal(0.0, 1.0, 8000)
    y = Plant(desc, seed=1).simulate(u).position
    assert not feedback_test(u, y).closed_loop
    u_c, y_c, _, _ = _closed_loop("pid", references.sine(10e-6, 1.0, 20e-6))
    fb = feedback_test(u_c, y_c)
    assert fb.closed_loop
    assert fb.explained > 0.5


@pytest.mark.parametrize("kind", ["pid", "iodsmc"])
def test_reference_as_instrument_recovers_the_preset(kind: str) -> None:
    u, y, r, dt = _closed_loop(kind, _sweep_reference())
    res = identify(u, y, dt, reference=r)
    assert res.method.startswith("closed loop")
    assert res.second_order.gain == pytest.approx(K_CH4, rel=0.05)
    assert res.second_order.natural_frequency_hz == pytest.approx(FN_CH4, rel=0.02)
    lo, hi = res.valid_band_hz
    assert lo <= FN_CH4 / 5 and hi >= 1.1 * FN_CH4


def test_closed_loop_without_reference_is_refused() -> None:
    u, y, _, dt = _closed_loop("mpoidsmc", references.sine(10e-6, 1.0, 20e-6))
    with pytest.raises(IdentificationRefused, match="closed-loop data") as info:
        identify(u, y, dt)
    assert info.value.suggestion["kind"] == "multisine"


def test_a_slow_reference_is_refused_with_the_experiment_that_fixes_it() -> None:
    u, y, r, dt = _closed_loop("pid", references.sine(10e-6, 1.0, 20e-6))
    with pytest.raises(IdentificationRefused, match="poor excitation") as info:
        identify(u, y, dt, reference=r)
    freqs = info.value.suggestion["params"]["frequencies"]
    assert min(freqs) == 1.0 and max(freqs) > FN_CH4


def test_cli_refuses_and_prints_the_experiment(tmp_path, capsys) -> None:
    from piezo_ros.cli.ident import main

    u, y, r, dt = _closed_loop("pid", references.sine(10e-6, 1.0, 20e-6), duration=2.0)
    t = np.arange(u.size) * dt
    csv = tmp_path / "run.csv"
    rows = "\n".join(
        f"{a:.6f},{b:.9f},{c:.12e},{d:.12e}" for a, b, c, d in zip(t, u, y, r, strict=True)
    )
    csv.write_text("t,command,position,reference\n" + rows + "\n")
    assert main([str(csv)]) == 1
    err = capsys.readouterr().err
    assert "refused: closed-loop data" in err
    assert "ros2 param set /reference kind multisine" in err
    assert main([str(csv), "--reference-column", "reference"]) == 1
    assert "refused: poor excitation" in capsys.readouterr().err
