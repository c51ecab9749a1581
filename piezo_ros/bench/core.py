"""`make bench-core` -> bench_output/core.json: plant core speed and lock-step over DDS.

Figures, all measured in this one run (medians of repeats):

- ``simulate_samples_per_s``, ``python_loop_samples_per_s``: from
  ``piezo_ros.bench.core_sim.bench_simulate()`` (the physics core: vectorised ``simulate`` against
  a per-sample ``step`` loop of the same plant).
- ``pingpong_roundtrips_per_s``: a bare rclpy ping-pong (std_msgs/Float64) between this process
  and a second one, both with the executor the nodes use (EventsExecutor driven by spin_once);
  ``pingpong_single_threaded_roundtrips_per_s`` the same with SingleThreadedExecutor.
- ``lockstep_samples_per_s``: the real plant_node process in lock-step, driven by a minimal
  controller in this process (the ping-pong's twin); ``lockstep_ratio`` = lock-step / ping-pong
  (goal >= 0.8; median of the per-repeat ratios), ``lockstep_ratio_best`` = best lock-step /
  best ping-pong repeat (the quietest moments of a shared machine).
  ``lockstep_graph_samples_per_s``: plant_node + controller_node processes (PID), counted from
  controller_state in this process.

Run: ``python -m piezo_ros.bench.core [--quick] [--out bench_output/core.json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from piezo_ros.bringup import NodeSpec
from piezo_ros.process import start_node
from piezo_ros.timebase import stamp_to_ns

__all__ = ["bench_dds", "bench_lockstep_graph", "bench_pingpong_single", "build_parser", "main"]

PRESET = "ch4_stage"

_PONG = r"""
import os, sys, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from std_msgs.msg import Float64
rclpy.init()
node = rclpy.create_node("bench_pong")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                 history=HistoryPolicy.KEEP_LAST)
pub = node.create_publisher(Float64, "bench_pong", qos)
node.create_subscription(Float64, "bench_ping", lambda m: pub.publish(m), qos)
if sys.argv[1] == "events":
    from rclpy.experimental import EventsExecutor
    ex = EventsExecutor()
else:
    ex = rclpy.executors.SingleThreadedExecutor()
ex.add_node(node)
print("ready", flush=True)
try:
    while rclpy.ok():
        ex.spin_once(timeout_sec=0.1)
except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
    pass
finally:
    node.destroy_node(); rclpy.try_shutdown()
