"""Fault injection and bad input into the running stage graph, free-running.

One `piezo-ros launch` of config/bringup_stage.yaml in /rel_stage with the plant free-running on
its 2 kHz wall-clock timer (as real hardware) and its ``joint_states`` routed through this test,
which can corrupt the measurement.  In order:

1. measurement NaN, then stuck (``stuck_samples`` on), then silent: the controller holds the last
   command (``holding``, status says why; the watchdog for silence), the free-running plant
   reports the command silence, and control resumes without a command jump;
2. set-points NaN, inf, beyond ``position_limit`` and out of order: rejected and logged, control
   goes on;
3. parameter updates out of the declared ranges through rclpy's set_parameters service (plant,
   controller, reference node): rejected with a reason naming the rule, the old value kept;
4. a best-effort publisher on the reliable ``reference`` and a String on ``command``: the QoS and
   the type mismatch are logged by the nodes;
5. controller SIGKILL: the free-running plant keeps its clock, holds the last command, reports
   the timeout; NaN / inf commands are rejected, a 1 kV command is clamped and reported; the
   controller restarted by hand starts from the held command.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from conftest import CONFIG
from nodes_support import STAGE_PLANT_PARAMS, Launcher, harness, kill_safe_transport, status_values

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module", autouse=True)
def _kill_safe_transport():
    """This file SIGKILLs nodes: UDPv4 only (nodes_support.KILL_SAFE_TRANSPORT says why)."""
    with kill_safe_transport():
        yield


NS = "rel_stage"
PLANT = "ch6_bimorph"
V_MAX = 10.0  # [V] its amplifier limit
SILENCE = 0.3  # [s] plant: command silence reported after this long
STUCK = 50  # controller stuck_samples
SAFE = -1.0  # [V] plant safe_command after one silence timeout (not 0: the
# controller's last command is often near 0 V here)


def _bringup(tmp: Path) -> Path:
    text = (
        (CONFIG / "bringup_stage.yaml").read_text().replace("namespace: stage", f"namespace: {NS}")
    )
    # the ch. 6 bimorph: 250 Hz (T = 4 ms), a rate a Python graph keeps in free-running on 2 shared
    # cores
    text = text.replace("  plant: ch4_stage", f"  plant: {PLANT}")
    assert f"plant: {PLANT}" in text
    old = f"    {STAGE_PLANT_PARAMS}"
    assert old in text, text
    text = text.replace(
        old,
        f"    parameters: {{mode: free_running, lockstep_timeout: {SILENCE}, status_period: 0.1, "
        f"safe_after_timeouts: 1, safe_command: {SAFE}}}\n"
        "    remappings: {joint_states: joint_states_raw}",
    )
    old = "    parameters: {sync_inputs: true}\n"  # the controller's line (one key per node)
    assert text.count(old) == 1, text
    text = text.replace(old, f"    parameters: {{sync_inputs: true, stuck_samples: {STUCK}}}\n")
    path = tmp / "bringup_rel_stage.yaml"
    path.write_text(text)
    return path


class _World:
    """Relay of the measurement (pass / nan / stuck / drop) and what the test sees."""

    def __init__(self, h: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState

        from piezo_msgs.msg import Command, ControllerState, Reference
        from piezo_ros.nodes.qos import SAMPLE_QOS, STATUS_QOS

        n = h.node
        self.h = h
        self.mode = "pass"
        self._stuck: float | None = None
        self.states: list[Any] = []
        self.plant: list[dict[str, str]] = []
        self.relayed = 0
        self.modes: dict[int, str] = {}  # sample stamp -> what the relay did with it
        self._pub_js = n.create_publisher(JointState, "joint_states", SAMPLE_QOS)
        self.pub_ref = n.create_publisher(Reference, "reference", SAMPLE_QOS)
        self.pub_cmd = n.create_publisher(Command, "command", SAMPLE_QOS)
        n.create_subscription(JointState, "joint_states_raw", self._relay, SAMPLE_QOS)
        n.create_subscription(ControllerState, "controller_state", self.states.append, SAMPLE_QOS)
        n.create_subscription(
            DiagnosticArray,
            "plant_status",
            lambda m: self.plant.append(status_values(m)),
            STATUS_QOS,
        )

    def _relay(self, msg: Any) -> None:
        self.modes[_stamp(msg)] = self.mode
        if self.mode == "drop":
            return
        if self.mode == "nan":
            msg.position = [math.nan]
        elif self.mode == "stuck":
            if self._stuck is None:
                self._stuck = float(msg.position[0])
            msg.position = [self._stuck]
        self._pub_js.publish(msg)
        self.relayed += 1

    def of(self, mode: str, since: int = 0) -> list[Any]:
        """controller_state of the samples the relay handled in ``mode`` (from index ``since``)."""
        return [s for s in self.states[since:] if self.modes.get(_stamp(s)) == mode]

    def wait_mode(self, mode: str, n: int, since: int, timeout: float = 30.0) -> bool:
        """Relay in ``mode`` until n controller states of such samples came back (the controller
        may lag behind the relay under load: samples are matched by stamp, not by arrival)."""
        self.mode = mode
        return self.h.spin_until(lambda: len(self.of(mode, since)) >= n, timeout)

    def after(self, n: int, timeout: float = 30.0) -> bool:
        k = len(self.states)
        return self.h.spin_until(lambda: len(self.states) >= k + n, timeout)

    def ref(self, stamp_ns: int, position: float) -> None:
        from piezo_msgs.msg import Reference

        m = Reference()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        m.name = ["axis"]
        m.position = [position]
        self.pub_ref.publish(m)

    def cmd(self, u: float) -> None:
        from piezo_msgs.msg import Command

        self.pub_cmd.publish(Command(data=u))  # unstamped: for the current sample


def _stamp(m: Any) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def _set_params(h: Any, node: str, values: dict[str, Any]) -> list[Any]:
    """rcl_interfaces/srv/SetParameters on /rel_stage/<node>: one result per parameter."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    cli = h.node.create_client(SetParameters, f"/{NS}/{node}/set_parameters")
    assert h.spin_until(cli.service_is_ready, 20.0), node
    req = SetParameters.Request(
        parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
    )
    fut = cli.call_async(req)
    assert h.spin_until(fut.done, 20.0)
    h.node.destroy_client(cli)
    return list(fut.result().results)


