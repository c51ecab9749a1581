"""Divergence guard: trips on a loop that slams the limits or leaves the travel, never on a
loop that tracks; latched, with the reason and the sample."""

from __future__ import annotations

import math

import pytest

from piezo_ros.control import load_controller_config, make_controller, make_reference
from piezo_ros.control.guard import DivergenceGuard, GuardParams
from piezo_ros.errors import ConfigError
from piezo_ros.physics import Plant, load_preset

from conftest import CONFIG

TRAVEL = (-5e-6, 50e-6)  # ch4_stage: about 46 um at 10 V


def _run(kind: str, latency_design: int, n: int = 2000):
    """ch4_stage, 1 Hz 8 um sine, one sample of latency; the guard sits between law and plant."""
    model, gains = load_controller_config(CONFIG / "controller_ch4.yaml")
    ctrl = make_controller(kind, model.replace(latency_steps=latency_design), gains[kind])
    guard = DivergenceGuard(GuardParams.from_model(model, *TRAVEL, periods=100))
    plant = Plant(load_preset("ch4_stage"), seed=1)
    ref = make_reference("sine", amplitude=8e-6, frequency=1.0, offset=8e-6)
    dt = plant.sample_time
    ctrl.reset(plant.peek().position, 0.0)
    held = 0.0
    sent = []
    for k in range(n):
        y = plant.peek().position
        out = ctrl.update(ref(k * dt), y, ref((k + 1) * dt))
        dec = guard.check(k, out.u, y)
        plant.step(held)  # latency 1: the command of k - 1
        held = dec.u
        sent.append(dec)
    return guard, sent, plant


def test_guard_trips_on_the_diverging_lockstep_design_and_holds_the_safe_command():
    guard, sent, plant = _run("dsmc", latency_design=0)
    assert guard.tripped
    assert 99 <= guard.sample < 600  # the first full window
    assert "divergence guard" in guard.reason and "periods" in guard.reason
    assert str(guard.sample) in guard.reason
    after = sent[guard.sample :]
    assert all(d.u == 0.0 and d.tripped and d.reason == guard.reason for d in after)
    # with the safe command held the stage comes back to rest inside the travel
    assert TRAVEL[0] <= plant.peek().position <= TRAVEL[1]


def test_guard_never_trips_on_the_latency_designed_loop():
    guard, sent, _ = _run("dsmc", latency_design=1)
    assert not guard.tripped and guard.reason == "" and guard.sample == -1
    assert all(not d.tripped for d in sent)


def test_command_at_one_limit_trips_after_the_window():
    g = DivergenceGuard(
        GuardParams(
            u_min=-2.0,
            u_max=10.0,
            travel_min=0.0,
            travel_max=1e-4,
            periods=10,
            limit_fraction=1.0,
            safe_command=1.0,
        )
    )
    for k in range(9):
        assert g.check(k, 10.0, 5e-5).u == 10.0
    dec = g.check(9, 10.0, 5e-5)
    assert dec.tripped and dec.u == 1.0 and dec.sample == 9
    assert "10 of the last 10 periods (10 upper, 0 lower)" in dec.reason
    assert g.check(10, 3.0, 5e-5).u == 1.0  # latched
    g.reset()
    assert g.check(11, 3.0, 5e-5) == (3.0, False, "", -1)


def test_limit_fraction_counts_a_loop_slamming_between_both_limits():
    g = DivergenceGuard(
        GuardParams(
            u_min=-2.0, u_max=10.0, travel_min=0.0, travel_max=1e-4, periods=20, limit_fraction=0.5
        )
    )
    seq = [10.0, 4.0, -2.0, 4.0] * 10  # 50 % at the limits
    trips = [g.check(k, u, 5e-5).tripped for k, u in enumerate(seq)]
    assert trips.index(True) == 19
    g2 = DivergenceGuard(
        GuardParams(
            u_min=-2.0, u_max=10.0, travel_min=0.0, travel_max=1e-4, periods=20, limit_fraction=0.6
        )
    )
    assert not any(g2.check(k, u, 5e-5).tripped for k, u in enumerate(seq))


def test_position_outside_the_travel_trips_and_a_return_resets_the_count():
    g = DivergenceGuard(
        GuardParams(u_min=-2.0, u_max=10.0, travel_min=0.0, travel_max=1e-4, periods=5)
    )
    for k in range(4):
        assert not g.check(k, 1.0, 2e-4).tripped
    assert not g.check(4, 1.0, 5e-5).tripped  # back inside: count restarts
    for k in range(5, 9):
        assert not g.check(k, 1.0, -1e-5).tripped
    assert not g.check(9, 1.0, math.nan).tripped  # NaN: neither counts nor clears
    dec = g.check(10, 1.0, -1e-5)
    assert dec.tripped and "outside the travel [0.000, 100.000] um" in dec.reason


@pytest.mark.parametrize(
    "kw",
    [
        {"u_min": 1.0, "u_max": 1.0},
        {"travel_min": 1.0, "travel_max": 0.0},
        {"periods": 0},
        {"limit_fraction": 0.0},
        {"safe_command": 20.0},
        {"u_max": math.inf},
    ],
)
def test_params_are_validated(kw):
    base = {"u_min": -2.0, "u_max": 10.0, "travel_min": 0.0, "travel_max": 1e-4}
    with pytest.raises(ConfigError):
        GuardParams(**{**base, **kw})


def test_travel_from_the_model_when_none_is_configured():
    model, _ = load_controller_config(CONFIG / "controller_ch4.yaml")
    p = GuardParams.for_model(model, margin=0.5, periods=10)
    dc = model.dc_gain  # 5.461 um/V, limits -2 .. 10 V
    span = 12.0 * dc
    assert p.travel_min == pytest.approx(-2.0 * dc - 0.5 * span)
    assert p.travel_max == pytest.approx(10.0 * dc + 0.5 * span)
    assert (p.u_min, p.u_max, p.periods) == (-2.0, 10.0, 10)
