"""Composed container: every node of a bringup as its own rclpy Node, in one process, one executor.

rclpy has no component container (rclcpp has).  This one reads a bringup YAML (the same file
``piezo-ros launch`` reads), builds each node class of the package with that node's own ROS
arguments (name, namespace, remappings, params files, parameters: ``NodeSpec.ros_args()``,
passed as the node's ``cli_args`` with ``use_global_arguments=False``), adds all of them to one
executor and spins it.  Nodes, topics and parameters stay as they are; messages between the
nodes of the process stay in the process (intra-process delivery of the RMW), which is what
makes the composed graph faster than one process per node.

    python -m piezo_ros.nodes.container BRINGUP.yaml      (or: piezo_container BRINGUP.yaml)
    piezo-ros launch --composed BRINGUP.yaml             (the launcher starts this)

Stops on SIGINT/SIGTERM, or when a node marked ``required`` is done (``node.done``, e.g. the
plant after ``max_samples``), as ``piezo-ros launch`` stops when a required process exits.
Exit code 0, or 1 with one line per node that failed to start.
"""

from __future__ import annotations

import importlib
import inspect
import signal
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from piezo_ros.errors import ConfigError, PiezoError
from piezo_ros.nodes.params import ParameterizedNode

__all__ = ["ComposedGraph", "main", "node_class"]


def node_class(executable: str) -> type[ParameterizedNode]:
    """The node class behind an executable of the package (``plant_node`` -> PlantNode)."""
    try:
        module = importlib.import_module(f"piezo_ros.nodes.{executable}")
    except ImportError:
        msg = f"{executable!r} is not a node executable of piezo_ros"
        raise ConfigError(msg) from None
    classes = [
        c
        for _, c in inspect.getmembers(module, inspect.isclass)
        if issubclass(c, ParameterizedNode)
        and c is not ParameterizedNode
        and c.__module__ == module.__name__
    ]
    if len(classes) != 1:
        msg = f"{executable!r}: expected one node class in {module.__name__}, found {len(classes)}"
        raise ConfigError(msg)
    return classes[0]


def _composed(cls: type[ParameterizedNode], cli_args: list[str]) -> Callable[[], ParameterizedNode]:
    """``cls`` whose ParameterizedNode.__init__ gets this node's own ROS arguments.

    The node classes call ``super().__init__("<name>")``; the injected class sits between them
    and ParameterizedNode in the MRO, so no node file needs to know it runs composed.
    """

    class _Args(ParameterizedNode):
        def __init__(self, name: str, **kwargs: Any) -> None:
            kwargs.setdefault("cli_args", cli_args)
            kwargs.setdefault("use_global_arguments", False)
            super().__init__(name, **kwargs)

    return type(f"Composed{cls.__name__}", (cls, _Args), {})


class ComposedGraph:
    """The nodes of a bringup in this process; ``spin()`` until stopped or a required one ends."""

    def __init__(self, bringup: Any) -> None:
        self.bringup = bringup
        self.nodes: list[ParameterizedNode] = []
        self.required: list[ParameterizedNode] = []
        try:
            for spec in bringup.nodes:
                node = _composed(node_class(spec.executable), spec.ros_args())()
                self.nodes.append(node)
                if spec.required:
                    self.required.append(node)
        except BaseException:
            for node in self.nodes:
                node.destroy_node()
            raise
        kinds = {n.executor_kind() for n in self.nodes}
        if "single" in kinds:
            self.executor: Any = SingleThreadedExecutor()
        else:
            from rclpy.experimental import EventsExecutor

            self.executor = EventsExecutor()
        for node in self.nodes:
            self.executor.add_node(node)
        self._stop = False

    def request_stop(self) -> None:
        """Make ``spin`` return after the current callback (safe from a signal handler)."""
        self._stop = True

    def done(self) -> bool:
        """A required node finished (or, with none required, every node did)."""
        nodes = self.required or self.nodes
        check = any if self.required else all
        return check(bool(getattr(n, "done", False)) for n in nodes)

    def spin(self) -> None:
        """Spin until stopped, a required node is done, or the context goes.

        ``spin_once`` handles one event (about 20 per lock-step sample of the gripper graph):
        the housekeeping of every node and the stop checks run once per shortest SPIN_PERIOD,
        not after every event (that was 8 % of the composed graph's time).  A steady timer in
        ``spin_until_future_complete`` would do the same without the Python loop, but the
        EventsExecutor stopped firing it once the lock-step messages flowed.
        """
        period = min(n.SPIN_PERIOD for n in self.nodes)
        spin_once = self.executor.spin_once
        due = 0.0
        while True:
            now = time.monotonic()
            if now >= due:
                if self._stop or self.done() or not rclpy.ok():
                    return
                for node in self.nodes:
                    node.housekeeping()
                due = now + period
            spin_once(timeout_sec=period)

    def close(self) -> list[str]:
        """close() and destroy every node (all of them, whatever fails); the errors as lines."""
        errors = []
        for node in self.nodes:
            try:
                node.close()
            except PiezoError as exc:
                errors.append(f"[ERROR] [{node.get_name()}]: {exc}")
            self.executor.remove_node(node)
            node.destroy_node()
        self.nodes = []
        return errors


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m piezo_ros.nodes.container BRINGUP.yaml [--ros-args ...]``."""
    from piezo_ros.cli.piezo_ros import load_bringup

    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if args else 2
    try:
        bringup = load_bringup(args[0])
    except ConfigError as exc:
        print(f"[ERROR] [container]: {exc}", file=sys.stderr, flush=True)
        return 2
    rclpy.init(args=["container", *args[1:]], signal_handler_options=SignalHandlerOptions.NO)
    graph: ComposedGraph | None = None
    code = 0

    def _on_signal(_signum: int, _frame: Any) -> None:
        if graph is not None:
            graph.request_stop()

    old = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        graph = ComposedGraph(bringup)
        graph.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except PiezoError as exc:
        print(f"[ERROR] [container]: {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        if graph is not None:
            for line in graph.close():
                print(line, file=sys.stderr, flush=True)
                code = 1
        rclpy.try_shutdown()
        for sig, handler in old.items():
            signal.signal(sig, handler)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
