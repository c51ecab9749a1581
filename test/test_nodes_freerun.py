"""plant_node in free-running mode (wall-clock timer, zero-order hold), and mismatch detection.

Covers: the sample rate follows the wall clock with every sample published (late ones counted,
none skipped); the applied command is held between commands, so the samples equal
``simulate`` of a step command; silence is reported as a timeout while the plant keeps
holding; a QoS mismatch and a message-type mismatch on ``command`` are logged, not silent.
"""

from __future__ import annotations

import numpy as np
import pytest

from nodes_support import Harness, harness, node_process, probe_qos, status_values

pytestmark = pytest.mark.ros

NS = "/freerun_test"
PRESET = "ch4_stage"
SEED = 11
U_STEP = 2.0  # [V]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from piezo_msgs.msg import Command
    from piezo_ros.nodes.qos import SAMPLE_QOS, STATUS_QOS
    from piezo_ros.physics import load_preset

    t_step_ns = round(load_preset(PRESET).sample_time * 1e9)

    log = tmp_path_factory.mktemp("free") / "plant.log"
    params = {
        "plant": PRESET,
        "seed": SEED,
        "mode": "free_running",
        "lockstep_timeout": 0.3,
        "status_period": 0.1,
    }
    samples: list[tuple[int, float]] = []
    applied: list[tuple[int, float]] = []
    status: list[dict[str, str]] = []
    rec: dict = {}
    with node_process("plant_node", params, NS, log) as plant, harness("driver", NS) as h:
        pub = h.node.create_publisher(Command, "command", SAMPLE_QOS)
        msg = Command(data=U_STEP)
        state = {"send": False}

        def on_sample(m: JointState) -> None:
            t_ns = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            samples.append((t_ns, m.position[0]))
            if state["send"]:
                pub.publish(msg)
                state["sent"] = state.get("sent", 0) + 1
                if state["sent"] == 100:  # one command computed from a sample 10 periods old
                    late = Command(data=U_STEP)
                    late.header.stamp.sec, late.header.stamp.nanosec = divmod(
                        t_ns - 10 * t_step_ns, 10**9
                    )
                    pub.publish(late)

        # KEEP_ALL: this node takes samples slower than 2 kHz on a loaded machine (probe_qos)
        h.node.create_subscription(JointState, "joint_states", on_sample, probe_qos())
        h.node.create_subscription(
            Command,
            "applied_command",
            lambda m: applied.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.data)),
            probe_qos(),
        )

        def on_status(m: DiagnosticArray) -> None:
            v = status_values(m)
            v["wall"] = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9  # plant's wall clock
            status.append(v)

        h.node.create_subscription(DiagnosticArray, "plant_status", on_status, STATUS_QOS)
        assert h.spin_until(lambda: len(samples) > 100, 30.0), plant.text()
        state["send"] = True
        s0 = len(status)
        h.spin_for(1.5)
        rec["sending_status"] = status[s0:]
        state["send"] = False
        h.spin_for(1.0)  # silence > lockstep_timeout
        rec["silent_status"] = dict(status[-1])
        # QoS mismatch: a best-effort publisher; type mismatch: String, from another participant.
        h.node.create_publisher(
            Command, "command", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        )
        other = Harness("wrong_type", NS)
        try:
            other.node.create_publisher(String, "command", 10)
            ok = h.spin_until(
                lambda: "type mismatch" in plant.text() and "QoS mismatch" in plant.text(), 10.0
            )
        finally:
            other.close()
        rec["mismatch_seen"] = ok
        rec["log"] = plant.text()
        rec["exit"] = plant.stop()
    rec["samples"], rec["status"], rec["applied"] = samples, status, applied
    return rec


def _indexed(run, T):
    """(first sample index, positions): the plant started before this test subscribed."""
    stamps = [s[0] for s in run["samples"]]
    k_first = round(stamps[0] / (T * 1e9))
    return k_first, stamps, np.array([s[1] for s in run["samples"]])