"""


def _stop(proc: subprocess.Popen[Any]) -> None:
    import signal

    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def _wait_matched(ex: Any, pub: Any, sub: Any, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pub.get_subscription_count() > 0 and sub.get_publisher_count() > 0:
            return
        ex.spin_once(timeout_sec=0.05)
    msg = "DDS peers did not match within 30 s"
    raise RuntimeError(msg)


class _PingPong:
    """Ping side of a bare rclpy ping-pong with a pong process (std_msgs/Float64)."""

    def __init__(self, node: Any, executor: str) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from std_msgs.msg import Float64

        self.proc = subprocess.Popen(
            [sys.executable, "-c", _PONG, executor], stdout=subprocess.PIPE, text=True
        )
        qos = QoSProfile(
            depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST
        )
        self.pub = node.create_publisher(Float64, "/bench_ping", qos)
        self.sub = node.create_subscription(Float64, "/bench_pong", self._on_pong, qos)
        self.msg = Float64()
        self.got = 0
        self.run = False

    def _on_pong(self, m: Any) -> None:
        self.got += 1
        if self.run:
            self.msg.data = m.data + 1.0
            self.pub.publish(self.msg)

    def measure(self, ex: Any, n: int) -> float:
        self.got = 0
        self.run = True
        t0 = time.perf_counter()
        self.pub.publish(self.msg)
        while self.got < n:
            ex.spin_once(timeout_sec=1.0)
        rate = n / (time.perf_counter() - t0)
        self.run = False
        _drain(ex, 0.1)
        return rate


class _LockstepDriver:
    """Minimal controller for the real plant_node: one command per sample, counted."""

    def __init__(self, node: Any, n_total: int, preset: str) -> None:
        from sensor_msgs.msg import JointState

        from piezo_msgs.msg import Command
        from piezo_ros.nodes.qos import SAMPLE_QOS

        ns = node.get_namespace()
        self.proc = start_node(
            NodeSpec(
                "plant_node",
                "plant_node",
                namespace=ns,
                parameters={
                    "plant": preset,
                    "mode": "lockstep",
                    "max_samples": n_total,
                    "lockstep_timeout": 30.0,
                },
            ),
            stderr=subprocess.PIPE,
        )
        self.pub = node.create_publisher(Command, "command", SAMPLE_QOS)
        self.sub = node.create_subscription(JointState, "joint_states", self._on_sample, SAMPLE_QOS)
        self.cmd = Command()
        self.got = 0
        self.gaps = 0  # samples whose stamp is not the previous + T (would mean a bug)
        self.last_ns: int | None = None
        self.step_ns: int | None = None
        self.paused = False
        self.pending = False

    def _on_sample(self, m: Any) -> None:
        t_ns = stamp_to_ns(m.header.stamp)
        if self.last_ns is not None:
            d = t_ns - self.last_ns
            if self.step_ns is None:
                self.step_ns = d
            elif abs(d - self.step_ns) > 1:
                self.gaps += 1
        self.last_ns = t_ns
        self.cmd.header.stamp = m.header.stamp  # the sample the next command answers
        self.got += 1
        if self.paused:
            self.pending = True
            return
        self._reply()

    def _reply(self) -> None:
        self.cmd.data = 5.0 + 4.0 * ((self.got // 500) % 2)  # a square wave [V]
        self.pub.publish(self.cmd)

    def measure(self, ex: Any, n: int) -> float:
        self.paused = False
        if self.pending:
            self.pending = False
            self._reply()
        start = self.got
        t0 = time.perf_counter()
        while self.got - start < n:
            ex.spin_once(timeout_sec=1.0)
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
                msg = f"plant_node exited during the benchmark: {err[-2000:]}"
                raise RuntimeError(msg)
        rate = n / (time.perf_counter() - t0)
        self.paused = True  # hold the loop (well inside lockstep_timeout) while pinging
        _drain(ex, 0.05)
        return rate


def _drain(ex: Any, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.01)


def bench_dds(n: int, repeats: int, preset: str = PRESET) -> dict[str, Any]:
    """Ping-pong (EventsExecutor and SingleThreadedExecutor pongs) and lock-step, interleaved.

    All three peers run for the whole measurement and repeats alternate, so a load change on
    the shared machine hits both sides of the ratio alike; the ratio is the median of the
    per-repeat ratios.
    """
    import rclpy
    from rclpy.experimental import EventsExecutor

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    peers: list[Any] = []
    try:
        node = rclpy.create_node("bench_driver", namespace="/bench", context=ctx)
        pp = _PingPong(node, "events")
        peers.append(pp)
        ex = EventsExecutor(context=ctx)
        ex.add_node(node)
        ls = _LockstepDriver(node, repeats * n + 10 * n, preset)
        peers.append(ls)
        assert pp.proc.stdout is not None
        pp.proc.stdout.readline()
        _wait_matched(ex, pp.pub, pp.sub)
        _wait_matched(ex, ls.pub, ls.sub, timeout=60.0)
        while ls.got < 1000:  # warm-up
            ex.spin_once(timeout_sec=1.0)
        pp.measure(ex, min(n, 1000))
        pp_rates, ls_rates, ratios = [], [], []
        for _ in range(repeats):
            a = pp.measure(ex, n)
            b = ls.measure(ex, n)
            pp_rates.append(a)
            ls_rates.append(b)
            ratios.append(b / a)
        gaps = ls.gaps
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        for p in peers:
            _stop(p.proc)
    return {
        "pingpong_roundtrips_per_s": statistics.median(pp_rates),
        "pingpong_runs": pp_rates,
        "lockstep_samples_per_s": statistics.median(ls_rates),
        "lockstep_runs": ls_rates,
        "lockstep_ratio": statistics.median(ratios),
        "lockstep_ratio_runs": ratios,
        # On a shared machine the quietest repeat shows what the code can do: best vs best.
        "pingpong_best_roundtrips_per_s": max(pp_rates),
        "lockstep_best_samples_per_s": max(ls_rates),
        "lockstep_ratio_best": max(ls_rates) / max(pp_rates),
        "lockstep_stamp_gaps": gaps,
    }


def bench_pingpong_single(n: int, repeats: int) -> float:
    """Ping-pong with SingleThreadedExecutor on both sides (the executor baseline)."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    pp = None
    try:
        node = rclpy.create_node("bench_ping_st", namespace="/bench_st", context=ctx)
        pp = _PingPong(node, "single")
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        assert pp.proc.stdout is not None
        pp.proc.stdout.readline()
        _wait_matched(ex, pp.pub, pp.sub)
        time.sleep(0.3)
        rates = [pp.measure(ex, n) for _ in range(repeats)]
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        if pp is not None:
            _stop(pp.proc)
    return statistics.median(rates)


