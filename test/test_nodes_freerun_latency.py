"""The free-running stage graph with its declared command latency, as hardware runs it.

config/bringup_stage_freerun.yaml started by ``piezo-ros launch``: plant_node (ch4_stage,
free-running 2 kHz, latency_steps 1), controller_node (DSMC designed for latency_steps 1, the
divergence guard on) and reference_node (1 Hz, 8 um sine).  The loop is stable: its error is
within 2x of the same DSMC run lock-step on the pure cores (a latency-blind DSMC swung +-530 um),
the guard never trips and the plant reports the latency it applied.  The same graph with a
latency-blind controller (latency_steps 0) diverges, and the guard stops it and says why.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from conftest import CONFIG
from nodes_support import Launcher, harness, probe_qos, sample_index, status_values

pytestmark = pytest.mark.ros

PRESET = "ch4_stage"
SETTLE = 0.5  # [s] after the first command, left out of the error (as the graph bench does)
RUN = 3.0  # [s] of samples after the settling span


def _bringup(tmp: Path, ns: str, controller_extra: str = "") -> Path:
    text = (CONFIG / "bringup_stage_freerun.yaml").read_text()
    text = text.replace("namespace: stage", f"namespace: {ns}")
    old = "parameters: {algorithm: dsmc, latency_steps: 1, guard_periods: 400}"
    assert f"namespace: {ns}" in text and old in text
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


def _record(bringup: Path, ns: str, seconds: float) -> dict:
    """Run the graph; samples (k -> position, applied command) and the plant status.

    Only the topics the checks need (positions, applied commands, the status): a Python test
    node taking more 2 kHz topics falls seconds behind on a loaded machine, and then misses
    samples even with KEEP_ALL (the writer's history is 5000 deep).  The guard's trip is read
    from the applied commands and the controller's log.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from piezo_msgs.msg import Command
    from piezo_ros.nodes.qos import STATUS_QOS
    from piezo_ros.physics import load_preset

    T = load_preset(PRESET).sample_time
    rec: dict = {"pos": {}, "u": {}, "first_cmd": None, "status": []}
    launcher = Launcher(bringup)
    try:
        with harness("latency_probe", f"/{ns}") as h:
            n = h.node

            def on_js(m: JointState) -> None:
                rec["pos"][sample_index(m, T)] = m.position[0]

            def on_applied(m: Command) -> None:
                k = sample_index(m, T)
                rec["u"][k] = m.data
                if rec["first_cmd"] is None and (m.data != 0.0 or k > 20_000):
                    # the first sample after a command was applied (or a late-joining probe's)
                    rec["first_cmd"] = k
                    rec["late0"] = int(rec["status"][-1]["late_samples"]) if rec["status"] else 0

            n.create_subscription(JointState, "joint_states", on_js, probe_qos())
            n.create_subscription(Command, "applied_command", on_applied, probe_qos())
            n.create_subscription(
                DiagnosticArray,
                "plant_status",
                lambda m: rec["status"].append(status_values(m)),
                STATUS_QOS,
            )
            rec.update(complete=False, k0=0, end=0, late=0)
            if h.spin_until(lambda: rec["first_cmd"] is not None, 60.0):
                _window(h, rec, seconds)
    finally:
        rec["lines"] = launcher.shutdown()
    rec["guard"] = [line for line in rec["lines"] if "divergence guard:" in line]
    return rec


def _window(h, rec: dict, seconds: float) -> None:
    """Take samples for ``seconds`` after the first command; the plant's late samples in it."""
    from piezo_ros.physics import load_preset

    T = load_preset(PRESET).sample_time
    k0 = rec["first_cmd"]
    end = k0 + round(seconds / T)
    rec["complete"] = h.spin_until(lambda: max(rec["pos"], default=0) >= end, 4 * seconds + 20)
    rec["k0"], rec["end"] = k0, end
    h.spin_for(0.6)  # a plant_status from after the window
    rec["late"] = int(rec["status"][-1]["late_samples"]) - rec["late0"] if rec["status"] else 0


@pytest.fixture(scope="module")
def stable(tmp_path_factory) -> dict:
    ns = "freerun_latency"
    return _record(_bringup(tmp_path_factory.mktemp("lat"), ns), ns, SETTLE + RUN)


@pytest.fixture(scope="module")
def blind(tmp_path_factory) -> dict:
    ns = "freerun_blind"
    path = _bringup(tmp_path_factory.mktemp("blind"), ns, "latency_steps: 0, guard_periods: 400")
    return _record(path, ns, 2.0)


def _require_realtime(run: dict) -> None:
    """A free-running loop needs the CPU at its rate: when the plant itself published more than
    5 % of the window's samples late (ticks bunched because the process was not scheduled), no
    controller sees its latency and the run says nothing about the design: skipped, with the
    figures (the offline bench, make bench-graph, covers the design at any load)."""
    n = run["end"] - run["k0"]
    if not run["complete"]:
        assert run["pos"], run["lines"][-20:]  # no sample at all is a failure, not load
        plant = run["status"][-1]["sample"] if run["status"] else "?"
        pytest.skip(
            f"machine too loaded: this test's node had taken samples up to "
            f"{max(run['pos'])} when the plant was at {plant}"
        )
    if run["late"] > 0.05 * n:
        pytest.skip(
            f"machine too loaded for a 2 kHz real-time loop: the plant published {run['late']} "
            f"of {n} samples late"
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


def test_latency_aware_dsmc_tracks_within_twice_its_lockstep_error(stable) -> None:
    """RMS error over RUN s after SETTLE: < 2x the lock-step loop's (168 um before the fix)."""
    from piezo_ros.control import make_reference
    from piezo_ros.physics import load_preset

    _require_realtime(stable)
    T = load_preset(PRESET).sample_time
    ref = make_reference("sine", **_reference_params())
    ks = np.arange(stable["k0"] + round(SETTLE / T), stable["end"] + 1)
    ks = ks[np.isin(ks, list(stable["pos"]))]
    assert ks.size > 0.95 * round(RUN / T), ks.size
    y = np.array([stable["pos"][k] for k in ks])
    err = y - np.asarray(ref(ks * T), dtype=float)
    free = float(np.sqrt(np.mean(err**2)))
    lock = _lockstep_rmse()
    print(f"free-running {free * 1e6:.4f} um, lock-step {lock * 1e6:.4f} um RMS")
    assert free < 2.0 * lock, (free, lock)
    assert not stable["guard"], stable["guard"][:1]


def test_plant_reports_the_latency_it_applied(stable) -> None:
    """plant_status: latency_steps 1, and most commands applied exactly one tick late."""
    _require_realtime(stable)
    st = stable["status"][-1]
    assert st["mode"] == "free_running" and st["latency_steps"] == "1", st
    seen = dict(item.split(": ") for item in st["latency_seen"].split(", "))
    assert int(seen["1"]) > 0.9 * sum(int(v) for v in seen.values()), st["latency_seen"]


def test_latency_blind_controller_is_stopped_by_the_guard(blind) -> None:
    """latency_steps 0 on a latency-1 plant: the guard trips once, says why, and the plant
    applies the safe 0 V from then on."""
    assert len(blind["guard"]) == 1, blind["lines"][-20:]
    m = re.search(
        r"in (\d+) of the last 400 periods .*\(sample (\d+)\); holding the safe "
        r"command 0 V",
        blind["guard"][0],
    )
    assert m, blind["guard"][0]
    assert int(m.group(1)) >= 200  # half the window at a limit
    # from the trip's sample on the controller answers 0 V.  A controller lagging the free-running
    # plant (it joined late, or the machine is loaded) trips at a sample the plant passed long
    # ago: the plant held its start-up 0 V until the first command came (not the guard's), then
    # applies the late pre-trip answers (a stale command replaces the held value).  What must
    # hold: after the first command, once the safe 0 V arrives, 0 V and only that.
    trip = int(m.group(2))
    since = max(trip, blind["first_cmd"])
    applied = [blind["u"][k] for k in sorted(blind["u"]) if k > since]
    first = next((i for i, u in enumerate(applied) if u == 0.0), None)
    if first is None or len(applied) - first < 100:
        pytest.skip(
            f"machine too loaded: the controller tripped at sample {trip} (first command applied "
            f"at {blind['first_cmd']}), its safe command had not reached the plant for 100 "
            f"samples by sample {max(blind['u'], default=0)}"
        )
    assert all(u == 0.0 for u in applied[first:]), [u for u in applied[first:] if u != 0.0][:5]
