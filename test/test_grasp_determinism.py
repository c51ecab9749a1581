"""Determinism of the grasp cores: the same messages in another arrival order give bit-identical
observer and supervisor outputs when the samples are joined by stamp (grasp.sync.StampJoin)
and the grasp request is scheduled by sample time; pairing "the newest force" on arrival, as a
node that does not join, gives different outputs for the same messages."""

from __future__ import annotations

import math
import random
from collections import deque
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from test_grasp_closed_loop import _run

from piezo_ros.grasp import (
    ForceObserver,
    ForceObserverParams,
    GraspParams,
    GraspScheme,
    GraspSupervisor,
)
from piezo_ros.grasp.sync import StampJoin, needs_recovery

T = 5e-4
NS = 500_000  # T in ns
NUM, DEN = [13.8e-6 / 2e-3], [1.0, 1.0 / 2e-3]


@pytest.fixture(scope="module")
def messages() -> list[tuple[int, float, float, float]]:
    """(stamp, position, command that acted before the sample, force) of a recorded grasp."""
    run, _ = _run(GraspScheme.SWITCHING, seed=3, duration=4.0)
    u_prev = np.concatenate(([0.0], run.command[:-1]))
    return [
        (k * NS, float(x), float(u), float(f))
        for k, (x, u, f) in enumerate(zip(run.position, u_prev, run.force, strict=True))
    ]


def _cores() -> tuple[ForceObserver, GraspSupervisor]:
    obs = ForceObserver(ForceObserverParams.from_continuous(NUM, DEN, T, tip_stiffness=1e3))
    sup = GraspSupervisor(GraspParams())
    sup.schedule("grasp", at=0.05, scheme="switching")
    return obs, sup


def _record(est: Any, out: Any) -> tuple[str, str]:
    """(phase, every output as text): repr keeps all digits and compares NaN equal to NaN."""
    return out.phase.value, repr(
        (
            est.force,
            est.contact,
            est.sensor_fault.value,
            out.position_target,
            out.force_target,
            out.event,
        )
    )


def _queues(stamp: int, x: float, u: float, f: float) -> dict[str, deque]:
    """One topic queue per subscription; the observer's estimate is appended when it is made."""
    return {
        "obs/joint_states": deque([(stamp, (x, u))]),
        "obs/force": deque([(stamp, f)]),
        "sup/joint_states": deque([(stamp, x)]),
        "sup/force_estimate": deque(),
    }


def _deliveries(rng: random.Random, queues: dict[str, deque]) -> Iterator[tuple[str, Any]]:
    """Messages from random non-empty topics (DDS keeps the order within a topic only)."""
    while True:
        ready = [name for name, q in queues.items() if q]
        if not ready:
            return
        name = rng.choice(ready)
        yield name, queues[name].popleft()


def run_joined(msgs: list[tuple[int, float, float, float]], seed: int) -> list[tuple[str, str]]:
    """Observer and supervisor behind StampJoin; a new sample only once the last one is done
    (lock-step), the messages of each sample in a random order."""
    rng = random.Random(seed)
    obs, sup = _cores()
    obs_join = StampJoin(["joint_states", "force"])
    sup_join = StampJoin(["joint_states", "force_estimate"])
    est_of: dict[int, Any] = {}
    out: list[tuple[str, str]] = []
    for msg in msgs:
        queues = _queues(*msg)
        done = False
        for name, (st, value) in _deliveries(rng, queues):
            node, channel = name.split("/")
            join = obs_join if node == "obs" else sup_join
            for sample in join.push(channel, st, value):
                if node == "obs":
                    (xk, uk), fk = sample.values["joint_states"], sample.values.get("force")
                    est_of[sample.stamp_ns] = obs.update(xk, uk, fk)
                    est = est_of[sample.stamp_ns]
                    queues["sup/force_estimate"].append((sample.stamp_ns, est.force))
                else:
                    res = sup.update(
                        sample.stamp_ns * 1e-9,
                        sample.values["joint_states"],
                        sample.values["force_estimate"],
                    )
                    out.append(_record(est_of[sample.stamp_ns], res))
                    done = True
            if done:
                break
        assert done, "lock-step stalled"
    return out


