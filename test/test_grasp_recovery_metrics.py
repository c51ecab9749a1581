"""reconstruct_phase after a supervisor restart, and the Table 11.3 metrics on synthetic records
with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from piezo_ros.grasp import (
    GraspPhase,
    GraspScheme,
    Observed,
    grasp_metrics,
    phase_segments,
    reconstruct_phase,
)

KW = {"contact_force": 3.5e-3, "home_position": 0.0, "home_tolerance": 1e-6}


@pytest.mark.parametrize(
    ("obs", "phase", "scheme"),
    [
        (
            Observed(
                status_phase="hold",
                status_scheme="switching",
                status_age=0.2,
                status_time_in_phase=1.0,
            ),
            GraspPhase.HOLD,
            GraspScheme.SWITCHING,
        ),
        (
            Observed(controller_algorithm="force_pid", force=19e-3, position=60e-6),
            GraspPhase.HOLD,
            GraspScheme.SWITCHING,
        ),
        (
            Observed(controller_algorithm="dsmc", controller_holding=True, force=20e-3),
            GraspPhase.HOLD,
            GraspScheme.MONITORING,
        ),
        (
            Observed(controller_algorithm="dsmc", contact=True, force=8e-3, reference_slope=50e-6),
            GraspPhase.CONTACT,
            GraspScheme.MONITORING,
        ),
        (
            Observed(controller_algorithm="dsmc", force=10e-3, reference_slope=-50e-6),
            GraspPhase.OPENING,
            None,
        ),
        (
            Observed(controller_algorithm="dsmc", force=0.0, reference_slope=50e-6),
            GraspPhase.CLOSING,
            None,
        ),
        (
            Observed(controller_algorithm="dsmc", force=0.0, reference_slope=-50e-6),
            GraspPhase.OPENING,
            None,
        ),
        (Observed(force=0.0, reference_slope=0.0, position=0.3e-6), GraspPhase.OPEN, None),
        (Observed(force=0.0, reference_slope=0.0, position=30e-6), GraspPhase.IDLE, None),
        (
            Observed(status_phase="hold", status_age=5.0, force=0.0, position=0.0),
            GraspPhase.OPEN,
            None,
        ),  # stale
    ],
)
def test_reconstruct_phase_from_status_topics(obs: Observed, phase: GraspPhase, scheme) -> None:
    rec = reconstruct_phase(obs, **KW)
    assert rec.phase is phase
    assert rec.scheme is scheme
    assert rec.reason


def test_reconstruct_time_in_phase_adds_status_age() -> None:
    rec = reconstruct_phase(
        Observed(
            status_phase="hold",
            status_scheme="monitoring",
            status_age=0.25,
            status_time_in_phase=1.0,
        ),
        **KW,
    )
    assert rec.time_in_phase == pytest.approx(1.25)


def _record():
    """1 s closing (error +0.2 um), 1 s hold (force error -1 mN / +1 mN alternating), 1 s opening
    (error -0.1 um), then open; T = 1 ms; command steps 0.01 V/sample, a 0.5 V jump at
    closing->hold."""
    T = 1e-3
    t = np.arange(4000) * T
    phase = ["closing"] * 1000 + ["hold"] * 1000 + ["opening"] * 1000 + ["open"] * 1000
    xr = np.where(np.arange(4000) < 1000, 1e-5, np.nan)
    xr[2000:3000] = 2e-5
    x = np.zeros(4000)
    x[:1000] = 1e-5 + 0.2e-6
    x[2000:3000] = 2e-5 - 0.1e-6
    f = np.zeros(4000)
    f[1000:2000] = 20e-3 + np.where(np.arange(1000) % 2, 1e-3, -1e-3)
    u = np.cumsum(np.full(4000, 0.01))
    u[1000:] += 0.5
    return t, phase, x, xr, f, u


def test_metrics_windows_match_hand_computed_values() -> None:
    t, phase, x, xr, f, u = _record()
    m = grasp_metrics(t, phase, x, xr, f, 20e-3, u, settle_time=0.1)
    # position window: closing and opening minus the first 0.1 s of each: 900 + 900 samples
    assert m.position_samples == 1800
    assert m.position_rmse_m == pytest.approx(math.sqrt((0.2e-6**2 + 0.1e-6**2) / 2), rel=1e-9)
    assert m.force_samples == 1000
    assert m.force_rmse_n == pytest.approx(1e-3, rel=1e-9)
    assert m.overall_time_s == pytest.approx(3.0)
    assert m.max_command_jump_v == pytest.approx(0.51)
    assert m.max_in_phase_step_v == pytest.approx(0.01)
    assert [s["to"] for s in m.switches] == ["hold", "opening", "open"]


def test_phase_segments() -> None:
    t, phase, *_ = _record()
    segs = phase_segments(t, phase)
    assert [s[0] for s in segs] == ["closing", "hold", "opening", "open"]
    assert segs[1][1:] == pytest.approx((1.0, 2.0))


def test_grasp_record_joins_late_commands_by_stamp_and_gives_the_same_figures() -> None:
    """The record of the hand-computed grasp, its commands arriving in reverse order and the
    last one missing (still in flight): the hand-computed figures, the last command bridged by
    the one before (so the final step is 0, not NaN)."""
    from piezo_ros.grasp.record import GraspRecord

    t, phase, x, xr, f, u = _record()
    rec = GraspRecord(settle_time=0.1)
    for k in range(len(t)):
        rec.add(round(t[k] * 1e9), GraspPhase(phase[k]), x[k], xr[k], f[k])
    for k in reversed(range(len(t) - 1)):
        rec.command(round(t[k] * 1e9), u[k])
    m = rec.metrics(20e-3)
    assert m.position_samples == 1800
    assert m.position_rmse_m == pytest.approx(math.sqrt((0.2e-6**2 + 0.1e-6**2) / 2), rel=1e-9)
    assert m.force_rmse_n == pytest.approx(1e-3, rel=1e-9)
    assert m.overall_time_s == pytest.approx(3.0)
    assert m.max_command_jump_v == pytest.approx(0.51)
    assert m.max_in_phase_step_v == pytest.approx(0.01)
