"""The stage graph with its declared command latency, as hardware runs it.

config/bringup_stage_freerun.yaml started by ``piezo-ros launch``: plant_node (ch4_stage,
latency_steps 1), controller_node (DSMC designed for latency_steps 1, the divergence guard on)
and reference_node (1 Hz, 8 um sine).

The design is checked on the plant's ``lockstep_latency`` mode: one sample per command, each
command applied exactly ``latency_steps`` samples after the sample it answers, so the run is the
same however loaded the machine is.  The loop is stable: its error is within 2x of the same DSMC
run lock-step on the pure cores (a latency-blind DSMC swung +-530 um) and the guard never trips;
every command the plant applied is the one answering ``latency_steps`` samples before (read from
the command and applied_command topics) and ``plant_status`` reports exactly that latency.  The
same graph with a latency-blind controller (latency_steps 0) diverges, and the guard stops it and
says why.

The bringup as it is (free-running at 2 kHz on the wall clock) is run too; a loop is real time only
if the machine gives it the CPU, so those checks read the run's own record (the latency at which
the plant applied the window's commands, from its ``latency_seen`` histogram) and skip with those
figures when the commands did not come at the declared latency.
"""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import CONFIG
from nodes_support import (
    Launcher,
    harness,
    latency_histogram,
    probe_qos,
    sample_index,
    status_values,
)

pytestmark = pytest.mark.ros

PRESET = "ch4_stage"
SETTLE = 0.5  # [s] after the first command, left out of the error (as the graph bench does)
RUN = 3.0  # [s] of samples after the settling span
LATENCY = 1  # [samples] the plant's latency_steps in the bringup
REALTIME_SHARE = 0.95  # a free-running window counts as real time with this share at LATENCY
PROBE = "latency_probe"
# lockstep_latency: the plant waits for this test's `gate`, which comes once the test's
# subscriptions have matched their publishers (a node that is up may not have matched yet: its
# first commands were lost); a stalled controller pauses simulated time (a timeout would hold a
# sample and say nothing about the design)
PACED = (
    "mode: lockstep_latency, latency_steps: 1, lockstep_timeout: 10.0, status_period: 0.1, "
    f"wait_for_nodes: [controller_node, reference_node, {PROBE}], wait_for_topics: [reference], "
    "wait_for_publishers: [gate]"
)
FREE = "mode: free_running, latency_steps: 1, status_period: 0.1"


def _bringup(tmp: Path, ns: str, plant: str, controller_extra: str = "") -> Path:
    text = (CONFIG / "bringup_stage_freerun.yaml").read_text()
    text = text.replace("namespace: stage", f"namespace: {ns}")
    old_plant = "parameters: {mode: free_running, latency_steps: 1}"
    old = "parameters: {algorithm: dsmc, latency_steps: 1, guard_periods: 400}"
    assert f"namespace: {ns}" in text and old in text and old_plant in text
    text = text.replace(old_plant, "parameters: {" + plant + "}")
    if controller_extra:
        text = text.replace(old, "parameters: {algorithm: dsmc, " + controller_extra + "}")
    path = tmp / f"bringup_{ns}.yaml"
    path.write_text(text)
    return path


def _reference_params() -> dict[str, float]:
    from piezo_ros.bringup import load_bringup
    from piezo_ros.nodes.reference_node import parse_params

    b = load_bringup(CONFIG / "bringup_stage_freerun.yaml")
    (ref,) = [s for s in b.nodes if s.executable == "reference_node"]
    return parse_params(ref.parameters["params"])


