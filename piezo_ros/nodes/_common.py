"""Shared node plumbing: parameter specs, on-set validation, QoS, message fills, main().

Every node declares its parameters from a tuple of :class:`ParamSpec` (type, default, unit,
range declared once), so the ParameterDescriptor, the on-set validation and the ``--help``
table all come from the same place.  The on-set callback validates only (never mutates);
nodes apply accepted values in a post-set callback.
"""
from __future__ import annotations

import math
import signal
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.parameter import Parameter
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
import yaml

from piezo_ros.errors import ConfigError, PiezoError
from piezo_ros.timebase import split_ns

__all__ = [
    "CLOCK_QOS",
    "ParamSpec",
    "ParameterizedNode",
    "SAMPLE_QOS",
    "STATUS_QOS",
    "TopicTypeGuard",
    "config_dir",
    "finite",
    "make_event_callbacks",
    "param_table",
    "parse_yaml_mapping",
    "reason_from",
    "resolve_config_file",
    "run_node",
    "set_stamp",
    "type_name",
]

# Samples (joint_states, command, reference, force): reliable and deep, so a burst after a VM
# hiccup is queued, not dropped (TOOLCHAIN.md: depth 10 loses most messages above 6 kHz). A
# reliable keep-last writer overwrites what a starved reader has not acknowledged: 5000 is
# 2.5 s at 2 kHz (1000 lost samples on this loaded 2-core VM in free-running tests).
SAMPLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=5000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# /clock: reliable publisher; rclpy's time source subscribes best-effort depth 1 (compatible).
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# Status and diagnostics: a late joiner gets the latest one.
STATUS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

_TYPE_NAMES = {bool: "bool", int: "int", float: "double", str: "string"}
_PARAM_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}


def finite(value: Any) -> bool:
    """True for a real finite number (bools and non-numbers are not)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    return math.isfinite(value)


def parse_yaml_mapping(text: str, example: str) -> dict[str, Any]:
    """YAML flow mapping parameter (``"{kp: 0.1}"``) -> dict; empty text -> {}.

    ``example`` is shown in the error when the text is valid YAML but not a mapping.
    """
    if not text.strip():
        return {}
    try:
        data = yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError) as exc:  # (deep nesting: RecursionError, issue 7)
        problem = " ".join(str(getattr(exc, "problem", None) or exc or type(exc).__name__).split())
        msg = f"not valid YAML ({problem})"        # one line: it becomes a parameter reason
        raise ConfigError(msg) from None
    if not isinstance(data, Mapping):
        msg = f"must be a YAML mapping, e.g. \"{example}\""
        raise ConfigError(msg)
    return {str(k): v for k, v in data.items()}


def reason_from(parse: Callable[[str], object]) -> Callable[[str], str | None]:
    """A ParamSpec ``check`` from a parser that raises ConfigError: its message, or None."""

    def check(text: str) -> str | None:
        try:
            parse(text)
        except ConfigError as exc:
            return str(exc)
        return None

    return check


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter: declared once, used for the descriptor, validation and help.

    ``lo``/``hi`` are inclusive bounds for int/float parameters; ``choices`` restricts a string;
    ``check`` is an extra rule returning a reason string (or ``None`` when the value is fine).
    """

    name: str
    default: bool | int | float | str
    description: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False
    check: Callable[[Any], str | None] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        kind = type(self.default)
        if kind not in _TYPE_NAMES:
            msg = f"parameter {self.name!r}: default {self.default!r} must be bool, int, float or str"
            raise ConfigError(msg)
        reason = self.validate(self.default)
        if reason is not None:
            msg = f"parameter {self.name!r}: default {self.default!r} invalid: {reason}"
            raise ConfigError(msg)

    @property
    def kind(self) -> type:
        """The Python type of the value (bool, int, float or str)."""
        return type(self.default)

    def descriptor(self) -> ParameterDescriptor:
        """ParameterDescriptor with the unit in the description and the declared range."""
        text = self.description + (f" [{self.unit}]" if self.unit else "")
        if self.choices:
            text += " (one of: " + ", ".join(self.choices) + ")"
        desc = ParameterDescriptor(
            name=self.name,
            type=_PARAM_TYPES[self.kind],
            description=text,
            read_only=self.read_only,
        )
        if self.kind is float and (self.lo is not None or self.hi is not None):
            desc.floating_point_range = [
                FloatingPointRange(
                    from_value=float(self.lo if self.lo is not None else -sys.float_info.max),
                    to_value=float(self.hi if self.hi is not None else sys.float_info.max),
                    step=0.0,
                ),
            ]
        elif self.kind is int and (self.lo is not None or self.hi is not None):
            desc.integer_range = [
                IntegerRange(
                    from_value=int(self.lo if self.lo is not None else -(2**63)),
                    to_value=int(self.hi if self.hi is not None else 2**63 - 1),
                    step=1,
                ),
            ]
        return desc

    def validate(self, value: Any) -> str | None:
        """Reason the value is unacceptable, or None.  Never mutates anything."""
        kind = self.kind
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if kind is bool:
            ok_type = isinstance(value, bool)
        elif kind is int:
            ok_type = isinstance(value, int) and not isinstance(value, bool)
        else:
            ok_type = isinstance(value, kind)
        if not ok_type:
            return f"{self.name} = {value!r}: must be of type {_TYPE_NAMES[kind]}"
        if kind in (int, float):
            if kind is float and not math.isfinite(value):
                return f"{self.name} = {value!r}: must be finite"
            if self.lo is not None and value < self.lo:
                return f"{self.name} = {value!r}: must be >= {self.lo:g}{_u(self.unit)}"
            if self.hi is not None and value > self.hi:
                return f"{self.name} = {value!r}: must be <= {self.hi:g}{_u(self.unit)}"
        if self.choices and value not in self.choices:
            return f"{self.name} = {value!r}: must be one of {', '.join(self.choices)}"
        if self.check is not None:
            reason = self.check(value)
            if reason is not None:
                return f"{self.name} = {value!r}: {reason}"
        return None


