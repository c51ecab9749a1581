"""Node processes: find an executable, start a node of a bringup, stop a graph.

The one way the package starts node processes: ``piezo-ros launch`` (cli/piezo_ros.py),
``make demo``, the soak, the benchmarks and the tests call :func:`start_node` (or
:class:`NodeGraph`, a bringup's nodes with log files).  Executables are found as ros2run finds
them (``ament_index_python.get_package_prefix`` + ``lib/piezo_ros/<exe>``).
"""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from piezo_ros.bringup import NodeSpec, load_bringup
from piezo_ros.config import PACKAGE
from piezo_ros.errors import ConfigError

__all__ = [
    "ESCALATION",
    "NodeGraph",
    "PackageNotFoundError",
    "executable_path",
    "executable_paths",
    "node_command",
    "set_pdeathsig",
    "start_node",
    "stop_escalating",
]

ESCALATION = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
_PR_SET_PDEATHSIG = 1


class PackageNotFoundError(ConfigError):
    """The package is not in the ament index (install/setup.bash not sourced?)."""


def executable_paths(package_name: str = PACKAGE) -> list[str]:
    """Every executable file under <prefix>/lib/<package>, as ros2run lists them."""
    from ament_index_python.packages import PackageNotFoundError as _NotFound
    from ament_index_python.packages import get_package_prefix

    try:
        prefix = get_package_prefix(package_name)
    except (_NotFound, KeyError, ValueError):
        msg = (
            f"package {package_name!r} not found in the ament index "
            "(source install/setup.bash or tools/env.sh)"
        )
        raise PackageNotFoundError(msg) from None
    base = os.path.join(prefix, "lib", package_name)
    paths: list[str] = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for filename in sorted(filenames):
            path = os.path.join(dirpath, filename)
            if os.access(path, os.X_OK):
                paths.append(path)
    return paths


def executable_path(executable: str, package_name: str = PACKAGE) -> str:
    """The one executable named ``executable`` in the package (ros2run's rule)."""
    matches = [p for p in executable_paths(package_name) if os.path.basename(p) == executable]
    if not matches:
        msg = f"no executable {executable!r} found in package {package_name!r}"
        raise ConfigError(msg)
    if len(matches) > 1:
        msg = f"multiple executables {executable!r} found: {', '.join(matches)}"
        raise ConfigError(msg)
    return matches[0]


