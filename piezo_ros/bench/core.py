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
  (goal >= 0.8).  ``lockstep_graph_samples_per_s``: plant_node + controller_node processes
  (PID), counted from controller_state in this process.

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

__all__ = ["bench_lockstep", "bench_pingpong", "build_parser", "main"]

PRESET = "ch4_stage"

_PONG = r"""
import os, sys, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from std_msgs.msg import Float64
rclpy.init()
node = rclpy.create_node("bench_pong")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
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


def _executor(kind: str, ctx: Any) -> Any:
    import rclpy.executors

    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=ctx)
    return rclpy.executors.SingleThreadedExecutor(context=ctx)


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


def bench_pingpong(n: int, repeats: int, executor: str = "events") -> dict[str, Any]:
    """Round trips/s of a bare rclpy ping-pong between two processes (median of repeats)."""
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64

    proc = subprocess.Popen([sys.executable, "-c", _PONG, executor], stdout=subprocess.PIPE,
                            text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("bench_ping", context=ctx)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST)
        pub = node.create_publisher(Float64, "bench_ping", qos)
        state = {"got": 0, "run": True}
        msg = Float64()

        def on_pong(m: Float64) -> None:
            state["got"] += 1
            if state["run"]:
                msg.data = m.data + 1.0
                pub.publish(msg)

        sub = node.create_subscription(Float64, "bench_pong", on_pong, qos)
        ex = _executor(executor, ctx)
        ex.add_node(node)
        assert proc.stdout is not None
        proc.stdout.readline()
        _wait_matched(ex, pub, sub)
        time.sleep(0.3)
        rates = []
        for _ in range(repeats):
            state["got"] = 0
            state["run"] = True
            t0 = time.perf_counter()
            pub.publish(msg)
            while state["got"] < n:
                ex.spin_once(timeout_sec=1.0)
            rates.append(n / (time.perf_counter() - t0))
            # let the one still in flight die out before the next repeat
            state["run"] = False
            deadline = time.monotonic() + 0.2
            while time.monotonic() < deadline:
                ex.spin_once(timeout_sec=0.01)
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        _stop(proc)
    return {"median": statistics.median(rates), "runs": rates}


def _plant_exe() -> str:
    from piezo_ros.cli.piezo_ros import get_executable_path

    return get_executable_path("plant_node")


def bench_lockstep(n: int, repeats: int, preset: str = PRESET) -> dict[str, Any]:
    """Samples/s of the real plant_node in lock-step with a minimal controller in this process."""
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from piezo_ros.nodes._common import SAMPLE_QOS

    total = repeats * n + 1000
    proc = subprocess.Popen([_plant_exe(), "--ros-args", "-p", f"plant:={preset}",
                             "-p", "mode:=lockstep", "-p", f"max_samples:={total + 10}",
                             "-p", "lockstep_timeout:=2.0", "-r", "__ns:=/bench"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("bench_controller", namespace="/bench", context=ctx)
        pub = node.create_publisher(Float64, "command", SAMPLE_QOS)
        state = {"got": 0}
        cmd = Float64()

        def on_sample(m: JointState) -> None:
            state["got"] += 1
            cmd.data = 5.0 + 4.0 * ((state["got"] // 500) % 2)   # a square wave [V]
            pub.publish(cmd)

        sub = node.create_subscription(JointState, "joint_states", on_sample, SAMPLE_QOS)
        from rclpy.experimental import EventsExecutor

        ex = EventsExecutor(context=ctx)
        ex.add_node(node)
        _wait_matched(ex, pub, sub, timeout=60.0)
        rates = []
        warm = 1000
        while state["got"] < warm:
            ex.spin_once(timeout_sec=1.0)
            if proc.poll() is not None:
                raise RuntimeError(f"plant_node exited: {proc.stderr.read() if proc.stderr else ''}")
        for _ in range(repeats):
            start = state["got"]
            t0 = time.perf_counter()
            while state["got"] - start < n:
                ex.spin_once(timeout_sec=1.0)
            rates.append(n / (time.perf_counter() - t0))
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        _stop(proc)
    return {"median": statistics.median(rates), "runs": rates}


def bench_lockstep_graph(n: int, preset: str = PRESET) -> float:
    """Samples/s of plant_node + controller_node processes, counted from controller_state."""
    import rclpy
    from piezo_msgs.msg import ControllerState

    from piezo_ros.cli.piezo_ros import get_executable_path
    from piezo_ros.nodes._common import SAMPLE_QOS

    common = ["-r", "__ns:=/benchg", "-p", f"plant:={preset}"]
    plant = subprocess.Popen([get_executable_path("plant_node"), "--ros-args", *common,
                              "-p", "lockstep_timeout:=2.0"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ctrl = subprocess.Popen([get_executable_path("controller_node"), "--ros-args", *common,
                             "-p", "algorithm:=pid", "-p", "gains:={kp: 0.0, ki: 5000.0, kd: 0.0}",
                             "-p", "use_sim_time:=true"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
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
    p = argparse.ArgumentParser(prog="python -m piezo_ros.bench.core", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="bench_output/core.json", help="output JSON (default %(default)s)")
    p.add_argument("--samples", type=int, default=5000, help="round trips / samples per repeat")
    p.add_argument("--repeats", type=int, default=5, help="repeats (median reported)")
    p.add_argument("--quick", action="store_true", help="1000 samples x 3 repeats, for development")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run all figures and write the JSON."""
    args = build_parser().parse_args(argv)
    n, reps = (1000, 3) if args.quick else (args.samples, args.repeats)
    os.environ.setdefault("ROS_DOMAIN_ID", "77")
    out: dict[str, Any] = {"plant_preset": PRESET, "samples_per_repeat": n, "repeats": reps,
                           "machine_cores": os.cpu_count()}
    try:
        sim = bench_core_sim()
        out.update(sim)
    except Exception as exc:  # noqa: BLE001 - report what could be measured
        out["core_sim_error"] = f"{type(exc).__name__}: {exc}"
    pp = bench_pingpong(n, reps, "events")
    out["pingpong_roundtrips_per_s"] = pp["median"]
    out["pingpong_runs"] = pp["runs"]
    pps = bench_pingpong(n, reps, "single")
    out["pingpong_single_threaded_roundtrips_per_s"] = pps["median"]
    ls = bench_lockstep(n, reps)
    out["lockstep_samples_per_s"] = ls["median"]
    out["lockstep_runs"] = ls["runs"]
    out["lockstep_ratio"] = ls["median"] / pp["median"]
    out["lockstep_goal_ratio"] = 0.8
    try:
        out["lockstep_graph_samples_per_s"] = bench_lockstep_graph(n)
        out["lockstep_graph_ratio"] = out["lockstep_graph_samples_per_s"] / pp["median"]
    except Exception as exc:  # noqa: BLE001
        out["lockstep_graph_error"] = f"{type(exc).__name__}: {exc}"
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    keys = ("simulate_samples_per_s", "python_loop_samples_per_s", "pingpong_roundtrips_per_s",
            "pingpong_single_threaded_roundtrips_per_s", "lockstep_samples_per_s",
            "lockstep_ratio", "lockstep_graph_samples_per_s")
    for k in keys:
        if k in out:
            print(f"{k:45s} {out[k]:14.3f}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
