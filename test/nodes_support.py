"""Test support for node tests: start installed executables, drive them from an in-test node."""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


# The plant's parameters line of config/bringup_stage.yaml and bringup_xy_stage.yaml, as the tests
# that rewrite it for their own graph find it (each keeps the two ~/ready waits)
STAGE_PLANT_PARAMS = (
    "parameters: {lockstep_timeout: 10.0,\n"
    "                 wait_for_nodes: [controller_node, reference_node], "
    "wait_for_topics: [reference],\n"
    "                 wait_for_publishers: [controller_node/ready, reference_node/ready]}"
)
STAGE_READY = "controller_node/ready, reference_node/ready"
# the stage bringup's set-points (config/reference_params.yaml, the reference node's defaults)
STAGE_SINE = {"amplitude": 1.0e-5, "frequency": 2.0, "offset": 1.0e-5}


def stage_pid_loop(n: int, k_first_ref: int = 0) -> tuple[Any, Any]:
    """(positions, commands) of the stage bringup's loop on the pure cores: PID defaults on
    ch4_stage, :data:`STAGE_SINE`, plant seed 0.  Before sample ``k_first_ref`` the controller
    has no set-point yet and holds (a NaN set-point, as the node's)."""
    import numpy as np

    from piezo_ros.control import ControllerModel, make_controller
    from piezo_ros.control.references import make_reference
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset("ch4_stage")
    plant = Plant(desc, seed=0)
    ctrl = make_controller("pid", ControllerModel.from_plant(desc), None)
    ref = make_reference("sine", **STAGE_SINE)
    T = desc.sample_time
    ys, us = [], []
    for k in range(n):
        y = plant.peek().position
        o = (
            ctrl.update(ref(k * T), y, ref((k + 1) * T))
            if k >= k_first_ref
            else ctrl.update(math.nan, y)
        )
        plant.step(o.u)
        ys.append(y)
        us.append(o.u)
    return np.asarray(ys), np.asarray(us)