def _get_params(h: Any, node: str, names: list[str]) -> list[Any]:
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    cli = h.node.create_client(GetParameters, f"/{NS}/{node}/get_parameters")
    assert h.spin_until(cli.service_is_ready, 20.0), node
    fut = cli.call_async(GetParameters.Request(names=names))
    assert h.spin_until(fut.done, 20.0)
    h.node.destroy_client(cli)
    return [parameter_value_to_python(v) for v in fut.result().values]


# (node, parameter, bad value, words the reason must contain)
BAD_PARAMS = [
    ("plant_node", "lockstep_timeout", -1.0, "out of range"),
    ("plant_node", "safe_command", math.nan, "safe_command"),
    ("plant_node", "mode", "lockstep", "read-only"),
    ("controller_node", "watchdog_periods", 0, "out of range"),
    ("controller_node", "algorithm", "fuzzy", "one of"),
    ("controller_node", "gains.dsmc.eps", -1.0, "out of range"),
    ("controller_node", "safe_command", 1.0e9, "out of range"),
    ("reference_node", "lead_time", 11.0, "out of range"),
    ("reference_node", "params", "{amplitude: .nan, frequency: 2.0}", "amplitude"),
    ("reference_node", "kind", "sawtooth", "one of"),
]


def _sequence(
    h: Any,
    w: _World,
    la: Launcher,
    bringup: Path,
    tmp: Path,
    rec: dict[str, Any],
    procs: list[subprocess.Popen[bytes]],
) -> None:
    assert h.spin_until(lambda: len(w.states) > 10 and not w.states[-1].holding, 60.0), "\n".join(
        la.lines[-30:]
    )
    assert w.after(250)  # 1 s of tracking
    rec["normal"] = w.states[-200:]

    # 1. measurement faults ---------------------------------------------------------------
    def fault(mode: str, n: int) -> None:
        k = len(w.states)
        assert w.wait_mode(mode, n, k)
        rec[f"{mode}_states"] = w.of(mode, k)
        last = max(_stamp(x) for x in rec[f"{mode}_states"])
        assert w.wait_mode("pass", 150, k)
        assert h.spin_until(lambda: sum(_stamp(x) > last for x in w.of("pass", k)) >= 150, 30.0)
        rec[f"{mode}_resumed"] = [x for x in w.of("pass", k) if _stamp(x) > last]

    fault("nan", 150)
    k = len(w.states)
    w.mode = "drop"
    # watchdog: max(100 x 4 ms, 0.25 s) = 0.4 s after the last sample the controller processed
    # (under load it may still work through a backlog for a while)
    h.spin_until(lambda: any("watchdog" in s.status for s in w.states[k:]), 10.0)
    h.spin_until(lambda: w.plant[-1]["holding"] == "true", 5.0)
    h.spin_for(0.2)
    rec["silent_states"] = w.states[k:]
    rec["silent_plant"] = dict(w.plant[-1])
    k = len(w.states)
    w.mode = "pass"
    assert w.after(150)
    h.spin_for(0.3)
    rec["silent_resumed"] = w.states[k:]
    rec["resumed_plant"] = dict(w.plant[-1])
    # 2. bad set-points ---------------------------------------------------------------------
    t_now = _stamp(w.states[-1])
    k = len(w.states)
    w.ref(t_now + 10_000_000, math.nan)
    h.spin_for(1.1)  # (the controller throttles each log to 1/s)
    w.ref(t_now + 10_000_000, math.inf)
    h.spin_for(1.1)
    w.ref(t_now + 10_000_000, 5.0)  # 5 m: beyond position_limit
    h.spin_for(1.1)
    w.ref(1_000_000, 1.0e-5)  # stamped 1 ms: older than the newest
    assert w.after(150)
    rec["bad_ref_states"] = w.states[k:]
    fault("stuck", 150)  # after the others: a PID winds up on the frozen value
    # 3. parameter updates out of range -----------------------------------------------------
    rec["params"] = []
    for node, name, bad, words in BAD_PARAMS:
        before = _get_params(h, node, [name])[0]
        (res,) = _set_params(h, node, {name: bad})
        after = _get_params(h, node, [name])[0]
        rec["params"].append((node, name, bad, words, res.successful, res.reason, before, after))
    (ok,) = _set_params(h, "controller_node", {"watchdog_min_timeout": 0.3})
    rec["param_ok"] = (
        ok.successful,
        _get_params(h, "controller_node", ["watchdog_min_timeout"])[0],
    )
    # 4. QoS and type mismatches ------------------------------------------------------------
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    from piezo_msgs.msg import Reference

    h.node.create_publisher(
        Reference, "reference", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    )
    # one DDS participant holds one type per topic: the String publisher gets its own context
    # (kept until the plant reports it or 20 s: discovering a new participant took 3-5 s here)
    with harness("wrong_type", f"/{NS}") as h2:
        h2.node.create_publisher(String, "command", 10)
        t_end = time.monotonic() + 20.0
        while time.monotonic() < t_end and not any(
            ln.startswith(f"[{NS}/plant_node]")
            and "type mismatch on" in ln
            and "std_msgs/msg/String" in ln
            for ln in la.lines
        ):
            h.spin_for(0.05)
            h2.spin_for(0.01)
    # 5. controller SIGKILL, bad commands, restart ------------------------------------------
    pid = int(la.wait_for(r"\[launch\] started .*controller_node \(pid (\d+)\)", 1).group(1))
    os.kill(pid, signal.SIGKILL)
    la.wait_for(r"\[launch\] ERROR: controller_node .* crashed: killed by SIGKILL", 10)
    h.spin_for(0.2)
    rec["u_last"] = w.states[-1].command
    h.spin_for(SILENCE + 0.5)
    rec["killed_plant"] = dict(w.plant[-1])
    h.spin_for(0.5)
    rec["killed_plant_later"] = dict(w.plant[-1])
    for bad in (math.nan, math.inf, -math.inf):
        w.cmd(bad)
        h.spin_for(0.1)
    h.spin_for(0.3)
    rec["after_nan_cmd"] = dict(w.plant[-1])
    w.cmd(1000.0)
    h.spin_for(0.4)
    rec["after_kv_cmd"] = dict(w.plant[-1])
    w.cmd(SAFE)  # what the plant applies once silent again
    h.spin_for(SILENCE + 0.4)
    rec["before_restart"] = dict(w.plant[-1])
    from piezo_ros.bringup import load_bringup
    from piezo_ros.process import start_node

    spec = next(n for n in load_bringup(bringup).nodes if n.executable == "controller_node")
    k = len(w.states)
    log = (tmp / "controller2.log").open("wb")
    procs.append(start_node(spec, stdout=log))
    assert w.after(300, 60.0)
    rec["restart_states"] = w.states[k:]
    # its commands reach the plant once its publisher is matched there too (DDS discovery of a
    # new process is pairwise: that can come seconds after this test hears its states)
    h.spin_until(lambda: w.plant[-1]["holding"] == "false", 30.0)
    rec["restart_plant"] = dict(w.plant[-1])
    rec["ctrl2_log"] = (tmp / "controller2.log").read_text()


