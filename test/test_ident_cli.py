"""piezo-ident end to end: bag and CSV recordings of the ch. 4 plant -> model YAML + Bode PNG."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_ros.cli.ident import build_parser, main
from piezo_ros.control import load_controller_model, make_controller
from piezo_ros.ident import swept_sine
from piezo_ros.physics import Plant, load_preset


@pytest.fixture(scope="module")
def recording():
    desc = load_preset("ch4_stage")
    dt = desc.sample_time
    t, u = swept_sine(1.0, 900.0, 6.0, dt, 0.1, offset=2.0)
    sim = Plant(desc, seed=5).simulate(u)
    return t, u, sim.position, dt


def test_csv_to_model_and_plot(tmp_path, recording, capsys):
    t, u, y, dt = recording
    csv = tmp_path / "rec.csv"
    rows = "\n".join(f"{a:.6f},{b:.9f},{c * 1e6:.9f}" for a, b, c in zip(t, u, y, strict=False))
    csv.write_text("time,volts,x_um\n" + rows + "\n")
    out = tmp_path / "model.yaml"
    png = tmp_path / "bode.png"
    rc = main(
        [
            str(csv),
            "-o",
            str(out),
            "--plot",
            str(png),
            "--time-column",
            "time",
            "--command-column",
            "volts",
            "--position-column",
            "x_um",
            "--position-scale",
            "1e-6",
            "--u-min",
            "-2",
            "--u-max",
            "10",
            "--max-order",
            "4",
            "--delay",
            "0",
        ]
    )
    assert rc == 0
    model = load_controller_model(out)
    assert model.sample_time == pytest.approx(dt)
    assert (model.u_min, model.u_max) == (-2.0, 10.0)
    fn = np.sqrt(model.den[2] / model.den[0]) / (2 * np.pi)
    assert fn == pytest.approx(522.07, rel=0.02)  # (4.76): 522 Hz
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert "ARX(n=" in capsys.readouterr().out
    # the written model drives a controller
    ctrl = make_controller("iodsmc", model, None)
    ctrl.reset(0.0, 0.0)
    assert np.isfinite(ctrl.update(1e-6, 0.0, 1e-6).u)


def test_bag_to_model(tmp_path, recording):
    from piezo_ros.bag import write_series_bag

    t, u, y, _dt = recording
    bag = tmp_path / "rec_bag"
    write_series_bag(bag, t, {"/stage/command.data": u, "/stage/joint_states.position[0]": y})
    out = tmp_path / "model.yaml"
    assert main([str(bag), "-o", str(out), "--max-order", "3"]) == 0  # --delay auto
    model = load_controller_model(out)
    assert model.delay_steps == 0  # ch4_stage: no delay
    gain = model.num[0] / model.den[2]
    assert gain == pytest.approx(5.461e-6 * (1 - 0.3403), rel=0.1)  # small-signal Bouc-Wen gain


def test_bad_inputs_give_one_line_and_nonzero_exit(tmp_path, capsys):
    assert main([str(tmp_path / "missing.csv")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such file" in err[0]
    bad = tmp_path / "bad.csv"
    bad.write_text("t,command,position\n0,1,x\n")
    assert main([str(bad)]) == 1
    assert "not numeric" in capsys.readouterr().err
    flat = tmp_path / "flat.csv"
    flat.write_text("t,command,position\n" + "\n".join(f"{k * 1e-3},1.0,0.0" for k in range(500)))
    assert main([str(flat), "--delay", "0"]) == 1
    assert "constant" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["x.csv", "--u-min", "nan"])
    assert exc.value.code == 2


def test_help_mentions_units():
    text = build_parser().format_help()
    assert "[V]" in text and "[m]" in text
