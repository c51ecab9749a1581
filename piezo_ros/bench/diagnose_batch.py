"""piezo-diagnose batch at archive scale: N short pairs on the process pool vs one process.

Both runs diagnose the same bags in the same process tree, one after the other; the ratio
(one-process wall time / pool wall time) is the speed-up, and the two runs' rows must agree
(same verdicts, effects and held-out errors). The pairs mix every case family of the generator
(open and closed loop, one or two concealed effects, none) so the timing is not that of one
easy family; the named effects are scored against the simulator's truth for information.

    python -m piezo_ros.bench.diagnose_batch [--pairs 40] [--samples 3000] [--jobs 0]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from piezo_ros.bench.diagnose import write_case_bags
from piezo_ros.diagnose import make_case
from piezo_ros.diagnose.batch import Pair, run_batch
from piezo_ros.diagnose.candidates import VOCABULARY

OUT = Path("bench_output") / "diagnose_batch.json"
IN, OUTPUT = "/stage/command", "/stage/joint_states.position[0]"


def _kinds(n: int) -> list[str]:
    """n case kinds cycling through open, closed, pair and none families."""
    effects = list(VOCABULARY)
    fams: list[str] = []
    for i in range(n):
        e = effects[i % len(effects)]
        fams.append(
            ("open:", "closed:", "pair:", "none")[i % 4]
            + ("" if i % 4 == 3 else e)
            + (f"+{effects[(i + 3) % len(effects)]}" if i % 4 == 2 else "")
        )
    return fams


def make_archive(n: int, samples: int, directory: Path) -> tuple[list[Pair], dict[str, tuple]]:
    """n bag pairs from the simulator, and each pair's concealed effects (the truth)."""
    pairs, truth = [], {}
    for i, kind in enumerate(_kinds(n)):
        case = make_case(1000 + i, kind, n=samples)
        name = f"p{i:02d}"
        (directory / name).mkdir(parents=True)
        sim, real = write_case_bags(case, directory / name)
        pairs.append(Pair(name, str(sim), str(real), (IN,), OUTPUT))
        truth[name] = case.truth
    return pairs, truth


def _key(row: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in row.items() if k != "time_s"}


def run(n: int, samples: int, jobs: int) -> dict[str, Any]:
    jobs = jobs or os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        pairs, truth = make_archive(n, samples, d / "archive")
        t0 = time.perf_counter()
        one = run_batch(pairs, d / "one", jobs=1, progress=None)
        t_one = time.perf_counter() - t0
        t0 = time.perf_counter()
        pool = run_batch(pairs, d / "pool", jobs=jobs, progress=None)
        t_pool = time.perf_counter() - t0
    named = sum(sorted(r["effects"]) == sorted(truth[r["pair"]]) for r in one)
    return {
        "pairs": n,
        "samples_per_record": samples,
        "jobs": jobs,
        "cpu_count": os.cpu_count(),
        "one_process_s": t_one,
        "pool_s": t_pool,
        "speedup": t_one / t_pool,
        "rows_agree": [_key(r) for r in one] == [_key(r) for r in pool],
        "ok": sum(r["status"] == "ok" for r in one),
        "named_as_truth": named,
        "median_pair_s": sorted(r["time_s"] for r in one)[n // 2],
    }


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m piezo_ros.bench.diagnose_batch", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--pairs", type=int, default=40)
    p.add_argument("--samples", type=int, default=3000, help="samples per record")
    p.add_argument("--jobs", type=int, default=0, help="pool workers (default: one per core)")
    args = p.parse_args(argv)
    result = run(args.pairs, args.samples, args.jobs)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2), encoding="utf-8")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
