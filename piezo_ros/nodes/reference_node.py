"""reference_node: stamped set-points from the pure generators of piezo_ros.control.references.

Publishes ``reference`` (piezo_msgs/Reference, for the joint ``joint_name``) with one set-point
per plant sample, each stamped with the sample time it is meant for and sent ``lead_time`` ahead
of it (CONTRACTS.md), so the controller always finds the set-point for the measurement it handles.
Time follows ``/clock`` (the plant is the time master); ``time_source: wall`` uses the wall
clock instead.  ``signal: force`` puts the set-point in ``force`` [N] (force mode).

``~/ready`` appears once the set-points can be heard: the ``/clock`` reader has matched the
plant's writer (time_source clock) and the ``reference`` writer has matched every reader the
graph shows (at least one).  A lock-step plant that waits for it (``wait_for_publishers``) starts
sample 0 only then: the first ``/clock`` starts the trajectory and its first batch (``lead_time``
of set-points) goes out at once, to the readers matched at that moment only.

``joints`` names several joints (a stage with several joints): each sample's message carries a
set-point per joint, from the trajectory ``kind`` with that joint's entry of ``joint_params``
(e.g. X and Y sines of different amplitude and frequency), or ``params`` for every joint.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from typing import Any, cast

import numpy as np
import numpy.typing as npt
from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg

from piezo_msgs.msg import Reference
from piezo_ros.config import find_config
from piezo_ros.errors import ConfigError
from piezo_ros.nodes.diagnostics import OK, WARN, DiagnosticsReporter
from piezo_ros.nodes.guards import TopicTypeGuard
from piezo_ros.nodes.local_bus import has_subscribers
from piezo_ros.nodes.params import ParameterizedNode, ParamSpec
from piezo_ros.nodes.ready import advertise_ready, all_matched, matches_every_reader
from piezo_ros.nodes.run import run_node
from piezo_ros.nodes.yaml_text import parse_yaml_mapping, reason_from
from piezo_ros.physics.joints import stage_from_name
from piezo_ros.timebase import ns_to_s, s_to_ns, set_stamp, stamp_to_ns

__all__ = ["ReferenceNode", "build_reference", "main", "parse_params"]

try:  # the generators' own list (book_sine, table, ... included)
    from piezo_ros.control.references import REFERENCE_KINDS as KINDS
except ImportError:  # pragma: no cover - control core not importable
    KINDS = ("csv", "multisine", "ramp", "sine", "step", "triangle")


# [s] the trajectory of a graph joined within this of its start begins at sample 0
_START_WINDOW = 1.0


def parse_params(text: str) -> dict[str, Any]:
    """YAML flow mapping of generator parameters -> dict ({} for empty text)."""
    return parse_yaml_mapping(text, "{amplitude: 1.0e-5, frequency: 2.0}")


def build_reference(kind: str, params: Mapping[str, Any]) -> Callable[[float], float]:
    """The control helper's generator; a relative CSV path is looked up in config/ too."""
    from piezo_ros.control.references import make_reference

    kw = dict(params)
    if kind == "csv":
        for key in ("path", "file", "csv_path"):
            if key in kw and isinstance(kw[key], str):
                kw[key] = str(find_config(kw[key]))
    try:
        return make_reference(kind, **kw)
    except ConfigError:
        raise
    except (TypeError, ValueError, OSError) as exc:
        msg = f"reference {kind} {dict(params)!r}: {exc}"
        raise ConfigError(msg) from None


_check_params = reason_from(parse_params)


