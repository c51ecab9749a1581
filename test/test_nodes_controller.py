"""The real controller_node process against an in-test plant (the physics core) over DDS.

One scripted run covers: commands equal the pure controller core fed the same set-points and
measurements; NaN and out-of-order references rejected; gains and algorithm changed at run
time without a command jump; out-of-range parameter updates rejected with a reason (old value
kept); the watchdog holding a safe command and reporting, then resuming without a jump.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from nodes_support import harness, node_process

pytestmark = pytest.mark.ros

PRESET = "ch4_stage"
NS = "/ctrl_test"
N_REF = 800  # < the subscription depth (SAMPLE_QOS): all of them are queued
SAFE = 1.5  # [V] watchdog safe command
PID2_KI = 3000.0  # [V/m] gains.pid.ki after the switch (kp, kd stay 0)
SWITCH_GAINS_AT = 150
SWITCH_ALGO_AT = 300
HOLD_AT, HOLD_END = 380, 400
SILENCE_AT = 450
N_TOTAL = 550


def _ref(t: float) -> float:
    return 1.0e-5 + 1.0e-5 * math.sin(2 * math.pi * 2.0 * t)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """Run the script; return what the test plant sent and what the controller answered."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from sensor_msgs.msg import JointState

    from piezo_msgs.msg import Command, ControllerState, Reference
    from piezo_ros.nodes.qos import SAMPLE_QOS
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset(PRESET)
    T = desc.sample_time
    plant = Plant(desc, seed=3)
    log = tmp_path_factory.mktemp("ctrl") / "controller.log"
    params = {
        "plant": PRESET,
        "algorithm": "pid",
        "watchdog_periods": 1,
        "watchdog_min_timeout": 2.0,
        "watchdog_action": "safe_command",
        "safe_command": SAFE,
        "use_sim_time": False,
    }
    rec = {"y": [], "u": [], "states": [], "events": {}, "param_results": {}}
    with node_process("controller_node", params, NS, log) as ctrl, harness("fake_plant", NS) as h:
        pub_y = h.node.create_publisher(JointState, "joint_states", SAMPLE_QOS)
        pub_r = h.node.create_publisher(Reference, "reference", SAMPLE_QOS)
        cmds: list[float] = []
        cmd_stamps: list[int] = []  # header stamp of each command [ns]

        def on_command(m: Command) -> None:
            cmds.append(m.data)
            cmd_stamps.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)

        h.node.create_subscription(Command, "command", on_command, SAMPLE_QOS)
        h.node.create_subscription(
            ControllerState, "controller_state", lambda m: rec["states"].append(m), SAMPLE_QOS
        )
        client = AsyncParameterClient(h.node, f"{NS}/controller_node")
        assert h.spin_until(
            lambda: (
                pub_y.get_subscription_count() > 0
                and pub_r.get_subscription_count() > 0
                and client.services_are_ready()
            ),
            30.0,
        ), ctrl.text()

        def ref_msg(t_ns: int, pos: float) -> Reference:
            m = Reference(name=["axis"])
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(t_ns, 10**9)
            m.position = [pos]
            return m

        for k in range(N_REF):
            if k == HOLD_AT:  # CONTRACTS.md hold request, 20 samples
                hold = ref_msg(round(k * T * 1e9), math.nan)
                hold.hold = [True]
                pub_r.publish(hold)
            if HOLD_AT <= k < HOLD_END:
                continue
            pub_r.publish(ref_msg(round(k * T * 1e9), _ref(k * T)))
        pub_r.publish(ref_msg(round(5 * T * 1e9), 3.0e-6))  # out of order: rejected
        pub_r.publish(ref_msg(round(N_REF * T * 1e9), math.nan))  # NaN: rejected
        pub_r.publish(ref_msg(round(N_REF * T * 1e9), 0.5))  # 0.5 m: beyond the limit
        # every set-point in the controller's reader before the first measurement (a burst can
        # need repairs on a loaded machine; a late one would change what the node computes)
        from rclpy.duration import Duration

        assert pub_r.wait_for_all_acked(Duration(seconds=20))
        h.spin_for(0.3)

        def set_params(*pairs: tuple[str, object]) -> list:
            fut = client.set_parameters([Parameter(n, value=v) for n, v in pairs])
            assert h.spin_until(fut.done, 10.0)
            return list(fut.result().results)

        def get_param(name: str):
            fut = client.get_parameters([name])
            assert h.spin_until(fut.done, 10.0)
            v = fut.result().values[0]
            return {2: v.integer_value, 3: v.double_value}.get(v.type, v.string_value)

        def sample(k: int) -> float:
            y = plant.peek().position
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(round(k * T * 1e9), 10**9)
            m.position = [y]
            m.velocity = [0.0]
            n0 = len(cmds)
            pub_y.publish(m)
            assert h.spin_until(lambda: len(cmds) > n0, 10.0), (
                f"no command for sample {k}\n{ctrl.text()}"
            )
            u = cmds[n0]
            rec.setdefault("stamp_pairs", []).append((round(k * T * 1e9), cmd_stamps[n0]))
            plant.step(u)
            rec["y"].append(y)
            rec["u"].append(u)
            return u

        for k in range(N_TOTAL):
            if k == SWITCH_GAINS_AT:
                rec["param_results"]["gains"] = set_params(("gains.pid.ki", PID2_KI))
            if k == SWITCH_ALGO_AT:
                rec["param_results"]["algorithm"] = set_params(("algorithm", "iodsmc"))
                rec["param_results"]["bad_range"] = set_params(("watchdog_periods", 0))
                rec["param_results"]["bad_choice"] = set_params(("algorithm", "bogus"))
                rec["param_results"]["bad_type"] = set_params(("gains.dsmc.ks", "fast"))
                rec["param_results"]["bad_gain"] = set_params(("gains.dsmc.ks", -1.0e-6))
                # K1 = kp + ki + kd = 0 (7.30): each gain is fine alone, the law refuses the set
                fut = client.set_parameters_atomically(
                    [
                        Parameter("gains.iodsmc.kp", value=1.0),
                        Parameter("gains.iodsmc.ki", value=-2.0),
                        Parameter("gains.iodsmc.kd", value=1.0),
                    ]
                )
                assert h.spin_until(fut.done, 10.0)
                rec["param_results"]["bad_law"] = [fut.result().result]
                rec["iodsmc_kp_after"] = get_param("gains.iodsmc.kp")
                rec["watchdog_periods_after"] = get_param("watchdog_periods")
                rec["algorithm_after"] = get_param("algorithm")
            if k == SILENCE_AT:
                # a short watchdog only for this phase: a loaded machine may pause the test
                rec["param_results"]["timeout"] = set_params(("watchdog_min_timeout", 0.3))
                n_cmd, n_state = len(cmds), len(rec["states"])
                h.spin_for(1.0)  # > 0.3 s without a measurement
                rec["events"]["watchdog_cmds"] = cmds[n_cmd:]
                rec["events"]["watchdog_cmd_stamps"] = cmd_stamps[n_cmd:]
                rec["events"]["last_answered"] = round((k - 1) * T * 1e9)
                rec["events"]["watchdog_states"] = rec["states"][n_state:]
                rec["param_results"]["timeout_back"] = set_params(("watchdog_min_timeout", 2.0))
            sample(k)
        # A stuck sensor: the same reading again and again (stuck_samples = 5).
        rec["param_results"]["stuck"] = set_params(("stuck_samples", 5))
        y_stuck = plant.peek().position
        n_state = len(rec["states"])
        stuck_cmds = []
        for j in range(8):
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(
                round((N_TOTAL + j) * T * 1e9), 10**9
            )
            m.position = [y_stuck]
            n0 = len(cmds)
            pub_y.publish(m)
            assert h.spin_until(lambda n0=n0: len(cmds) > n0, 10.0)
            stuck_cmds.append(cmds[n0])
        h.spin_for(0.1)
        rec["stuck_cmds"] = stuck_cmds
        rec["stuck_states"] = rec["states"][n_state:]
        # A NaN measurement: hold, logged, node alive.
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(round((N_TOTAL + 8) * T * 1e9), 10**9)
        m.position = [math.nan]
        n0 = len(cmds)
        pub_y.publish(m)
        assert h.spin_until(lambda: len(cmds) > n0, 10.0)
        rec["nan_cmd"] = cmds[n0]
        # Simulated time restarts (plant restarted): far back = reset, not an out-of-order sample.
        replies = []
        for t_s in (5.0, 0.0):
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(round(t_s * 1e9), 10**9)
            m.position = [1.0e-5]
            n0 = len(cmds)
            pub_y.publish(m)
            replies.append(h.spin_until(lambda n0=n0: len(cmds) > n0, 5.0))
        rec["reset_replies"] = replies
        h.spin_for(0.2)
        rec["log"] = ctrl.text()
        rec["exit"] = ctrl.stop()
    rec["desc"], rec["T"] = desc, T
    return rec