def run_newest(msgs: list[tuple[int, float, float, float]], seed: int) -> list[tuple[str, str]]:
    """The same cores, each node acting on joint_states with the newest force it has."""
    rng = random.Random(seed)
    obs, sup = _cores()
    f_obs, f_sup = 0.0, 0.0
    out: list[tuple[str, str]] = []
    est = None
    for msg in msgs:
        queues = _queues(*msg)
        for name, (st, value) in _deliveries(rng, queues):
            if name == "obs/force":
                f_obs = value
            elif name == "obs/joint_states":
                est = obs.update(value[0], value[1], f_obs)
                queues["sup/force_estimate"].append((st, est.force))
            elif name == "sup/force_estimate":
                f_sup = value
            else:
                res = sup.update(st * 1e-9, value, f_sup)
                out.append(_record(est, res) if est is not None else ("", "no estimate yet"))
                break
    return out


def test_joined_cores_are_bit_identical_for_any_arrival_order(messages):
    a = run_joined(messages, seed=1)
    b = run_joined(messages, seed=2)
    assert len(a) == len(messages)
    assert a == b
    phases = {phase for phase, _ in a}  # the grasp really ran: contact, hold, opening
    assert {"closing", "contact", "hold", "opening"} <= phases


def test_newest_value_pairing_depends_on_arrival_order(messages):
    """What the test guards against: same messages, other order, other decisions."""
    assert run_newest(messages, seed=1) != run_newest(messages, seed=2)


def test_join_waits_for_every_required_channel_and_releases_in_stamp_order():
    j = StampJoin(["js", "f"])
    assert j.push("js", 0, "x0") == []
    assert j.push("js", NS, "x1") == []  # sample 0 still waits for its force
    out = j.push("f", 0, "f0")
    assert [(s.stamp_ns, s.values, s.complete) for s in out] == [(0, {"js": "x0", "f": "f0"}, True)]
    assert j.push("f", NS, "f1")[0].values == {"js": "x1", "f": "f1"}


def test_join_releases_a_sample_incomplete_only_when_its_message_was_lost():
    j = StampJoin(["js", "f"])
    j.push("js", 0, "x0")
    j.push("js", NS, "x1")
    out = j.push("f", NS, "f1")  # f moved past 0: f0 is lost
    assert [(s.stamp_ns, s.complete) for s in out] == [(0, False), (NS, True)]
    assert j.incomplete == 1
    assert j.push("f", 0, "f0-late") == [] and j.late == 1


def test_join_optional_channels_and_depth():
    j = StampJoin(["js", "f", "state"], required=["js"])
    assert j.push("js", 0, 1.0)[0].values == {"js": 1.0}
    d = StampJoin(["js", "f"], depth=2)
    for k in range(2):
        assert d.push("js", k * NS, k) == []
    assert [s.stamp_ns for s in d.push("js", 2 * NS, 2)] == [0]  # bounded memory
    with pytest.raises(ValueError):
        StampJoin(["a"], required=["b"])
    with pytest.raises(ValueError):
        d.push("nope", 0, 0)


def test_join_required_channels_change_and_a_caller_gives_up_waiting():
    j = StampJoin(["js", "u", "f"], required=["js", "u", "f"])
    j.push("js", 0, "x0")
    j.push("u", 0, "u0")
    assert j.newest("u") == 0 and j.newest("f") is None
    # the force source went away: sample 0 no longer waits for it
    out = j.set_required(["js", "u"])
    assert [(s.stamp_ns, s.values, s.complete) for s in out] == [(0, {"js": "x0", "u": "u0"}, True)]
    assert j.set_required(["js", "u"]) == []
    with pytest.raises(ValueError):
        j.set_required([])
    # a wall-clock fallback releases the waiting samples up to a stamp, incomplete, in order
    j3 = StampJoin(["js", "u"])
    for k in range(3):
        j3.push("js", k * NS, k)
    out = j3.release_through(NS)
    assert [(s.stamp_ns, s.complete) for s in out] == [(0, False), (NS, False)]
    assert len(j3) == 1 and j3.incomplete == 2
    assert j3.push("u", NS, "late") == [] and j3.late == 1
    assert [(s.stamp_ns, s.complete) for s in j3.push("u", 2 * NS, "u2")] == [(2 * NS, True)]


def test_scheduled_request_takes_effect_at_its_sample_time():
    sup = GraspSupervisor(GraspParams())
    sup.schedule("grasp", at=0.0105, scheme="monitoring")
    phases = [sup.update(k * T, 0.0, 0.0).phase.value for k in range(30)]
    assert phases[20] == "idle" and phases[21] == "closing"  # 21 * 0.5 ms >= 10.5 ms
    ((t, action, res),) = sup.request_results
    assert math.isclose(t, 21 * T) and action == "grasp" and res.accepted
    assert sup.scheme is GraspScheme.MONITORING


def test_needs_recovery_from_the_first_stamp():
    assert not needs_recovery(0, T)
    assert needs_recovery(NS, T) and needs_recovery(10**12, T)
