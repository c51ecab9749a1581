"""The stage demo: drive the real plant_node over DDS with the book's 0.5 Hz, 10 V sine.

Starts ``plant_node`` (ch. 4 stage, lock-step) as its own process, sends
u(t) = 5 - 5 cos(2 pi 0.5 t) V (0 -> 10 V, Fig. 4.2) one command per sample from an in-process
node, and prints the measured hysteresis loop width h/H beside the book's 14.4 % and beside
the same loop computed offline with ``Plant.simulate`` (which the node must equal).

Run: ``python -m piezo_ros.demo_stage [--periods 2] [--preset ch4_stage]`` (tools/env.sh sourced).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence

import numpy as np

__all__ = ["BOOK_LOOP_WIDTH", "build_parser", "main", "run_demo"]

BOOK_LOOP_WIDTH = 0.144  # Xu & Tan (2016) Fig. 4.2: h = 11.3 um of H = 78.4 um
FREQUENCY = 0.5  # [Hz]
AMPLITUDE = 10.0  # [V] peak-to-peak swing 0 -> 10 V


def command(t: float) -> float:
    """The book's open-loop input: 0 -> 10 V at 0.5 Hz [V]."""
    return 0.5 * AMPLITUDE * (1.0 - math.cos(2.0 * math.pi * FREQUENCY * t))


def run_demo(
    preset: str = "ch4_stage", periods: int = 2, seed: int = 0, timeout: float = 120.0
) -> dict[str, float]:
    """Drive the plant node for ``periods`` input periods; return the loop figures (fractions)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    from piezo_msgs.msg import Command
    from piezo_ros.bringup import NodeSpec
    from piezo_ros.nodes.qos import SAMPLE_QOS
    from piezo_ros.physics import Plant, hysteresis_loop_width, load_preset
    from piezo_ros.process import start_node

    desc = load_preset(preset)
    T = desc.sample_time
    n = round(periods / FREQUENCY / T)
    u = np.array([command(k * T) for k in range(n)])
    plant = start_node(
        NodeSpec(
            "plant_node",
            "plant_node",
            namespace="demo_stage",
            parameters={
                "plant": preset,
                "seed": seed,
                "mode": "lockstep",
                "lockstep_timeout": 2.0,
                "max_samples": n + 1,
            },
        ),
        stderr=subprocess.PIPE,
    )
    y: list[float] = []
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("demo_stage_driver", namespace="/demo_stage", context=ctx)
        pub = node.create_publisher(Command, "command", SAMPLE_QOS)
        msg = Command()

        def on_sample(m: JointState) -> None:
            k = len(y)
            y.append(m.position[0])
            if k < n:
                msg.header.stamp = m.header.stamp
                msg.data = float(u[k])
                pub.publish(msg)

        node.create_subscription(JointState, "joint_states", on_sample, SAMPLE_QOS)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        t0 = time.monotonic()
        while len(y) < n and time.monotonic() - t0 < timeout:
            ex.spin_once(timeout_sec=0.1)
            if plant.poll() is not None and len(y) < n:
                err = plant.stderr.read().decode(errors="replace") if plant.stderr else ""
                msg_text = f"plant_node exited early: {err.strip().splitlines()[-1:]}"
                raise RuntimeError(msg_text)
        wall = time.monotonic() - t0
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        if plant.poll() is None:
            plant.send_signal(signal.SIGINT)
            try:
                plant.wait(10)
            except subprocess.TimeoutExpired:
                plant.kill()
    if len(y) < n:
        msg_text = f"only {len(y)} of {n} samples within {timeout:g} s"
        raise RuntimeError(msg_text)
    y_arr = np.asarray(y[:n])
    sim = Plant(desc, seed=seed).simulate(u)
    last = slice(n - round(1.0 / FREQUENCY / T), n)  # the last (steady) period
    return {
        "loop_width": hysteresis_loop_width(u[last], y_arr[last]),
        "loop_width_offline": hysteresis_loop_width(u[last], sim.position[last]),
        "max_abs_diff_m": float(np.max(np.abs(y_arr - sim.position))),
        "travel_m": float(np.ptp(y_arr[last])),
        "samples": float(n),
        "samples_per_s": n / wall,
    }


def build_parser() -> argparse.ArgumentParser:
    """--preset, --periods, --seed."""
    p = argparse.ArgumentParser(
        prog="python -m piezo_ros.demo_stage", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--preset", default="ch4_stage", help="plant preset (default %(default)s)")
    p.add_argument(
        "--periods", type=int, default=2, help="input periods of 2 s (default %(default)s)"
    )
    p.add_argument("--seed", type=int, default=0, help="sensor-noise seed (default %(default)s)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the demo and print the loop width beside the book's."""
    args = build_parser().parse_args(argv)
    if args.periods < 1:
        print("demo_stage: --periods must be >= 1", file=sys.stderr)
        return 2
    os.environ.setdefault("ROS_DOMAIN_ID", "42")
    try:
        r = run_demo(args.preset, args.periods, args.seed)
    except Exception as exc:  # one line, no traceback
        print(f"demo_stage: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    print(
        f"plant_node '{args.preset}' driven over DDS in lock-step: 0.5 Hz, 0-10 V sine, "
        f"{int(r['samples'])} samples at {r['samples_per_s']:.0f} samples/s"
    )
    print(f"  travel H                       {r['travel_m'] * 1e6:8.2f} um")
    print(f"  hysteresis loop width h/H      {r['loop_width'] * 100:8.2f} %   (node over DDS)")
    print(
        f"  same input, Plant.simulate     {r['loop_width_offline'] * 100:8.2f} %   "
        f"(max |node - simulate| = {r['max_abs_diff_m'] * 1e9:.3g} nm)"
    )
    print(f"  Xu & Tan (2016), Fig. 4.2      {BOOK_LOOP_WIDTH * 100:8.2f} %   (11.3 um of 78.4 um)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
