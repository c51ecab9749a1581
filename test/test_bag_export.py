"""Export: resampling onto one time base, CSV header and first column, NPZ layout."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from piezo_ros.bag import align_union, read_series, resample, write_csv, write_npz, write_series_bag
from piezo_ros.cli.bag import main as cli_main
from piezo_ros.errors import ConfigError

F_HZ = 7.0  # analytic test signal frequency [Hz]


def _signal(t: np.ndarray) -> np.ndarray:
    return 2e-6 * np.sin(2 * np.pi * F_HZ * t) + 1e-6 * t


@pytest.fixture
def two_rate_bag(tmp_path: Path) -> Path:
    """Position at 2 kHz (header stamps), force at 1.3 kHz on another topic, offset starts."""
    t1 = 0.1 + np.arange(4000) / 2000.0
    write_series_bag(tmp_path / "a", t1, {"/stage/joint_states.position[0]": _signal(t1)})
    t2 = 0.05 + np.arange(2700) / 1300.0
    write_series_bag(tmp_path / "b", t2, {"/gripper/force.wrench.force.x": np.cos(t2)})
    return tmp_path


def test_resample_matches_the_analytic_signal(tmp_path: Path) -> None:
    """Linear interpolation of a 2 kHz sine onto 750 Hz: error below the closed-form bound.

    Bound for linear interpolation: h^2 / 8 * max|f''| = (1/2000)^2 / 8 * 2e-6 * (2 pi 7)^2.
    """
    t = 0.1 + np.arange(4000) / 2000.0
    write_series_bag(
        tmp_path / "s",
        t,
        {
            "/stage/joint_states.position[0]": _signal(t),
            "/stage/command.data": np.cos(2 * np.pi * F_HZ * t),
        },
    )
    series = read_series(tmp_path / "s", ["/stage/joint_states.position[0]", "/stage/command"])
    table = resample(series, 750.0)
    bound = (1 / 2000) ** 2 / 8 * 2e-6 * (2 * np.pi * F_HZ) ** 2
    np.testing.assert_allclose(np.diff(table.t), 1 / 750.0, rtol=0, atol=1e-9)
    err = np.abs(table.column("/stage/joint_states.position[0]") - _signal(table.t))
    assert err.max() <= bound * 1.01 + 1e-15
    assert err.max() > 0  # really interpolated, not copied
    # The grid covers the common span only: starts at the later first sample.
    assert table.t[0] == pytest.approx(0.1, abs=1e-6)
    assert table.t[-1] <= t[-1] + 1e-9


def test_resample_rejects_bad_rates_and_disjoint_series(two_rate_bag: Path) -> None:
    """rate must be finite > 0; series that never overlap cannot share a grid."""
    a = read_series(two_rate_bag / "a", ["/stage/joint_states.position[0]"])
    with pytest.raises(ConfigError, match="must be a finite number > 0"):
        resample(a, 0.0)
    with pytest.raises(ConfigError, match="must be a finite number > 0"):
        resample(a, float("nan"))
    t = 100.0 + np.arange(10) / 10
    write_series_bag(two_rate_bag / "late", t, {"/x/command": t})
    late = read_series(two_rate_bag / "late", ["/x/command"])
    with pytest.raises(ConfigError, match="do not overlap"):
        resample({**a, **late}, 100.0)


def test_union_alignment_keeps_each_series_at_its_own_stamps(tmp_path: Path) -> None:
    """Two topics at different instants: the union of times, NaN where a topic has no sample."""
    t = np.array([0.0, 1.0, 2.0])
    write_series_bag(tmp_path / "u", t, {"/a/command": [1.0, 2.0, 3.0]})
    a = read_series(tmp_path / "u", ["/a/command"])
    t2 = np.array([0.5, 1.0])
    write_series_bag(tmp_path / "v", t2, {"/b/command": [10.0, 20.0]})
    b = read_series(tmp_path / "v", ["/b/command"])
    table = align_union({**a, **b})
    np.testing.assert_array_equal(table.t, [0.0, 0.5, 1.0, 2.0])
    np.testing.assert_array_equal(table.columns[:, 0], [1.0, np.nan, 2.0, 3.0])
    np.testing.assert_array_equal(table.columns[:, 1], [np.nan, 10.0, 20.0, np.nan])


def test_cli_export_csv_has_selector_header_and_time_first(tmp_path: Path) -> None:
    """CSV: header 't' + the selectors as typed; first column time in seconds."""
    t = 2.0 + np.arange(50) / 100.0
    write_series_bag(
        tmp_path / "bag",
        t,
        {"/stage/joint_states.position[0]": 1e-6 * t, "/stage/joint_states.velocity[0]": -t},
    )
    out = tmp_path / "out.csv"
    code = cli_main(
        [
            "export",
            str(tmp_path / "bag"),
            "/stage/joint_states.position[0]",
            "/stage/joint_states.velocity[0]",
            "-o",
            str(out),
        ]
    )
    assert code == 0
    rows = list(csv.reader(out.open()))
    assert rows[0] == ["t", "/stage/joint_states.position[0]", "/stage/joint_states.velocity[0]"]
    data = np.array(rows[1:], dtype=float)
    np.testing.assert_allclose(data[:, 0], t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(data[:, 1], 1e-6 * t, rtol=1e-12)
    np.testing.assert_allclose(data[:, 2], -t, rtol=1e-12)


def test_cli_export_npz_resampled_and_relative(two_rate_bag: Path, tmp_path: Path) -> None:
    """--resample puts both topics on one grid; --relative starts time at 0."""
    import shutil

    merged = tmp_path / "merged.npz"
    a = read_series(two_rate_bag / "a", ["/stage/joint_states.position[0]"])
    b = read_series(two_rate_bag / "b", ["/gripper/force.wrench.force.x"])
    table = resample({**a, **b}, 500.0)
    write_npz(table, merged)
    with np.load(merged) as npz:
        assert list(npz["selectors"]) == [
            "/stage/joint_states.position[0]",
            "/gripper/force.wrench.force.x",
        ]
        assert npz["values"].shape == (npz["t"].size, 2)
        np.testing.assert_allclose(npz["values"][:, 1], np.cos(npz["t"]), atol=1e-6)
    shutil.rmtree(two_rate_bag / "b")
    out = tmp_path / "one.npz"
    code = cli_main(
        [
            "export",
            str(two_rate_bag / "a"),
            "/stage/joint_states.position[0]",
            "-o",
            str(out),
            "--resample",
            "1000",
            "--relative",
        ]
    )
    assert code == 0
    with np.load(out) as npz:
        assert npz["t"][0] == 0.0
        np.testing.assert_allclose(np.diff(npz["t"]), 1e-3, atol=1e-12)
        np.testing.assert_allclose(npz["values"][:, 0], _signal(0.1 + npz["t"]), atol=1e-11)


def test_write_csv_leaves_nan_cells_empty(tmp_path: Path) -> None:
    """A missing sample is an empty cell, which spreadsheets read as blank."""
    from piezo_ros.bag import Table

    table = Table(np.array([0.0, 1.0]), ["/a.b"], np.array([[np.nan], [2.5]]))
    write_csv(table, tmp_path / "x.csv")
    assert (tmp_path / "x.csv").read_text().splitlines() == ["t,/a.b", "0.0,", "1.0,2.5"]
