"""Benchmark of the physics core: vectorised ``Plant.simulate`` against a per-sample loop.

``python -m piezo_ros.bench.core_sim [preset] [n]`` prints the JSON; ``piezo_ros.bench.core``
folds :func:`bench_simulate` into bench_output/core.json. Both sides run in the same process
on the same plant and input (the book's open-loop test: a 0.5 Hz sine over 0-10 V), and
each figure is the median of a few repeats.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from piezo_ros.physics import (
    BoucWen,
    Plant,
    bouc_wen_h,
    bouc_wen_update,
    hysteresis_loop_width,
    load_preset,
)

__all__ = ["bench_simulate", "main"]


def _median_rate(fn: Callable[[], Any], samples: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return samples / statistics.median(times)


def bench_simulate(
    preset: str = "ch4_stage", n: int = 200_000, repeats: int = 5, loop_samples: int = 20_000
) -> dict[str, Any]:
    """Samples/s of ``simulate`` and of a ``step`` loop (and of the Bouc-Wen kernels alone).

    The loop runs ``min(n, loop_samples)`` samples per repeat to keep the benchmark short;
    rates are per sample, so the ratio compares like with like.
    """
    desc = load_preset(preset)
    plant = Plant(desc, seed=1)
    t = np.arange(n) * desc.sample_time
    u = 5.0 - 5.0 * np.cos(2.0 * math.pi * 0.5 * t)  # 0.5 Hz, 0-10 V (ch. 4 Fig. 4.2)
    m = min(n, loop_samples)
    u_loop = u[:m].tolist()

    def run_loop() -> None:
        plant.reset()
        step = plant.step
        for uk in u_loop:
            step(uk)

    sim_rate = _median_rate(lambda: plant.simulate(u), n, repeats)
    loop_rate = _median_rate(run_loop, m, max(1, repeats // 2 + 1))
    out: dict[str, Any] = {
        "preset": preset,
        "samples": n,
        "loop_samples": m,
        "repeats": repeats,
        "hysteresis": type(desc.hysteresis).__name__ if desc.hysteresis is not None else None,
        "simulate_samples_per_s": sim_rate,
        "python_loop_samples_per_s": loop_rate,
        "ratio": sim_rate / loop_rate,
    }
    period = round(2.0 / desc.sample_time)
    if n >= 2 * period:
        res = plant.simulate(u[: 2 * period])
        out["hysteresis_loop_width"] = hysteresis_loop_width(
            u[period : 2 * period], res.position_true[period:]
        )
    hyst = desc.hysteresis
    if isinstance(hyst, BoucWen):  # the two ways of running the recursion, measured
        v = desc.amplifier.gain * u

        def bw_loop() -> None:
            h, prev = 0.0, 0.0
            a, b, g = hyst.alpha, hyst.beta, hyst.gamma
            for vk in v[:m].tolist():
                h = bouc_wen_update(h, vk - prev, a, b, g)
                prev = vk

        out["bouc_wen_vectorised_samples_per_s"] = _median_rate(
            lambda: bouc_wen_h(v, 0.0, 0.0, hyst.alpha, hyst.beta, hyst.gamma), n, repeats
        )
        out["bouc_wen_python_loop_samples_per_s"] = _median_rate(bw_loop, m, repeats)
    return out


def main(argv: list[str] | None = None) -> int:
    """Print the benchmark JSON: ``[preset] [n]``."""
    args = sys.argv[1:] if argv is None else argv
    preset = args[0] if args else "ch4_stage"
    n = int(args[1]) if len(args) > 1 else 200_000
    print(json.dumps(bench_simulate(preset, n), indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
