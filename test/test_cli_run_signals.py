"""`piezo-ros run`: SIGTERM and SIGINT sent to the wrapper reach the node; the exit code is its.

What `docker stop` or `kill <pid>` does: signal the wrapper alone.  Without forwarding, the
wrapper exits and the node keeps running, orphaned.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from nodes_support import alive, session_popen

# A child that reports readiness, then exits with a code of its own on SIGTERM / SIGINT.
_TRAPPING_CHILD = textwrap.dedent("""
    import signal, time
    codes = {signal.SIGTERM: 7, signal.SIGINT: 9}
    def bye(signum, _frame):
        print(f"got {signal.Signals(signum).name}", flush=True)
        raise SystemExit(codes[signum])
    for s in codes:
        signal.signal(s, bye)
    print("ready", flush=True)
    while True:
        time.sleep(0.05)
""")

# A child with the default dispositions: the signal itself ends it.
_PLAIN_CHILD = 'import time\nprint("ready", flush=True)\ntime.sleep(600)\n'

# The wrapper of `piezo-ros run`, around a plain Python child instead of a node executable.
_WRAPPER = (
    "import sys\n"
    "from piezo_ros.cli.piezo_ros import run_executable\n"
    "raise SystemExit(run_executable(sys.executable, ['-c', sys.argv[1]]))\n"
)


def _children(pid: int) -> list[int]:
    """Direct children of ``pid`` (Linux /proc)."""
    out: list[int] = []
    with contextlib.suppress(FileNotFoundError):
        for task in Path(f"/proc/{pid}/task").iterdir():
            with contextlib.suppress(FileNotFoundError):
                out += [int(c) for c in (task / "children").read_text().split()]
    return out


def _wait_line(proc: subprocess.Popen[str], needle: str, timeout: float) -> list[str]:
    """Lines of the wrapper's output up to the first that contains ``needle``."""
    assert proc.stdout is not None
    os.set_blocking(proc.stdout.fileno(), False)
    lines: list[str] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if line:
            lines.append(line.rstrip())
            if needle in line:
                return lines
        elif proc.poll() is not None:
            break
        else:
            time.sleep(0.02)
    raise AssertionError(f"no {needle!r} within {timeout} s:\n" + "\n".join(lines))


@contextlib.contextmanager
def _started(cmd: list[str]) -> Iterator[subprocess.Popen[str]]:
    """The wrapper in its own session (a signal to it reaches nothing else); whatever is
    left of it and its children is killed at the end."""
    proc = session_popen(cmd)
    try:
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # the child is in the same group
        proc.wait(10)
        if proc.stdout is not None:
            proc.stdout.close()


def _stop_and_check(proc: subprocess.Popen[str], sig: signal.Signals) -> tuple[int, list[int]]:
    """Signal the wrapper alone; its exit code, and the children it had (all must be gone)."""
    kids = _children(proc.pid)
    assert len(kids) == 1, kids
    os.kill(proc.pid, sig)
    code = proc.wait(30)
    deadline = time.monotonic() + 10
    while any(alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    return code, kids


@pytest.mark.parametrize(("sig", "child_code"), [(signal.SIGTERM, 7), (signal.SIGINT, 9)])
def test_signal_reaches_the_child_and_its_exit_code_is_returned(sig, child_code):
    """The child's own handler runs (it prints the signal) and its code is the wrapper's."""
    with _started([sys.executable, "-c", _WRAPPER, _TRAPPING_CHILD]) as proc:
        _wait_line(proc, "ready", 30)
        code, kids = _stop_and_check(proc, sig)
        assert not any(alive(k) for k in kids)
        assert code == child_code
        assert proc.stdout is not None
        assert f"got {sig.name}" in proc.stdout.read()


def test_child_ended_by_the_signal_gives_128_plus_n():
    """A child without a handler dies of the forwarded SIGTERM: exit 128 + 15, as a shell."""
    with _started([sys.executable, "-c", _WRAPPER, _PLAIN_CHILD]) as proc:
        _wait_line(proc, "ready", 30)
        code, kids = _stop_and_check(proc, signal.SIGTERM)
        assert not any(alive(k) for k in kids)
        assert code == 128 + signal.SIGTERM


@pytest.mark.ros
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_piezo_ros_run_plant_node_leaves_no_node_behind(sig):
    """`piezo-ros run plant_node`, then the signal to the wrapper alone: no node remains and
    the exit code is the node's clean-shutdown code 0 (it was 0 before, with the node left
    running)."""
    cmd = [
        sys.executable,
        "-m",
        "piezo_ros.cli.piezo_ros",
        "run",
        "plant_node",
        "--ros-args",
        "-r",
        "__ns:=/runsig",
        "-p",
        "plant:=ch4_stage",
        "-p",
        "mode:=lockstep",
    ]
    with _started(cmd) as proc:
        _wait_line(proc, "lockstep", 60)
        code, kids = _stop_and_check(proc, sig)
        left = [k for k in kids if alive(k)]
        assert not left, f"node process(es) {left} still running after {sig.name} to the wrapper"
        assert code == 0
