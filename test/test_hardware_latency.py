"""CommandPipe: a free-running plant applies each command exactly latency_steps after the sample
it answers, whichever way the race with the tick went, and reports the latency it saw."""

from __future__ import annotations

import random

import numpy as np
import pytest

from piezo_ros.control import load_controller_config, make_controller, make_reference
from piezo_ros.control.closed_loop import run_closed_loop
from piezo_ros.hardware import CommandPipe
from piezo_ros.physics import Plant, load_preset

from conftest import CONFIG


def _free_running(pipe: CommandPipe | None, arrival_lag, n: int, latency: int, seed: int = 5):
    """Ticks of a free-running plant.  At tick k the plant holds ``pipe.apply(k)`` over
    [t_k, t_k+1) (or, without a pipe, the newest command received) and publishes y_k; the
    controller's answer to y_k arrives before tick k + 1 + arrival_lag(k)."""
    model, gains = load_controller_config(CONFIG / "controller_ch4.yaml")
    ctrl = make_controller("iodsmc", model.replace(latency_steps=latency), gains["iodsmc"])
    ref = make_reference("sine", amplitude=8e-6, frequency=1.0, offset=8e-6)
    plant = Plant(load_preset("ch4_stage"), seed=seed)
    dt = plant.sample_time
    in_flight: dict[int, list[tuple[int, float]]] = {}
    newest = 0.0
    ys, us = [], []
    for k in range(n):
        for sample, volts in in_flight.pop(k, []):
            if pipe is not None:
                pipe.push(sample, volts)
            newest = volts
        held = pipe.apply(k) if pipe is not None else newest
        y = plant.peek().position
        plant.step(held)
        if k == 0:
            ctrl.reset(y, 0.0)
        u = ctrl.update(ref(k * dt), y, ref((k + 1) * dt)).u
        in_flight.setdefault(k + 1 + arrival_lag(k), []).append((k, u))
        ys.append(y)
        us.append(u)
    return np.asarray(ys), np.asarray(us)


def _offline(n: int, latency: int, seed: int = 5):
    model, gains = load_controller_config(CONFIG / "controller_ch4.yaml")
    ctrl = make_controller("iodsmc", model.replace(latency_steps=latency), gains["iodsmc"])
    ref = make_reference("sine", amplitude=8e-6, frequency=1.0, offset=8e-6)
    return run_closed_loop(
        Plant(load_preset("ch4_stage"), seed=seed), ctrl, ref, n * 5e-4, latency_steps=latency
    )


N = 1500


def test_on_time_commands_give_the_offline_latency_loop_bit_for_bit():
    pipe = CommandPipe(latency_steps=1)
    ys, us = _free_running(pipe, lambda k: 0, N, latency=1)
    ref = _offline(N, 1)
    assert np.array_equal(ys, ref.position) and np.array_equal(us, ref.u)
    assert pipe.late == 0 and set(pipe.seen) == {1}


def test_a_racing_controller_still_gets_the_declared_latency():
    """Answers arriving 0 or 1 tick late at random, latency 2 declared: the same run as the
    offline loop with latency 2, nothing late."""
    rng = random.Random(4)
    pipe = CommandPipe(latency_steps=2)
    ys, us = _free_running(pipe, lambda k: rng.choice((0, 1)), N, latency=2)
    ref = _offline(N, 2)
    assert np.array_equal(ys, ref.position) and np.array_equal(us, ref.u)
    assert pipe.late == 0 and pipe.seen_max == 2 and set(pipe.seen) == {2}


def test_newest_command_free_running_depends_on_the_race():
    """The plant without the pipe: the same controller, other arrival luck, another run."""
    rng = random.Random(4)
    a = _free_running(None, lambda k: 0, N, latency=1)[0]
    b = _free_running(None, lambda k: rng.choice((0, 1)), N, latency=1)[0]
    assert not np.array_equal(a, b)


def test_late_commands_are_held_counted_and_applied_at_the_next_tick():
    pipe = CommandPipe(latency_steps=1, initial=0.5)
    assert pipe.apply(0) == 0.5 and pipe.late == 0  # nothing due before sample 0 answers
    pipe.push(0, 1.0)
    assert pipe.apply(1) == 1.0
    assert pipe.apply(2) == 1.0 and pipe.late == 1  # sample 1's command not here: hold
    pipe.push(1, 2.0)  # it comes late
    assert pipe.apply(3) == 2.0  # applied one tick late (no newer due)
    pipe.push(2, 3.0)
    pipe.push(3, 4.0)
    assert pipe.apply(4) == 4.0 and pipe.stale == 1  # sample 2's never applied
    pipe.push(3, 9.0)
    assert pipe.stale == 2  # answers a sample already applied
    assert pipe.seen_max == 2 and pipe.seen[1] == 2 and pipe.seen[2] == 1
    st = pipe.status()
    assert st["latency_steps"] == "1" and st["latency_seen_max"] == "2"
    assert st["latency_seen"] == "1: 2, 2: 1" and st["late_ticks"] == "1"


def test_early_commands_wait_for_their_tick():
    pipe = CommandPipe(latency_steps=3)
    pipe.push(0, 7.0)
    assert [pipe.apply(k) for k in range(4)] == [0.0, 0.0, 0.0, 7.0]


def test_latency_is_validated():
    with pytest.raises(ValueError):
        CommandPipe(latency_steps=-1)
