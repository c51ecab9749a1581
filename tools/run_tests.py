#!/usr/bin/env python3
"""`make test`: the pure-core suite once, then each file of process-level ROS tests.

Tests marked ``ros`` start real node processes; each file runs once in its own pytest process
(its own ROS domain, its graph fixtures torn down with it).  There are no re-attempts: the graph
is lock-step and waits for its matches, so a ros test that fails once is a bug to fix.  The last
line is the plain ``N passed, N failed`` summary.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
_COUNTS = re.compile(r"(\d+) (passed|failed|error|errors)\b")


def _pytest(args: list[str]) -> tuple[int, dict[str, int]]:
    cmd = [sys.executable, "-m", "pytest", "-q", *args]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, check=False)
    sys.stdout.write(proc.stdout)
    sys.stderr.write(proc.stderr)
    sys.stdout.flush()
    counts = {"passed": 0, "failed": 0, "error": 0}
    tail = proc.stdout.strip().splitlines()[-1:] or [""]
    for n, what in _COUNTS.findall(tail[0]):
        counts["error" if what.startswith("error") else what] += int(n)
    return proc.returncode, counts


def _ros_files() -> list[str]:
    marked = re.compile(r"pytest\.mark\.ros\b")
    return sorted(
        str(p.relative_to(REPO))
        for p in (REPO / "test").glob("test_*.py")
        if marked.search(p.read_text(encoding="utf-8"))
    )


def main() -> int:
    passed = failed = 0
    runs = [["-m", "not ros", "test"], *(["-m", "ros", path] for path in _ros_files())]
    for args in runs:
        if args[1] == "ros":
            print(f"== {args[2]} (ros)", flush=True)
        rc, counts = _pytest(args)
        passed += counts["passed"]
        if rc not in (0, 5):  # 5: nothing collected
            failed += counts["failed"] + counts["error"] or 1
    print(f"{passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
