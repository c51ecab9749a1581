"""piezo-ros: `ros2 run` and `ros2 launch` for pip-only users (no ros2cli, no launch).

``piezo-ros run <node> [--ros-args ...]`` resolves the executable exactly as ros2run does
(``ament_index_python.get_package_prefix`` + ``lib/piezo_ros/<exe>``) and runs it; SIGINT and
SIGTERM sent to the wrapper are passed on to the node, and the node's exit code is returned.
``piezo-ros launch <bringup.yaml>`` starts every node of a bringup file in its own process,
with its parameters from config/; Ctrl-C (SIGINT) stops them all, and a node that exits on its
own with a non-zero code is reported; ``--composed`` runs them all in one container process
(piezo_ros.nodes.container) instead.  launch/*.launch.py reads the same bringup file.
``piezo-ros lifecycle NODE get|set TRANSITION`` drives a managed node (plant, controller).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from piezo_ros.bringup import Bringup, NodeSpec, find_bringup, load_bringup
from piezo_ros.cli._common import positive_float
from piezo_ros.cli.lifecycle import TRANSITIONS, lifecycle
from piezo_ros.config import PACKAGE
from piezo_ros.errors import ConfigError
from piezo_ros.process import (
    executable_path,
    executable_paths,
    node_command,
    start_node,
    stop_escalating,
)

__all__ = ["FORWARDED_SIGNALS", "build_parser", "launch", "main", "run_executable"]

DEFAULT_STOP_TIMEOUT = 5.0  # [s] SIGINT -> SIGTERM -> SIGKILL grace per stage


# ---------------------------------------------------------------- ros2run, re-done
FORWARDED_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def run_executable(path: str, argv: Sequence[str], prefix: Sequence[str] = ()) -> int:
    """Run and wait, as ros2run does, and pass SIGINT and SIGTERM on to the child.

    ``docker stop``, ``kill`` and systemd with ``KillMode=mixed`` signal the wrapper alone:
    without forwarding the node would outlive it, orphaned.  Ctrl-C at a terminal reaches
    both (one process group); the nodes treat a repeated stop signal as one.  The exit code
    is the child's, and 128 + N when a signal N ended it (as a shell reports it).
    """
    pending: list[int] = []
    process: subprocess.Popen[bytes] | None = None

    def forward(signum: int, _frame: Any) -> None:
        if process is None:
            pending.append(signum)  # arrived before the child existed: sent once it does
            return
        with contextlib.suppress(ProcessLookupError):
            process.send_signal(signum)

    old = {s: signal.signal(s, forward) for s in FORWARDED_SIGNALS}
    try:
        process = subprocess.Popen([*prefix, path, *argv])  # the user's own command
        for signum in pending:
            forward(signum, None)
        code = process.wait()
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)
    return 128 - code if code < 0 else code


# ---------------------------------------------------------------- the launcher
@dataclass
class _Proc:
    spec: NodeSpec
    popen: subprocess.Popen[bytes]
    reader: threading.Thread
    reported: bool = False


def _pump(proc: subprocess.Popen[bytes], label: str, out: Any) -> None:
    assert proc.stdout is not None
    for raw in iter(proc.stdout.readline, b""):
        out.write(f"[{label}] {raw.decode(errors='replace').rstrip()}\n")
        out.flush()


def _start_composed(bringup: Bringup, tmp: str) -> tuple[NodeSpec, subprocess.Popen[bytes]]:
    """The container running every node of ``bringup``, as one required process."""
    from piezo_ros.nodes.composition import CONTAINER_NAME, start_container

    popen = start_container(bringup.nodes, Path(tmp) / "bringup.yaml", stdout=subprocess.PIPE)
    return NodeSpec("piezo_container", CONTAINER_NAME, required=True), popen


def launch(
    bringup: Bringup,
    *,
    out: Any = None,
    stop_timeout: float = DEFAULT_STOP_TIMEOUT,
    composed: bool = False,
) -> int:
    """Start every node, wait; SIGINT/SIGTERM stops all.  Exit 0 iff nothing crashed.

    ``composed``: every node in one container process (piezo_ros.nodes.container), which the
    launcher watches and stops as it does a node process.

    A node that exits on its own is reported with its exit code; a ``required`` node's exit
    stops the whole graph.  The launcher's exit code is 1 if any node crashed (exited non-zero
    before it was asked to stop) or failed to stop cleanly, else 0.
    """
    out = out or sys.stdout
    procs: list[_Proc] = []
    stop = threading.Event()
    stopping_by_signal = False

    def on_signal(signum: int, _frame: Any) -> None:
        nonlocal stopping_by_signal
        stopping_by_signal = True
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    crashed = False
    tmp = tempfile.TemporaryDirectory(prefix="piezo-ros-launch-")
    try:
        started = (
            [_start_composed(bringup, tmp.name)]
            if composed
            else [(spec, start_node(spec, stdout=subprocess.PIPE)) for spec in bringup.nodes]
        )
        for spec, popen in started:
            label = spec.label
            cmd = popen.args if isinstance(popen.args, list) else [str(popen.args)]
            reader = threading.Thread(target=_pump, args=(popen, label, out), daemon=True)
            reader.start()
            procs.append(_Proc(spec, popen, reader))
            out.write(f"[launch] started {label} (pid {popen.pid}): {' '.join(map(str, cmd))}\n")
        out.flush()
        while not stop.is_set():
            alive = 0
            for p in procs:
                rc = p.popen.poll()
                if rc is None:
                    alive += 1
                    continue
                if not p.reported:
                    p.reported = True
                    label = p.spec.name
                    if rc != 0:
                        crashed = True
                        out.write(
                            f"[launch] ERROR: {label} (pid {p.popen.pid}) crashed: "
                            f"{_describe_rc(rc)}\n"
                        )
                    else:
                        out.write(f"[launch] {label} (pid {p.popen.pid}) exited cleanly\n")
                    out.flush()
                    if p.spec.required:
                        out.write(f"[launch] {label} is required: stopping the graph\n")
                        stop.set()
            if alive == 0:
                break
            stop.wait(0.05)
    except ConfigError as exc:
        out.write(f"[launch] ERROR: {exc}\n")
        crashed = True
    finally:
        if not _stop_all(procs, out, stop_timeout):
            crashed = True
        for p in procs:
            p.reader.join(timeout=1.0)
        for s, h in old.items():
            signal.signal(s, h)
        tmp.cleanup()
    if stopping_by_signal:
        out.write("[launch] stopped by signal\n")
    out.flush()
    return 1 if crashed else 0


def _describe_rc(rc: int) -> str:
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit code {rc}"


def _stop_all(procs: list[_Proc], out: Any, timeout: float) -> bool:
    """SIGINT everything still running, then SIGTERM, then SIGKILL.  True if all stopped cleanly."""
    clean = True
    by_name = [(p.spec.name, p.popen) for p in procs]
    for sig, names in stop_escalating(by_name, timeout, group=False, poll=0.02):
        if sig != signal.SIGKILL:
            out.write(f"[launch] {', '.join(names)} still running after {sig.name}; escalating\n")
            clean = False
    for p in procs:
        rc = p.popen.wait()
        if not p.reported:
            p.reported = True
            if rc != 0:
                # ROS 2 Jazzy nodes exit 0 on SIGINT; anything else is a failure to stop cleanly.
                clean = False
                out.write(f"[launch] ERROR: {p.spec.name} stopped with {_describe_rc(rc)}\n")
    return clean


# ---------------------------------------------------------------- argv front end
def build_parser() -> argparse.ArgumentParser:
    """piezo-ros run | launch | list | lifecycle."""
    parser = argparse.ArgumentParser(
        prog="piezo-ros", description=__doc__.split("\n\n")[0] if __doc__ else None
    )
    sub = parser.add_subparsers(dest="verb", required=True)
    run = sub.add_parser("run", help="run one node executable (as `ros2 run piezo_ros <node>`)")
    run.add_argument(
        "executable",
        help="e.g. plant_node, controller_node, reference_node "
        "(a leading package name piezo_ros is accepted, as in ros2 run)",
    )
    run.add_argument("--prefix", default="", help="command prefix, e.g. 'gdb -ex run --args'")
    run.add_argument(
        "argv", nargs=argparse.REMAINDER, help="passed on, e.g. --ros-args -p mode:=lockstep"
    )
    lau = sub.add_parser(
        "launch", help="start every node of a bringup YAML, each its own process or composed"
    )
    lau.add_argument(
        "bringup", help="bringup YAML (a path, or a name in config/, e.g. bringup_stage.yaml)"
    )
    mode = lau.add_mutually_exclusive_group()
    mode.add_argument(
        "--composed",
        action="store_true",
        help="every node in one process on one executor (the container; same nodes, topics "
        "and parameters, faster)",
    )
    mode.add_argument(
        "--processes",
        action="store_false",
        dest="composed",
        help="one process per node (the default)",
    )
    lau.add_argument(
        "--stop-timeout",
        type=positive_float,
        default=DEFAULT_STOP_TIMEOUT,
        help=f"grace per stop stage [s] (default {DEFAULT_STOP_TIMEOUT})",
    )
    lau.add_argument(
        "--print", action="store_true", dest="dry_run", help="print the command lines and exit"
    )
    sub.add_parser("list", help="list the package's executables")
    life = sub.add_parser(
        "lifecycle", help="state and transitions of a managed node (as `ros2 lifecycle`)"
    )
    life.add_argument("node", help="fully qualified node name, e.g. /stage/plant_node")
    life.add_argument("action", choices=("get", "set"))
    life.add_argument("transition", nargs="?", choices=TRANSITIONS, help="for set")
    life.add_argument(
        "--timeout", type=positive_float, default=10.0, help="service wait [s] (default 10)"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of piezo-ros."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.verb == "list":
            for path in executable_paths():
                print(os.path.basename(path))
            return 0
        if args.verb == "lifecycle":
            if (args.action == "set") != (args.transition is not None):
                parser.error("set needs a TRANSITION, get takes none")
            return lifecycle(args.node, args.action, args.transition, args.timeout)
        if args.verb == "run":
            exe, rest = args.executable, list(args.argv)
            if exe == PACKAGE and rest and not rest[0].startswith("-"):
                exe, rest = rest[0], rest[1:]  # `piezo-ros run piezo_ros plant_node`, as ros2 run
            path = executable_path(exe)
            prefix = args.prefix.split() if args.prefix else []
            if rest[:1] == ["--"]:
                rest = rest[1:]
            return run_executable(path, rest, prefix)
        bringup_path = find_bringup(args.bringup)
        bringup = load_bringup(bringup_path)
        if args.dry_run:
            if args.composed:
                from piezo_ros.nodes.composition import container_command

                print(" ".join(container_command(bringup_path)))
                return 0
            for spec in bringup.nodes:
                print(" ".join(node_command(spec)))
            return 0
        return launch(bringup, stop_timeout=args.stop_timeout, composed=args.composed)
    except ConfigError as exc:
        print(f"piezo-ros: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
