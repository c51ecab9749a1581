"""force_observer_node: the gripping-force estimate (sensor fused with the (10.42) model estimate).

Subscribes ``joint_states`` (measured tip position), ``applied_command`` (piezo_msgs/Command
stamped with the sample: the command that acted over the period before it, CONTRACTS.md) and
``force`` (geometry_msgs/WrenchStamped, the force sensor; optional); the three are joined by
stamp (:class:`piezo_ros.grasp.sync.StampJoin`): each sample waits for the applied command and
force of its own stamp, whatever order the topics deliver them in, and goes without one only
when that topic has delivered a later stamp (its message was lost).  Only while no plant
publishes ``applied_command``, ``controller_state`` as well (the command of sample k-1 acted
before sample k).  For each
sample it publishes ``force_estimate`` (geometry_msgs/WrenchStamped, ``wrench.force.x`` [N], same
stamp as the sample) and ``force_observer_state`` (piezo_msgs/ForceEstimate: estimate, variance,
model force, sensor force, contact, sensor_ok, sensor_fault).  A faulty sensor (NaN, stuck,
drifting, outliers) is flagged and left out: the estimate falls back to the model.  With
``force_sensor: false``, or while no node publishes ``force``, it runs on the model alone.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Mapping
from typing import Any

from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState

from piezo_msgs.msg import Command, ControllerState, ForceEstimate
from piezo_ros.errors import ConfigError
from piezo_ros.grasp import ForceObserver, ForceObserverParams, SensorFault
from piezo_ros.grasp.sync import Joined, StampJoin
from piezo_ros.nodes.diagnostics import ERROR, OK, WARN, DiagnosticsReporter
from piezo_ros.nodes.grasp_codes import to_code
from piezo_ros.nodes.guards import finite
from piezo_ros.nodes.local_bus import has_publishers
from piezo_ros.nodes.params import ParameterizedNode, ParamSpec
from piezo_ros.nodes.qos import SAMPLE_QOS
from piezo_ros.nodes.run import run_node
from piezo_ros.physics.description import plant_from_name
from piezo_ros.timebase import s_to_ns, stamp_to_ns

__all__ = ["ForceObserverNode", "main"]


# the inputs of one sample, joined by stamp
_CHANNELS = ("joint_states", "applied", "force")
# samples that may wait at once: a free-running graph's topics may be this far apart; a
# required topic that publishes nothing any more holds the estimates back this many samples
_JOIN_DEPTH = 16


# parameters that map 1:1 onto ForceObserverParams fields (changeable at run time)
_TUNABLE = (
    ParamSpec(
        "sensor_std",
        0.0,
        "1-sigma force-sensor noise (0 = from the plant preset)",
        "N",
        lo=0.0,
        hi=1.0,
    ),
    ParamSpec(
        "model_std",
        3.0e-3,
        "1-sigma error of the model-based estimate (10.42)",
        "N",
        lo=1e-9,
        hi=1.0,
    ),
    ParamSpec(
        "contact_force",
        3.5e-3,
        "contact detected above this estimate (f0, Table 11.2)",
        "N",
        lo=1e-9,
        hi=10.0,
    ),
    ParamSpec(
        "release_force", 1.5e-3, "contact released below this estimate", "N", lo=0.0, hi=10.0
    ),
    ParamSpec("contact_samples", 3, "consecutive samples for a contact change", lo=1, hi=100000),
    ParamSpec(
        "bias_time_constant",
        0.2,
        "time constant of the out-of-contact model bias",
        "s",
        lo=1e-4,
        hi=1e4,
    ),
    ParamSpec(
        "bias_lookback", 0.1, "on contact the bias rolls back this far", "s", lo=0.0, hi=10.0
    ),
    ParamSpec(
        "stuck_samples",
        40,
        "identical consecutive readings that flag a stuck sensor",
        lo=1,
        hi=10**7,
    ),
    ParamSpec(
        "outlier_sigma",
        8.0,
        "reading rejected beyond this many sensor sigmas of its prediction",
        lo=1e-3,
        hi=1e6,
    ),
    ParamSpec(
        "outlier_count", 5, "rejections within fault_window that flag the sensor", lo=1, hi=10**7
    ),
    ParamSpec(
        "outlier_clear_samples",
        20,
        "consecutive accepted readings that clear an outlier flag",
        "samples",
        lo=1,
        hi=10**7,
    ),
    ParamSpec("fault_window", 400, "window of the outlier count", "samples", lo=1, hi=10**7),
    ParamSpec(
        "drift_time_constant", 0.2, "low-pass of the sensor-model residual", "s", lo=1e-4, hi=1e4
    ),
    ParamSpec(
        "drift_limit", 1.5e-3, "residual that flags drift out of contact", "N", lo=1e-9, hi=10.0
    ),
    ParamSpec(
        "drift_limit_contact", 6.0e-3, "residual that flags drift in contact", "N", lo=1e-9, hi=10.0
    ),
    ParamSpec(
        "fault_hold_samples",
        400,
        "a fault stays flagged this long after its last evidence",
        "samples",
        lo=1,
        hi=10**7,
    ),
)
PARAMS = (
    ParamSpec(
        "pair_timeout",
        0.0,
        "0 = each sample waits for the force reading and applied command of its own stamp "
        "(released without one only when that topic has moved past it: the same estimate "
        "every run); > 0: also after this long (wall time)",
        "s",
        lo=0.0,
        hi=10.0,
        read_only=True,
    ),
    ParamSpec(
        "plant",
        "ch11_gripper",
        "plant preset or YAML path: free-motion model, tip stiffness, sensor noise",
        read_only=True,
    ),
    ParamSpec(
        "tip_stiffness",
        0.0,
        "tip stiffness 1/s_p of (10.42) (0 = from the plant preset)",
        "N/m",
        lo=0.0,
        hi=1e9,
        read_only=True,
    ),
    ParamSpec(
        "inverse_dynamics",
        True,
        "apply the full G^-1 of (10.42) (backward differences, the plant's "
        "slowest mode) instead of its DC part",
        read_only=True,
    ),
    ParamSpec("force_sensor", True, "use the force sensor (false = model only)"),
    *_TUNABLE,
)


class ForceObserverNode(ParameterizedNode):
    """Adapter: joint_states + force + controller_state -> ForceObserver.update -> two messages."""

    PARAMS = PARAMS

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("force_observer_node", **kwargs)
        self._est_msg = WrenchStamped()
        self._state_msg = ForceEstimate()
        self._pub_est = self.watched_publisher(WrenchStamped, "force_estimate")
        self._pub_state = self.create_publisher(ForceEstimate, "force_observer_state", SAMPLE_QOS)
        self.watched_subscription(JointState, "joint_states", self._on_joint_states)
        self._sub_force = self.watched_subscription(WrenchStamped, "force", self._on_force)
        self._sub_applied = self.watched_subscription(Command, "applied_command", self._on_applied)
        self._sub_cs: Any = None  # controller_state, only for a plant without applied_command
        self._diag = DiagnosticsReporter(self, self._report)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.2, self._poll_publishers, clock=wall)
        if self._pair_timeout > 0:  # read-only; 0: nothing waits on the wall clock
            self.create_timer(0.005, self._flush_pending, clock=wall)
        p, v = self._obs.params, self.values()
        self.get_logger().info(
            f"model from {v['plant']!r}: tip stiffness {p.tip_stiffness:g} N/m, sensor sigma "
            f"{p.sensor_std * 1e3:.3f} mN, model sigma {p.model_std * 1e3:.3f} mN, force sensor "
            f"{'on' if v['force_sensor'] else 'off (model only)'}"
        )

    # ---------------------------------------------------------------- configuration
    def _configure(self, v: Mapping[str, Any]) -> None:
        self._base = self._base_params(v)
        self._obs = ForceObserver(self._params_from(v))
        self._join = StampJoin(_CHANNELS, required=("joint_states",), depth=_JOIN_DEPTH)
        self._waiting: deque[tuple[int, float]] = deque()  # pair_timeout: (stamp, wall time)
        self._T_ns = s_to_ns(self._obs.params.sample_time)
        self._pair_timeout = v["pair_timeout"]
        self._u = 0.0
        self._fault = self._obs.sensor_fault
        self._contact = False
        self._force_publishers = 0
        self.samples = 0
        self.rejected = 0
        self.missing = 0
        self._last: tuple[int, float, float] | None = None  # (stamp, estimate, model) newest

    def _base_params(self, v: Mapping[str, Any]) -> ForceObserverParams:
        desc = plant_from_name(v["plant"])
        extra: dict[str, Any] = {"source": f"plant {v['plant']}"}
        if v["tip_stiffness"] > 0:
            extra["tip_stiffness"] = v["tip_stiffness"]
        return ForceObserverParams.from_plant(desc, inverse_dynamics=v["inverse_dynamics"], **extra)

    def _params_from(self, v: Mapping[str, Any]) -> ForceObserverParams:
        from dataclasses import replace

        changes = {s.name: v[s.name] for s in _TUNABLE}
        if changes["sensor_std"] <= 0:
            changes["sensor_std"] = self._base.sensor_std
        changes["sensor_present"] = bool(v["force_sensor"]) and self._base.sensor_present
        changes["source"] = "force_observer_node parameters"
        return replace(self._base, **changes)

    def _cross_check(self, values: Mapping[str, Any]) -> str | None:
        try:
            self._params_from(values)
        except (ConfigError, ValueError) as exc:
            return str(exc)
        return None

    def _apply(self, changed: set[str]) -> None:
        params = self._params_from(self.values())
        self._obs.set_params(params)
        self.get_logger().info(f"parameters changed: {', '.join(sorted(changed))}")

    # ---------------------------------------------------------------- inputs
    def _poll_publishers(self) -> None:
        n = self._sub_force.get_publisher_count()
        if n != self._force_publishers:
            self.get_logger().info(f"force topic: {n} publisher(s)" + ("" if n else "; model only"))
        self._force_publishers = n

    def _on_controller_state(self, msg: ControllerState) -> None:
        """Without applied_command: the command answering sample k-1 acted before sample k."""
        if finite(msg.command):
            self._push("applied", stamp_to_ns(msg.header.stamp) + self._T_ns, float(msg.command))

    def _sensor_active(self) -> bool:
        """A sensor is configured and publishes: asked per sample (not from the periodic poll),
        so the first samples of a run wait for their force like all the others."""
        if not self._obs.params.sensor_present:
            return False
        return self._force_publishers > 0 or has_publishers(self._sub_force)

    def _required(self) -> tuple[str, ...]:
        """What a sample waits for: its force while a sensor publishes, the command that acted
        before it while a plant publishes applied_command (else a controller its state); a
        one-sample-old command would bias the model."""
        required = ["joint_states"]
        commands = self._sub_applied if self._sub_cs is None else self._sub_cs
        if has_publishers(commands):
            required.append("applied")
        if self._sensor_active():
            required.append("force")
        return tuple(required)

    def _flush_pending(self) -> None:
        """pair_timeout > 0: a sample waits at most that long (wall) for its force and command
        (a silent sensor in a free-running graph)."""
        if self._pair_timeout <= 0:
            return
        w, now = self._waiting, time.monotonic()
        while w and now - w[0][1] >= self._pair_timeout:
            stamp, _ = w.popleft()
            self._take(self._join.release_through(stamp))

    def _on_applied(self, msg: Command) -> None:
        self._push("applied", stamp_to_ns(msg.header.stamp), msg.data)

    def _on_force(self, msg: WrenchStamped) -> None:
        # NaN stays NaN: a NaN reading is the sensor's fault to flag
        f = msg.wrench.force.x
        self._push("force", stamp_to_ns(msg.header.stamp), float(f) if finite(f) else math.nan)

    def _push(self, channel: str, t_ns: int, value: Any) -> None:
        """One input of a sample into the join; step every sample it decides, in stamp order.
        A stamp before the newest of its topic starts a new run (the plant restarted)."""
        newest = self._join.newest(channel)
        if newest is not None and t_ns < newest:
            self.get_logger().warning(
                f"{channel} stamp went back from {newest} to {t_ns} ns: a new run"
            )
            self._join.reset()
            self._waiting.clear()
        self._take(self._join.push(channel, t_ns, value))

    def _take(self, joined: list[Joined]) -> None:
        for j in joined:
            sample = j.values.get("joint_states")
            if sample is None:
                continue  # the inputs of a sample that was skipped
            applied = j.values.get("applied")
            if applied is not None and finite(applied):
                # what the amplifier held over the period before the sample (the held command
                # after a lock-step timeout, the clamped one at a limit)
                self._u = float(applied)
            x, header = sample
            self._process(j.stamp_ns, x, header, j.values.get("force"))

    def _on_joint_states(self, msg: JointState) -> None:
        t_ns = stamp_to_ns(msg.header.stamp)
        x = msg.position[0] if len(msg.position) else math.nan
        if not finite(x):
            self.rejected += 1
            self.get_logger().error(
                f"joint_states position {x!r} not finite; sample skipped ({self.rejected} skipped)",
                throttle_duration_sec=1.0,
            )
            return
        if self._sub_cs is None and not has_publishers(self._sub_applied):
            self.get_logger().info(
                "no applied_command publisher: taking the command from controller_state by stamp"
            )
            self._sub_cs = self.create_subscription(
                ControllerState, "controller_state", self._on_controller_state, SAMPLE_QOS
            )
        self._take(self._join.set_required(self._required()))
        if self._pair_timeout > 0:
            self._waiting.append((t_ns, time.monotonic()))
        self._push("joint_states", t_ns, (float(x), msg.header))

    # ---------------------------------------------------------------- one sample
    def _process(self, t_ns: int, x: float, header: Any, force: float | None) -> None:
        u = self._u
        # a sample whose force message never came (lock-step timeout, lost message) counts as
        # "absent" for that sample only; a NaN *reading* is a sensor fault and stays flagged
        # fault_hold_samples
        active = self._sensor_active()
        reading = force if active else None
        est = self._obs.update(x, u, reading)
        self.samples += 1
        fault = est.sensor_fault
        if reading is None and active:
            self.missing += 1
            self.get_logger().warning(
                f"no force reading for sample {t_ns} ns; model estimate used "
                f"({self.missing} so far)",
                throttle_duration_sec=1.0,
            )
            fault = self._fault  # a single missing reading is not a sensor state change
        if fault is not self._fault:
            if est.sensor_fault is SensorFault.NONE:
                self.get_logger().info("force sensor trusted again")
            elif est.sensor_fault is SensorFault.ABSENT:
                self.get_logger().info("force sensor absent: model-based estimate only")
            else:
                self.get_logger().error(
                    f"force sensor flagged {est.sensor_fault.value}: reading "
                    f"{est.sensor_force!r} N not used; "
                    f"model estimate {est.model_force * 1e3:.3f} mN"
                )
            self._fault = fault
            self._diag.publish_now()
        if est.contact != self._contact:
            self.get_logger().info(
                f"contact {'detected' if est.contact else 'released'}: "
                f"estimate {est.force * 1e3:.3f} mN"
            )
            self._contact = est.contact
        m = self._est_msg
        m.header = header
        m.wrench.force.x = float(est.force)
        self._pub_est.publish(m)
        s = self._state_msg
        s.header = header
        s.force = float(est.force)
        s.variance = float(est.variance)
        s.model_force = float(est.model_force)
        s.sensor_force = float(est.sensor_force) if reading is not None else math.nan
        s.contact = bool(est.contact)
        s.sensor_ok = bool(est.sensor_ok)
        s.sensor_fault.id = to_code(est.sensor_fault)
        self._pub_state.publish(s)
        self._last = (t_ns, float(est.force), float(est.model_force))

    # ---------------------------------------------------------------- diagnostics
    def _report(self) -> tuple[int, str, dict[str, object]]:
        """OK with a trusted sensor; WARN on the model alone (no sensor, or readings missing);
        ERROR for a sensor flagged faulty (its readings are left out)."""
        fault = self._fault
        values: dict[str, object] = {
            "sensor_fault": fault.value or "none",
            "contact": self._contact,
            "samples": self.samples,
            "missing_readings": self.missing,
            "skipped_samples": self.rejected,
        }
        if self._last is not None:
            t_ns, force, model = self._last
            values.update(
                sample_time_s=f"{t_ns * 1e-9:.6f}",
                estimate_n=f"{force:.6g}",
                model_n=f"{model:.6g}",
            )
        if self._last is None:
            return WARN, "no joint_states yet", values
        if fault is SensorFault.ABSENT:
            return WARN, "no force sensor: model-based estimate only", values
        if fault is not SensorFault.NONE:
            return ERROR, f"force sensor {fault.value}: model-based estimate only", values
        return OK, "sensor and model fused", values


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run piezo_ros force_observer_node`` (a bad parameter: one line,
    exit 1)."""
    return run_node(ForceObserverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
