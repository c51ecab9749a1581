"""GraspSupervisor: every transition of the latched (11.15) state machine on scripted inputs, the
abort paths, requests, and restore; sample counts checked against the Table 11.2 numbers."""

from __future__ import annotations

import math

import pytest

from piezo_ros.errors import ConfigError
from piezo_ros.grasp import ControlMode, GraspParams, GraspPhase, GraspScheme, GraspSupervisor

T = 5e-4


def _drive(sup: GraspSupervisor, n: int, k0: int, position, force):
    """Call update for samples k0..k0+n-1 with position(k)/force(k); return the outputs."""
    return [sup.update((k0 + i) * T, position(k0 + i), force(k0 + i)) for i in range(n)]


def test_defaults_are_table_11_2() -> None:
    p = GraspParams()
    assert (p.contact_force, p.grip_force, p.hold_time, p.sample_time) == (3.5e-3, 20e-3, 2.7, 5e-4)


def test_idle_holds_home_until_grasp_requested() -> None:
    sup = GraspSupervisor(GraspParams(home_position=1e-6))
    out = sup.update(0.0, 0.0, 0.0)
    assert out.phase is GraspPhase.IDLE and out.mode is ControlMode.POSITION
    assert out.position_target == 1e-6 and math.isnan(out.force_target)


def test_closing_ramp_has_the_approach_speed_and_starts_at_the_measured_position() -> None:
    sup = GraspSupervisor(GraspParams(approach_speed=50e-6))
    assert sup.request("grasp", t=0.1, position=2e-6).accepted
    outs = [sup.update(0.1 + k * T, 2e-6, 0.0) for k in range(100)]
    assert all(o.phase is GraspPhase.CLOSING for o in outs)
    assert outs[0].position_target == pytest.approx(2e-6, abs=1e-15)
    assert outs[99].position_target - outs[0].position_target == pytest.approx(
        50e-6 * 99 * T, rel=1e-9
    )


@pytest.mark.parametrize("scheme", list(GraspScheme))
def test_full_cycle_every_transition(scheme: GraspScheme) -> None:
    """IDLE -> CLOSING -> CONTACT -> HOLD -> OPENING -> OPEN with the hold lasting 2.7 s = 5400
    samples."""
    p = GraspParams(scheme=scheme)
    sup = GraspSupervisor(p)
    sup.request("grasp", t=0.0, position=0.0)

    def force(k: int) -> float:  # ramps from 0 at k = 1900 by 0.05 mN/sample, then 20 mN
        return max(0.0, (k - 1900) * 0.05e-3) if k < 2400 else 20e-3

    outs = []
    x = 60e-6
    for k in range(11000):  # the tip sits on the object, then follows the opening ramp
        out = sup.update(k * T, x, force(k) if sup.phase is not GraspPhase.OPENING else 0.0)
        outs.append(out)
        if out.phase is GraspPhase.OPENING:
            x = out.position_target
    phases = [o.phase for o in outs]
    changes = [(k, phases[k]) for k in range(1, len(phases)) if phases[k] is not phases[k - 1]]
    seq = [ph for _, ph in changes]
    assert seq[:4] == [GraspPhase.CONTACT, GraspPhase.HOLD, GraspPhase.OPENING, GraspPhase.OPEN]
    k_c = changes[0][0]
    # contact: |f| >= f0 on contact_samples (2) consecutive samples; f = 3.5 mN first at k = 1970
    assert k_c == 1971
    k_h, k_o = changes[1][0], changes[2][0]
    if scheme is GraspScheme.SWITCHING:
        assert outs[k_c].mode is ControlMode.FORCE and outs[k_c].force_target == 20e-3
        # settled: within 2 mN of f_grip (18 mN at k = 2260) for settle_time 0.02 s = 40 samples
        assert k_h == 2260 + 40
        assert k_o - k_c == 5400  # hold timer counts from the contact switch, eq. (11.15)
        assert outs[k_h].mode is ControlMode.FORCE
    else:
        assert outs[k_c].mode is ControlMode.POSITION  # keeps closing under position control
        assert k_h == 2300  # f >= f_grip first at k = 2300
        assert outs[k_h].mode is ControlMode.HOLD  # constant voltage
        assert k_o - k_h == 5400
    # opening starts at the measured position and ramps back to home at v_r: 60 um / 50 um/s = 1.2 s
    assert outs[k_o].position_target == pytest.approx(60e-6, abs=1e-12)
    assert outs[k_o].mode is ControlMode.POSITION
    assert changes[3][0] - k_o == pytest.approx(60e-6 / 50e-6 / T, abs=2)
    assert "grasp complete" in outs[changes[3][0]].event