def _replica(rec):
    """The same controller sequence computed offline with the pure core."""
    from piezo_ros.control import ControllerModel, make_controller, switch_controller

    model = ControllerModel.from_plant(rec["desc"])
    T = rec["T"]
    ctrl = make_controller("pid", model, None)
    out = []
    u_last = 0.0
    for k, y in enumerate(rec["y"]):
        if k == SWITCH_GAINS_AT:
            ctrl = switch_controller(
                ctrl,
                make_controller("pid", model, {"kp": 0.0, "ki": PID2_KI, "kd": 0.0}),
                rec["y"][k - 1],
                u_last,
            )
        if k == SWITCH_ALGO_AT:
            ctrl = switch_controller(
                ctrl, make_controller("iodsmc", model, None), rec["y"][k - 1], u_last
            )
        if k == SILENCE_AT:
            u_last = SAFE
            ctrl.reset(y, SAFE)
        if HOLD_AT <= k < HOLD_END:
            o = ctrl.update(math.nan, y)
        else:
            r_next = _ref((k + 1) * T) if not HOLD_AT <= k + 1 < HOLD_END else _ref(k * T)
            o = ctrl.update(_ref(k * T), y, r_next)
        u_last = o.u
        out.append(o.u)
    return np.asarray(out)


def test_commands_equal_the_pure_controller_core(run):
    """Every command == the offline core fed the same set-points and measurements."""
    u = np.asarray(run["u"])
    ref = _replica(run)
    assert np.ptp(u) > 0.5  # it really controlled something
    np.testing.assert_allclose(u, ref, rtol=0, atol=1e-9)


