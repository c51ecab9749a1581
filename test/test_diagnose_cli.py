"""piezo-diagnose on real bag files: exit codes, JSON schema, a patch that loads and helps."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from piezo_ros.bench.diagnose import write_case_bags
from piezo_ros.cli.diagnose import main
from piezo_ros.diagnose import make_case

SEL = ["--input", "/stage/command", "--output", "/stage/joint_states.position[0]"]


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, object]:
    d = tmp_path_factory.mktemp("bags")
    case = make_case(31, "open:sensor_drift", n=6000)
    sim, real = write_case_bags(case, d)
    return sim, real, case


def test_cli_writes_schema_report_and_a_patch_that_reduces_the_error(bags, tmp_path: Path) -> None:
    """Exit 0; issue-6 JSON keys; report files; the patch loads and simulates closer to real."""
    from piezo_ros.physics import Plant, load_plant

    sim, real, case = bags
    out, rep, patch = tmp_path / "o.json", tmp_path / "rep", tmp_path / "p.yaml"
    rc = main(
        [
            "--sim",
            str(sim),
            "--real",
            str(real),
            *SEL,
            "--json",
            str(out),
            "--report",
            str(rep),
            "--patch",
            str(patch),
        ]
    )
    assert rc == 0
    data = json.loads(out.read_text())
    assert set(data) >= {"mismatch", "noise_floor", "effects", "locations"}
    assert data["mismatch"] is True and data["effects"][0]["name"] == "sensor_drift"
    eff = data["effects"][0]
    assert set(eff) >= {"name", "confidence", "parameters", "evidence", "fit"}
    assert set(eff["fit"]) == {
        "rmse_before",
        "rmse_after",
        "holdout_rmse_before",
        "holdout_rmse_after",
    }
    for loc in data["locations"]:
        assert set(loc) == {"t_start", "t_end", "band_hz", "description"}
    assert (rep / "report.md").exists() and (rep / "errors.png").stat().st_size > 1000
    import dataclasses

    desc = load_plant(patch)
    quiet = dataclasses.replace(
        desc, sensor=dataclasses.replace(desc.sensor, noise_std=0.0, quantisation=0.0)
    )
    _, real_rec = case.recordings()
    y = Plant(quiet).simulate(real_rec.u[:, 0]).position
    k0 = real_rec.n // 10
    ok = real_rec.valid[k0:]
    rmse = float(np.sqrt(np.mean((real_rec.y[k0:] - y[k0:])[ok] ** 2)))
    assert rmse < 0.6 * eff["fit"]["rmse_before"]


def test_cli_missing_bag_exits_nonzero_with_one_line(tmp_path: Path, capsys) -> None:
    """A bag that does not exist: exit 2 and a one-line message, no traceback."""
    rc = main(
        [
            "--sim",
            str(tmp_path / "nope"),
            "--real",
            str(tmp_path / "nope"),
            *SEL,
            "--json",
            str(tmp_path / "o.json"),
            "--report",
            str(tmp_path / "r"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("piezo-diagnose: error:") and "Traceback" not in err
    assert err.count("\n") == 1


def test_cli_unknown_selector_and_truncated_bag_exit_nonzero(bags, tmp_path: Path, capsys) -> None:
    """A topic not in the bag, and a truncated storage file, are clear errors (exit 2)."""
    sim, real, _ = bags
    rc = main(
        [
            "--sim",
            str(sim),
            "--real",
            str(real),
            "--input",
            "/nope",
            "--output",
            "/stage/joint_states.position[0]",
            "--json",
            str(tmp_path / "o.json"),
            "--report",
            str(tmp_path / "r"),
        ]
    )
    assert rc == 2 and "piezo-diagnose: error:" in capsys.readouterr().err
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in Path(real).iterdir():
        data = f.read_bytes()
        (bad / f.name).write_bytes(data[: len(data) // 3] if f.suffix == ".mcap" else data)
    rc = main(
        [
            "--sim",
            str(sim),
            "--real",
            str(bad),
            *SEL,
            "--json",
            str(tmp_path / "o.json"),
            "--report",
            str(tmp_path / "r"),
        ]
    )
    assert rc == 2 and "piezo-diagnose: error:" in capsys.readouterr().err


def _mimo_bags(d: Path) -> tuple[Path, Path]:
    """Two command topics driving one output; the real amplifier gain is 8 % higher."""
    from piezo_ros.bench.diagnose import write_bag
    from piezo_ros.diagnose import ChainModel, DiscreteLinear, TimeSeries

    T, n = 2e-4, 3000
    w = 2 * np.pi * 250
    b1 = DiscreteLinear.from_tf([1e-7 * w * w], [1, 2 * 0.3 * w, w * w], T).b[0]
    b2 = DiscreteLinear.from_tf([-4e-8 * w * w], [1, 2 * 0.3 * w, w * w], T).b[0]
    a = DiscreteLinear.from_tf([1e-7 * w * w], [1, 2 * 0.3 * w, w * w], T).a
    sim_m = ChainModel(DiscreteLinear(np.vstack([b1, b2]), a, T))
    real_m = sim_m.replace(amp_gain=1.08)
    rng = np.random.default_rng(4)
    from scipy import signal

    bb, aa = signal.butter(2, 0.05)
    u = signal.lfilter(bb, aa, rng.normal(0, 3.0, (n, 2)), axis=0)
    t = 3.0 + np.arange(n) * T
    out = []
    for name, m in (("sim", sim_m), ("real", real_m)):
        y = m.simulate(u) + rng.normal(0, 2e-9, n)
        cmds = [(f"/fsm/u{j}", TimeSeries(t, u[:, j], t + 0.3 * T, f"u{j}")) for j in range(2)]
        out.append(write_bag(d / name, cmds, "/fsm/joint_states", t, t + 0.2 * T, y))
    return out[0], out[1]


def test_cli_takes_several_inputs_and_writes_a_mimo_patch(tmp_path: Path, capsys) -> None:
    """MIMO input (two --input selectors): the gain error is found; --patch writes a
    multi-input plant (one channel per input) that physics.load_plant reads."""
    sim, real = _mimo_bags(tmp_path)
    sel = ["--input", "/fsm/u0", "--input", "/fsm/u1", "--output", "/fsm/joint_states.position[0]"]
    out = tmp_path / "o.json"
    args = [
        "--sim",
        str(sim),
        "--real",
        str(real),
        *sel,
        "--json",
        str(out),
        "--report",
        str(tmp_path / "r"),
        "--max-order",
        "3",
    ]
    rc = main(args)
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["effects"][0]["name"] == "gain_mismatch"
    assert data["effects"][0]["parameters"]["gain_ratio"] == pytest.approx(1.08, rel=0.01)
    capsys.readouterr()
    rc = main([*args, "--patch", str(tmp_path / "p.yaml")])
    assert rc == 0
    from piezo_ros.physics import load_plant
    from piezo_ros.physics.multi_input import MultiInputPlantDescription

    desc = load_plant(tmp_path / "p.yaml")
    assert isinstance(desc, MultiInputPlantDescription) and desc.n_inputs == 2
    gains = [ch.amplifier.gain for ch in desc.inputs]
    assert gains == pytest.approx([1.08, 1.08], rel=0.01)
