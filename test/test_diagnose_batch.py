"""piezo-diagnose batch: pairs from a manifest or folders, the single command's answers,
a failing pair kept as a failed row, the pool and dask giving the one-process result."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from piezo_ros.bench.diagnose import write_case_bags
from piezo_ros.cli.diagnose import main
from piezo_ros.diagnose import make_case
from piezo_ros.diagnose.batch import pairs_from_folders, read_manifest, run_batch, write_summary

IN, OUT = "/stage/command", "/stage/joint_states.position[0]"
N = 4000


def _write_csv(rec: Any, path: Path) -> Path:
    """A simulator recording (uniform grid, t [s], u [V], y [m]) as a CSV, valid rows only."""
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "command", "position"])
        for k in np.flatnonzero(rec.valid):
            w.writerow([repr(float(rec.t[k])), repr(float(rec.u[k, 0])), repr(float(rec.y[k]))])
    return path


@pytest.fixture(scope="module")
def archive(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Two good pairs (a bag pair, a CSV pair) and one whose real record is missing."""
    d = tmp_path_factory.mktemp("archive")
    drift = make_case(3, "open:sensor_drift", n=N)
    gain = make_case(4, "open:gain_mismatch", n=N)
    (d / "drift").mkdir()
    sim, real = write_case_bags(drift, d / "drift")
    sim_rec, real_rec = gain.recordings()
    sim_csv = _write_csv(sim_rec, d / "gain_sim.csv")
    real_csv = _write_csv(real_rec, d / "gain_real.csv")
    manifest = d / "manifest.csv"
    manifest.write_text(
        "name,sim,real,input,output\n"
        f"drift,drift/{sim.name},drift/{real.name},,\n"
        f"gain,{sim_csv.name},{real_csv.name},command,position\n"
        f"lost,drift/{sim.name},drift/no_such_bag,,\n",
        encoding="utf-8",
    )
    pairs = read_manifest(manifest, {"input": [IN], "output": OUT})
    rows = run_batch(pairs, d / "one", jobs=1, progress=None)
    return {"dir": d, "pairs": pairs, "rows": rows, "cases": {"drift": drift, "gain": gain}}


def test_manifest_rows_take_global_selectors_and_resolve_paths(archive) -> None:
    drift, gain, lost = archive["pairs"]
    assert drift.inputs == (IN,) and drift.output == OUT
    assert gain.inputs == ("command",) and gain.output == "position"
    assert Path(drift.sim).is_absolute() and Path(drift.sim).exists()
    assert not Path(lost.real).exists()


def test_summary_has_two_ok_and_one_failed_with_reason(archive) -> None:
    """The concealed effects (the simulator's truth) are named; the missing bag fails alone."""
    rows = archive["rows"]
    assert [r["pair"] for r in rows] == ["drift", "gain", "lost"]
    assert [r["status"] for r in rows] == ["ok", "ok", "failed"]
    for r in rows[:2]:
        truth = list(archive["cases"][r["pair"]].truth)
        assert r["verdict"] == "mismatch" and r["effects"] == truth
        assert r["holdout_gain"] == pytest.approx(
            r["holdout_rmse_before"] / r["holdout_rmse_after"]
        )
        assert r["holdout_gain"] > 1.2
    assert "no_such_bag" in rows[2]["reason"] and "does not exist" in rows[2]["reason"]
    out = archive["dir"] / "one"
    csv_path, md_path = write_summary(rows, out)
    with csv_path.open(newline="", encoding="utf-8") as fh:
        table = list(csv.DictReader(fh))
    assert [t["status"] for t in table] == ["ok", "ok", "failed"]
    assert table[0]["effects"] == "sensor_drift"
    md = md_path.read_text(encoding="utf-8")
    assert "3 pairs, 2 diagnosed, 1 failed" in md and md.count("\n| ") == 4
    assert (out / "drift" / "report" / "report.md").exists()


def _strip(data: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in data.items() if k != "elapsed_s"}


def test_batch_json_equals_the_single_command(archive, tmp_path: Path) -> None:
    """The same pair through ``piezo-diagnose --sim .. --real ..`` writes the same JSON."""
    pair = archive["pairs"][0]
    single = tmp_path / "single.json"
    rc = main(
        [
            *("--sim", pair.sim, "--real", pair.real, "--input", IN, "--output", OUT),
            *("--json", str(single), "--report", str(tmp_path / "rep")),
        ]
    )
    assert rc == 0
    batch = json.loads((archive["dir"] / "one" / "drift" / "result.json").read_text())
    assert _strip(batch) == _strip(json.loads(single.read_text()))