def _u(unit: str) -> str:
    return f" {unit}" if unit else ""


def param_table(specs: Iterable[ParamSpec]) -> str:
    """Plain-text table of parameters (for ``--help`` and the docs)."""
    rows = [("parameter", "type", "default", "unit", "range / choices", "description")]
    for s in specs:
        rng = ", ".join(s.choices) if s.choices else _range_text(s)
        rows.append((s.name, _TYPE_NAMES[s.kind], repr(s.default), s.unit, rng, s.description))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    lines = []
    for r in rows:
        lines.append("  ".join(c.ljust(w) for c, w in zip(r[:5], widths)) + "  " + r[5])
    return "\n".join(lines)


def _range_text(s: ParamSpec) -> str:
    if s.lo is None and s.hi is None:
        return ""
    fmt = (lambda v: str(int(v))) if s.kind is int else (lambda v: f"{v:g}")
    lo = "-inf" if s.lo is None else fmt(s.lo)
    hi = "inf" if s.hi is None else fmt(s.hi)
    return f"[{lo}, {hi}]"


class ParameterizedNode(Node):
    """A Node whose parameters come from ``PARAMS``; subclasses implement ``_apply``.

    Validation runs in the on-set callback (rejecting with a reason keeps the old value); the
    accepted values are handed to ``_apply`` from the post-set callback.  ``_cross_check`` may
    add rules spanning several parameters.
    """

    PARAMS: tuple[ParamSpec, ...] = ()
    SPIN_PERIOD = 0.1       # [s] run_node's spin_once timeout: the housekeeping / stop-check period
    HELP_EXTRA = ""         # lines run_node's --help prints after the parameter table

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self._specs = {s.name: s for s in self.PARAMS}
        self._declare_parameters()
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)

    def _declare_parameters(self) -> None:
        from rclpy.exceptions import ParameterException

        for spec in self.PARAMS:
            try:
                self.declare_parameter(spec.name, spec.default, spec.descriptor())
            except ParameterException as exc:
                # out of the descriptor's range or of the wrong type on the command line / file
                msg = f"node {self.get_name()!r}: parameter {spec.name}: {exc}"
                raise ConfigError(msg) from None
        # Overrides from the command line / YAML are checked at start-up, not only at run time.
        for spec in self.PARAMS:
            value = self.get_parameter(spec.name).value
            reason = spec.validate(value)
            if reason is not None:
                msg = f"node {self.get_name()!r}: parameter {reason}"
                raise ConfigError(msg)
        reason = self._cross_check(self.values())
        if reason is not None:
            msg = f"node {self.get_name()!r}: {reason}"
            raise ConfigError(msg)

    def values(self) -> dict[str, Any]:
        """Current values of the declared parameters, by name."""
        out: dict[str, Any] = {}
        for name, spec in self._specs.items():
            value = self.get_parameter(name).value
            if spec.kind is float and isinstance(value, int):
                value = float(value)
            out[name] = value
        return out

    def _cross_check(self, values: Mapping[str, Any]) -> str | None:  # noqa: ARG002
        """Rules over several parameters; override.  Return a reason or None."""
        return None

    def _on_set(self, params: Sequence[Parameter]) -> SetParametersResult:
        proposed = self.values()
        for p in params:
            spec = self._specs.get(p.name)
            if spec is None:
                continue  # use_sim_time and other rclpy-owned parameters
            reason = spec.validate(p.value)
            if reason is not None:
                return SetParametersResult(successful=False, reason=reason)
            proposed[p.name] = float(p.value) if spec.kind is float else p.value
        try:
            reason = self._cross_check(proposed)
        except Exception as exc:  # noqa: BLE001 - a parameter request must never kill the node
            reason = f"rejected: {type(exc).__name__}: {exc}"
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set(self, params: Sequence[Parameter]) -> None:
        changed = {p.name for p in params if p.name in self._specs}
        if changed:
            self._apply(changed)

    def _apply(self, changed: set[str]) -> None:
        """Copy accepted values into the node's state; override.  Never rejects."""

    # -- endpoints whose QoS problems are logged ------------------------------------------
    def watched_publisher(self, msg_type: Any, topic: str, qos: QoSProfile | None = None) -> Any:
        """create_publisher (SAMPLE_QOS by default) whose incompatible-QoS and matching events
        are logged (make_event_callbacks), so a mismatch is never silent."""
        return self.create_publisher(msg_type, topic, SAMPLE_QOS if qos is None else qos,
                                     event_callbacks=make_event_callbacks(self, topic, publisher=True))

    def watched_subscription(self, msg_type: Any, topic: str, callback: Callable[[Any], None],
                             qos: QoSProfile | None = None) -> Any:
        """create_subscription counterpart of :meth:`watched_publisher`."""
        return self.create_subscription(msg_type, topic, callback, SAMPLE_QOS if qos is None else qos,
                                        event_callbacks=make_event_callbacks(self, topic, publisher=False))

    # -- run_node hooks --------------------------------------------------------------------
    def executor_kind(self) -> str:
        """``events`` (rclpy.experimental.EventsExecutor) or ``single``; PIEZO_EXECUTOR=single."""
        import os

        return "single" if os.environ.get("PIEZO_EXECUTOR") == "single" else "events"

    def housekeeping(self) -> None:
        """Called by run_node after every spin_once (at least every SPIN_PERIOD); override."""

    def close(self) -> None:
        """Called by run_node before the node is destroyed (e.g. close a bag); override."""