def test_each_command_is_stamped_with_the_measurement_it_answers(run):
    """The command for the measurement stamped t_k carries t_k (a lock-step plant applies it to
    sample k only); the watchdog's safe command keeps the stamp of the last sample answered, so a
    lock-step plant holds it instead of advancing a sample."""
    pairs = run["stamp_pairs"]
    assert len(pairs) >= N_TOTAL
    assert all(sent == got for sent, got in pairs), [p for p in pairs if p[0] != p[1]][:5]
    ev = run["events"]
    assert ev["watchdog_cmd_stamps"] and set(ev["watchdog_cmd_stamps"]) == {ev["last_answered"]}


def test_runtime_gain_and_algorithm_switch_accepted_without_jump(run):
    """Both switches succeed; the step in u at each switch is no larger than the usual step."""
    assert run["param_results"]["gains"][0].successful
    assert run["param_results"]["algorithm"][0].successful
    u = np.asarray(run["u"])
    du = np.abs(np.diff(u[:SILENCE_AT]))
    typical = np.percentile(du[10:SWITCH_GAINS_AT], 99)
    for k in (SWITCH_GAINS_AT, SWITCH_ALGO_AT):
        assert abs(u[k] - u[k - 1]) <= 3 * typical + 1e-3, (k, u[k - 1], u[k], typical)


def test_bad_parameter_updates_rejected_with_reason_old_value_kept(run):
    """Out of range, bad choice, wrong type, a gain out of its range and a gain set the law
    refuses: each rejected, with its reason; the old values kept."""
    pr = run["param_results"]
    bad = pr["bad_range"][0]
    # rclpy checks the descriptor's IntegerRange before our on-set callback; either reason names it
    assert not bad.successful and "watchdog_periods" in bad.reason
    assert "out of range" in bad.reason or "must be >= 1" in bad.reason
    assert not pr["bad_choice"][0].successful and "must be one of" in pr["bad_choice"][0].reason
    bad_type = pr["bad_type"][0]  # rclpy checks the declared type first
    assert not bad_type.successful and "expected 'Type.DOUBLE'" in bad_type.reason
    bad_gain = pr["bad_gain"][0]
    assert not bad_gain.successful and "gains.dsmc.ks" in bad_gain.reason
    assert "out of range" in bad_gain.reason or "must be >= 0" in bad_gain.reason
    assert not pr["bad_law"][0].successful and "iodsmc" in pr["bad_law"][0].reason
    assert run["iodsmc_kp_after"] == 0.001  # IODSMCParams' default, kept
    assert run["watchdog_periods_after"] == 1
    assert run["algorithm_after"] == "iodsmc"
    assert pr["timeout"][0].successful and pr["timeout_back"][0].successful


def test_references_nan_out_of_order_and_out_of_range_rejected(run):
    """Out-of-order, NaN and out-of-range set-points: logged errors; the good ones were used."""
    log = run["log"]
    assert "reference rejected: out of order" in log
    assert "reference rejected: position nan not finite" in log
    assert "reference rejected: position 0.5 m / force nan N beyond the limits" in log


def test_watchdog_holds_safe_command_and_reports(run):
    """Silence: one safe command published, a holding state naming the watchdog, then resume."""
    ev = run["events"]
    assert ev["watchdog_cmds"] == [SAFE]
    st = [s for s in ev["watchdog_states"] if s.holding]
    assert st and st[0].status.startswith("watchdog: no measurement for")
    assert st[0].command == SAFE
    assert "measurements resumed" in run["log"]
    u = np.asarray(run["u"])
    # The first command after the resume starts from the safe command (no jump back).
    typical = np.percentile(np.abs(np.diff(u[10:SWITCH_GAINS_AT])), 99)
    assert abs(u[SILENCE_AT] - SAFE) <= 3 * typical + 1e-3


