"""Start a bringup composed: every node in one container process (no rclpy import here).

``piezo-ros launch --composed``, ``make demo`` and the graph bench hand the container a bringup
file with the overrides already applied (:func:`write_bringup`), so the composed graph has the
same nodes, names, namespaces, remappings and parameters as the one-process-per-node graph.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

import yaml

from piezo_ros.bringup import NodeSpec
from piezo_ros.errors import ConfigError
from piezo_ros.process import NodeGraph, set_pdeathsig

__all__ = [
    "CONTAINER_NAME",
    "ComposedNodeGraph",
    "container_command",
    "start_container",
    "write_bringup",
]

CONTAINER_NAME = "container"  # its label in logs and launcher messages


def write_bringup(specs: Iterable[NodeSpec], path: Path) -> Path:
    """Resolved NodeSpecs (overrides and namespace applied) as a bringup file that loads back
    to the same specs."""
    nodes = [
        {
            "executable": s.executable,
            "name": s.name,
            "namespace": s.namespace,
            "params_files": list(s.params_files),
            "parameters": dict(s.parameters),
            "remappings": dict(s.remappings),
            "required": bool(s.required),
        }
        for s in specs
    ]
    path.write_text(yaml.safe_dump({"nodes": nodes}, sort_keys=False), encoding="utf-8")
    return path


def container_command(bringup: Path) -> list[str]:
    """The composed graph of ``bringup``: one process of this interpreter."""
    return [sys.executable, "-m", "piezo_ros.nodes.container", str(bringup)]


def start_container(
    specs: Iterable[NodeSpec],
    bringup_path: Path,
    stdout: int | IO[Any] | None = subprocess.DEVNULL,
) -> subprocess.Popen[bytes]:
    """Write ``specs`` to ``bringup_path`` and start the container on it, as start_node starts
    a node (own session, dying with this process)."""
    write_bringup(specs, bringup_path)
    return subprocess.Popen(
        container_command(bringup_path),
        stdout=stdout,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
        preexec_fn=set_pdeathsig,
    )


class ComposedNodeGraph(NodeGraph):
    """A :class:`~piezo_ros.process.NodeGraph` whose nodes all run in one container process.

    Same specs, overrides and namespace; the log is ``container.log``.  A single node cannot be
    killed or restarted on its own (use a NodeGraph for fault injection).
    """

    def start(self) -> None:
        """Start the container with every node."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = (self.log_dir / f"{CONTAINER_NAME}.log").open("wb")
        specs = [self.spec(name) for name in self.specs]
        popen = start_container(specs, self.log_dir / "bringup_composed.yaml", stdout=log)
        self.current = dict.fromkeys(self.specs, popen)
        self.all.append((CONTAINER_NAME, popen, log))
        if self.echo:
            print(f"  started {len(specs)} nodes composed (pid {popen.pid})", flush=True)

    def start_node(self, name: str) -> subprocess.Popen[bytes]:
        msg = f"composed graph: {name!r} cannot be (re)started on its own"
        raise ConfigError(msg)

    def kill(self, name: str, sig: signal.Signals = signal.SIGKILL) -> None:
        msg = f"composed graph: {name!r} cannot be killed on its own"
        raise ConfigError(msg)

    def crashed(self) -> list[str]:
        """The container, if it exited on its own."""
        return [
            f"{name} (exit {p.returncode})"
            for name, p, _ in self.all
            if p.poll() is not None and p.pid not in self.killed
        ]
