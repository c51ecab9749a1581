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
    rc = main(["--sim", str(sim), "--real", str(real), *SEL, "--json", str(out),
               "--report", str(rep), "--patch", str(patch)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert set(data) >= {"mismatch", "noise_floor", "effects", "locations"}
    assert data["mismatch"] is True and data["effects"][0]["name"] == "sensor_drift"
    eff = data["effects"][0]
    assert set(eff) >= {"name", "confidence", "parameters", "evidence", "fit"}
    assert set(eff["fit"]) == {"rmse_before", "rmse_after", "holdout_rmse_before",
                               "holdout_rmse_after"}
    for loc in data["locations"]:
        assert set(loc) == {"t_start", "t_end", "band_hz", "description"}
    assert (rep / "report.md").exists() and (rep / "errors.png").stat().st_size > 1000
    import dataclasses

    desc = load_plant(patch)
    quiet = dataclasses.replace(desc, sensor=dataclasses.replace(desc.sensor, noise_std=0.0,
                                                                   quantisation=0.0))
    _, real_rec = case.recordings()
    y = Plant(quiet).simulate(real_rec.u[:, 0]).position
    k0 = real_rec.n // 10
    ok = real_rec.valid[k0:]
    rmse = float(np.sqrt(np.mean((real_rec.y[k0:] - y[k0:])[ok] ** 2)))
    assert rmse < 0.6 * eff["fit"]["rmse_before"]


def test_cli_missing_bag_exits_nonzero_with_one_line(tmp_path: Path, capsys) -> None:
    """A bag that does not exist: exit 2 and a one-line message, no traceback."""
    rc = main(["--sim", str(tmp_path / "nope"), "--real", str(tmp_path / "nope"), *SEL,
               "--json", str(tmp_path / "o.json"), "--report", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("piezo-diagnose: error:") and "Traceback" not in err
    assert err.count("\n") == 1


def test_cli_unknown_selector_and_truncated_bag_exit_nonzero(bags, tmp_path: Path, capsys) -> None:
    """A topic not in the bag, and a truncated storage file, are clear errors (exit 2)."""
    sim, real, _ = bags
    rc = main(["--sim", str(sim), "--real", str(real), "--input", "/nope", "--output",
               "/stage/joint_states.position[0]", "--json", str(tmp_path / "o.json"),
               "--report", str(tmp_path / "r")])
    assert rc == 2 and "piezo-diagnose: error:" in capsys.readouterr().err
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in Path(real).iterdir():
        data = f.read_bytes()
        (bad / f.name).write_bytes(data[: len(data) // 3] if f.suffix == ".mcap" else data)
    rc = main(["--sim", str(sim), "--real", str(bad), *SEL, "--json", str(tmp_path / "o.json"),
               "--report", str(tmp_path / "r")])
    assert rc == 2 and "piezo-diagnose: error:" in capsys.readouterr().err
