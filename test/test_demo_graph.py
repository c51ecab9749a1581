"""`make demo` in a short run: the real node processes (plant, controller, force observer,
supervisor, recorder) grasp, hold and release the wire with both schemes; the assertions are on
the summary the demo computes from its bag, and on the bag itself."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from nodes_support import run_module

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def demo(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[subprocess.CompletedProcess[str], Path, str]:
    out = tmp_path_factory.mktemp("demo")
    ns = f"gripper_t{os.getpid()}"  # a private namespace as well as a private domain
    res = run_module(
        ["piezo_ros.demo", "--short", "--output", str(out), "--namespace", ns], 150.0, "demo"
    )
    return res, out, ns


@pytest.mark.ros
def test_demo_exits_zero_and_writes_summary_shape(demo) -> None:
    res, out, _ = demo
    assert res.returncode == 0, res.stdout[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) >= {"bag", "schemes"}
    assert set(summary["schemes"]) == {"switching", "monitoring"}
    for m in summary["schemes"].values():
        for key in ("position_rmse_m", "force_rmse_n", "overall_time_s", "max_command_jump_v"):
            assert isinstance(m[key], float), key
    assert "Table 11.3" in res.stdout
    for scheme in ("switching", "monitoring"):
        png = out / f"grasp_{scheme}.png"
        assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.ros
def test_demo_switching_scheme_meets_the_goals(demo) -> None:
    """Switching: position RMSE <= 0.20 um and force RMSE <= 0.75 mN (Table 11.3: 0.202 um,
    0.747 mN); no command jump at a switch larger than the largest per-sample change inside a
    phase; force never above f_grip + 20 %.  (Switching beating monitoring needs the full 2.7 s
    hold, in which the creep under the held command shows: test_grasp_closed_loop checks it on the
    same plant and objects offline; the 0.6 s hold here is too short for a reliable margin.)"""
    _, out, _ = demo
    sch = json.loads((out / "summary.json").read_text())["schemes"]
    sw, mon = sch["switching"], sch["monitoring"]
    assert sw["position_rmse_m"] <= 0.20e-6
    assert sw["force_rmse_n"] <= 0.75e-3
    assert mon["position_rmse_m"] <= 0.25e-6
    # the grip force is really applied during the hold
    assert mon["hold_force_mean_n"] == pytest.approx(20e-3, abs=2e-3)
    for m in (sw, mon):
        assert m["max_command_jump_v"] <= m["max_in_phase_step_v"]
        assert m["max_force_n"] <= 1.2 * 20e-3
        # short run: 60 um at 100 um/s closing + 0.6 s hold + 60 um opening = 1.8 s (+ settling)
        assert 1.6 < m["overall_time_s"] < 2.3
        names = [p[0] for p in m["phases"]]
        assert [p for p in names if p not in ("idle", "open")] == [
            "closing",
            "contact",
            "hold",
            "opening",
        ]
        assert names[-1] == "open"


@pytest.mark.ros
def test_demo_bag_has_every_sample(demo) -> None:
    """The recorder lost nothing: from the moment every topic is recorded (the plant starts before
    the recorder has subscribed) each plant sample has its joint_states, force, force estimate and
    controller_state, all on the 0.5 ms grid; only the newest sample may still be in flight."""
    from piezo_ros.bag import read_series

    _, out, ns = demo
    bag = json.loads((out / "summary.json").read_text())["bag"]
    sel = [
        f"/{ns}/joint_states.position[0]",
        f"/{ns}/force.wrench.force.x",
        f"/{ns}/controller_state.command",
        f"/{ns}/force_estimate.wrench.force.x",
    ]
    s = read_series(bag, sel)
    stamps = {k: np.round(v.t / 5e-4).astype(np.int64) for k, v in s.items()}
    t = stamps[sel[0]]
    assert np.all(np.diff(t) == 1)  # joint_states: every sample, in order
    start = max(int(v[0]) for v in stamps.values())
    end = int(t[-1]) - 2
    assert end - start > 7000  # two grasps of ~1.8 s at 2 kHz
    for key, v in stamps.items():
        v = np.unique(v)  # a controller watchdog report repeats the last stamp
        window = v[(v >= start) & (v <= end)]
        assert np.array_equal(window, np.arange(start, end + 1)), key


@pytest.mark.ros
def test_demo_grasps_through_the_action_with_the_figures_of_each(demo) -> None:
    """Each grasp is a Grasp action goal: it succeeds and its result carries the Table 11.3
    figures, computed by the supervisor from the samples it stepped; those that do not depend
    on the force source (the supervisor decides on the estimate, the bag analysis uses the
    sensor) equal the bag's, and the goals started at the sample times the demo chose."""
    from piezo_ros.demo.driver import FIRST_START, GAP

    _, out, _ = demo
    summary = json.loads((out / "summary.json").read_text())
    results = summary["action_results"]
    assert list(results) == ["switching", "monitoring"]
    assert results["switching"]["start_time_s"] == pytest.approx(FIRST_START, abs=1e-3)
    assert results["monitoring"]["start_time_s"] == pytest.approx(
        results["switching"]["end_time_s"] + GAP, abs=1e-3
    )
    for scheme, r in results.items():
        bag = summary["schemes"][scheme]
        assert r["success"] and r["final_phase"] == "open", r["reason"]
        assert r["position_rmse"] == pytest.approx(bag["position_rmse_m"], rel=1e-6), scheme
        assert r["overall_time"] == pytest.approx(bag["overall_time_s"], abs=1e-9), scheme
        assert r["max_command_jump"] == pytest.approx(bag["max_command_jump_v"], rel=1e-6)
        assert r["max_in_phase_step"] == pytest.approx(bag["max_in_phase_step_v"], rel=1e-6)
        # the estimate the supervisor decides on, against the sensor: the same hold
        assert r["hold_force_mean"] == pytest.approx(bag["hold_force_mean_n"], abs=1.5e-3)
