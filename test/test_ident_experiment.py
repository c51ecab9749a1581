"""piezo-ident experiment without a graph: the multisine design, the run's overrides, the
command's errors before anything starts (the run over the real graph:
test_ident_experiment_graph.py)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from piezo_ros.bringup import NodeSpec
from piezo_ros.cli import ident as cli
from piezo_ros.cli.ident_experiment import experiment_overrides
from piezo_ros.control import ControllerModel
from piezo_ros.control.references import make_reference
from piezo_ros.ident.experiment import design_experiment, stage_selectors
from piezo_ros.physics import Plant, load_preset

# (4.76): 58.76 / (s^2 + 183.7 s + 1.076e7) m per command volt; D/A range -2 .. 10 V (ch. 4)
K_CH4 = 58.76 / 1.076e7
FN_CH4 = math.sqrt(1.076e7) / (2 * math.pi)


def _prior() -> ControllerModel:
    return ControllerModel.from_plant(load_preset("ch4_stage"))


def test_design_on_the_prior_resonance_and_stroke() -> None:
    exp = design_experiment(_prior())
    f = np.asarray(exp.frequencies)
    a = np.asarray(exp.amplitudes)
    assert exp.prior_fn_hz == pytest.approx(FN_CH4, rel=1e-9)
    assert np.all(f == np.round(f)) and f[0] == 1.0  # whole hertz from 1 Hz
    assert f[-1] == pytest.approx(min(2 * FN_CH4, 0.4 / 5e-4), abs=0.5)  # 2 fn, below Nyquist
    near = f[(f >= 0.8 * FN_CH4) & (f <= 1.25 * FN_CH4)]
    assert near.size >= 8  # the peak is sampled
    # span 0.4 x K x (10 - (-2)) V, RMS span / 4, about mid-stroke K x 4 V
    assert exp.span == pytest.approx(0.4 * K_CH4 * 12.0, rel=1e-6)
    assert math.sqrt(0.5 * float(np.sum(a * a))) == pytest.approx(exp.span / 4, rel=0.01)
    assert exp.offset == pytest.approx(K_CH4 * 4.0, rel=1e-3)
    # amplitudes fall as 1 / sqrt(f)
    assert a[0] / a[-1] == pytest.approx(math.sqrt(f[-1] / f[0]), rel=0.02)


def test_the_reference_node_generator_repeats_every_second() -> None:
    """Whole-hertz lines: the reference has a 1 s period, so N seconds hold N periods."""
    exp = design_experiment(_prior(), resonance_hz=300.0)
    r = make_reference(exp.kind, **exp.params)
    t = np.arange(0.0, 1.0, 5e-4)
    assert np.allclose(r(t), r(t + 3.0), atol=1e-12)
    assert float(np.mean(r(t))) == pytest.approx(exp.offset, rel=1e-6)
    assert max(exp.frequencies) == pytest.approx(600.0, abs=0.5)


def test_selectors_name_the_stage_topics() -> None:
    sel = stage_selectors("/lab/")
    assert sel.topics == ("/lab/command", "/lab/joint_states", "/lab/reference")
    assert cli.DEFAULT_COMMAND == stage_selectors().command == "/stage/command.data"


def test_overrides_add_a_recorder_the_plant_waits_for(tmp_path: Path) -> None:
    specs = [
        NodeSpec("plant_node", "plant_node", "stage", parameters={"wait_for_nodes": ["a"]}),
        NodeSpec("controller_node", "controller_node", "stage"),
        NodeSpec("reference_node", "reference_node", "stage"),
    ]
    exp = design_experiment(_prior())
    sel = stage_selectors("stage")
    out, over = experiment_overrides(specs, exp, sel, tmp_path / "bag", 17000, "dsmc", 3)
    rec = out[-1]
    assert rec.executable == "recorder_node" and rec.namespace == "stage"
    assert rec.parameters["topics"] == list(sel.topics)
    assert rec.parameters["output"] == str(tmp_path / "bag")
    assert out[0].required
    p = over["plant_node"]
    assert p["max_samples"] == 17000 and p["seed"] == 3 and p["mode"] == "lockstep"
    assert p["wait_for_nodes"] == ["a", rec.name]
    assert p["wait_for_publishers"] == [f"{rec.name}/ready"]
    assert over["controller_node"] == {"algorithm": "dsmc"}
    assert over["reference_node"]["kind"] == "multisine"
    assert "frequencies: [1.0," in over["reference_node"]["params"]


def test_errors_before_the_graph_starts(tmp_path: Path, capsys) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    assert cli.main(["experiment", "--bag", str(bag)]) == 1
    assert "exists already" in capsys.readouterr().err
    assert cli.main(["experiment", "no_such_bringup.yaml", "--bag", str(tmp_path / "b2")]) == 1
    err = capsys.readouterr().err
    assert "no_such_bringup.yaml" in err and "error" in err
    other = tmp_path / "bringup_no_plant.yaml"
    other.write_text("nodes:\n  - executable: reference_node\n")
    assert cli.main(["experiment", str(other), "--bag", str(tmp_path / "b3")]) == 1
    assert "no plant_node" in capsys.readouterr().err
    assert not (tmp_path / "b2").exists() and not (tmp_path / "b3").exists()
    assert cli.main(["experiment", "--controller", "nope", "--bag", str(tmp_path / "b4")]) == 1
    assert "unknown controller algorithm 'nope'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli.main(["experiment", "--help"])
    assert exc.value.code == 0
    assert "--controller" in capsys.readouterr().out


def _open_loop(desc, seconds: float = 2.5):
    """An open-loop multisine command [V] about 4 V on ``desc`` (physics.Plant), from rest."""
    dt = desc.sample_time
    t = np.arange(round(seconds / dt)) * dt
    exp = design_experiment(_prior(), span=4.0, offset=4.0)  # volts here: span 4 V, RMS 1 V
    u = make_reference(exp.kind, **exp.params)(t)
    return u, Plant(desc, seed=2).simulate(u).position, dt


@pytest.mark.slow
def test_linear_part_under_bouc_wen_is_the_preset_linear_gain() -> None:
    """ch4_stage with its Bouc-Wen (physics core), the poles of (4.76) given: the FRF's
    low-frequency gain is the smaller BLA, the linear part is (4.76)'s K; without the
    hysteresis nothing is found and the linear model leaves the sensor noise (3 nm)."""
    from piezo_ros.ident import SecondOrderFit, estimate_frf
    from piezo_ros.ident.experiment import linear_part

    hyst = load_preset("ch4_stage")
    wn = 2 * math.pi * FN_CH4
    for desc, hysteretic in ((hyst, True), (dataclasses.replace(hyst, hysteresis=None), False)):
        u, y, dt = _open_loop(desc)
        k0 = round(0.5 / dt)  # the FRF after the start transient, as the experiment does
        frf = estimate_frf(u[k0:], y[k0:], dt)
        k_bla = float(np.median(np.abs(frf.h[frf.freq < 50.0])))
        so = SecondOrderFit(
            k_bla, FN_CH4, 183.7 / (2 * wn), (k_bla * wn**2,), (1.0, 183.7, wn**2), (1, 800), 0.0
        )
        lp = linear_part(u, y, dt, so)
        assert lp.hysteresis is hysteretic, lp.summary()
        assert lp.determined, lp.summary()
        assert lp.gain == pytest.approx(K_CH4, rel=0.02), lp.summary()
        assert lp.apply(so).num[0] == pytest.approx(lp.gain * wn**2, rel=1e-12)
        if hysteretic:
            assert k_bla < 0.85 * K_CH4  # the BLA alone would miss the goal
            assert 0.2 < lp.bouc_wen.hysteresis.alpha < 0.5  # preset: 0.3403
        else:
            assert lp.gain == k_bla
            assert lp.rmse_linear < 6e-9