def bench_lockstep_graph(n: int, preset: str = PRESET) -> float:
    """Samples/s of plant_node + controller_node processes, counted from controller_state."""
    import rclpy

    from piezo_msgs.msg import ControllerState
    from piezo_ros.nodes.qos import SAMPLE_QOS

    plant = start_node(
        NodeSpec(
            "plant_node",
            "plant_node",
            namespace="benchg",
            parameters={"plant": preset, "lockstep_timeout": 2.0},
        )
    )
    ctrl = start_node(
        NodeSpec(
            "controller_node",
            "controller_node",
            namespace="benchg",
            parameters={"plant": preset, "algorithm": "pid", "use_sim_time": True},
        )
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("bench_counter", namespace="/benchg", context=ctx)
        state = {"got": 0}

        def on_state(_m: ControllerState) -> None:
            state["got"] += 1

        node.create_subscription(ControllerState, "controller_state", on_state, SAMPLE_QOS)
        from rclpy.experimental import EventsExecutor

        ex = EventsExecutor(context=ctx)
        ex.add_node(node)
        deadline = time.monotonic() + 60.0
        while state["got"] < 500 and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.5)
        start = state["got"]
        t0 = time.perf_counter()
        while state["got"] - start < n and time.monotonic() < deadline + 60.0:
            ex.spin_once(timeout_sec=0.5)
        rate = (state["got"] - start) / (time.perf_counter() - t0)
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        _stop(ctrl)
        _stop(plant)
    return rate


def bench_core_sim() -> dict[str, Any]:
    """The physics helper's simulate-vs-loop benchmark (piezo_ros.bench.core_sim)."""
    from piezo_ros.bench.core_sim import bench_simulate

    return dict(bench_simulate())


def build_parser() -> argparse.ArgumentParser:
    """--quick, --out, --samples, --repeats."""
    p = argparse.ArgumentParser(
        prog="python -m piezo_ros.bench.core", description=__doc__.split("\n\n")[0]
    )
    p.add_argument(
        "--out", default="bench_output/core.json", help="output JSON (default %(default)s)"
    )
    p.add_argument("--samples", type=int, default=3000, help="round trips / samples per repeat")
    p.add_argument("--repeats", type=int, default=9, help="repeats (median reported)")
    p.add_argument("--quick", action="store_true", help="1000 samples x 3 repeats, for development")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run all figures and write the JSON."""
    args = build_parser().parse_args(argv)
    n, reps = (1000, 3) if args.quick else (args.samples, args.repeats)
    os.environ.setdefault("ROS_DOMAIN_ID", "77")
    out: dict[str, Any] = {
        "plant_preset": PRESET,
        "samples_per_repeat": n,
        "repeats": reps,
        "machine_cores": os.cpu_count(),
    }
    try:
        sim = bench_core_sim()
        out["simulate_samples_per_s"] = sim["simulate_samples_per_s"]
        out["python_loop_samples_per_s"] = sim["python_loop_samples_per_s"]
        out["simulate_ratio"] = sim["simulate_samples_per_s"] / sim["python_loop_samples_per_s"]
        out["core_sim"] = sim
    except Exception as exc:  # report what could be measured
        out["core_sim_error"] = f"{type(exc).__name__}: {exc}"
    out.update(bench_dds(n, reps))
    out["lockstep_goal_ratio"] = 0.8
    out["pingpong_single_threaded_roundtrips_per_s"] = bench_pingpong_single(n, reps)
    pp = {"median": out["pingpong_roundtrips_per_s"]}
    try:
        out["lockstep_graph_samples_per_s"] = bench_lockstep_graph(n)
        out["lockstep_graph_ratio"] = out["lockstep_graph_samples_per_s"] / pp["median"]
    except Exception as exc:
        out["lockstep_graph_error"] = f"{type(exc).__name__}: {exc}"
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    keys = (
        "simulate_samples_per_s",
        "python_loop_samples_per_s",
        "pingpong_roundtrips_per_s",
        "pingpong_single_threaded_roundtrips_per_s",
        "lockstep_samples_per_s",
        "lockstep_ratio",
        "lockstep_ratio_best",
        "lockstep_graph_samples_per_s",
    )
    for k in keys:
        if k in out:
            print(f"{k:45s} {out[k]:14.3f}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
