"""model_monitor_node: the nominal plant in shadow beside the stage, health on /diagnostics.

Subscribes to the command and the measurement (selectors as in the tools, e.g.
``/stage/command`` and ``/stage/joint_states.position[0]``; their types are taken from the
graph), pairs them by stamp, steps the noise-free nominal plant (``model``) with each command
and judges the error over sliding windows against the noise floor measured from the data
(``piezo_ros.monitor``).  When the model stops fitting, the diagnosis candidates are fitted on
the data since the onset in a worker (a process by default), so the sample callbacks never
wait for a fit.  Publishes one DiagnosticStatus (OK / WARN / ERROR; key-values ``error_rms``,
``noise_floor``, ``ratio``, ``effect``, ``param.<name>``, ``window``, ``fit_id``) every
``diagnostics_period`` and at once on a level change or a new fit.  Once both subscriptions are
matched it advertises ``~/ready`` (``piezo_ros.nodes.ready``), so a publisher that must not lose
the first samples can wait for it.  ``piezo-monitor BAG`` gives the same answers from a
recording.
"""

from __future__ import annotations

import dataclasses
import importlib
import multiprocessing
from collections.abc import Mapping
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from typing import Any

from piezo_ros.bag.selector import Selector, parse_selector
from piezo_ros.errors import ConfigError
from piezo_ros.monitor import FitResult, ModelMonitor, MonitorSettings, run_fit
from piezo_ros.monitor.pairing import SamplePairer, stamp_key
from piezo_ros.nodes import diagnostics
from piezo_ros.nodes.diagnostics import DiagnosticsReporter, Report
from piezo_ros.nodes.params import ParameterizedNode, ParamSpec
from piezo_ros.nodes.ready import advertise_ready, all_matched
from piezo_ros.nodes.run import run_node
from piezo_ros.physics.description import plant_from_name
from piezo_ros.timebase import ns_to_s, stamp_to_ns

__all__ = ["ModelMonitorNode", "main"]

_D = MonitorSettings()
# the core's levels as diagnostic_msgs levels (bytes in rclpy)
_LEVELS = {0: diagnostics.OK, 1: diagnostics.WARN, 2: diagnostics.ERROR}


def _selector_reason(text: str) -> str | None:
    try:
        parse_selector(text)
    except ValueError as exc:
        return str(exc)
    return None


def _ratio(name: str, default: float, text: str) -> ParamSpec:
    return ParamSpec(name, default, text, "1", lo=1.0, hi=1.0e6)


PARAMS = (
    ParamSpec("model", "ch4_stage", "nominal plant: preset name or YAML path", read_only=True),
    ParamSpec(
        "input", "/stage/command", "command selector", read_only=True, check=_selector_reason
    ),
    ParamSpec(
        "output",
        "/stage/joint_states.position[0]",
        "measured output selector",
        read_only=True,
        check=_selector_reason,
    ),
    ParamSpec(
        "input_type", "", "message type of the input topic ('' = from the graph)", read_only=True
    ),
    ParamSpec(
        "output_type", "", "message type of the output topic ('' = from the graph)", read_only=True
    ),
    ParamSpec("unit", "m", "unit of the output", choices=("m", "N"), read_only=True),
    ParamSpec("window", _D.window, "window length", "s", lo=1e-3, hi=60.0, read_only=True),
    ParamSpec("hop", _D.hop, "time between judged windows", "s", lo=1e-4, hi=60.0, read_only=True),
    _ratio("warn", _D.warn_on, "WARN above this error RMS / noise floor"),
    _ratio("warn_off", _D.warn_off, "back to OK below this ratio"),
    _ratio("error", _D.error_on, "ERROR above this ratio"),
    _ratio("error_off", _D.error_off, "back to WARN below this ratio"),
    ParamSpec("confirm", _D.confirm, "windows in a row that change a level", lo=1, hi=1000),
    ParamSpec(
        "fit_worker",
        "process",
        "where the candidate fits run (never in a sample callback)",
        choices=("process", "thread"),
        read_only=True,
    ),
    ParamSpec(
        "diagnostics_period", 1.0, "period of /diagnostics", "s", lo=0.01, hi=3600.0, read_only=True
    ),
)


def _settings(values: Mapping[str, Any]) -> MonitorSettings:
    return MonitorSettings(
        window=values["window"],
        hop=values["hop"],
        warn_on=values["warn"],
        warn_off=values["warn_off"],
        error_on=values["error"],
        error_off=values["error_off"],
        confirm=values["confirm"],
    )


def _message_class(type_name: str) -> Any:
    """``pkg/msg/Name`` -> the rclpy message class."""
    parts = type_name.split("/")
    if len(parts) != 3:
        raise ConfigError(f"message type {type_name!r}: must be pkg/msg/Name")
    return getattr(importlib.import_module(f"{parts[0]}.{parts[1]}"), parts[2])


