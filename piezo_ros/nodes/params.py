"""Node parameters declared once (:class:`ParamSpec`) and the node base class that uses them.

Every node declares its parameters from a tuple of :class:`ParamSpec` (type, default, unit,
range declared once), so the ParameterDescriptor, the on-set validation and the ``--help``
table all come from the same place.  The on-set callback validates only (never mutates);
nodes apply accepted values in a post-set callback.
"""

from __future__ import annotations

import array
import math
import os
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile

from piezo_ros.errors import ConfigError
from piezo_ros.nodes.guards import make_event_callbacks
from piezo_ros.nodes.qos import SAMPLE_QOS, sample_overrides

__all__ = ["ParamSpec", "ParameterizedNode", "param_table"]

_TYPE_NAMES = {bool: "bool", int: "int", float: "double", str: "string"}
_PARAM_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}
# arrays, by element type (a tuple default; its element type is ``ParamSpec.item``)
_ARRAY_TYPES = {
    float: ParameterType.PARAMETER_DOUBLE_ARRAY,
    str: ParameterType.PARAMETER_STRING_ARRAY,
}
_ARRAY_PARAMETER_TYPES = {float: Parameter.Type.DOUBLE_ARRAY, str: Parameter.Type.STRING_ARRAY}

Value = bool | int | float | str | tuple[float, ...] | tuple[str, ...]


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter: declared once, used for the descriptor, validation and help.

    ``lo``/``hi`` are inclusive bounds for int/float parameters (each element of a double
    array); ``choices`` restricts a string; ``check`` is an extra rule returning a reason string
    (or ``None`` when the value is fine).  A tuple default declares a DOUBLE_ARRAY (``item``
    float) or STRING_ARRAY (``item`` str) parameter: lists stay lists, never comma strings.
    """

    name: str
    default: Value
    description: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False
    check: Callable[[Any], str | None] | None = field(default=None, compare=False)
    item: type | None = None

    def __post_init__(self) -> None:
        kind = type(self.default)
        if isinstance(self.default, tuple):
            item = self.item or (type(self.default[0]) if self.default else str)
            object.__setattr__(self, "item", item)
            ok = item in _ARRAY_TYPES
        else:
            ok = kind in _TYPE_NAMES
        if not ok:
            msg = (
                f"parameter {self.name!r}: default {self.default!r} must be bool, int, float, "
                "str or a tuple of floats or strings"
            )
            raise ConfigError(msg)
        reason = self.validate(self.default)
        if reason is not None:
            msg = f"parameter {self.name!r}: default {self.default!r} invalid: {reason}"
            raise ConfigError(msg)

    @property
    def kind(self) -> type:
        """The Python type of the value (bool, int, float, str or tuple)."""
        return type(self.default)

    @property
    def type_name(self) -> str:
        """ROS type of the parameter as ``ros2 param describe`` words it (``double array``)."""
        if self.kind is tuple:
            return f"{_TYPE_NAMES[self.item or str]} array"
        return _TYPE_NAMES[self.kind]

    def parameter_type(self) -> int:
        """The rcl_interfaces ParameterType of the value."""
        if self.kind is tuple:
            return _ARRAY_TYPES[self.item or str]
        return _PARAM_TYPES[self.kind]

    def typed_default(self) -> Parameter:
        """The default as a typed rclpy Parameter (an empty array keeps its element type)."""
        if isinstance(self.default, tuple):
            return Parameter(
                self.name, _ARRAY_PARAMETER_TYPES[self.item or str], list(self.default)
            )
        return Parameter(self.name, value=self.default)

    def normalise(self, value: Any) -> Any:
        """A value as the node uses it: float for an int given to a double, tuple for arrays."""
        if self.kind is float and isinstance(value, int) and not isinstance(value, bool):
            return float(value)
        if self.kind is tuple and isinstance(value, (list, tuple, array.array)):
            if self.item is float:  # ints are fine for doubles; anything else is left to validate
                return tuple(
                    float(x) if isinstance(x, int) and not isinstance(x, bool) else x for x in value
                )
            return tuple(value)
        return value

    def descriptor(self) -> ParameterDescriptor:
        """ParameterDescriptor with the unit in the description and the declared range."""
        text = self.description + (f" [{self.unit}]" if self.unit else "")
        if self.choices:
            text += " (one of: " + ", ".join(self.choices) + ")"
        desc = ParameterDescriptor(
            name=self.name,
            type=self.parameter_type(),
            description=text,
            read_only=self.read_only,
        )
        floats = self.kind is float or (self.kind is tuple and self.item is float)
        if floats and (self.lo is not None or self.hi is not None):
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
        value = self.normalise(value)
        if kind is tuple:
            return self._validate_array(value)
        if kind is bool:
            ok_type = isinstance(value, bool)
        elif kind is int:
            ok_type = isinstance(value, int) and not isinstance(value, bool)
        else:
            ok_type = isinstance(value, kind)
        if not ok_type:
            return f"{self.name} = {value!r}: must be of type {_TYPE_NAMES[kind]}"
        if kind in (int, float):
            reason = self._bounds(value)
            if reason is not None:
                return reason
        if self.choices and value not in self.choices:
            return f"{self.name} = {value!r}: must be one of {', '.join(self.choices)}"
        return self._extra(value)

    def _bounds(self, value: float) -> str | None:
        if isinstance(value, float) and not math.isfinite(value):
            return f"{self.name} = {value!r}: must be finite"
        if self.lo is not None and value < self.lo:
            return f"{self.name} = {value!r}: must be >= {self.lo:g}{_u(self.unit)}"
        if self.hi is not None and value > self.hi:
            return f"{self.name} = {value!r}: must be <= {self.hi:g}{_u(self.unit)}"
        return None

    def _validate_array(self, value: Any) -> str | None:
        if not isinstance(value, tuple):
            return f"{self.name} = {value!r}: must be a list of {self.type_name.split()[0]}s"
        for x in value:
            if self.item is float:
                if isinstance(x, bool) or not isinstance(x, (int, float)):
                    return f"{self.name} = {list(value)!r}: {x!r} is not a number"
                reason = self._bounds(float(x))
                if reason is not None:
                    return reason
            elif not isinstance(x, str):
                return f"{self.name} = {list(value)!r}: {x!r} is not a string"
        return self._extra(value)

    def _extra(self, value: Any) -> str | None:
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
        default = repr(list(s.default)) if isinstance(s.default, tuple) else repr(s.default)
        rows.append((s.name, s.type_name, default, s.unit, rng, s.description))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    lines = []
    for r in rows:
        lines.append(
            "  ".join(c.ljust(w) for c, w in zip(r[:5], widths, strict=False)) + "  " + r[5]
        )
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
    SPIN_PERIOD = 0.1  # [s] run_node's spin_once timeout: the housekeeping / stop-check period
    HELP_EXTRA = ""  # lines run_node's --help prints after the parameter table
    # False for a managed (lifecycle) node: its on_configure calls configure_from_parameters
    CONFIGURE_AT_INIT = True

    def __init__(self, name: str, **kwargs: Any) -> None:
        super().__init__(name, **kwargs)
        self._specs = {s.name: s for s in self.PARAMS}
        self.configured = False
        reason = self._check_overrides(set(self._given_parameters()))
        if reason is not None:
            msg = f"node {self.get_name()!r}: {reason}"
            raise ConfigError(msg)
        self._declare_parameters()
        if self.CONFIGURE_AT_INIT:
            self.configure_from_parameters()
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)

    def configure_from_parameters(self) -> None:
        """``_configure`` then ``_cross_check`` on the current values (ConfigError if refused)."""
        values = self.values()
        # the node's state first, so that the cross-parameter rules can use it (a model, a
        # sample time); start-up errors here are ConfigErrors like the per-parameter ones
        self._configure(values)
        reason = self._cross_check(self.values())  # _configure may set designed values
        if reason is not None:
            msg = f"node {self.get_name()!r}: {reason}"
            raise ConfigError(msg)
        self.configured = True

    def _given_parameters(self) -> dict[str, Any]:
        """Start-up values given on the command line or in a params file, by name.

        rclpy keeps them in ``Node._parameter_overrides`` (no public accessor): needed to tell
        a value the user chose from a declared default, and to name parameters in an old form
        that rclpy would otherwise ignore without a word.
        """
        if not hasattr(self, "_given"):  # snapshot: _declare_parameters adds array defaults
            given = getattr(self, "_parameter_overrides", {})
            self._given = {name: p.value for name, p in given.items()}
        return self._given

    def _check_overrides(self, names: set[str]) -> str | None:
        """Reason a start-up parameter name is refused (an old form, a typo); override."""
        return None

    def _declare_parameters(self) -> None:
        given = self._given_parameters()
        for spec in self.PARAMS:
            try:
                if spec.kind is tuple:
                    # rclpy infers byte[] from an empty list default: declare the type (not yet
                    # read-only), set the typed default, then apply the full descriptor
                    desc = spec.descriptor()
                    writable = ParameterDescriptor(type=desc.type, description=desc.description)
                    self.declare_parameter(spec.name, spec.typed_default().type_, writable)
                    if spec.name not in given:
                        self.set_parameters([spec.typed_default()])
                    self.set_descriptor(spec.name, desc)
                else:
                    self.declare_parameter(spec.name, spec.default, spec.descriptor())
            except ParameterException as exc:
                # out of the descriptor's range or of the wrong type on the command line / file
                hint = f' (a list now, e.g. {spec.name}:="[a, b]")' if spec.kind is tuple else ""
                msg = f"node {self.get_name()!r}: parameter {spec.name}: {exc}{hint}"
                raise ConfigError(msg) from None
        # Overrides from the command line / YAML are checked at start-up, not only at run time.
        for spec in self.PARAMS:
            reason = spec.validate(self.get_parameter(spec.name).value)
            if reason is not None:
                msg = f"node {self.get_name()!r}: parameter {reason}"
                raise ConfigError(msg)

    def _configure(self, values: Mapping[str, Any]) -> None:
        """Set the node's state from the start-up values; override.  Runs before
        :meth:`_cross_check` and before any parameter callback."""

    def values(self) -> dict[str, Any]:
        """Current values of the declared parameters, by name."""
        return {
            name: spec.normalise(self.get_parameter(name).value)
            for name, spec in self._specs.items()
        }

    def set_values(self, values: Mapping[str, Any], source: str) -> None:
        """Set declared parameters from the node itself (a design, a config file), each
        checked by its spec first: a bad value is a ConfigError naming ``source``."""
        params = []
        for name, value in values.items():
            spec = self._specs[name]
            reason = spec.validate(value)
            if reason is not None:
                msg = f"{source}: {reason}"
                raise ConfigError(msg)
            value = spec.normalise(value)
            if spec.kind is tuple:
                params.append(Parameter(name, spec.typed_default().type_, list(value)))
            else:
                params.append(Parameter(name, value=value))
        if params:
            self.set_parameters(params)

    def _cross_check(self, values: Mapping[str, Any]) -> str | None:
        """Rules over several parameters; override.  Return a reason or None.

        Runs after :meth:`_configure`, so the node's state is there."""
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
            proposed[p.name] = spec.normalise(p.value)
        if not self.configured:
            return SetParametersResult(successful=True)  # the rules run at configure
        try:
            reason = self._cross_check(proposed)
        except Exception as exc:
            reason = f"rejected: {type(exc).__name__}: {exc}"
        if reason is not None:
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set(self, params: Sequence[Parameter]) -> None:
        changed = {p.name for p in params if p.name in self._specs}
        if changed and self.configured:
            self._apply(changed)

    def _apply(self, changed: set[str]) -> None:
        """Copy accepted values into the node's state; override.  Never rejects."""

    # -- endpoints whose QoS problems are logged ------------------------------------------
    def watched_publisher(self, msg_type: Any, topic: str, qos: QoSProfile | None = None) -> Any:
        """create_publisher (SAMPLE_QOS by default) whose incompatible-QoS and matching events
        are logged (make_event_callbacks), so a mismatch is never silent."""
        return self.create_publisher(
            msg_type,
            topic,
            SAMPLE_QOS if qos is None else qos,
            event_callbacks=make_event_callbacks(self, topic, publisher=True),
        )

    def watched_subscription(
        self,
        msg_type: Any,
        topic: str,
        callback: Callable[[Any], None],
        qos: QoSProfile | None = None,
    ) -> Any:
        """create_subscription counterpart of :meth:`watched_publisher`."""
        return self.create_subscription(
            msg_type,
            topic,
            callback,
            SAMPLE_QOS if qos is None else qos,
            event_callbacks=make_event_callbacks(self, topic, publisher=False),
            qos_overriding_options=sample_overrides(),  # best effort for a hardware driver
        )

    # -- run_node hooks --------------------------------------------------------------------
    def executor_kind(self) -> str:
        """``events`` (rclpy.experimental.EventsExecutor) or ``single``; PIEZO_EXECUTOR=single."""
        return "single" if os.environ.get("PIEZO_EXECUTOR") == "single" else "events"

    def housekeeping(self) -> None:
        """Called by run_node after every spin_once (at least every SPIN_PERIOD); override."""

    def close(self) -> None:
        """Called by run_node before the node is destroyed (e.g. close a bag); override."""
