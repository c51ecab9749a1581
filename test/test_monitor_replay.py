"""piezo-monitor: a bag replayed through pairing and core gives the windows of the samples
fed directly, and the CLI reports the effect."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from monitor_support import INPUT, OUTPUT, TYPES, desc, gain_step_run

from piezo_ros.bag import write_series_bag
from piezo_ros.cli.monitor import main
from piezo_ros.monitor import WARN, ModelMonitor
from piezo_ros.monitor.replay import replay_bag
from piezo_ros.physics import save_plant


def _bag(tmp_path: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    t, u, y = gain_step_run(1.5, 2.45, 1.004)
    bag = tmp_path / "run"
    write_series_bag(bag, t, {OUTPUT: y, f"{INPUT}.data": u}, types=TYPES)
    return bag, u, y


def test_replay_gives_the_windows_of_the_samples(tmp_path: Path) -> None:
    bag, u, y = _bag(tmp_path)
    run = replay_bag(bag, desc(), INPUT, OUTPUT)
    direct = ModelMonitor(desc()).feed(u, y)
    assert run.samples == len(u)
    assert run.windows == direct
    assert run.final[0] >= WARN
    assert run.fits and run.fits[-1].effect == "gain_mismatch"


def test_cli_reports_the_effect_and_writes_json(tmp_path: Path, capsys) -> None:
    bag, _, _ = _bag(tmp_path)
    model = tmp_path / "plant.yaml"
    save_plant(desc(), model)
    out = tmp_path / "monitor.json"
    assert main([str(bag), "--model", str(model), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "WARN" in text and text.strip().endswith("gain_mismatch")
    data = json.loads(out.read_text())
    assert data["final"]["values"]["effect"] == "gain_mismatch"
    assert data["fits"][-1]["params"]["gain_ratio"] > 1.0


def test_cli_refuses_a_missing_bag(tmp_path: Path, capsys) -> None:
    assert main([str(tmp_path / "nope"), "--model", "ch4_stage"]) == 2
    assert "does not exist" in capsys.readouterr().err
