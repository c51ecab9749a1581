"""The physics benchmark's contract (bench/core.py folds it into bench_output/core.json)."""

from __future__ import annotations

import pytest

from piezo_ros.bench.core_sim import bench_simulate


def test_bench_simulate_reports_rates_ratio_and_preset() -> None:
    """Keys as bench/core.py expects; ratio = simulate / loop; the loop width is the book's."""
    out = bench_simulate("ch4_stage", n=8000, repeats=1, loop_samples=400)
    assert out["preset"] == "ch4_stage"
    assert out["hysteresis"] == "BoucWen"
    assert out["simulate_samples_per_s"] > 0 and out["python_loop_samples_per_s"] > 0
    assert out["ratio"] == pytest.approx(
        out["simulate_samples_per_s"] / out["python_loop_samples_per_s"], rel=1e-12
    )
    assert out["hysteresis_loop_width"] == pytest.approx(0.144, abs=0.01)
    assert out["loop_samples"] == 400