def set_stamp(stamp: Any, t_ns: int) -> None:
    """Fill a builtin_interfaces/Time from int nanoseconds."""
    stamp.sec, stamp.nanosec = split_ns(t_ns)


def make_event_callbacks(node: Node, topic: str, *, publisher: bool) -> Any:
    """Event callbacks that log QoS and type mismatches instead of staying silent."""
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks

    def on_qos(status: Any) -> None:
        node.get_logger().error(
            f"QoS mismatch on {topic!r}: {status.total_count} incompatible endpoint(s), "
            f"last policy id {status.last_policy_kind}",
        )

    def on_type(status: Any) -> None:
        node.get_logger().error(
            f"type mismatch on {topic!r}: {status.total_count} endpoint(s) with another message type",
        )

    cls = PublisherEventCallbacks if publisher else SubscriptionEventCallbacks
    return cls(incompatible_qos=on_qos, incompatible_type=on_type)


def type_name(msg_cls: type) -> str:
    """ROS type name of a message class: ``std_msgs/msg/Float64``."""
    return f"{msg_cls.__module__.split('.')[0]}/msg/{msg_cls.__name__}"


class TopicTypeGuard:
    """Logs an error for every other endpoint on our topics with a different message type.

    Fast DDS does not raise rclpy's ``incompatible_type`` event, so the graph is checked on a
    wall-clock timer instead (one graph query per topic and period); each offending endpoint is
    reported once.  QoS mismatches come through the event callbacks (make_event_callbacks).
    """

    def __init__(self, node: Node, topics: Mapping[str, type], period: float = 1.0) -> None:
        from rclpy.clock import Clock, ClockType

        self._node = node
        self._topics = {node.resolve_topic_name(t): type_name(c) for t, c in topics.items()}
        self._seen: set[tuple[str, str, str, str]] = set()
        self.mismatches = 0
        self._timer = node.create_timer(period, self.check,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))

    def check(self) -> None:
        node = self._node
        for topic, expected in self._topics.items():
            for role, infos in (("publishes", node.get_publishers_info_by_topic(topic)),
                                ("subscribes to", node.get_subscriptions_info_by_topic(topic))):
                for info in infos:
                    if info.topic_type == expected:
                        continue
                    who = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                    key = (topic, role, who, info.topic_type)
                    if key in self._seen:
                        continue
                    self._seen.add(key)
                    self.mismatches += 1
                    node.get_logger().error(
                        f"type mismatch on {topic!r}: {who} {role} it as {info.topic_type}, "
                        f"this node uses {expected}; no messages will pass")