def set_pdeathsig() -> None:
    """In the child before exec: it gets SIGTERM when its parent dies, even by SIGKILL (Linux)."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass  # not Linux: the process group stop still reaches the child


def node_command(spec: NodeSpec) -> list[str]:
    """The command line of one node: the executable and its ``--ros-args``."""
    return [executable_path(spec.executable), *spec.ros_args()]


def start_node(
    spec: NodeSpec,
    stdout: int | IO[Any] | None = subprocess.DEVNULL,
    stderr: int | IO[Any] | None = subprocess.STDOUT,
) -> subprocess.Popen[bytes]:
    """Start one node process in its own session (stopping its group stops all it started),
    dying with this process."""
    return subprocess.Popen(
        node_command(spec),
        stdout=stdout,
        stderr=stderr,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
        preexec_fn=set_pdeathsig,
    )


def stop_escalating(
    procs: Sequence[tuple[str, subprocess.Popen[Any]]],
    timeout: float,
    *,
    group: bool,
    poll: float = 0.05,
) -> list[tuple[signal.Signals, list[str]]]:
    """SIGINT every running process, then SIGTERM, then SIGKILL, each given ``timeout`` s.

    ROS 2 nodes exit cleanly on SIGINT; the later signals are for nodes that hang.  ``group``
    signals the whole process group (children started with ``start_new_session``).  Returns,
    for each signal after which some were still running, the signal and their names.
    """
    stuck: list[tuple[signal.Signals, list[str]]] = []
    running = [(name, p) for name, p in procs if p.poll() is None]
    for sig in ESCALATION:
        if not running:
            break
        for _, p in running:
            try:
                if group:
                    os.killpg(p.pid, sig)
                else:
                    p.send_signal(sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + timeout
        while running and time.monotonic() < deadline:
            running = [(name, p) for name, p in running if p.poll() is None]
            time.sleep(poll)
        if running:
            stuck.append((sig, [name for name, _ in running]))
    return stuck


class NodeGraph:
    """The node processes of a bringup, each its own process group, output in log files.

    ``overrides``: per executable, parameters that replace the bringup's (``None`` drops the
    bringup's value, so the node's declared default applies: an empty list cannot be written
    as a ROS parameter); ``exclude``:
    executables or node names left out; ``namespace``: move the graph (and the recorder's
    topic list) to a private namespace.  ``kill``/``start_node`` let a test inject a crash and
    a restart.
    """

    def __init__(
        self,
        bringup: Path,
        overrides: Mapping[str, Mapping[str, Any]],
        log_dir: Path,
        echo: bool = False,
        exclude: tuple[str, ...] = (),
        namespace: str | None = None,
    ) -> None:
        spec = load_bringup(bringup)
        self.specs = {
            n.name: n for n in spec.nodes if n.executable not in exclude and n.name not in exclude
        }
        self.log_dir = log_dir
        self.current: dict[str, subprocess.Popen[bytes]] = {}
        self.all: list[tuple[str, subprocess.Popen[bytes], IO[bytes]]] = []
        self.killed: set[int] = set()
        self.overrides = overrides
        self.echo = echo
        self.namespace = namespace

    def start(self) -> None:
        """Start every node."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for name in self.specs:
            self.start_node(name)

    def spec(self, name: str) -> NodeSpec:
        """The node's spec with the overrides and the namespace applied."""
        spec = self.specs[name]
        params = {**spec.parameters, **self.overrides.get(spec.executable, {})}
        params = {k: v for k, v in params.items() if v is not None}
        if self.namespace is not None:
            old = f"/{spec.namespace.strip('/')}/"
            if isinstance(params.get("topics"), list):
                params["topics"] = [
                    t.replace(old, f"/{self.namespace}/", 1) for t in params["topics"]
                ]
            spec = dataclasses.replace(spec, namespace=self.namespace)
        return dataclasses.replace(spec, parameters=params)

    def start_node(self, name: str) -> subprocess.Popen[bytes]:
        """(Re)start one node; a restart logs to ``<name>.<n>.log``."""
        n = sum(1 for m, _, _ in self.all if m == name)
        log = (self.log_dir / f"{name}{'' if n == 0 else f'.{n}'}.log").open("wb")
        popen = start_node(self.spec(name), stdout=log)
        self.current[name] = popen
        self.all.append((name, popen, log))
        if self.echo:
            print(f"  started {name} (pid {popen.pid})", flush=True)
        return popen

    def kill(self, name: str, sig: signal.Signals = signal.SIGKILL) -> None:
        """Send ``sig`` to a node (fault injection); it no longer counts as crashed."""
        p = self.current[name]
        self.killed.add(p.pid)
        os.killpg(p.pid, sig)
        p.wait(timeout=10)

    def crashed(self) -> list[str]:
        """Nodes that exited on their own, with their exit codes."""
        return [
            f"{name} (exit {p.returncode})"
            for name, p in self.current.items()
            if p.poll() is not None and p.pid not in self.killed
        ]

    def stop(self, timeout: float = 10.0) -> list[str]:
        """SIGINT every process group, then SIGTERM, then SIGKILL; return what went wrong."""
        problems = [
            f"{', '.join(names)} still running after {sig.name}"
            for sig, names in stop_escalating([(n, p) for n, p, _ in self.all], timeout, group=True)
        ]
        for name, p, log in self.all:
            p.wait()
            log.close()
            if p.returncode not in (0, -signal.SIGINT) and p.pid not in self.killed:
                problems.append(f"{name} exited with {p.returncode}")
        return problems