def _same_rows(a: list[dict[str, Any]], b: list[dict[str, Any]]) -> None:
    drop = ("time_s",)
    assert [{k: v for k, v in r.items() if k not in drop} for r in a] == [
        {k: v for k, v in r.items() if k not in drop} for r in b
    ]


def test_pool_result_equals_the_one_process_result(archive) -> None:
    rows = run_batch(archive["pairs"], archive["dir"] / "pool", jobs=2, progress=None)
    _same_rows(rows, archive["rows"])


def test_folders_pair_by_name_and_bad_or_lone_records_fail(tmp_path: Path) -> None:
    """Two folders pair by record name; an empty record and a record only in one folder fail,
    each with its own reason."""
    sim_dir, real_dir = tmp_path / "sim", tmp_path / "real"
    sim_dir.mkdir()
    real_dir.mkdir()
    for folder, names in ((sim_dir, ("a.csv", "b.csv")), (real_dir, ("a.csv", "b.csv", "c.csv"))):
        for name in names:
            (folder / name).write_text("t,command,position\n", encoding="utf-8")
    pairs = pairs_from_folders(sim_dir, real_dir, {"input": "command", "output": "position"})
    assert [p.name for p in pairs] == ["a", "b", "c"]
    assert Path(pairs[2].sim).name == "c" and not Path(pairs[2].sim).exists()
    rows = run_batch([pairs[0], pairs[2]], tmp_path / "out", jobs=1, progress=None)
    assert [r["status"] for r in rows] == ["failed", "failed"]
    assert "0 finite samples" in rows[0]["reason"]
    assert "sim bag" in rows[1]["reason"] and "does not exist" in rows[1]["reason"]


def test_cli_batch_exits_1_when_a_pair_failed(archive, tmp_path: Path, capsys) -> None:
    """Only the failing pair runs here (cheap); exit 1, the summary and progress line exist."""
    manifest = tmp_path / "m.yaml"
    lost = archive["pairs"][2]
    manifest.write_text(
        f"defaults: {{input: [{IN}], output: '{OUT}'}}\n"
        f"pairs:\n  - {{name: lost, sim: {lost.sim}, real: {lost.real}}}\n",
        encoding="utf-8",
    )
    rc = main(["batch", "--manifest", str(manifest), "--out", str(tmp_path / "o"), "--jobs", "1"])
    assert rc == 1
    err = capsys.readouterr().err
    assert "[1/1] lost: failed" in err
    assert (tmp_path / "o" / "summary.csv").exists() and (tmp_path / "o" / "summary.md").exists()


def test_dask_local_cluster_gives_the_one_process_result(archive) -> None:
    distributed = pytest.importorskip(
        "dask.distributed",
        reason='dask.distributed not installed (pip install "dask[distributed]")',
    )
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        rows = run_batch(
            archive["pairs"],
            archive["dir"] / "dask",
            scheduler=cluster.scheduler_address,
            progress=None,
        )
    _same_rows(rows, archive["rows"])


def test_scheduler_without_dask_is_one_clear_line(archive, tmp_path: Path, monkeypatch, capsys):
    """--scheduler with dask not importable: exit 2 and the pip command to install it."""
    import sys

    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    lost = archive["pairs"][2]
    argv = ["batch", "--sim-dir", str(Path(lost.sim).parent), "--real-dir", str(tmp_path)]
    argv += ["--input", IN, "--output", OUT, "--out", str(tmp_path / "o")]
    assert main([*argv, "--scheduler", "tcp://127.0.0.1:1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'pip install "dask[distributed]"' in err[0]


def test_a_pair_sets_every_option_of_the_single_command(tmp_path: Path) -> None:
    """Each row runs the single command's ``run``: its arguments name every option the
    command's parser has (an option added to the command must be set here too)."""
    from piezo_ros.cli.diagnose import build_parser
    from piezo_ros.diagnose.batch import Pair, _args_for

    options = {a.dest for a in build_parser()._actions if a.dest != "help"}
    args = vars(_args_for(Pair("p", "s", "r", (IN,), OUT), tmp_path))
    assert options <= set(args), sorted(options - set(args))