class _Rec(dict):
    def __missing__(self, key: str) -> Any:
        pytest.fail(
            f"{key!r} not recorded: the sequence stopped early: {self.get('error')}\n"
            + "\n".join(self.get("lines", [])[-30:])
        )


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    tmp = tmp_path_factory.mktemp("rel_stage")
    bringup = _bringup(tmp)
    rec: dict[str, Any] = _Rec()
    procs: list[subprocess.Popen[bytes]] = []
    la = Launcher(bringup)
    try:
        with harness("injector", f"/{NS}") as h:
            w = _World(h)
            try:
                _sequence(h, w, la, bringup, tmp, rec, procs)
            except AssertionError as exc:
                rec["error"] = str(exc)[:3000]
    finally:
        rec["lines"] = la.shutdown(procs)
    return rec


def _bumpless(run: dict[str, Any]) -> float:
    """Largest first-command change accepted as 'no jump': 5 normal per-sample steps, at least
    0.25 V (1.25 % of the +-10 V range).  The hold leaves a tracking error the law then corrects;
    an unseeded restart would jump by the held command itself."""
    return max(5 * _max_step(run["normal"]), 0.25)


def _max_step(states: list[Any]) -> float:
    u = np.array([s.command for s in states])
    return float(np.max(np.abs(np.diff(u)))) if len(u) > 1 else 0.0