def _record(bringup: Path, ns: str, seconds: float, timeout: float, commands: bool) -> dict:
    """Run the graph; samples (k -> position, applied command, and with ``commands`` the
    command) and the plant status.

    Only the topics the checks need: a Python test node taking more 2 kHz topics falls seconds
    behind on a loaded machine, and then misses samples even with KEEP_ALL (the writer's history
    is 5000 deep).  The guard's trip is read from the controller's log.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Empty

    from piezo_msgs.msg import Command
    from piezo_ros.nodes.qos import STATUS_QOS
    from piezo_ros.physics import load_preset

    T = load_preset(PRESET).sample_time
    rec: dict = {"pos": {}, "u": {}, "cmd": {}, "first_cmd": None, "status": []}
    launcher = Launcher(bringup)
    try:
        with harness(PROBE, f"/{ns}") as h:
            n = h.node

            def on_js(m: JointState) -> None:
                rec["pos"][sample_index(m, T)] = m.position[0]

            def on_applied(m: Command) -> None:
                k = sample_index(m, T)
                rec["u"][k] = m.data
                if rec["first_cmd"] is None and (m.data != 0.0 or k > 20_000):
                    # the first sample after a command was applied (or a late-joining probe's)
                    rec["first_cmd"] = k
                    rec["status0"] = rec["status"][-1] if rec["status"] else None

            def on_command(m: Command) -> None:
                rec["cmd"][sample_index(m, T)] = m.data

            subs = [
                n.create_subscription(JointState, "joint_states", on_js, probe_qos()),
                n.create_subscription(Command, "applied_command", on_applied, probe_qos()),
            ]
            if commands:
                subs.append(n.create_subscription(Command, "command", on_command, probe_qos()))
            n.create_subscription(
                DiagnosticArray,
                "plant_status",
                lambda m: rec["status"].append(status_values(m)),
                STATUS_QOS,
            )
            rec.update(complete=False, k0=0, end=0)
            if commands:  # lockstep_latency: sample 0 waits for the gate
                matched = h.spin_until(lambda: all(s.get_publisher_count() for s in subs), 60.0)
                assert matched, launcher.lines[-20:]
                h.spin_for(0.3)  # let the writers' side of the match settle
                n.create_publisher(Empty, "gate", 1)
            if h.spin_until(lambda: rec["first_cmd"] is not None, 60.0):
                k0 = rec["first_cmd"]
                end = k0 + round(seconds / T)
                rec["k0"], rec["end"] = k0, end
                rec["complete"] = h.spin_until(lambda: max(rec["pos"], default=0) >= end, timeout)
                h.spin_for(0.6)  # a plant_status from after the window
    finally:
        rec["lines"] = launcher.shutdown()
    rec["guard"] = [line for line in rec["lines"] if "divergence guard:" in line]
    return rec


def _window_latency(run: dict) -> tuple[Counter[int], int, int]:
    """Over the window (two of the plant's status snapshots, one before it and one after): the
    latencies at which the plant applied commands, the ticks at which no new command had come,
    and the ticks the snapshots span."""
    before, after = run.get("status0"), run["status"][-1]

    def diff(key: str) -> int:
        return int(after[key]) - (int(before[key]) if before else 0)

    return latency_histogram(after) - latency_histogram(before), diff("late_ticks"), diff("sample")


def _graph(
    factory: pytest.TempPathFactory, ns: str, plant: str, blind: bool, seconds: float
) -> dict:
    """One recorded run of the bringup with the plant's ``plant`` parameters; ``blind``: the
    controller designed for latency 0.  A lockstep_latency run goes at the machine's pace (up
    to 300 s), a free-running one in real time (4x its length + 20 s for this test's node)."""
    paced = plant == PACED
    controller = "latency_steps: 0, guard_periods: 400" if blind else ""
    path = _bringup(factory.mktemp(ns), ns, plant, controller)
    return _record(path, ns, seconds, 300.0 if paced else 4 * seconds + 20, commands=paced)


def _run_fixture(name: str, plant: str, blind: bool, seconds: float) -> Any:
    """A module fixture ``name``: the run of :func:`_graph` in namespace ``name``."""

    @pytest.fixture(scope="module", name=name)
    def fixture(tmp_path_factory: pytest.TempPathFactory) -> dict:
        return _graph(tmp_path_factory, name, plant, blind, seconds)

    return fixture


paced = _run_fixture("paced", PACED, blind=False, seconds=SETTLE + RUN)
paced_blind = _run_fixture("paced_blind", PACED, blind=True, seconds=2.0)
stable = _run_fixture("stable", FREE, blind=False, seconds=SETTLE + RUN)
blind = _run_fixture("blind", FREE, blind=True, seconds=2.0)


def _require_complete(run: dict) -> None:
    assert run["first_cmd"] is not None and run["complete"], (
        f"samples up to {max(run['pos'], default=None)} of {run['end']}",
        run["lines"][-20:],
    )


def _require_realtime(run: dict) -> None:
    """A free-running loop is real time only when the machine gives it the CPU: the window's
    commands must have been applied at the declared latency (the plant's own record); otherwise
    the run says nothing about the design (the lockstep_latency tests cover it at any load):
    skipped, with the figures."""
    if not run["complete"]:
        assert run["pos"], run["lines"][-20:]  # no sample at all is a failure, not load
        plant = run["status"][-1]["sample"] if run["status"] else "?"
        pytest.skip(
            f"machine too loaded: this test's node had taken samples up to "
            f"{max(run['pos'])} when the plant was at {plant}"
        )
    seen, late, n = _window_latency(run)
    if seen[LATENCY] < REALTIME_SHARE * n:
        lags = np.repeat(list(seen), list(seen.values())) if seen else np.zeros(1)
        pytest.skip(
            f"machine too loaded for a 2 kHz real-time loop: of the {n} ticks around the window "
            f"{seen[LATENCY]} applied a command at latency {LATENCY}, "
            f"{seen.total() - seen[LATENCY]} at another (median {np.median(lags):g}, largest "
            f"{lags.max()} samples), {late} had no new command"
        )


def _lockstep_rmse() -> float:
    """The same DSMC, reference and plant run lock-step (latency 0) offline on the pure cores."""
    from piezo_ros.control import ControllerModel, make_controller, make_reference, rmse
    from piezo_ros.control.closed_loop import run_closed_loop
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset(PRESET)
    ref = make_reference("sine", **_reference_params())
    ctrl = make_controller("dsmc", ControllerModel.from_plant(desc), None)
    res = run_closed_loop(Plant(desc, seed=0), ctrl, ref, SETTLE + RUN)
    return rmse(res.error[round(SETTLE / desc.sample_time) :])


def _tracking_rmse(run: dict) -> float:
    """RMS error of the recorded positions over RUN s after SETTLE."""
    from piezo_ros.control import make_reference
    from piezo_ros.physics import load_preset

    T = load_preset(PRESET).sample_time
    ref = make_reference("sine", **_reference_params())
    ks = np.arange(run["k0"] + round(SETTLE / T), run["end"] + 1)
    ks = ks[np.isin(ks, list(run["pos"]))]
    assert ks.size > 0.95 * round(RUN / T), ks.size
    y = np.array([run["pos"][k] for k in ks])
    err = y - np.asarray(ref(ks * T), dtype=float)
    return float(np.sqrt(np.mean(err**2)))


def _applied_latency(run: dict) -> tuple[int, list[tuple[int, float, float]]]:
    """Samples m with both records where applied_command(m) (held over [t_m-1, t_m)) is not the
    command answering m - 1 - LATENCY (clamped by the amplifier): (compared, mismatches)."""
    from piezo_ros.physics import load_preset

    amp = load_preset(PRESET).amplifier
    pairs = [
        (m, u, amp.clamp(run["cmd"][m - 1 - LATENCY]))
        for m, u in sorted(run["u"].items())
        if m - 1 - LATENCY in run["cmd"]
    ]
    return len(pairs), [p for p in pairs if p[1] != p[2]]


def test_latency_aware_dsmc_tracks_within_twice_its_lockstep_error(paced) -> None:
    """lockstep_latency: RMS error over RUN s after SETTLE < 2x the lock-step loop's (168 um
    before the latency design); the guard never trips."""
    _require_complete(paced)
    got, lock = _tracking_rmse(paced), _lockstep_rmse()
    print(f"latency 1 {got * 1e6:.4f} um, lock-step {lock * 1e6:.4f} um RMS")
    assert got < 2.0 * lock, (got, lock)
    assert not paced["guard"], paced["guard"][:1]


def test_plant_applies_and_reports_exactly_its_declared_latency(paced) -> None:
    """lockstep_latency: every applied command is the one answering LATENCY samples before (the
    topics), and plant_status says latency 1 for every tick of the window (from a status before
    its first command to one after its end: a start-up race is not the latency's)."""
    _require_complete(paced)
    compared, wrong = _applied_latency(paced)
    assert compared > 0.95 * (paced["end"] - paced["k0"]), compared
    assert not wrong, wrong[:5]
    before, st = paced["status0"], paced["status"][-1]
    assert before is not None  # the plant publishes its status from start-up on (latched)
    assert st["mode"] == "lockstep_latency" and st["latency_steps"] == "1", st
    seen, late, _ = _window_latency(paced)
    # the ticks from the first status's sample to the last one's that had a command due
    due = int(st["sample"]) - max(int(before["sample"]), LATENCY)
    assert due > paced["end"] - paced["k0"], (before, st)
    assert seen == Counter({LATENCY: due}) and late == 0, (seen, late, due)
    assert st["timeouts"] == before["timeouts"], (before, st)


def test_latency_blind_controller_is_stopped_by_the_guard(paced_blind) -> None:
    """latency_steps 0 on a latency-1 plant: the guard trips once, says why, and from the
    trip's sample on the controller answers 0 V, which the plant applies one sample later."""
    run = paced_blind
    _require_complete(run)
    assert len(run["guard"]) == 1, run["lines"][-20:]
    m = re.search(
        r"in (\d+) of the last 400 periods .*\(sample (\d+)\); holding the safe "
        r"command 0 V",
        run["guard"][0],
    )
    assert m, run["guard"][0]
    assert int(m.group(1)) >= 200  # half the window at a limit
    trip = int(m.group(2))
    compared, wrong = _applied_latency(run)
    assert compared > 0.95 * (run["end"] - run["k0"]) and not wrong, (compared, wrong[:5])
    assert trip < run["end"] - 1000, (trip, run["end"])  # it diverged and tripped early
    assert any(u != 0.0 for k, u in run["u"].items() if k <= trip)  # it had been driving
    after = [u for k, u in sorted(run["u"].items()) if k >= trip + 1 + LATENCY]
    assert len(after) >= 1000 and all(u == 0.0 for u in after), after[:5]


def test_free_running_in_real_time_tracks_within_twice_its_lockstep_error(stable) -> None:
    """The bringup as it is, when its commands came at the declared latency: RMS error < 2x
    the lock-step loop's, the guard never trips, the plant reports its mode and latency."""
    _require_realtime(stable)
    got, lock = _tracking_rmse(stable), _lockstep_rmse()
    print(f"free-running {got * 1e6:.4f} um, lock-step {lock * 1e6:.4f} um RMS")
    assert got < 2.0 * lock, (got, lock)
    assert not stable["guard"], stable["guard"][:1]
    st = stable["status"][-1]
    assert st["mode"] == "free_running" and st["latency_steps"] == "1", st


def test_free_running_latency_blind_controller_is_stopped_by_the_guard(blind) -> None:
    """The same on the wall clock, when the window was real time: the guard trips once and the
    plant applies the safe 0 V from then on."""
    _require_realtime(blind)
    assert len(blind["guard"]) == 1, blind["lines"][-20:]
    m = re.search(r"\(sample (\d+)\); holding the safe command 0 V", blind["guard"][0])
    assert m, blind["guard"][0]
    trip = int(m.group(1))
    # Even a real-time window has a few late ticks: a tick applies the newest command that came,
    # at most the window's largest latency old, or holds the last one through a run of late
    # ticks.  So every tick from trip + that latency + the late ticks on applies a command
    # answering a sample after the trip: the safe 0 V, and only that.
    seen, late, _ = _window_latency(blind)
    since = trip + max(seen) + late + 1
    after = [(k, u) for k, u in sorted(blind["u"].items()) if k > since]
    assert len(after) >= 100, (since, max(blind["u"]), dict(seen), late)
    assert all(u == 0.0 for _, u in after), [a for a in after if a[1] != 0.0][:5]
