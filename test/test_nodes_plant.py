"""The real plant_node process, driven over DDS in lock-step from an in-test node.

One process start covers: samples equal ``Plant.simulate`` of the same commands (same seed),
a NaN command rejected and the last valid one held, a command beyond the amplifier limits
clamped and reported, and the lock-step timeout holding the last command.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nodes_support import harness, node_process, status_values


def stamp_ns(msg) -> int:
    """A message's header stamp [ns]."""
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


pytestmark = pytest.mark.ros

PRESET = "ch4_stage"
SEED = 7
N = 400  # samples driven by the test
TIMEOUT = (
    0.5  # [s] lockstep_timeout (well above VM hiccups: a spurious timeout would shift the commands)
)
N_IDLE = 3  # timeouts waited for at the end
NS = "/plant_test"


def _command(k: int, v_max: float) -> float:
    """The test's command for sample k: a ramp with a NaN, an inf and two over-limit values."""
    if k == 100:
        return math.nan
    if k == 101:
        return math.inf
    if k in (200, 201):
        return v_max + 40.0
    return 0.02 * (k % 150)


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    """Drive N samples, then go silent for N_IDLE timeouts; return everything observed."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from piezo_msgs.msg import Command
    from piezo_ros.nodes.qos import CLOCK_QOS, SAMPLE_QOS, STATUS_QOS
    from piezo_ros.physics import load_preset

    desc = load_preset(PRESET)
    log = tmp_path_factory.mktemp("plant") / "plant.log"
    params = {
        "plant": PRESET,
        "seed": SEED,
        "mode": "lockstep",
        "lockstep_timeout": TIMEOUT,
        "status_period": 0.1,
    }
    samples: list[tuple[int, float, float]] = []
    applied: dict[int, float] = {}  # applied_command by stamp
    effort_sizes: set[int] = set()  # len(joint_states.effort) seen
    clocks: list[int] = []
    sent: list[float] = []
    statuses: list[dict[str, str]] = []
    with node_process("plant_node", params, NS, log) as plant, harness("driver", NS) as h:
        pub = h.node.create_publisher(Command, "command", SAMPLE_QOS)
        msg = Command()

        def on_sample(m: JointState) -> None:
            t_ns = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
            samples.append((t_ns, m.position[0], m.velocity[0]))
            effort_sizes.add(len(m.effort))
            k = len(samples) - 1
            if k < N:
                msg.header.stamp = m.header.stamp
                msg.data = _command(k, desc.amplifier.v_max)
                sent.append(msg.data)
                pub.publish(msg)

        h.node.create_subscription(JointState, "joint_states", on_sample, SAMPLE_QOS)
        h.node.create_subscription(
            Command,
            "applied_command",
            lambda m: applied.__setitem__(stamp_ns(m), m.data),
            SAMPLE_QOS,
        )
        h.node.create_subscription(
            Clock,
            "/clock",
            lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
            CLOCK_QOS,
        )
        h.node.create_subscription(
            DiagnosticArray, "plant_status", lambda m: statuses.append(status_values(m)), STATUS_QOS
        )
        ok = h.spin_until(lambda: len(samples) >= N + 1 + N_IDLE, timeout=45.0)
        assert ok, f"got {len(samples)} samples\n{plant.text()}"
        h.spin_until(lambda: all(s[0] in applied for s in samples), 5.0)
        h.spin_until(lambda: int(statuses[-1]["timeouts"]) >= N_IDLE if statuses else False, 3.0)
        log_text = plant.text()
        code = plant.stop()
    return {
        "desc": desc,
        "samples": samples,
        "applied": applied,
        "efforts": effort_sizes,
        "clocks": clocks,
        "sent": sent,
        "statuses": statuses,
        "log": log_text,
        "exit": code,
    }


def _held(sent: list[float]) -> np.ndarray:
    """The commands the plant should have applied: non-finite ones replaced by the last valid."""
    out, last = [], 0.0
    for u in sent:
        if math.isfinite(u):
            last = u
        out.append(last)
    return np.asarray(out)


def test_lockstep_samples_equal_simulate_of_the_same_commands(lockstep_run):
    """Published positions and velocities == Plant.simulate(applied commands, same seed)."""
    from piezo_ros.physics import Plant

    r = lockstep_run
    n = len(r["samples"])
    u = _held(r["sent"])
    u_full = np.concatenate([u, np.full(n - len(u), u[-1])])  # timeouts hold the last one
    sim = Plant(r["desc"], seed=SEED).simulate(u_full)
    pos = np.array([s[1] for s in r["samples"]])
    vel = np.array([s[2] for s in r["samples"]])
    scale = np.max(np.abs(sim.position))
    assert scale > 1e-7  # the stage really moved
    np.testing.assert_allclose(pos, sim.position[:n], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(
        vel, sim.velocity[:n], rtol=0, atol=1e-12 * np.max(np.abs(sim.velocity))
    )


def test_applied_command_is_the_command_the_amplifier_holds(lockstep_run):
    """applied_command stamped with sample k = the clamped command applied over the previous
    period (0 at k=0); joint_states carries no effort (a voltage is no joint effort)."""
    r = lockstep_run
    n = len(r["samples"])
    u = _held(r["sent"])
    u_full = np.concatenate([u, np.full(n - len(u), u[-1])])
    amp = r["desc"].amplifier
    expected = np.concatenate([[0.0], np.clip(u_full[: n - 1], amp.v_min, amp.v_max)])
    np.testing.assert_array_equal([r["applied"].get(s[0]) for s in r["samples"]], expected)
    assert r["efforts"] == {0}


def test_stamps_and_clock_are_k_times_the_sample_time(lockstep_run):
    """Sample k is stamped round(k T) ns and /clock carries the same times, in order."""
    r = lockstep_run
    T = r["desc"].sample_time
    stamps = [s[0] for s in r["samples"]]
    assert stamps == [round(k * T * 1e9) for k in range(len(stamps))]
    clocks = r["clocks"][: len(stamps)]
    assert len(clocks) >= len(stamps) - 1  # the last /clock may still be in flight
    assert clocks == stamps[: len(clocks)]


def test_nan_and_inf_commands_rejected_and_logged(lockstep_run):
    """Both non-finite commands are counted, logged as errors, and the node keeps running."""
    r = lockstep_run
    final = r["statuses"][-1]
    assert final["rejected_commands"] == "2"
    assert r["log"].count("rejected (not finite)") == 2
    assert "[ERROR]" in r["log"]
    assert r["exit"] == 0


def test_over_limit_command_is_clamped_and_reported(lockstep_run):
    """Two samples above v_max: saturated_samples = 2, a warning, and a WARN status on the way."""
    r = lockstep_run
    assert r["statuses"][-1]["saturated_samples"] == "2"
    assert "beyond the amplifier limits; clamped to" in r["log"]
    assert any(s["saturated"] == "true" for s in r["statuses"])


def test_lockstep_timeout_holds_the_last_command(lockstep_run):
    """Silence after N commands: the plant advances once per timeout, holding, and says so."""
    r = lockstep_run
    final = r["statuses"][-1]
    assert int(final["timeouts"]) >= N_IDLE
    assert final["holding"] == "true"
    assert f"holding {r['sent'][-1]:.6g} V" in r["log"]


@pytest.fixture(scope="module")
def gripper_run(tmp_path_factory):
    """The ch. 11 gripper plant: joint_states and force for a command ramp into contact."""
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    from piezo_msgs.msg import Command
    from piezo_ros.nodes.qos import SAMPLE_QOS
    from piezo_ros.physics import load_preset

    preset = "ch11_gripper"
    desc = load_preset(preset)
    n = 600
    u = np.linspace(0.0, desc.amplifier.v_max, n)
    log = tmp_path_factory.mktemp("gripper") / "plant.log"
    pos: list[float] = []
    force: list[tuple[int, float]] = []
    with (
        node_process(
            "plant_node",
            {"plant": preset, "seed": SEED, "lockstep_timeout": 2.0},
            "/gripper_test",
            log,
        ) as plant,
        harness("driver", "/gripper_test") as h,
    ):
        pub = h.node.create_publisher(Command, "command", SAMPLE_QOS)
        msg = Command()

        def on_sample(m: JointState) -> None:
            k = len(pos)
            pos.append(m.position[0])
            if k < n:
                msg.header.stamp = m.header.stamp
                msg.data = float(u[k])
                pub.publish(msg)

        h.node.create_subscription(JointState, "joint_states", on_sample, SAMPLE_QOS)
        h.node.create_subscription(
            WrenchStamped,
            "force",
            lambda m: force.append(
                (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.wrench.force.x)
            ),
            SAMPLE_QOS,
        )
        assert h.spin_until(lambda: len(pos) >= n and len(force) >= n, 45.0), plant.text()
        plant.stop()
    return {"desc": desc, "u": u, "pos": np.array(pos[:n]), "force": force[:n]}


def test_gripper_force_topic_equals_simulate(gripper_run):
    """With a force sensor the plant publishes force [N] per sample == simulate().force."""
    from piezo_ros.physics import Plant

    r = gripper_run
    sim = Plant(r["desc"], seed=SEED).simulate(r["u"])
    T = r["desc"].sample_time
    n = len(r["u"])
    assert [f[0] for f in r["force"]] == [round(k * T * 1e9) for k in range(n)]
    f = np.array([x[1] for x in r["force"]])
    np.testing.assert_allclose(
        f, sim.force, rtol=0, atol=1e-12 * max(np.max(np.abs(sim.force)), 1e-9)
    )
    np.testing.assert_allclose(
        r["pos"], sim.position, rtol=0, atol=1e-12 * np.max(np.abs(sim.position))
    )
    assert np.max(sim.force_true) > 0.0  # the ramp reached the object: real contact


# ---------------------------------------------------------------- stamped commands
LATE_AT = 40  # the reply to this sample is withheld past the timeout, then sent late
DUP_AT = 60  # this sample gets its reply twice (the second with another value)
AHEAD_AT = 80  # this sample first gets a command stamped 1 s ahead
N_LATE = 120
LATE_TIMEOUT = 0.3


def _late_value(k: int) -> float:
    return 0.01 * (k % 50) + 0.5


@pytest.fixture(scope="module")
def late_command_run(tmp_path_factory):
    """Lock-step where one reply comes after the timeout, one twice, one stamped ahead."""
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    from piezo_msgs.msg import Command
    from piezo_ros.nodes.qos import SAMPLE_QOS, STATUS_QOS

    log = tmp_path_factory.mktemp("late") / "plant.log"
    params = {
        "plant": PRESET,
        "seed": SEED,
        "mode": "lockstep",
        "lockstep_timeout": LATE_TIMEOUT,
        "status_period": 0.1,
        "max_samples": N_LATE + 1,
    }  # done after the reply to sample N_LATE: no more timeouts
    samples: list[int] = []
    applied: dict[int, float] = {}  # applied_command by stamp
    statuses: list[dict[str, str]] = []
    with (
        node_process("plant_node", params, NS + "_late", log) as plant,
        harness("driver", NS + "_late") as h,
    ):
        pub = h.node.create_publisher(Command, "command", SAMPLE_QOS)
        withheld: list = []

        def send(stamp: Time, value: float) -> None:
            pub.publish(Command(header=Header(stamp=stamp), data=value))

        def on_sample(m: JointState) -> None:
            samples.append(stamp_ns(m))
            k = len(samples) - 1
            if k > N_LATE:
                return
            if k == LATE_AT:
                withheld.append(m.header.stamp)  # no reply: the plant times out
                return
            if k == LATE_AT + 1:
                send(withheld[0], 9.0)  # the late reply arrives first
            if k == AHEAD_AT:
                send(Time(sec=m.header.stamp.sec + 1, nanosec=m.header.stamp.nanosec), 8.0)
            send(m.header.stamp, _late_value(k))
            if k == DUP_AT:
                send(m.header.stamp, 7.0)

        h.node.create_subscription(JointState, "joint_states", on_sample, SAMPLE_QOS)
        h.node.create_subscription(
            Command,
            "applied_command",
            lambda m: applied.__setitem__(stamp_ns(m), m.data),
            SAMPLE_QOS,
        )
        h.node.create_subscription(
            DiagnosticArray, "plant_status", lambda m: statuses.append(status_values(m)), STATUS_QOS
        )
        assert h.spin_until(lambda: bool(statuses) and statuses[-1]["done"] == "true", 45.0), (
            plant.text()
        )
        h.spin_until(lambda: all(t in applied for t in samples), 5.0)
        log_text = plant.text()
        plant.stop()
    return {
        "samples": [(t, applied.get(t, math.nan)) for t in samples],
        "statuses": statuses,
        "log": log_text,
    }


def test_late_duplicate_and_ahead_commands_do_not_shift_the_loop(late_command_run):
    """applied_command of sample k+1 is the command stamped t_k, for every k: the timeout held the
    previous command for sample LATE_AT, and neither the late reply (9 V), the duplicate (7 V)
    nor the command stamped ahead (8 V) was ever applied; without stamps the late reply would
    have been applied to sample LATE_AT + 1 and every later command one sample late."""
    s = late_command_run["samples"]
    stamps = [t for t, _ in s]
    T_ns = stamps[1] - stamps[0]
    assert stamps[: N_LATE + 1] == [k * T_ns for k in range(N_LATE + 1)]  # one sample per step
    expected = [0.0] + [
        _late_value(k - 1 if k - 1 != LATE_AT else LATE_AT - 1) for k in range(1, N_LATE + 1)
    ]
    assert [e for _, e in s[: N_LATE + 1]] == pytest.approx(expected, abs=1e-12)


def test_late_and_duplicate_commands_counted_as_stale(late_command_run):
    """plant_status: 1 timeout, 2 stale commands (late + duplicate), 1 rejected (ahead)."""
    r = late_command_run
    final = r["statuses"][-1]
    assert final["timeouts"] == "1"
    assert final["stale_commands"] == "2"
    assert final["rejected_commands"] == "1"
    assert "held, not applied to sample" in r["log"]
    assert "is ahead of sample" in r["log"]


def test_lockstep_start_waits_for_the_listed_topics(tmp_path):
    """wait_for_topics: no sample 0 while `probe` lacks a subscriber (its publisher alone is not
    enough), then the first sample within seconds of one appearing."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Empty

    from piezo_msgs.msg import Command
    from piezo_ros.nodes.qos import SAMPLE_QOS

    ns = NS + "_topics"
    params = {
        "plant": PRESET,
        "mode": "lockstep",
        "lockstep_timeout": 5.0,
        "wait_for_topics": ["probe"],
    }
    got: list[int] = []
    with (
        node_process("plant_node", params, ns, tmp_path / "plant.log") as plant,
        harness("driver", ns) as h,
    ):
        h.node.create_subscription(JointState, "joint_states", lambda m: got.append(1), SAMPLE_QOS)
        h.node.create_publisher(Command, "command", SAMPLE_QOS)  # the peers it also waits for
        h.node.create_publisher(Empty, "probe", 10)
        assert plant.wait_log("lockstep", 30.0), plant.text()
        h.spin_for(3.0)
        assert got == [], "sample 0 before `probe` had a subscriber"
        h.node.create_subscription(Empty, "probe", lambda m: None, 10)
        assert h.spin_until(lambda: bool(got), 20.0), plant.text()