def test_every_sample_published_at_the_wall_clock_rate(run):
    """Stamps are k T with none missing; simulated time follows the wall clock within 5 %."""
    from piezo_ros.physics import load_preset

    T = load_preset(PRESET).sample_time
    k_first, stamps, _ = _indexed(run, T)
    assert stamps == [round((k_first + i) * T * 1e9) for i in range(len(stamps))]
    # simulated time advances with the plant's own wall clock (status stamps), so an observer
    # that is itself starved for a moment does not bias the figure.  A status sent while the
    # plant was stalled (a loaded machine) lags by the stall until the plant catches up, so
    # the clock is judged by the least lag in each half of the run: the plant neither gains
    # nor loses time between them.
    st = [v for v in run["status"] if v["done"] == "false"]
    assert len(st) >= 10
    half = len(st) // 2
    lag = [(v["wall"] - float(v["t"]), v["wall"]) for v in st]
    (lag0, w0), (lag1, w1) = min(lag[:half]), min(lag[half:])
    rate = 1.0 - (lag1 - lag0) / (w1 - w0)
    assert abs(rate - 1.0) < 0.05, (rate, lag0, lag1, w1 - w0)
    assert int(run["status"][-1]["late_samples"]) >= 0


def _switch_indices(run) -> list[int]:
    """Every k0 for which simulate([0]*k0 + [U]*...) reproduces the free-running samples."""
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset(PRESET)
    k_first, _, pos = _indexed(run, desc.sample_time)
    n = k_first + len(pos)
    plant = Plant(desc, seed=SEED)
    rest = plant.simulate(np.zeros(n)).position[k_first:]
    moved = np.flatnonzero(pos != rest)
    assert moved.size, "the command never acted"
    kd = k_first + int(moved[0])  # first sample that differs from rest
    matches = []
    for k0 in range(max(0, kd - 10), kd + 1):
        u = np.where(np.arange(n) >= k0, U_STEP, 0.0)
        sim = plant.simulate(u).position[k_first:]
        if np.allclose(pos, sim, rtol=0, atol=1e-12 * np.max(np.abs(sim))):
            matches.append(k0)
    return matches


def test_zero_order_hold_samples_equal_simulate_of_a_step(run):
    """Samples == simulate([0]*k0 + [U]*...) for the one k0 at which the first command landed."""
    assert len(_switch_indices(run)) == 1, "no single switch index reproduces the samples"


def test_applied_command_is_the_one_held_over_the_period_before_its_sample(run):
    """applied_command stamped t_m carries the command held over [t_m-1, t_m) (as in lock-step
    and the hardware driver): the first one at U is stamped k0 + 1, k0 the switch index that
    reproduces the positions (an independent record: the plant's samples)."""
    from piezo_ros.physics import load_preset

    (k0,) = _switch_indices(run)
    T_ns = round(load_preset(PRESET).sample_time * 1e9)
    first = next(t for t, u in run["applied"] if u == U_STEP)
    assert first == (k0 + 1) * T_ns, (first / T_ns, k0)


def test_silence_reported_as_timeout_while_holding(run):
    """No command for longer than the timeout: a warning, timeouts >= 1, holding = true."""
    st = run["silent_status"]
    assert int(st["timeouts"]) >= 1 and st["holding"] == "true"
    assert float(st["command"]) == U_STEP
    assert "no command for 0.3 s; holding 2 V" in run["log"]


def test_late_command_counted_with_its_lag(run):
    """A command stamped 10 samples before the sample it followed: late_commands 1, lag >= 10
    (more if this test's node itself lags the plant); unstamped commands are not counted."""
    st = run["sending_status"][-1]
    assert st["late_commands"] == "1", st
    assert 10 <= int(st["command_lag_max"]) < 2000, st


def test_qos_and_type_mismatch_are_logged(run):
    """Both mismatches on `command` reach the log as errors; the node exits cleanly later."""
    assert run["mismatch_seen"], run["log"][-2000:]
    assert "QoS mismatch on 'command'" in run["log"]
    assert f"type mismatch on '{NS}/command'" in run["log"]
    assert "std_msgs/msg/String" in run["log"]
    assert run["exit"] == 0