class ModelMonitorNode(ParameterizedNode):
    """See the module docstring."""

    PARAMS = PARAMS

    def __init__(self) -> None:
        super().__init__("model_monitor_node")
        self._reporter = DiagnosticsReporter(
            self, self._report, self.values()["diagnostics_period"]
        )

    def _report(self) -> Report:
        level, message, values = self._monitor.status()
        return _LEVELS[level], message, values

    # ------------------------------------------------------------------ parameters
    def _configure(self, values: Mapping[str, Any]) -> None:
        self._desc = plant_from_name(values["model"])
        self._unit = values["unit"]
        self._monitor = ModelMonitor(self._desc, _settings(values), self._unit)
        self._pairer = SamplePairer()
        self._selectors = {
            "u": parse_selector(values["input"]),
            "y": parse_selector(values["output"]),
        }
        self._types = {"u": values["input_type"], "y": values["output_type"]}
        self._subs: dict[str, Any] = {}
        self._resolved: dict[str, Selector] = {}
        self._has_header: dict[str, bool] = {}
        if values["fit_worker"] == "process":
            ctx = multiprocessing.get_context("spawn")  # no fork of a process with DDS threads
            self._pool: Executor = ProcessPoolExecutor(max_workers=1, mp_context=ctx)
        else:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="monitor_fit")
        self._future: Future[FitResult] | None = None
        self._level = self._monitor.level
        self._ready_pub: Any = None

    def _cross_check(self, values: Mapping[str, Any]) -> str | None:
        try:
            _settings(values)
        except ConfigError as exc:
            return str(exc)
        return None

    def _apply(self, changed: set[str]) -> None:
        s = _settings(self.values())
        self._monitor.settings = dataclasses.replace(
            self._monitor.settings,
            **{
                k: getattr(s, k)
                for k in ("warn_on", "warn_off", "error_on", "error_off", "confirm")
            },
        )

    # ------------------------------------------------------------------ subscriptions
    def _subscribe(self) -> None:
        """Subscribe to each selected topic once its type is known (parameter or graph)."""
        from piezo_ros.bag import make_typestore

        graph: dict[str, list[str]] = {}
        for kind, sel in self._selectors.items():
            if kind in self._subs:
                continue
            type_name = self._types[kind]
            if not type_name:
                if not graph:
                    graph = dict(self.get_topic_names_and_types())
                names = graph.get(sel.topic, [])
                if not names:
                    continue
                type_name = names[0]
            store = make_typestore()
            self._resolved[kind] = sel.resolve(store, type_name)
            cls = _message_class(type_name)
            self._has_header[kind] = "header" in cls.get_fields_and_field_types()
            callback = self._on_output if kind == "y" else self._on_input
            self._subs[kind] = self.watched_subscription(cls, sel.topic, callback)
            self.get_logger().info(f"monitoring {self._resolved[kind]} ({type_name})")

    def _key(self, kind: str, msg: Any) -> int:
        """The pairing key: the header stamp (a command's 0 = the newest sample), else now."""
        if self._has_header[kind]:
            return stamp_key(ns_to_s(stamp_to_ns(msg.header.stamp)))
        return stamp_key(ns_to_s(self.get_clock().now().nanoseconds))

    def _on_output(self, msg: Any) -> None:
        self._feed(self._pairer.output(self._key("y", msg), self._resolved["y"].value(msg)))

    def _on_input(self, msg: Any) -> None:
        self._feed(self._pairer.command(self._key("u", msg), self._resolved["u"].value(msg)))

    def _feed(self, pairs: list[tuple[float, float]]) -> None:
        for u, y in pairs:
            self._monitor.add(u, y)
        if self._monitor.level != self._level:
            self._level = self._monitor.level
            self._reporter.publish_now()

    # ------------------------------------------------------------------ worker
    def housekeeping(self) -> None:
        if len(self._subs) < 2:
            self._subscribe()
        if self._ready_pub is None and all_matched(self._subs.get(k) for k in ("u", "y")):
            self._ready_pub = advertise_ready(self, "monitoring")
            self.get_logger().info("ready: input and output subscribed and matched")
        fut = self._future
        if fut is not None and fut.done():
            self._future = None
            try:
                self._monitor.apply_fit(fut.result())
            except Exception as exc:  # a failed fit is reported, never fatal to the monitor
                self.get_logger().warning(f"candidate fit failed: {type(exc).__name__}: {exc}")
            self._reporter.publish_now()
        if self._future is None:
            req = self._monitor.take_fit_request()
            if req is not None:
                self._future = self._pool.submit(run_fit, req, self._desc, self._unit)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def main(args: list[str] | None = None) -> int:
    return run_node(ModelMonitorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