def test_opening_ends_open_when_home_reached() -> None:
    sup = GraspSupervisor(GraspParams())
    sup.request("grasp", t=0.0, position=0.0)
    sup.update(0.0, 0.0, 0.0)
    assert sup.request("release", t=T, position=10e-6).accepted
    outs = _drive(sup, 600, 2, lambda k: max(0.0, 10e-6 - (k - 2) * T * 50e-6), lambda k: 0.0)
    k_open = next(i for i, o in enumerate(outs) if o.phase is GraspPhase.OPEN)
    assert k_open == pytest.approx(10e-6 / 50e-6 / T, abs=2)  # 400 samples of ramp
    assert "grasp complete" in outs[k_open].event


def test_force_above_limit_aborts_to_opening_and_says_why() -> None:
    sup = GraspSupervisor(GraspParams(force_limit=30e-3, force_limit_samples=2))
    sup.request("grasp", t=0.0, position=0.0)
    _drive(sup, 10, 0, lambda k: 50e-6, lambda k: 10e-3)
    assert sup.phase is GraspPhase.HOLD or sup.phase is GraspPhase.CONTACT
    out = sup.update(10 * T, 50e-6, 31e-3)
    assert out.phase is not GraspPhase.OPENING  # one sample above the limit is not enough
    out = sup.update(11 * T, 50e-6, 31e-3)
    assert out.phase is GraspPhase.OPENING and out.mode is ControlMode.POSITION
    assert out.event.startswith("abort: force 31.00 mN > limit 30.00 mN")
    assert sup.aborted
    outs = _drive(sup, 2000, 12, lambda k: max(0.0, 50e-6 - (k - 12) * T * 100e-6), lambda k: 0.0)
    assert outs[-1].phase is GraspPhase.ABORTED  # after an abort the rest phase says so
    # abort speed 100 um/s: 50 um in 0.5 s = 1000 samples
    k_rest = next(i for i, o in enumerate(outs) if o.phase is GraspPhase.ABORTED)
    assert k_rest == pytest.approx(1000, abs=2)


def test_no_contact_within_max_travel_aborts() -> None:
    sup = GraspSupervisor(GraspParams(max_travel=10e-6, approach_speed=50e-6))
    sup.request("grasp", t=0.0, position=0.0)
    outs = _drive(sup, 500, 0, lambda k: k * T * 50e-6, lambda k: 0.0)
    k = next(i for i, o in enumerate(outs) if o.phase is GraspPhase.OPENING)
    assert k == 401  # 10 um / (50 um/s) = 0.2 s = 400 samples
    assert "no contact within 10 um" in outs[k].event


def test_abort_request_and_lost_controller_abort() -> None:
    sup = GraspSupervisor(GraspParams())
    assert not sup.request("abort", t=0.0, position=0.0).accepted  # nothing to abort
    sup.request("grasp", t=0.0, position=0.0)
    sup.update(0.0, 0.0, 0.0)
    sup.abort("no controller_state for 0.50 s", t=T, position=1e-6)
    out = sup.update(2 * T, 1e-6, 0.0)
    assert out.phase is GraspPhase.OPENING and "abort: no controller_state" in out.event


def test_requests_refused_with_reasons() -> None:
    sup = GraspSupervisor(GraspParams())
    assert "phase is idle" in sup.request("release", t=0.0, position=0.0).message
    assert sup.request("grasp", t=0.0, position=0.0).accepted
    assert "phase is closing" in sup.request("grasp", t=0.0, position=0.0).message
    assert "unknown action" in sup.request("squeeze", t=0.0, position=0.0).message
    sup2 = GraspSupervisor(GraspParams())
    assert not sup2.request("grasp", t=0.0, position=math.nan).accepted


def test_grasp_request_overrides_scheme_force_and_hold_time() -> None:
    sup = GraspSupervisor(GraspParams())
    sup.request(
        "grasp", t=0.0, position=0.0, scheme="monitoring", force_target=10e-3, hold_time=0.5
    )
    assert sup.scheme is GraspScheme.MONITORING
    assert sup.active_params.grip_force == 10e-3 and sup.active_params.hold_time == 0.5
    assert sup.params.grip_force == 20e-3  # configured defaults untouched
    r = GraspSupervisor(GraspParams()).request("grasp", t=0, position=0, force_target=40e-3)
    assert not r.accepted and "force_limit" in r.message  # f_grip above the safety limit refused