def _log(run: dict[str, Any], node: str) -> str:
    return "\n".join(ln for ln in run["lines"] if ln.startswith(f"[{NS}/{node}]"))


def test_nan_measurement_holds_the_last_command_and_resumes_smoothly(run) -> None:
    states = [s for s in run["nan_states"] if not math.isfinite(s.measurement)]
    assert len(states) > 100
    assert all(s.holding for s in states), {s.status for s in states}
    u = np.array([s.command for s in states])
    assert np.all(u == u[0])  # held, not recomputed
    assert "not finite" in _log(run, "controller_node")
    resumed = [s for s in run["nan_resumed"] if math.isfinite(s.measurement)]
    assert abs(resumed[0].command - u[-1]) <= _bumpless(run), (resumed[0].command, u[-1])


def test_stuck_measurement_trips_after_stuck_samples_and_resumes(run) -> None:
    """After stuck_samples identical readings the controller holds; the command it holds must be a
    safe one -- the command from before the reading froze (the law acted on a frozen value for
    stuck_samples samples meanwhile) -- and control must resume without a jump."""
    states = run["stuck_states"]
    held = [i for i, s in enumerate(states) if "stuck" in s.status]
    assert held, {s.status for s in states}
    assert STUCK - 5 <= held[0] <= STUCK + 40  # in-flight samples at the switch
    u = np.array([states[i].command for i in held])
    assert np.all(u == u[0]) and all(states[i].holding for i in held)
    before = states[0].command  # the last command on live data
    assert abs(u[0] - before) <= _bumpless(run), (
        "held a command wound up on the frozen reading",
        before,
        u[0],
        [round(s.command, 3) for s in states[: held[0] : 5]],
    )
    resumed = run["stuck_resumed"]
    assert "stuck" not in resumed[-1].status
    assert abs(resumed[0].command - u[-1]) <= _bumpless(run), (resumed[0].command, u[-1])


