"""Grasp-hold-release in a closed loop (pure core): toy gripper + observer + supervisor + the
incremental DSMC (11.9) and force PID (11.14) of piezo_ros.control with Table 11.2 gains."""

from __future__ import annotations

import numpy as np
import pytest
from test_grasp_sim import ToyGripper

from piezo_ros.control import ControllerModel, make_controller
from piezo_ros.grasp import (
    ForceObserver,
    ForceObserverParams,
    GraspParams,
    GraspPhase,
    GraspScheme,
    GraspSupervisor,
    SensorFault,
    run_grasp,
)

T, TAU, G0 = 5e-4, 2e-3, 13.8e-6
NUM, DEN = [G0 / TAU], [1.0, 1.0 / TAU]
DSMC = {
    "lambda_p": 4000.0,
    "lambda_i": 1.0,
    "ks": 0.0,
    "eps": 1e-6,
    "reaching": "s_next_zero",
    "model": "arx",
}  # Table 11.2 lambdas; arx = the exact first-order ZOH model of the toy
FORCE_PID = {"kp": 1.0, "ki": 3.0, "kd": 0.6}  # Table 11.2: 0.0010, 0.0030, 0.0006 V/mN in SI [V/N]


def _run(
    scheme: GraspScheme, seed: int = 1, duration: float = 8.0, hook=None, plant=None, **params
):
    model = ControllerModel.from_transfer_function(NUM, DEN, T, u_min=-2.0, u_max=10.0)
    plant = plant or ToyGripper(seed=seed)
    obs = ForceObserver(ForceObserverParams.from_continuous(NUM, DEN, T, tip_stiffness=1e3))
    sup = GraspSupervisor(GraspParams(**params))
    run = run_grasp(
        plant,
        make_controller("dsmc", model, DSMC),
        make_controller("force_pid", model, FORCE_PID),
        obs,
        sup,
        duration=duration,
        scheme=scheme,
        hook=hook,
    )
    return run, obs


@pytest.fixture(scope="module")
def runs():
    return {s: _run(s)[0] for s in GraspScheme}


@pytest.mark.parametrize("scheme", list(GraspScheme))
def test_closed_loop_visits_every_phase_in_order(runs, scheme: GraspScheme) -> None:
    run = runs[scheme]
    seq = [run.phase[0]] + [p for a, p in zip(run.phase, run.phase[1:], strict=False) if p is not a]
    assert seq == [
        GraspPhase.CLOSING,
        GraspPhase.CONTACT,
        GraspPhase.HOLD,
        GraspPhase.OPENING,
        GraspPhase.OPEN,
    ]


@pytest.mark.parametrize("scheme", list(GraspScheme))
def test_force_never_exceeds_grip_force_by_more_than_20_percent(runs, scheme: GraspScheme) -> None:
    run = runs[scheme]
    assert run.force_true.max() <= 1.2 * 20e-3
    hold = np.array([p is GraspPhase.HOLD for p in run.phase])
    assert abs(run.force_true[hold].mean() - 20e-3) < 2e-3  # and the grip force is really applied


@pytest.mark.parametrize("scheme", list(GraspScheme))
def test_no_command_jump_at_a_phase_switch(runs, scheme: GraspScheme) -> None:
    """|u_k - u_{k-1}| at every switch <= the largest per-sample change inside a phase."""
    m = runs[scheme].metrics()
    assert len(m.switches) >= 4
    assert m.max_command_jump_v <= m.max_in_phase_step_v
    # and independently of that comparison: below 0.1 V (the command spans about 6 V here)
    assert m.max_command_jump_v < 0.1


def test_switching_beats_monitoring_on_force_rmse(runs) -> None:
    sw, mon = runs[GraspScheme.SWITCHING].metrics(), runs[GraspScheme.MONITORING].metrics()
    assert sw.force_rmse_n < mon.force_rmse_n
    # the force loop leaves only the sensor noise (sigma 0.5 mN) plus a little
    assert sw.force_rmse_n < 0.6e-3
    assert 4.5 < sw.overall_time_s < 6.0  # 1.2 s closing + 2.7 s hold + 1.2 s opening


def test_force_spike_aborts_in_the_loop_and_gripper_opens() -> None:
    """A force above the safety limit for 10 ms during the hold aborts; the tips leave the wire.
    (A 2 ms spike would be rejected as an outlier by the observer, see test_grasp_observer.)"""

    def hook(k, t, y):
        if 6000 <= k < 6020:
            return type(y)(y.position, 40e-3, y.position_true, y.force_true)
        return None

    run, _ = _run(GraspScheme.SWITCHING, hook=hook, duration=8.0)
    assert run.phase[-1] is GraspPhase.ABORTED
    assert any("abort: force" in e for _, e in run.events)
    k_open = run.phase.index(GraspPhase.OPENING)
    assert 6000 <= k_open <= 6020
    assert run.force_true[-1] == 0.0


def test_stuck_force_sensor_in_hold_falls_back_to_model() -> None:
    """The sensor freezes during the hold: the observer flags it and force control goes on on the
    model estimate, holding the true force near f_grip."""
    frozen = {}

    def hook(k, t, y):
        if k >= 5000:
            frozen.setdefault("v", y.force)
            return type(y)(y.position, frozen["v"], y.position_true, y.force_true)
        return None

    run, obs = _run(GraspScheme.SWITCHING, hook=hook, duration=8.0, hold_time=2.7)
    hold = np.array([p is GraspPhase.HOLD for p in run.phase])
    late = hold & (np.arange(len(run.t)) > 5200)
    assert late.sum() > 1000
    assert abs(run.force_true[late].mean() - 20e-3) < 3e-3
    assert obs.sensor_fault is SensorFault.STUCK
    assert run.phase[-1] is GraspPhase.OPEN


def test_demo_plant_full_protocol_meets_table_11_3_goals() -> None:
    """The demo's plant (config/plant_ch11_gripper_demo.yaml) with the demo's controllers, the full
    Table 11.2 protocol: switching <= 0.20 um / 0.75 mN and better force RMSE than monitoring."""
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset("ch11_gripper_demo")
    model = ControllerModel.from_plant(desc)
    res = {}
    for scheme in GraspScheme:
        run = run_grasp(
            Plant(desc, seed=1),
            make_controller(
                "dsmc", model, {"lambda_p": 4000.0, "lambda_i": 1.0, "reaching": "s_next_zero"}
            ),
            make_controller("force_pid", model, FORCE_PID),
            ForceObserver(ForceObserverParams.from_plant(desc)),
            GraspSupervisor(GraspParams()),
            duration=8.0,
            scheme=scheme,
        )
        res[scheme] = run.metrics()
        assert run.phase[-1] is GraspPhase.OPEN
        assert run.force_true.max() <= 1.2 * 20e-3
        assert res[scheme].max_command_jump_v <= res[scheme].max_in_phase_step_v
        # a healthy sensor is never flagged; at most a few single readings at the contact onset are
        # rejected (the quasi-static model lags the contact transient by a sample)
        assert (~run.sensor_ok).sum() <= 5
    sw, mon = res[GraspScheme.SWITCHING], res[GraspScheme.MONITORING]
    assert sw.position_rmse_m <= 0.20e-6
    assert sw.force_rmse_n <= 0.75e-3
    assert sw.force_rmse_n < mon.force_rmse_n
    assert 5.0 < sw.overall_time_s < 5.5  # Table 11.3: 5.29 s