def test_hold_request_keeps_the_command_and_resumes_without_jump(run):
    """Reference.hold: constant command, holding + hold_requested, no error, smooth resume."""
    u = np.asarray(run["u"])
    assert np.all(u[HOLD_AT:HOLD_END] == u[HOLD_AT - 1])
    held = [s for s in run["states"] if s.hold_requested]
    assert len(held) == HOLD_END - HOLD_AT and all(s.holding for s in held)
    # the typed flag marks exactly the hold samples (a watchdog or stuck hold is no request)
    assert all(s.status == "hold requested" for s in held)
    assert any(s.holding and not s.hold_requested for s in run["states"])
    assert "hold request" not in run["log"]  # neither rejected nor an error
    # Resuming continues from the held command (incremental law): only the correction of the
    # error that built up during the hold, far from a restart from 0 V (the exact value is
    # checked by test_commands_equal_the_pure_controller_core).
    step = abs(u[HOLD_END] - u[HOLD_END - 1])
    assert step < 0.5 and step < 0.15 * abs(u[HOLD_END - 1])


def test_stuck_sensor_detected_and_command_held(run):
    """5 identical readings in a row count as stuck: the command is held and reported."""
    assert run["param_results"]["stuck"][0].successful
    c = run["stuck_cmds"]
    # readings 1..5 are repeats 0..4 (not yet stuck), from the 6th (5 repeats) on: hold
    assert c[5:] == [SAFE] * 3  # watchdog_action = safe_command
    st = [s for s in run["stuck_states"] if s.status.startswith("watchdog: measurement stuck")]
    assert len(st) == 3 and all(s.holding for s in st)
    assert "measurement stuck at" in run["log"]


def test_time_restart_is_accepted_not_rejected(run):
    """A stamp > 1 s behind the last one is a restarted clock: answered, warned, buffer cleared."""
    assert run["reset_replies"] == [True, True]
    assert "measurement time jumped back 5.000 s: plant restarted" in run["log"]


def test_nan_measurement_holds_last_command_and_node_survives(run):
    """A NaN position: the last command is repeated, an error logged, clean exit later."""
    assert run["nan_cmd"] == run["stuck_cmds"][-1]
    assert "measurement nan not finite" in run["log"]
    assert run["exit"] == 0


def test_controller_joining_a_running_plant_waits_for_its_held_command(tmp_path) -> None:
    """A controller whose first sample is not the graph's sample 0 (it joins a running plant)
    answers it only once the plant's held command is known, and starts from it: the samples'
    endpoints may match before the latched held_command's.  (Answered at once, the first
    command would be this node's own 0 V.)"""
    from sensor_msgs.msg import JointState

    from piezo_msgs.msg import Command
    from piezo_ros.nodes.qos import SAMPLE_QOS, STATUS_QOS
    from piezo_ros.physics import load_preset

    T_ns = round(load_preset(PRESET).sample_time * 1e9)
    held_u = 2.5  # [V], what the plant holds
    params = {"plant": PRESET, "algorithm": "pid", "use_sim_time": False}
    ns = "/ctrl_join"
    with (
        node_process("controller_node", params, ns, tmp_path / "ctrl.log") as ctrl,
        harness("running_plant", ns) as h,
    ):
        pub_y = h.node.create_publisher(JointState, "joint_states", SAMPLE_QOS)
        got: list[tuple[int, float]] = []
        h.node.create_subscription(
            Command,
            "command",
            lambda m: got.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.data)),
            SAMPLE_QOS,
        )
        assert h.spin_until(lambda: pub_y.get_subscription_count() > 0, 30.0), ctrl.text()
        assert h.spin_until(lambda: h.node.count_publishers("command") > 0, 30.0), ctrl.text()
        m = JointState(name=["axis"], position=[1.0e-6])
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(1000 * T_ns, 10**9)  # sample 1000
        pub_y.publish(m)
        h.spin_for(1.0)
        assert got == [], (got, ctrl.text())  # waits for the plant's command
        pub_held = h.node.create_publisher(Command, "held_command", STATUS_QOS)
        held = Command(data=held_u)
        held.header.stamp.sec, held.header.stamp.nanosec = divmod(999 * T_ns, 10**9)
        pub_held.publish(held)
        assert h.spin_until(lambda: len(got) >= 1, 20.0), ctrl.text()
        log = ctrl.text()
    assert got[0][0] == 1000 * T_ns
    assert got[0][1] == pytest.approx(held_u, abs=1e-12), log  # no reference yet: holds it
    assert f"plant holds {held_u:g} V: starting from it" in log
