#!/usr/bin/env python3
"""`make test`: the pure-core suite once, then each file of process-level ROS tests.

Tests marked ``ros`` start real node processes and wait on wall-clock timeouts; on a small machine a
scheduler stall can push one run past a timeout, and their module-scoped graph fixtures mean a
per-test rerun would only re-check the same recording.  So each such file gets up to
``ATTEMPTS`` fresh runs (new processes, new fixtures), as launch_testing's retry_on_failure does
for a whole launch test.  A file that fails every attempt fails the suite.  The last line is the
plain ``N passed, N failed`` summary.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ATTEMPTS = 3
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
    rc, counts = _pytest(["-m", "not ros", "test"])
    if rc not in (0, 5):
        failed += counts["failed"] + counts["error"] or 1
    passed += counts["passed"]
    for path in _ros_files():
        for attempt in range(1, ATTEMPTS + 1):
            print(f"== {path} (ros, attempt {attempt}/{ATTEMPTS})", flush=True)
            rc, counts = _pytest(["-m", "ros", path])
            if rc in (0, 5):
                passed += counts["passed"]
                break
        else:
            failed += counts["failed"] + counts["error"] or 1
            passed += counts["passed"]
    print(f"{passed} passed, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