PARAMS = (
    ParamSpec("kind", "sine", "trajectory", choices=KINDS),
    ParamSpec(
        "params",
        "{amplitude: 1.0e-5, frequency: 2.0, offset: 1.0e-5}",
        "YAML mapping of the generator's parameters (SI: m, Hz, s)",
        check=_check_params,
    ),
    ParamSpec(
        "signal",
        "position",
        "position: set-point in position [m]; force: in force [N] (force mode)",
        choices=("position", "force"),
    ),
    ParamSpec(
        "lead_time",
        0.005,
        "publish each set-point this long before its stamp",
        "s",
        lo=0.0,
        hi=10.0,
    ),
    ParamSpec(
        "rate",
        0.0,
        "set-point rate, 0 = the plant's sample rate",
        "Hz",
        lo=0.0,
        hi=1.0e6,
        read_only=True,
    ),
    ParamSpec(
        "plant",
        "ch4_stage",
        "plant preset or YAML path giving the sample time when rate = 0",
        read_only=True,
    ),
    ParamSpec(
        "time_source",
        "clock",
        "clock: follow /clock; wall: the wall clock from start",
        choices=("clock", "wall"),
        read_only=True,
    ),
    ParamSpec(
        "duration",
        0.0,
        "stop publishing after this trajectory time, 0 = never",
        "s",
        lo=0.0,
        hi=1.0e9,
    ),
    ParamSpec("joint_name", "axis", "joint name in the set-point message", read_only=True),
    ParamSpec(
        "joints",
        (),
        "several joints: their names (one set-point each per message), empty = [joint_name]",
        read_only=True,
        item=str,
    ),
    ParamSpec(
        "joint_params",
        (),
        "per joint of `joints`: a YAML mapping of the generator's parameters (as `params`); "
        "empty = `params` for every joint",
        item=str,
    ),
)


