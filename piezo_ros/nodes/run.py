"""Process start-up of every node: ``main()`` of each executable is ``run_node(NodeClass)``."""

from __future__ import annotations

import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.exceptions import NameValidationException, ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from piezo_ros.errors import PiezoError
from piezo_ros.nodes.params import ParameterizedNode, param_table

__all__ = ["run_node"]


def _wants_help(argv: Sequence[str]) -> bool:
    from rclpy.utilities import remove_ros_args

    try:
        user = remove_ros_args(list(argv))[1:]
    except Exception:
        user = list(argv[1 : argv.index("--ros-args")] if "--ros-args" in argv else argv[1:])
    return any(a in ("-h", "--help") for a in user)


def run_node(node_cls: type[ParameterizedNode], args: Sequence[str] | None = None) -> int:
    """The Jazzy main(): init, construct, spin, and always close, destroy and shut down.

    ``--help`` prints the node's parameter table.  A configuration error at start-up is one
    logged line and exit code 1, never a traceback.  The executor is
    ``rclpy.experimental.EventsExecutor`` driven by ``spin_once`` (the fastest that works in
    lock-step), or SingleThreadedExecutor (``node.executor_kind()``).  SIGINT and
    SIGTERM end the loop (``node.close()`` then runs while the context is still valid).
    """
    argv = list(sys.argv if args is None else args)
    if _wants_help(argv):
        doc = (sys.modules[node_cls.__module__].__doc__ or "").strip()
        print(f"usage: {Path(argv[0]).name if argv else node_cls.__name__} [--ros-args ...]\n")
        print(doc + "\n")
        print(param_table(node_cls.PARAMS))
        if node_cls.HELP_EXTRA:
            print(node_cls.HELP_EXTRA)
        return 0
    name = Path(argv[0]).name if argv else node_cls.__name__
    node: ParameterizedNode | None = None
    code = 0
    try:
        # Our own SIGINT handling: rclpy's handler shuts the context down under a running
        # callback (publish then fails with a traceback); a flag checked by the loop instead.
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:
        print(
            f"[ERROR] [{name}]: bad ROS arguments: {exc}".splitlines()[0],
            file=sys.stderr,
            flush=True,
        )
        return 2
    stop = {"requested": False}

    def _request_stop(_signum: int, _frame: Any) -> None:
        # Only a flag: an exception raised here could land inside a callback, where the
        # executor reports it as a FATAL error.  The loop below checks it every SPIN_PERIOD.
        stop["requested"] = True

    old_handlers = {
        sig: signal.signal(sig, _request_stop) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        node = node_cls()  # type: ignore[call-arg]  # node classes take no arguments (the base does)
        name = node.get_name()
        if node.executor_kind() == "single":
            executor: Any = SingleThreadedExecutor()
        else:
            from rclpy.experimental import EventsExecutor

            executor = EventsExecutor()
        executor.add_node(node)
        while rclpy.ok() and not stop["requested"] and not getattr(node, "done", False):
            executor.spin_once(timeout_sec=node.SPIN_PERIOD)
            node.housekeeping()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (PiezoError, OSError, ParameterException, NameValidationException) as exc:
        text = str(exc) if isinstance(exc, (PiezoError, OSError)) else str(exc).splitlines()[0]
        print(f"[ERROR] [{name}]: {text}", file=sys.stderr, flush=True)
        code = 1
    finally:
        if node is not None:
            try:
                node.close()
            except PiezoError as exc:
                print(f"[ERROR] [{name}]: {exc}", file=sys.stderr, flush=True)
                code = 1
            node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in old_handlers.items():
            signal.signal(sig, handler)
    return code