def test_silent_measurement_watchdog_holds_and_plant_reports_silence(run) -> None:
    wd = [s for s in run["silent_states"] if "watchdog" in s.status]
    assert wd and wd[0].holding
    assert run["silent_plant"]["holding"] == "true" and int(run["silent_plant"]["timeouts"]) >= 1
    assert "command timeout" in run["silent_plant"]["events"]
    assert run["resumed_plant"]["holding"] == "false"
    resumed = run["silent_resumed"]
    assert abs(resumed[0].command - wd[-1].command) <= _bumpless(run), (
        resumed[0].command,
        wd[-1].command,
    )
    log = _log(run, "controller_node")
    assert "watchdog: no measurement" in log and "measurements resumed" in log


def test_bad_setpoints_are_rejected_logged_and_control_continues(run) -> None:
    log = _log(run, "controller_node")
    assert "reference rejected: position nan not finite" in log
    assert "reference rejected: position inf not finite" in log
    assert "beyond the limits" in log
    assert "out of order" in log
    states = run["bad_ref_states"]
    assert len(states) >= 150  # the controller kept running
    assert all(math.isfinite(s.command) and abs(s.command) <= V_MAX for s in states)
    # none of the injected set-points was used: every reference in use is the reference node's
    assert all(
        math.isfinite(s.reference) and abs(s.reference) < 1e-4 for s in states if not s.holding
    )


@pytest.mark.parametrize(
    "case", range(len(BAD_PARAMS)), ids=[f"{n}.{p}" for n, p, _, _ in BAD_PARAMS]
)
def test_out_of_range_parameter_is_rejected_with_reason_and_old_value_kept(run, case: int) -> None:
    node, name, bad, words, ok, reason, before, after = run["params"][case]
    assert not ok, (node, name, bad)
    assert words.lower() in reason.lower(), reason
    assert after == before


def test_valid_parameter_update_is_accepted(run) -> None:
    assert run["param_ok"] == (True, 0.3)


def test_qos_and_type_mismatch_are_logged(run) -> None:
    assert "QoS mismatch on 'reference'" in _log(run, "controller_node"), _log(
        run, "controller_node"
    )[-2000:]
    assert re.search(
        r"type mismatch on '/rel_stage/command'.*std_msgs/msg/String", _log(run, "plant_node")
    )


def test_free_running_plant_applies_the_safe_command_after_controller_kill(run) -> None:
    """safe_after_timeouts = 1: one lockstep_timeout of silence and the plant applies safe_command
    (plant_node.md: 'after this many consecutive timeouts apply safe_command'), in free-running
    too."""
    st, later = run["killed_plant"], run["killed_plant_later"]
    assert st["holding"] == "true" and "command timeout" in st["events"]
    assert float(st["command"]) == pytest.approx(run["u_last"], rel=1e-8)  # the last one received
    assert abs(run["u_last"] - SAFE) > 0.05  # (so the test can tell)
    assert float(later["u_applied"]) == pytest.approx(SAFE, abs=1e-9), later


def test_free_running_plant_keeps_its_clock_after_controller_kill(run) -> None:
    st, later = run["killed_plant"], run["killed_plant_later"]
    assert (
        int(later["sample"]) > int(st["sample"]) + 60
    )  # the clock keeps running (0.5 s at 250 Hz)


def test_nan_inf_commands_rejected_and_kilovolt_clamped(run) -> None:
    a = run["after_nan_cmd"]
    assert int(a["rejected_commands"]) >= 3, a
    assert float(a["command"]) == pytest.approx(run["u_last"], rel=1e-8)  # the last valid one kept
    assert math.isfinite(float(a["u_applied"]))
    b = run["after_kv_cmd"]
    # (0.4 s later the silence is back and the safe command applies: look at the record, not the
    # state)
    assert int(b["saturated_samples"]) > int(a["saturated_samples"]), b
    assert "saturated at sample" in b["events"]
    assert re.search(
        r"command 1000 V beyond the amplifier limits; clamped to 10 V", _log(run, "plant_node")
    )
    assert "rejected command nan" in b["events"], b["events"]


def test_restarted_controller_starts_from_the_held_command(run) -> None:
    """From what the plant applies (plant_status u_applied), not from 0 V or its own default."""
    states = run["restart_states"]
    held = float(run["before_restart"]["u_applied"])
    assert "starting from it" in run["ctrl2_log"], run["ctrl2_log"][-1500:]
    assert abs(states[0].command - held) <= _bumpless(run), (states[0].command, held)
    assert run["restart_plant"]["holding"] == "false"