class NodeProcess:
    """An installed node executable as a child process, output in a log file."""

    def __init__(
        self,
        exe: str,
        params: Mapping[str, Any],
        namespace: str,
        log: Path,
        name: str | None = None,
    ) -> None:
        from piezo_ros.bringup import NodeSpec
        from piezo_ros.process import start_node

        spec = NodeSpec(
            executable=exe, name=name or exe, namespace=namespace, parameters=dict(params)
        )
        self.log = log
        self._fh = log.open("w")
        self.proc = start_node(spec, stdout=self._fh)

    def text(self) -> str:
        self._fh.flush()
        return self.log.read_text()

    def wait_log(self, needle: str, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if needle in self.text():
                return True
            time.sleep(0.05)
        return False

    def stop(self, timeout: float = 10.0) -> int:
        """SIGINT, wait; SIGKILL the group if it does not go.  Returns the exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._fh.close()
        return self.proc.returncode


# Fast DDS's shared-memory transport can stall the surviving peers of a SIGKILLed process (its
# segments and port locks are left behind; eProsima/Fast-DDS#2398: the survivor's listener spins).
# Measured on test_reliability_stage, interleaved runs on one loaded machine: default transports
# 4 of 9 runs failed after the controller's SIGKILL (the free-running plant's clock nearly
# stopped: 17 samples in ~0.9 s), UDPv4 only 9 of 9 passed.  The tests that kill nodes measure the
# nodes' reaction to a dead peer, not that RMW defect, so their graphs run on UDPv4.
KILL_SAFE_TRANSPORT = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}


@contextmanager
def kill_safe_transport() -> Iterator[None]:
    """Processes started inside (and rclpy contexts created inside) use UDPv4 only."""
    saved = {k: os.environ.get(k) for k in KILL_SAFE_TRANSPORT}
    os.environ.update(KILL_SAFE_TRANSPORT)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextmanager
def node_process(
    exe: str, params: Mapping[str, Any], namespace: str, log: Path, name: str | None = None
) -> Iterator[NodeProcess]:
    """A NodeProcess that is always stopped, even when the test fails."""
    p = NodeProcess(exe, params, namespace, log, name)
    try:
        yield p
    finally:
        if p.proc.poll() is None:
            try:
                p.stop()
            except Exception:
                os.killpg(p.proc.pid, signal.SIGKILL)
        if not p._fh.closed:
            p._fh.close()


class Harness:
    """An in-test rclpy node with its own Context and SingleThreadedExecutor."""

    def __init__(self, name: str, namespace: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, namespace=namespace, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def spin_until(self, pred: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return pred()

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


@contextmanager
def harness(name: str, namespace: str) -> Iterator[Harness]:
    h = Harness(name, namespace)
    try:
        yield h
    finally:
        h.close()


def session_popen(argv: list[str]) -> subprocess.Popen[str]:
    """``argv`` from the repo root in its own session (a signal to its group reaches nothing
    else), stdout and stderr together in one text pipe."""
    return subprocess.Popen(
        argv,
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )


def run_module(args: list[str], timeout: float, what: str) -> subprocess.CompletedProcess[str]:
    """``python -m <args>`` from the repo root as a user runs it; output collected.

    Past ``timeout`` it gets SIGINT (the demo and the soak stop their graphs in a finally), then
    SIGKILL, and the test fails with the output's tail.
    """
    import pytest

    proc = session_popen([sys.executable, "-m", *args])
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, _ = proc.communicate()
        pytest.fail(f"{what} did not finish in {timeout:g} s:\n{out[-3000:]}")
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, "")


def probe_qos() -> Any:
    """QoS of a test's reader that must see every sample: reliable and KEEP_ALL.

    The graph's readers keep the last 5000 samples (SAMPLE_QOS): a reliable writer only repairs
    what the reader did not receive, while a reader that *takes* slower than the samples come
    (a Python test node on a loaded machine, at 2 kHz) overwrites its own oldest unread ones.
    KEEP_ALL keeps them until the test has taken them.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def status_values(msg: Any) -> dict[str, str]:
    """KeyValues of the first DiagnosticStatus of a DiagnosticArray."""
    return {kv.key: kv.value for kv in msg.status[0].values}


def latency_histogram(status: Mapping[str, str] | None) -> Counter[int]:
    """A status's ``latency_seen`` ("1: 5998, 2: 3", hardware.latency) as latency -> count."""
    if not status or not status.get("latency_seen"):
        return Counter()
    pairs = (kv.split(":") for kv in status["latency_seen"].split(","))
    return Counter({int(a): int(b) for a, b in pairs})


def sample_index(msg: Any, sample_time: float) -> int:
    """k of a message stamped k T."""
    return round((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9) / sample_time)


def assert_plant_holds_last_command(
    status: Mapping[str, str],
    efforts: Mapping[int, float],
    commands: list[tuple[int, float]],
    step: float,
) -> float:
    """Lock-step plant after its controller was SIGKILLed: it holds the controller's last command.

    ``status``: a plant_status after the timeouts; ``efforts``: sample k -> applied_command
    (the command applied over the period before k); ``commands``: (k, command) as the controller
    stamped them; ``step``: the controller's largest per-sample command change.  The dead
    controller never answered sample K = sample - consecutive_timeouts; every timeout since
    advanced with the command of sample K - 1.  A SIGKILLed writer cannot repair what this test's
    reader missed, so its last commands may never arrive here: the newest one that did is
    compared, allowing ``step`` per sample in between.  Returns the held command.
    """
    import pytest

    held = float(status["u_applied"])
    k_now, n = int(status["sample"]), int(status["consecutive_timeouts"])
    k_unanswered = k_now - n
    assert n >= 3 and status["holding"] == "true", status
    assert [efforts.get(k) for k in range(k_unanswered, k_now + 1)] == [
        pytest.approx(held, rel=1e-8, abs=1e-12)
    ] * (n + 1), (k_unanswered, k_now)
    sent = [(k, u) for k, u in commands if k <= k_unanswered - 1]
    assert sent, commands[-5:]
    k_last, u_last = sent[-1]
    gap = k_unanswered - 1 - k_last
    assert abs(held - u_last) <= gap * step + 1e-8 * max(1.0, abs(held)), (held, u_last, gap, step)
    return held


def first_new_command(efforts: Mapping[int, float], after: int, held: float) -> float:
    """The first applied command after sample ``after`` that is not ``held`` (a restarted
    controller's first command, as the plant applied it)."""
    new = [efforts[k] for k in sorted(efforts) if k > after and efforts[k] != held]
    assert new, f"no new command after sample {after}"
    return new[0]


class Launcher:
    """`piezo-ros launch` as a subprocess whose output is collected; always cleaned up."""

    def __init__(self, bringup: Path) -> None:
        self.proc = session_popen(
            [
                sys.executable,
                "-m",
                "piezo_ros.cli.piezo_ros",
                "launch",
                str(bringup),
                "--stop-timeout",
                "5",
            ]
        )
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())

    def wait_for(self, pattern: str, timeout: float) -> re.Match[str]:
        deadline = time.monotonic() + timeout
        rx = re.compile(pattern)
        while time.monotonic() < deadline:
            for line in list(self.lines):
                m = rx.search(line)
                if m:
                    return m
            time.sleep(0.05)
        raise AssertionError(f"no line matching {pattern!r} in:\n" + "\n".join(self.lines))

    def child_pids(self) -> list[int]:
        return [
            int(m.group(1))
            for line in self.lines
            if (m := re.search(r"\[launch\] started .* \(pid (\d+)\)", line))
        ]

    def shutdown(self, hand_started: list[subprocess.Popen[bytes]] = ()) -> list[str]:
        """Stop nodes started by hand (SIGINT, then SIGKILL of their group), then the launcher
        (SIGINT: it stops its nodes); kill whatever is left; return the launcher's lines."""
        from piezo_ros.process import stop_escalating

        stop_escalating([(str(p.pid), p) for p in hand_started], 10.0, group=True)
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            with suppress(subprocess.TimeoutExpired):
                self.proc.wait(30)
        lines = list(self.lines)
        self.close()
        return lines

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(10)
        for pid in self.child_pids():
            with suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie (reaped later by the launcher) counts as gone
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def plant_sample(
    h: Harness, pub_y: Any, plant: Any, cmds: list[float], k: int, log: Callable[[], str]
) -> tuple[float, float]:
    """An in-test plant's sample k over DDS: publish its measurement (stamped k T), wait for the
    controller's command (appended to ``cmds`` by the test's subscription), apply it, return
    (y, u).  ``log`` gives the node's output for the failure message."""
    from sensor_msgs.msg import JointState

    y = plant.peek().position
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(
        round(k * plant.desc.sample_time * 1e9), 10**9
    )
    m.position = [y]
    n0 = len(cmds)
    pub_y.publish(m)
    assert h.spin_until(lambda: len(cmds) > n0, 10.0), log()
    plant.step(cmds[n0])
    return y, cmds[n0]