def test_hold_time_zero_holds_until_release() -> None:
    sup = GraspSupervisor(GraspParams(hold_time=0.0))
    sup.request("grasp", t=0.0, position=0.0)
    outs = _drive(sup, 20000, 0, lambda k: 60e-6, lambda k: 20e-3)
    assert outs[-1].phase is GraspPhase.HOLD
    assert sup.request("release", t=20000 * T, position=60e-6).accepted
    assert sup.phase is GraspPhase.OPENING


def test_restore_resumes_hold_without_restarting_the_grasp() -> None:
    sup = GraspSupervisor(GraspParams())
    sup.restore(
        GraspPhase.HOLD, t=10.0, position=60e-6, scheme=GraspScheme.SWITCHING, time_in_phase=1.0
    )
    out = sup.update(10.0, 60e-6, 20e-3)
    assert out.phase is GraspPhase.HOLD and out.mode is ControlMode.FORCE
    assert out.time_in_phase == pytest.approx(1.0)
    outs = _drive(sup, 4000, 20001, lambda k: 60e-6, lambda k: 20e-3)
    k = next(i for i, o in enumerate(outs) if o.phase is GraspPhase.OPENING)
    assert (20001 + k) * T == pytest.approx(10.0 - 1.0 + 2.7, abs=T)


@pytest.mark.parametrize(
    ("key", "value", "rule"),
    [
        ("grip_force", 1e-3, "must be > contact_force"),
        ("force_limit", 10e-3, "must be > grip_force"),
        ("approach_speed", -1.0, "must be in"),
        ("contact_samples", 0, "integer >= 1"),
    ],
)
def test_params_errors_name_source_key_and_rule(key: str, value: object, rule: str) -> None:
    with pytest.raises(ConfigError, match=rf"sup\.yaml: {key} = .*{rule}"):
        GraspParams(**{key: value, "source": "sup.yaml"})


def test_params_from_mapping_parses_scheme_and_rejects_bad_values() -> None:
    assert GraspParams.from_mapping({"scheme": "monitoring"}).scheme is GraspScheme.MONITORING
    with pytest.raises(
        ConfigError, match=r"s\.yaml: scheme = 'pinch', must be one of switching, monitoring"
    ):
        GraspParams.from_mapping({"scheme": "pinch"}, "s.yaml")


def test_negative_force_estimate_is_not_contact() -> None:
    """A large negative estimate (an estimation error) neither switches to contact nor goes unseen
    by the safety limit, which acts on |f|."""
    sup = GraspSupervisor(GraspParams())
    sup.request("grasp", t=0.0, position=0.0)
    outs = _drive(sup, 50, 0, lambda k: 0.0, lambda k: -10e-3)
    assert all(o.phase is GraspPhase.CLOSING for o in outs)
    outs = _drive(sup, 3, 50, lambda k: 0.0, lambda k: -40e-3)
    assert outs[-1].phase in (GraspPhase.OPENING, GraspPhase.ABORTED)
    assert (
        "abort: force 40.00 mN" in sup.events[-2][1] or "abort: force 40.00 mN" in sup.events[-1][1]
    )


def test_scheduled_request_outcome_and_unschedule() -> None:
    """A scheduled grasp applies at the first sample stamped >= its time and hands out its
    outcome once; an unscheduled one never applies; the request's approach_speed is the
    ramp's slope."""
    sup = GraspSupervisor(GraspParams())
    dropped = sup.schedule("grasp", at=0.0)
    assert sup.unschedule(dropped) and not sup.unschedule(dropped)
    token = sup.schedule("grasp", at=10 * T, approach_speed=80e-6, hold_time=0.0)
    outs = _drive(sup, 10, 0, lambda k: 1e-6, lambda k: 0.0)
    assert all(o.phase is GraspPhase.IDLE for o in outs) and sup.take_outcome(token) is None
    outs = _drive(sup, 11, 10, lambda k: 1e-6, lambda k: 0.0)
    assert outs[0].phase is GraspPhase.CLOSING
    res = sup.take_outcome(token)
    assert res is not None and res.accepted and sup.take_outcome(token) is None
    slope = (outs[10].position_target - outs[0].position_target) / (10 * T)
    assert slope == pytest.approx(80e-6, rel=1e-9)
    assert sup.active_params.hold_time == 0.0
    late = sup.schedule("grasp", at=0.0)  # a grasp runs: refused, with the reason
    sup.update(21 * T, 1e-6, 0.0)
    res = sup.take_outcome(late)
    assert res is not None and not res.accepted and "phase is closing" in res.message