class ReferenceNode(ParameterizedNode):
    """Adapter: /clock -> every set-point due within lead_time -> reference."""

    PARAMS = PARAMS

    def __init__(self) -> None:
        super().__init__("reference_node")
        v = self.values()
        self._msg = Reference()
        self._msg.name = list(self._joints)
        self._pub = self.watched_publisher(Reference, "reference")
        self._type_guard = TopicTypeGuard(self, {"reference": Reference})
        self._diag = DiagnosticsReporter(self, self._report)
        self._clock_sub: Any = None
        self._ready_pub: Any = None
        if v["time_source"] == "clock":
            # Best effort, as rclpy's own time source: compatible with any /clock publisher;
            # a missed /clock only makes the next batch larger.
            from rclpy.qos import QoSProfile, ReliabilityPolicy

            self._clock_sub = self.create_subscription(
                ClockMsg,
                "/clock",
                self._on_clock,
                QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT),
            )
        else:
            self._t0 = time.monotonic()
            self.create_timer(0.002, self._on_wall, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._ready_timer = self.create_timer(
            0.02, self._advertise_ready, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.get_logger().info(
            f"{v['kind']} {_params_text(v)} ({v['signal']}), T = {self._T * 1e6:.1f} us, "
            f"lead {v['lead_time'] * 1e3:g} ms"
        )

    def _configure(self, v: Mapping[str, Any]) -> None:
        self._T = 1.0 / v["rate"] if v["rate"] > 0.0 else stage_from_name(v["plant"]).sample_time
        self._joints = tuple(v["joints"]) or (v["joint_name"],)
        self._copy_values(v)
        self._next_k: int | None = None
        self.published = 0
        self._restarts = 0
        self._t_now = math.nan  # newest time heard [s]

    def _copy_values(self, v: Mapping[str, Any]) -> None:
        """The trajectories and the plain settings, from the parameter values."""
        self._refs = _build_references(v)
        self._lead = v["lead_time"]
        self._force = v["signal"] == "force"
        self._duration = v["duration"]

    def _cross_check(self, values: Mapping[str, Any]) -> str | None:
        try:
            _build_references(values)
        except ConfigError as exc:
            return str(exc)
        return None

    def _apply(self, changed: set[str]) -> None:
        v = self.values()
        self._copy_values(v)
        if changed & {"kind", "params", "joint_params"}:
            self.get_logger().info(f"trajectory now {v['kind']} {_params_text(v)}")

    def _advertise_ready(self) -> None:
        """``~/ready`` once /clock is heard from a writer and the set-points reach every reader
        the graph shows (module docstring).  Without it a lock-step graph could run hundreds of
        samples before this node heard its first /clock, the controller holding meanwhile."""
        if self._ready_pub is not None:
            return
        if self._clock_sub is not None and not all_matched([self._clock_sub]):
            return
        if not (has_subscribers(self._pub) and matches_every_reader(self, self._pub)):
            return
        self._ready_pub = advertise_ready(self, "set-points")
        self.destroy_timer(self._ready_timer)

    def _on_clock(self, msg: ClockMsg) -> None:
        self._publish_until(ns_to_s(stamp_to_ns(msg.clock)))

    def _on_wall(self) -> None:
        self._publish_until(time.monotonic() - self._t0)

    def _publish_until(self, t_now: float) -> None:
        """Publish every set-point with stamp <= t_now + lead_time not yet sent."""
        self._t_now = t_now
        if self._next_k is not None and t_now < (self._next_k * self._T - self._lead) - 1.0:
            # simulated time restarted (plant restarted): start the trajectory again
            self.get_logger().warning(f"clock jumped back to {t_now:.3f} s: trajectory restarted")
            self._next_k = None
            self._restarts += 1
        if self._next_k is None:
            # A graph heard within its first second starts at k = 0, whichever best-effort
            # /clock message came first (a lock-step run is then the same every time); one
            # joined later starts at the current sample.
            start = 0 if t_now < _START_WINDOW else math.ceil(t_now / self._T - 1e-9)
            self._next_k = max(0, start)
        k_last = math.floor((t_now + self._lead) / self._T + 1e-9)
        if self._duration > 0.0:
            k_last = min(k_last, math.floor(self._duration / self._T + 1e-9))
        if k_last < self._next_k:
            return
        ks = np.arange(self._next_k, k_last + 1)
        columns = []
        for gen in self._refs:
            # a Reference is vectorised (numpy in, numpy out) although annotated float -> float
            ref = cast("Callable[[npt.NDArray[np.float64]], npt.ArrayLike]", gen)
            col = np.broadcast_to(np.asarray(ref(ks * self._T), dtype=float), ks.shape)
            columns.append(col)
        values = np.stack(columns, axis=1)  # (samples, joints)
        msg = self._msg
        nans = [math.nan] * len(self._refs)
        for k, r in zip(ks.tolist(), values.tolist(), strict=False):
            set_stamp(msg.header.stamp, s_to_ns(k * self._T))
            if self._force:
                msg.position = nans
                msg.force = r
            else:
                msg.position = r
                msg.force = []  # (signal may have been force before)
            self._pub.publish(msg)
            self.published += 1
        self._next_k = k_last + 1

    def _report(self) -> tuple[int, str, dict[str, object]]:
        """OK while set-points go out; WARN before the first time is heard, after the
        trajectory's end, or after a time restart (the plant restarted)."""
        v = self.values()
        values: dict[str, object] = {
            "kind": v["kind"],
            "signal": v["signal"],
            "time_s": "none" if math.isnan(self._t_now) else f"{self._t_now:.6f}",
            "published": self.published,
            "next_sample": "none" if self._next_k is None else self._next_k,
            "restarts": self._restarts,
        }
        if self._next_k is None:
            return WARN, f"waiting for time ({v['time_source']})", values
        if self._duration > 0.0 and self._next_k * self._T > self._duration:
            return WARN, f"trajectory ended at {self._duration:g} s", values
        if self._restarts:
            return WARN, f"time restarted {self._restarts} time(s): trajectory restarted", values
        return OK, f"{v['kind']} set-points up to sample {self._next_k - 1}", values


def _params_text(v: Mapping[str, Any]) -> str:
    """The generator parameters for a log line: per joint when ``joint_params`` is set."""
    if not v["joint_params"]:
        return str(v["params"])
    joints = tuple(v["joints"]) or (v["joint_name"],)
    return ", ".join(f"{j}: {p}" for j, p in zip(joints, v["joint_params"], strict=False))


def _build_references(v: Mapping[str, Any]) -> list[Callable[[float], float]]:
    """One generator per joint: ``params``, or each joint's entry of ``joint_params``."""
    joints = tuple(v["joints"]) or (v["joint_name"],)
    per_joint = tuple(v["joint_params"])
    if per_joint and len(per_joint) != len(joints):
        msg = (
            f"joint_params has {len(per_joint)} entries, joints {list(joints)} has "
            f"{len(joints)}: one mapping per joint"
        )
        raise ConfigError(msg)
    texts = per_joint or (v["params"],) * len(joints)
    return [build_reference(v["kind"], parse_params(text)) for text in texts]


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run piezo_ros reference_node``."""
    return run_node(ReferenceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