def config_dir() -> Path:
    """The package's config/ directory: the source tree's, else the installed share/."""
    here = Path(__file__).resolve().parents[2] / "config"
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("piezo_ros")) / "config"
    except Exception:  # noqa: BLE001 - not a ROS install: keep the source guess
        return here


def resolve_config_file(name: str) -> Path:
    """A path as given if it exists, else the same name under config/."""
    p = Path(name).expanduser()
    if p.exists():
        return p
    q = config_dir() / name
    if q.exists():
        return q
    msg = f"{name}: no such file (also looked in {config_dir()})"
    raise ConfigError(msg)


def _wants_help(argv: Sequence[str]) -> bool:
    from rclpy.utilities import remove_ros_args

    try:
        user = remove_ros_args(list(argv))[1:]
    except Exception:  # noqa: BLE001 - malformed --ros-args: rclpy.init reports it
        user = list(argv[1:argv.index("--ros-args")] if "--ros-args" in argv else argv[1:])
    return any(a in ("-h", "--help") for a in user)


def run_node(node_cls: type[ParameterizedNode], args: Sequence[str] | None = None) -> int:
    """The Jazzy main(): init, construct, spin, and always close, destroy and shut down.

    ``--help`` prints the node's parameter table.  A configuration error at start-up is one
    logged line and exit code 1, never a traceback.  The executor is
    ``rclpy.experimental.EventsExecutor`` driven by ``spin_once`` (the fastest that works in
    lock-step, TOOLCHAIN.md), or SingleThreadedExecutor (``node.executor_kind()``).  SIGINT and
    SIGTERM end the loop (``node.close()`` then runs while the context is still valid).
    """
    from rclpy.exceptions import NameValidationException, ParameterException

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
    except Exception as exc:  # noqa: BLE001 - RCLInvalidROSArgsError and friends: one line
        print(f"[ERROR] [{name}]: bad ROS arguments: {exc}".splitlines()[0],
              file=sys.stderr, flush=True)
        return 2
    stop = {"requested": False}

    def _request_stop(_signum: int, _frame: Any) -> None:
        # Only a flag: an exception raised here could land inside a callback, where the
        # executor reports it as a FATAL error.  The loop below checks it every SPIN_PERIOD.
        stop["requested"] = True

    old_handlers = {sig: signal.signal(sig, _request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        node = node_cls()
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
