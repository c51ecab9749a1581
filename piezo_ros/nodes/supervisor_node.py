"""supervisor_node: the grasp-hold-release state machine (Xu & Tan 2016, eq. (11.15)) as a node.

Subscribes ``joint_states`` (measured position; one supervisor step per sample), the force
(``force_estimate`` by default, or the raw ``force``), ``controller_state`` and
``force_observer_state`` (liveness, the command of each sample for the grasp's figures, and the
evidence for a restart).  Publishes ``reference`` (piezo_msgs/Reference for the gripper's joint,
stamped ``lead_samples`` ahead: ``position`` in position mode, ``force`` = f_grip in force mode,
``hold`` to keep the command constant in the monitoring scheme's hold),
``grasp_status`` (piezo_msgs/GraspStatus, on every phase change or event and at ``status_rate``)
and ``/diagnostics``.  Action ``grasp`` (piezo_msgs/action/Grasp: goal, feedback at
``feedback_rate``, result with the grasp's Table 11.3 figures, cancel = release); service
``grasp`` (piezo_msgs/srv/Grasp: grasp | release | abort at once) is its one-call alias.
Each sample is stepped with the force of its own stamp (:class:`piezo_ros.grasp.sync.StampJoin`);
goals start at a sample time (``start_time``), and ``auto_grasp_time`` / ``grasp_schedule`` /
``grasp_sequence`` start grasps at sample times, so a lock-step run takes the same decisions
however loaded the machine is.

A force above ``force_limit`` aborts to opening; so does a lost controller or force observer:
the plant's samples went on ``liveness_timeout`` of sample time past the newest stamp of that
source (a stall of the whole machine stops every stamp at once and aborts nothing).  A
supervisor whose first sample is the graph's sample 0 starts idle; one that joins a running
graph listens for ``recover_window`` seconds and resumes the phase the other nodes' topics show
(a restarted supervisor does not start over blindly).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from geometry_msgs.msg import WrenchStamped
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.clock import Clock, ClockType
from rclpy.time import Time
from sensor_msgs.msg import JointState

from piezo_msgs.action import Grasp as GraspAction
from piezo_msgs.msg import ControllerState, ForceEstimate, GraspStatus, Reference
from piezo_msgs.srv import Grasp
from piezo_ros.errors import ConfigError
from piezo_ros.grasp import (
    ControlMode,
    GraspParams,
    GraspPhase,
    GraspScheme,
    GraspSupervisor,
    Observed,
    reconstruct_phase,
)
from piezo_ros.grasp.record import GraspRecord
from piezo_ros.grasp.sync import Joined, StampJoin, needs_recovery
from piezo_ros.nodes.diagnostics import ERROR, OK, WARN, DiagnosticsReporter
from piezo_ros.nodes.grasp_codes import RESULT_FIGURES, from_code, name_of, to_code
from piezo_ros.nodes.guards import finite
from piezo_ros.nodes.params import ParameterizedNode, ParamSpec
from piezo_ros.nodes.qos import SAMPLE_QOS, STATUS_QOS
from piezo_ros.nodes.run import run_node
from piezo_ros.nodes.yaml_text import reason_from
from piezo_ros.timebase import ns_to_s, s_to_ns, set_stamp, stamp_to_ns

__all__ = ["SupervisorNode", "main"]

_D = GraspParams()
# 1:1 with GraspParams fields
_GRASP = (
    ParamSpec(
        "sample_time",
        _D.sample_time,
        "sample period of the plant (2 kHz, Table 11.2)",
        "s",
        lo=1e-6,
        hi=1.0,
        read_only=True,
    ),
    ParamSpec(
        "scheme",
        _D.scheme.value,
        "grasp scheme (ch. 11)",
        choices=tuple(s.value for s in GraspScheme),
    ),
    ParamSpec(
        "contact_force",
        _D.contact_force,
        "f0: switch to contact above this force (Table 11.2)",
        "N",
        lo=1e-9,
        hi=10.0,
    ),
    ParamSpec(
        "grip_force", _D.grip_force, "f_grip: gripping force (Table 11.2)", "N", lo=1e-9, hi=10.0
    ),
    ParamSpec(
        "hold_time",
        _D.hold_time,
        "duration of the gripping force (Table 11.2); 0 = until release",
        "s",
        lo=0.0,
        hi=3600.0,
    ),
    ParamSpec(
        "approach_speed",
        _D.approach_speed,
        "v_r of the closing and opening ramps",
        "m/s",
        lo=1e-9,
        hi=0.1,
    ),
    ParamSpec(
        "abort_speed", _D.abort_speed, "opening speed after an abort", "m/s", lo=1e-9, hi=0.1
    ),
    ParamSpec("home_position", _D.home_position, "where the opening ends", "m", lo=-1e-2, hi=1e-2),
    ParamSpec(
        "max_travel",
        _D.max_travel,
        "closing this far without contact aborts",
        "m",
        lo=1e-9,
        hi=1e-1,
    ),
    ParamSpec(
        "force_limit",
        _D.force_limit,
        "safety limit: a force above it aborts to opening",
        "N",
        lo=1e-9,
        hi=10.0,
    ),
    ParamSpec(
        "force_limit_samples",
        _D.force_limit_samples,
        "consecutive samples above the limit",
        lo=1,
        hi=100000,
    ),
    ParamSpec(
        "contact_samples", _D.contact_samples, "consecutive samples with |f| >= f0", lo=1, hi=100000
    ),
    ParamSpec(
        "settle_tolerance",
        _D.settle_tolerance,
        "|f - f_grip| counted as settled",
        "N",
        lo=1e-9,
        hi=10.0,
    ),
    ParamSpec(
        "settle_time", _D.settle_time, "settled this long -> hold (switching)", "s", lo=0.0, hi=60.0
    ),
    ParamSpec(
        "home_tolerance",
        _D.home_tolerance,
        "opening ends within this of home",
        "m",
        lo=1e-12,
        hi=1e-2,
    ),
    ParamSpec(
        "home_timeout",
        _D.home_timeout,
        "or this long after the ramp reached home",
        "s",
        lo=1e-3,
        hi=600.0,
    ),
)
_SCHEMES = ("switching", "monitoring")


def parse_schedule(text: str) -> list[tuple[float, str]]:
    """``"t: scheme, t: scheme"`` -> [(t [s], scheme)], sorted by time (ConfigError if bad)."""
    out: list[tuple[float, str]] = []
    for item in filter(None, (part.strip() for part in text.split(","))):
        t_text, sep, scheme = item.partition(":")
        try:
            t = float(t_text)
        except ValueError:
            t = math.nan
        scheme = scheme.strip()
        if not sep or not (math.isfinite(t) and t >= 0.0) or scheme not in _SCHEMES:
            msg = (
                f"grasp_schedule item {item!r}: need 'time: scheme' with time >= 0 [s] and "
                f"scheme one of {', '.join(_SCHEMES)}"
            )
            raise ConfigError(msg)
        out.append((t, scheme))
    return sorted(out)


def parse_sequence(text: str) -> list[str]:
    """``"scheme, scheme"`` -> [scheme, ...] (ConfigError for an unknown scheme)."""
    out = [part.strip() for part in text.split(",") if part.strip()]
    bad = [name for name in out if name not in _SCHEMES]
    if bad:
        msg = f"grasp_sequence: unknown scheme(s) {bad}; use {', '.join(_SCHEMES)}"
        raise ConfigError(msg)
    return out


_sequence_reason = reason_from(parse_sequence)
_schedule_reason = reason_from(parse_schedule)


PARAMS = (
    *_GRASP,
    ParamSpec(
        "lead_samples", 1, "set-points are stamped up to this many samples ahead", lo=1, hi=1000
    ),
    ParamSpec(
        "relay_topic",
        "",
        "republish each joint_states sample here after its set-points are out "
        "(remap the controller's joint_states to it: the whole graph then runs in lock-step); "
        '"" = no relay',
        read_only=True,
    ),
    ParamSpec(
        "pair_timeout",
        0.0,
        "0 = step each sample with the force of the same stamp, waiting as long as it takes "
        "(a lost force message is known once a later one comes); > 0: step without it after "
        "this long (wall time; a graph that must go on when the force observer is lost)",
        "s",
        lo=0.0,
        hi=10.0,
    ),
    ParamSpec(
        "force_source",
        "force_estimate",
        "force topic used for the switching decisions",
        choices=("force_estimate", "force"),
        read_only=True,
    ),
    ParamSpec(
        "liveness_timeout",
        0.02,
        "while grasping, the plant's samples going on this far (sample time) past the newest "
        "controller_state or force stamp aborts (at least 4 samples)",
        "s",
        lo=1e-6,
        hi=3600.0,
    ),
    ParamSpec(
        "liveness_first_timeout",
        0.5,
        "the same limit for a source not heard since the supervisor started: its subscription "
        "may match after the samples' one, so the samples can run ahead of its first message "
        "(never shorter than liveness_timeout)",
        "s",
        lo=1e-6,
        hi=3600.0,
    ),
    ParamSpec(
        "feedback_rate",
        10.0,
        "Grasp action feedback rate (sample time)",
        "Hz",
        lo=0.01,
        hi=100000.0,
    ),
    ParamSpec(
        "status_rate",
        50.0,
        "grasp_status rate besides every phase change (sim time)",
        "Hz",
        lo=0.1,
        hi=100000.0,
    ),
    ParamSpec(
        "recover_window",
        0.5,
        "listen this long at start to reconstruct the phase (wall time)",
        "s",
        lo=0.0,
        hi=60.0,
        read_only=True,
    ),
    ParamSpec(
        "recover_timeout",
        15.0,
        "upper bound of the start-up listening, from the first sample heard "
        "(from start if none): recover with what was heard if the controller and the force "
        "observer "
        "have not both come by then (wall time)",
        "s",
        lo=0.0,
        hi=600.0,
        read_only=True,
    ),
    ParamSpec(
        "auto_grasp",
        "",
        'start a grasp with this scheme once running ("" = wait for the service)',
        choices=("", "switching", "monitoring"),
        read_only=True,
    ),
    ParamSpec(
        "auto_grasp_time",
        -1.0,
        "sample time [s] the auto grasp starts at (the same sample every run); < 0 = the first "
        "sample stepped",
        "s",
        lo=-1.0,
        hi=1.0e9,
        read_only=True,
    ),
    ParamSpec(
        "grasp_sequence",
        "",
        'grasps one after the other, "scheme, scheme, ...": the first starts at the first '
        "sample stepped, each next one grasp_gap after the one before came to rest (open or "
        "aborted); decided by sample time, so the same every run",
        check=_sequence_reason,
        read_only=True,
    ),
    ParamSpec(
        "grasp_gap",
        0.2,
        "rest between the grasps of grasp_sequence (sample time)",
        "s",
        lo=0.0,
        hi=3600.0,
        read_only=True,
    ),
    ParamSpec(
        "grasp_schedule",
        "",
        'grasps at sample times, "t: scheme, t: scheme" (e.g. "0.1: switching, 3.0: '
        'monitoring"): each starts at the first sample with stamp >= t',
        check=_schedule_reason,
        read_only=True,
    ),
)


_SOURCES = {"controller_state": "controller", "force": "force observer"}
_SERVICE_ACTIONS = {
    Grasp.Request.GRASP: "grasp",
    Grasp.Request.RELEASE: "release",
    Grasp.Request.ABORT: "abort",
}
_RESULT_STATES = ("succeed", "abort", "canceled")


@dataclass
class _Goal:
    """One Grasp action goal, from its acceptance to its result."""

    handle: Any
    grip_force: float
    token: object = None  # the scheduled grasp request (until it is applied)
    record: GraspRecord = field(default_factory=GraspRecord)
    started_ns: int | None = None
    active_seen: bool = False  # a sample was computed under a grasping phase
    end_ns: int | None = None  # stamp of the first sample at rest (the record's last sample)
    final_phase: GraspPhase = GraspPhase.IDLE
    finish_by_ns: int | None = None  # result then, whether or not that sample's command came
    cancelled: bool = False
    opening_reason: str = ""  # why it opened ("hold time 2.7 s elapsed", "abort: ...")
    end_event: str = ""  # how it came to rest ("home reached (grasp complete)")
    next_feedback_ns: int = 0
    outcome: tuple[str, Any] | None = None  # (goal state, GraspAction.Result) once it ended


class SupervisorNode(ParameterizedNode):
    """Adapter: joint_states -> GraspSupervisor.update -> reference + grasp_status."""

    PARAMS = PARAMS

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("supervisor_node", **kwargs)
        v = self.values()
        if v["relay_topic"]:
            self._relay: Any = self.create_publisher(JointState, v["relay_topic"], SAMPLE_QOS)

        self._pub_ref = self.watched_publisher(Reference, "reference")
        self._pub_status = self.create_publisher(GraspStatus, "grasp_status", STATUS_QOS)
        self.watched_subscription(JointState, "joint_states", self._on_joint_states)
        self.watched_subscription(WrenchStamped, v["force_source"], self._on_force)
        self.create_subscription(
            ControllerState, "controller_state", self._on_controller_state, SAMPLE_QOS
        )
        self.create_subscription(
            ForceEstimate, "force_observer_state", self._on_observer_state, SAMPLE_QOS
        )
        self.create_subscription(GraspStatus, "grasp_status", self._on_status, STATUS_QOS)
        self.create_service(Grasp, "grasp", self._on_grasp)
        self._action = ActionServer(
            self,
            GraspAction,
            "grasp",
            execute_callback=self._execute,
            goal_callback=self._on_goal,
            handle_accepted_callback=self._on_accepted,
            cancel_callback=self._on_cancel,
        )
        self._diag = DiagnosticsReporter(self, self._report)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.05, self._tick, clock=wall)
        # pair_timeout 0 (the default): nothing ever waits on the wall clock, no 200 Hz timer
        # (each event costs the executor's overhead, for as long as the run takes)
        self._flush_timer = self.create_timer(0.005, self._flush_waiting, clock=wall)
        if self._pair_timeout <= 0:
            self._flush_timer.cancel()
        p = self._sup.params
        self.get_logger().info(
            f"{p.scheme.value}: f0 {p.contact_force * 1e3:g} mN, "
            f"f_grip {p.grip_force * 1e3:g} mN, hold {p.hold_time:g} s, "
            f"v_r {p.approach_speed * 1e6:g} um/s, limit {p.force_limit * 1e3:g} mN"
        )

    # ---------------------------------------------------------------- configuration
    def _configure(self, v: Mapping[str, Any]) -> None:
        self._sup = GraspSupervisor(self._grasp_params(v))
        self._lead = v["lead_samples"]
        self._T_ns = s_to_ns(v["sample_time"])
        self._liveness_ns = s_to_ns(v["liveness_timeout"])
        self._first_liveness_ns = max(s_to_ns(v["liveness_first_timeout"]), self._liveness_ns)
        self._status_period_ns = s_to_ns(1.0 / v["status_rate"])
        self._feedback_period_ns = s_to_ns(1.0 / v["feedback_rate"])
        self._t_ns: int | None = None
        self._x = math.nan
        self._f = math.nan
        self._sensor_force = math.nan
        self._last_ref_ns = -1
        self._last_status_ns = -(10**18)
        self._last_event = ""
        self._recovering = v["recover_window"] > 0
        self._auto = v["auto_grasp"]
        self._t_start_wall = time.monotonic()
        self._first_heard: float | None = None
        self._last_sample_wall: float | None = None  # for people (diagnostics) only
        self._heard = {"joint_states": False, "controller_state": False, "force": False}
        # newest stamp of controller_state / force: liveness is decided on sample stamps
        self._stamps: dict[str, int] = {}
        self._active_from: int | None = None  # first sample stamp of the grasp under way
        self._lost: set[str] = set()
        self._obs: dict[str, Any] = {"refs": deque(maxlen=400)}
        self._ref = Reference()
        self._ref.name = ["tip"]  # the joint of joint_states (taken from the first sample)
        self._status = GraspStatus()
        # each sample steps with the force of its own stamp, whatever the arrival order
        self._join = StampJoin(("joint_states", "force"))
        self._waiting: deque[tuple[int, float]] = deque()  # (stamp, wall) joined samples wait on
        self._t_in_ns: int | None = None  # newest joint_states stamp taken
        self._first_stamp: int | None = None
        self._sample_time = v["sample_time"]
        self._pair_timeout = v["pair_timeout"]
        self._force_topic = v["force_source"]
        self._auto_at = -1.0
        if v["auto_grasp"]:
            # auto_grasp_time < 0: the first sample stepped (see _run_sample)
            self._auto_at = v["auto_grasp_time"]
        self._sequence = parse_sequence(v["grasp_sequence"])
        self._gap_ns = s_to_ns(v["grasp_gap"])
        self._rest_since: int | None = None  # stamp the supervisor came to rest at
        self._sequence_started = False
        for t, scheme in parse_schedule(v["grasp_schedule"]):
            self._sup.schedule("grasp", at=t, scheme=scheme)
        self._hold_fallback = False
        self._hold_x = 0.0
        self._hold_check: dict[str, Any] = {}
        self._relay = None
        # the phase the command of the next sample is computed under, and its set-point
        self._phase_in_effect = self._sup.phase
        self._targets: dict[int, float] = {}  # stamp -> position set-point published for it
        self._commands: deque[tuple[int, float]] = deque(maxlen=8)  # newest (stamp, command)
        self._goal: _Goal | None = None
        self._goal_busy = False  # a goal was accepted and has not sent its result yet
        self._last_rejected = ""
        self._outcomes: dict[bytes, tuple[str, Any]] = {}  # goal id -> outcome, until executed

    @staticmethod
    def _grasp_params(v: Mapping[str, Any]) -> GraspParams:
        names = {f.name for f in fields(GraspParams)} - {"source"}
        data = {s.name: v[s.name] for s in _GRASP if s.name in names}
        return GraspParams.from_mapping(data, "supervisor_node parameters")

    def _cross_check(self, values: Mapping[str, Any]) -> str | None:
        try:
            self._grasp_params(values)
        except ConfigError as exc:
            return str(exc)
        if values["liveness_timeout"] < 4 * values["sample_time"]:
            return (
                f"liveness_timeout {values['liveness_timeout']!r} s must be at least 4 samples "
                f"({4 * values['sample_time']:g} s): the newest controller_state is normally "
                "one or two samples behind"
            )
        return None

    def _apply(self, changed: set[str]) -> None:
        v = self.values()
        params = self._grasp_params(v)
        self._sup.params = params  # takes effect with the next grasp request
        self._liveness_ns = s_to_ns(v["liveness_timeout"])
        self._first_liveness_ns = max(s_to_ns(v["liveness_first_timeout"]), self._liveness_ns)
        self._status_period_ns = s_to_ns(1.0 / v["status_rate"])
        self._feedback_period_ns = s_to_ns(1.0 / v["feedback_rate"])
        self._lead = v["lead_samples"]
        self._pair_timeout = v["pair_timeout"]
        if self._pair_timeout > 0:
            self._flush_timer.reset()
        else:
            self._flush_timer.cancel()
        self.get_logger().info(
            f"parameters changed: {', '.join(sorted(changed))} (grasp parameters: next grasp)"
        )

    # ---------------------------------------------------------------- inputs
    def _on_force(self, msg: WrenchStamped) -> None:
        f = msg.wrench.force.x
        self._heard["force"] = True
        if not finite(f):
            self.get_logger().error(
                f"force {f!r} not finite; keeping {self._f!r}", throttle_duration_sec=1.0
            )
            f = self._f
        t_ns = stamp_to_ns(msg.header.stamp)
        self._stamps["force"] = max(t_ns, self._stamps.get("force", t_ns))
        if self._recovering or not self._joined():
            self._f = float(f)  # no sample waits on it: the newest force
            return
        self._take(self._join.push("force", t_ns, float(f)))

    def _on_controller_state(self, msg: ControllerState) -> None:
        self._heard["controller_state"] = True
        stamp = stamp_to_ns(msg.header.stamp)
        # controller_state answers sample k with stamp t_k
        self._stamps["controller_state"] = max(stamp, self._stamps.get("controller_state", stamp))
        self._commands.append((stamp, float(msg.command)))
        goal = self._goal
        if goal is not None and goal.started_ns is not None:
            goal.record.command(stamp, float(msg.command))
            if goal.end_ns is not None and stamp >= goal.end_ns:
                self._finish_goal(goal)
        o = self._obs
        o["algorithm"] = msg.algorithm
        o["holding"] = bool(msg.hold_requested)
        hc = self._hold_check
        if hc and not self._hold_fallback and stamp >= hc["from_ns"]:
            hc["n"] += 1
            hc["ok"] = hc["ok"] or bool(msg.hold_requested)
            if hc["n"] >= 10 and not hc["ok"]:
                self._hold_fallback = True
                self.get_logger().warning(
                    "the controller ignores hold set-points (docs/CONTRACTS.md 'Hold request'); "
                    f"holding the position measured at f_grip ({hc['x'] * 1e6:.3f} um) instead "
                    "of the command"
                )
        if msg.algorithm != "force_pid" and finite(msg.reference):
            o["refs"].append((ns_to_s(stamp), float(msg.reference)))

    def _on_observer_state(self, msg: ForceEstimate) -> None:
        self._obs["contact"] = bool(msg.contact)
        self._sensor_force = float(msg.sensor_force)
        if finite(msg.force):
            self._obs["force"] = float(msg.force)

    def _on_status(self, msg: GraspStatus) -> None:
        if self._recovering:  # only another publisher's status can arrive while we are silent
            stamp_ns = Time.from_msg(msg.header.stamp).nanoseconds  # a low-rate topic
            self._obs["status"] = (
                name_of(GraspPhase, msg.phase.id),
                name_of(GraspScheme, msg.scheme.id),
                msg.time_in_phase,
                stamp_ns,
            )

    def _joined(self) -> bool:
        """Whether samples wait for their force: the graph has a force source (not lost)."""
        if "force" in self._lost:
            return False
        return self._heard["force"] or self.count_publishers(self._force_topic) > 0

    def _take(self, joined: list[Joined]) -> None:
        """Step every sample the join released (in stamp order), each with its own force."""
        for j in joined:
            if "force" in j.values:
                self._f = j.values["force"]
            msg = j.values.get("joint_states")
            if msg is not None:  # else: the force of a sample that was rejected or lost
                self._run_sample(j.stamp_ns, msg)

    def _on_joint_states(self, msg: JointState) -> None:
        self._last_sample_wall = time.monotonic()
        if self._first_heard is None:
            self._first_heard = self._last_sample_wall
        if not self._heard["joint_states"] and len(msg.name):
            self._ref.name = [msg.name[0]]
        self._heard["joint_states"] = True
        x = msg.position[0] if len(msg.position) else math.nan
        if not finite(x):
            self.get_logger().error(
                f"joint_states position {x!r} not finite; sample skipped", throttle_duration_sec=1.0
            )
            if self._relay is not None:  # the controller holds on it; the lock-step goes on
                self._relay.publish(msg)
            return
        t_ns = stamp_to_ns(msg.header.stamp)
        if (
            self._t_in_ns is not None
            and t_ns < self._t_in_ns
            and not needs_recovery(t_ns, self._sample_time)
        ):
            self._restart_time(t_ns)
        if self._t_in_ns is not None and t_ns <= self._t_in_ns:
            self.get_logger().error(
                f"joint_states stamp {t_ns} ns not after {self._t_in_ns} ns; ignored",
                throttle_duration_sec=1.0,
            )
            if self._relay is not None:
                self._relay.publish(msg)
            return
        self._t_in_ns = t_ns
        if self._first_stamp is None:
            self._first_stamp = t_ns
            if self._recovering and not needs_recovery(t_ns, self._sample_time):
                # the graph's sample 0: a fresh start, decided by the stamp (no listening window)
                self._recovering = False
                self.get_logger().info("fresh start at sample 0: idle")
        self._check_liveness(t_ns)
        if self._recovering or not self._joined():
            self._run_sample(t_ns, msg)
            return
        if self._pair_timeout > 0:
            self._waiting.append((t_ns, time.monotonic()))
        self._take(self._join.push("joint_states", t_ns, msg))

    def _restart_time(self, t_ns: int) -> None:
        """The samples start again at the graph's sample 0 (the plant restarted, at rest): a
        new run.  A grasp under way ends (its goal aborted); the state machine starts idle and
        every stamp kept from the old run is dropped, liveness included."""
        self.get_logger().warning(
            f"sample time went back from {ns_to_s(self._t_in_ns or 0):.6f} s to "
            f"{ns_to_s(t_ns):.6f} s (the plant restarted): a new run, idle"
        )
        if self._goal is not None:
            self._goal_ended(
                self._goal, "abort", "the plant restarted (sample time went back)", None
            )
        self._sup = GraspSupervisor(self._sup.params)
        self._phase_in_effect = self._sup.phase
        self._join.reset()
        self._waiting.clear()
        self._stamps.clear()
        self._lost.clear()
        self._active_from = None
        self._targets.clear()
        self._commands.clear()
        self._t_in_ns = self._t_ns = None
        self._last_ref_ns = -1
        self._last_status_ns = -(10**18)

    def _flush_waiting(self) -> None:
        """pair_timeout > 0: a sample whose force has not come in time steps with the last one."""
        w = self._waiting
        done = self._t_ns if self._t_ns is not None else -1
        while w and w[0][0] <= done:
            w.popleft()
        if w and time.monotonic() - w[0][1] >= self._pair_timeout:
            stamp, _ = w.popleft()
            self._take(self._join.push("force", stamp, self._f))

    def _run_sample(self, t_ns: int, msg: JointState) -> None:
        """One supervisor step for sample t (force of the same stamp if it came), then the relay."""
        self._t_ns, self._x = t_ns, float(msg.position[0])
        if not self._recovering:
            if self._auto and self._sup.phase is GraspPhase.IDLE:
                at = self._auto_at if self._auto_at >= 0 else ns_to_s(t_ns)
                self._sup.schedule("grasp", at=at, scheme=self._auto)
                self.get_logger().info(f"auto grasp ({self._auto}) at t = {at:.6f} s")
                self._auto = ""
            if self._sequence:
                self._next_in_sequence(t_ns)
            self._step(t_ns)
        if self._relay is not None:
            self._relay.publish(msg)

    def _next_in_sequence(self, t_ns: int) -> None:
        """grasp_sequence: the next grasp, grasp_gap after the supervisor came to rest."""
        if not self._sup.phase.at_rest:
            self._rest_since = None
            return
        if self._rest_since is None:
            # the first grasp starts at once; later ones after the gap
            self._rest_since = t_ns - (0 if self._sequence_started else self._gap_ns)
        if t_ns - self._rest_since < self._gap_ns:
            return
        scheme = self._sequence.pop(0)
        res = self._sup.request("grasp", t=ns_to_s(t_ns), position=self._x, scheme=scheme)
        self._sequence_started = True
        self._rest_since = None
        self.get_logger().info(
            f"grasp sequence ({scheme}) at t = {ns_to_s(t_ns):.6f} s: {res.message}"
        )

    # ---------------------------------------------------------------- liveness
    def _check_liveness(self, t_in_ns: int) -> None:
        """While grasping, a source whose newest stamp the plant's samples left
        ``liveness_timeout`` behind is lost: abort.  Decided on stamps only, at the sample that
        crosses the limit; a machine stall stops the samples too and decides nothing."""
        if self._recovering or not self._sup.phase.active:
            if self._lost:
                self._lost.clear()
                self._join.reset()
            self._active_from = None
            return
        if self._active_from is None:  # a grasp just started: every source gets a full timeout
            self._active_from = t_in_ns
        for key, what in _SOURCES.items():
            behind = t_in_ns - max(self._stamps.get(key, -1), self._active_from)
            # not heard since the start (a restart mid-grasp): its subscription may still be
            # matching while the samples' one runs, so its first message gets the longer limit
            limit = self._liveness_ns if key in self._stamps else self._first_liveness_ns
            if behind >= limit and key not in self._lost:
                self._lost.add(key)
                if key == "force":
                    # samples waiting for their force step now with the last one, later ones
                    # without waiting: the abort must reach the controller
                    self._take(self._join.push("force", t_in_ns - 1, self._f))
                    self._join.reset()
                t = ns_to_s(self._t_ns) if self._t_ns is not None else ns_to_s(t_in_ns)
                self._sup.abort(
                    f"{what} lost: no {key} for {ns_to_s(behind):.4f} s of samples",
                    t=t,
                    position=self._x,
                )
                self.get_logger().error(f"[{self._sup.phase.value}] {self._sup.event}")
                self._diag.publish_now()
            elif behind < limit and key in self._lost:
                self._lost.discard(key)
                self.get_logger().info(f"{key} resumed")

    # ---------------------------------------------------------------- one sample
    def _step(self, t_ns: int) -> None:
        t = ns_to_s(t_ns)
        goal = self._goal
        if goal is not None:
            self._goal_before_step(goal, t)
        phase_k = self._phase_in_effect  # the phase the command of this sample is computed under
        target_k = self._targets.pop(t_ns, math.nan)
        for stamp in [s for s in self._targets if s < t_ns]:
            del self._targets[stamp]
        out = self._sup.update(t, self._x, self._f)
        if out.event != self._last_event:
            if out.event.startswith("abort"):
                self.get_logger().error(f"[{out.phase.value}] {out.event}")
            else:
                self.get_logger().info(f"[{out.phase.value}] {out.event}")
        if out.changed:
            self._hold_check = {}
            if out.mode is ControlMode.HOLD:
                self._hold_check = {
                    "from_ns": t_ns + 2 * self._T_ns,
                    "n": 0,
                    "ok": False,
                    "x": self._x,
                }
                self._hold_x = self._x
        # set-points for every sample from t to t + lead T not yet published (the controller uses,
        # for sample k, the newest set-point stamped <= t_k, and the next one for its r_next)
        first = max(self._last_ref_ns + self._T_ns, t_ns) if self._last_ref_ns >= 0 else t_ns
        last = t_ns + self._lead * self._T_ns
        stamp = first
        while stamp <= last:
            self._publish_reference(stamp, out.mode)
            stamp += self._T_ns
        if (
            out.changed
            or out.event != self._last_event
            or t_ns - self._last_status_ns >= self._status_period_ns
        ):
            self._publish_status(t_ns + self._lead * self._T_ns, out)
            self._last_status_ns = t_ns
        if goal is not None:
            self._goal_after_step(goal, t_ns, phase_k, target_k, out)
        if out.changed:
            self._diag.publish_now()
        self._last_event = out.event
        self._phase_in_effect = out.phase

    def _publish_reference(self, stamp_ns: int, mode: ControlMode) -> None:
        m = self._ref
        set_stamp(m.header.stamp, stamp_ns)
        target = math.nan
        force: list[float] = []
        hold: list[bool] = []
        if mode is ControlMode.POSITION:
            target = float(self._sup.position_target_at(ns_to_s(stamp_ns)))
            position = target
        elif mode is ControlMode.FORCE:
            position = self._x
            force = [float(self._sup.active_params.grip_force)]
        elif self._hold_fallback:
            position = float(self._hold_x)
        else:
            position = math.nan
            hold = [True]
        # refilled in place where the lengths stay (a setter makes a new array each time;
        # the bus copies what is published)
        if len(m.position) == 1:
            m.position[0] = position
        else:
            m.position = [position]
        if len(m.force) != len(force) or force:
            m.force = force
        if len(m.hold) != len(hold) or hold:
            m.hold = hold
        self._pub_ref.publish(m)
        self._targets[stamp_ns] = target
        self._last_ref_ns = stamp_ns

    def _publish_status(self, stamp_ns: int, out: Any) -> None:
        s = self._status
        set_stamp(s.header.stamp, stamp_ns)
        s.phase.id = to_code(out.phase)
        s.scheme.id = to_code(out.scheme)
        s.time_in_phase = float(out.time_in_phase)
        s.position_target = float(out.position_target)
        s.force_target = float(out.force_target)
        s.force = float(self._f)
        s.control_mode.id = to_code(out.mode)
        s.event = out.event
        self._pub_status.publish(s)

    # ---------------------------------------------------------------- Grasp action
    def _refusal(self) -> str | None:
        """Why no grasp can start now (None: it can)."""
        if self._recovering:
            return "still reconstructing the phase after start"
        if self._t_in_ns is None:
            return "no joint_states received yet"
        if self._goal_busy:
            return f"a grasp goal is running (phase {self._sup.phase.value})"
        if not self._sup.phase.at_rest:
            return f"a grasp is under way (phase {self._sup.phase.value})"
        return None

    def _goal_options(self, goal: Any) -> dict[str, Any]:
        """The goal as GraspSupervisor.request options (ValueError for a bad one)."""
        scheme = from_code(GraspScheme, goal.scheme.id) if goal.scheme.id else None
        options = {
            "scheme": scheme,
            "force_target": goal.grip_force,
            "hold_time": goal.hold_time,
            "approach_speed": goal.approach_speed,
        }
        probe = GraspSupervisor(self._sup.params)
        res = probe.request("grasp", t=0.0, position=0.0, **options)
        if not res.accepted:
            raise ValueError(res.message)
        return options

    def _on_goal(self, goal: Any) -> GoalResponse:
        reason = self._refusal()
        if reason is None:
            t_in = self._t_in_ns if self._t_in_ns is not None else 0
            if goal.start_time > 0 and s_to_ns(goal.start_time) <= t_in:
                reason = (
                    f"start_time {goal.start_time:.6f} s already passed "
                    f"(newest sample {ns_to_s(t_in):.6f} s)"
                )
        if reason is None:
            try:
                self._goal_options(goal)
            except ValueError as exc:
                reason = str(exc)
        if reason is not None:
            self._last_rejected = f"goal rejected: {reason}"
            self.get_logger().warning(self._last_rejected)
            self._diag.publish_now()
            return GoalResponse.REJECT
        self._goal_busy = True
        return GoalResponse.ACCEPT

    def _on_cancel(self, _handle: Any) -> CancelResponse:
        """Always accepted: the next sample releases (opens from where the tips are)."""
        return CancelResponse.ACCEPT

    def _on_accepted(self, handle: Any) -> None:
        """Schedule the grasp at its start sample.  The goal stays ACCEPTED while the samples
        drive it and is executed only to hand back its result (:meth:`_execute`): an execute
        callback awaiting the end would keep the EventsExecutor polling for the whole grasp."""
        request = handle.request
        goal = _Goal(handle, grip_force=self._sup.params.grip_force)
        try:
            options = self._goal_options(request)
        except ValueError as exc:  # parameters changed since the goal was accepted
            self._goal_ended(goal, "abort", f"grasp refused: {exc}", GraspPhase.IDLE)
            return
        if options["force_target"] > 0:
            goal.grip_force = float(options["force_target"])
        at = request.start_time if request.start_time > 0 else 0.0
        goal.token = self._sup.schedule("grasp", at=at, **options)
        self._goal = goal
        self.get_logger().info(
            f"grasp goal accepted: starts at the first sample stamped >= {at:.6f} s"
        )

    def _execute(self, handle: Any) -> Any:
        """The goal ended (see :meth:`_on_accepted`): set its state, return its result."""
        state, result = self._outcomes.pop(bytes(handle.goal_id.uuid))
        getattr(handle, state)()
        return result

    def _goal_before_step(self, goal: _Goal, t: float) -> None:
        """A cancel request releases at this sample (before the state machine steps)."""
        if goal.cancelled or not goal.handle.is_cancel_requested:
            return
        goal.cancelled = True
        if goal.started_ns is None:
            self._sup.unschedule(goal.token)
            self._goal_ended(goal, "canceled", "cancelled before the grasp started", None)
            return
        if self._sup.phase in (GraspPhase.CLOSING, GraspPhase.CONTACT, GraspPhase.HOLD):
            res = self._sup.request("release", t=t, position=self._x)
            self.get_logger().info(f"grasp goal cancelled: {res.message}")

    def _goal_after_step(
        self, goal: _Goal, t_ns: int, phase_k: GraspPhase, target_k: float, out: Any
    ) -> None:
        if goal.started_ns is None:
            if not self._started_by(goal):
                return
            goal.started_ns = t_ns
            goal.next_feedback_ns = t_ns
            for stamp, u in self._commands:
                goal.record.command(stamp, u)
        if goal.end_ns is None:
            goal.record.add(t_ns, phase_k, self._x, target_k, self._f)
            # a request between two samples changes the phase without out.changed: the event
            if out.phase is GraspPhase.OPENING and (out.changed or out.event != self._last_event):
                goal.opening_reason = out.event
            goal.active_seen = goal.active_seen or phase_k.active
            if goal.active_seen and phase_k in (GraspPhase.OPEN, GraspPhase.ABORTED):
                # the record ends with the first sample at rest; its command comes next
                goal.end_ns = t_ns
                goal.final_phase = phase_k
                goal.end_event = self._sup.event
                goal.finish_by_ns = t_ns + 2 * self._T_ns
        elif goal.finish_by_ns is not None and t_ns >= goal.finish_by_ns:
            self._finish_goal(goal)
            return
        if self._goal is goal and (out.changed or t_ns >= goal.next_feedback_ns):
            fb = GraspAction.Feedback()
            fb.phase.id = to_code(out.phase)
            fb.position = self._x
            fb.force = self._sensor_force
            fb.force_estimate = float(self._f)
            goal.handle.publish_feedback(fb)
            goal.next_feedback_ns = t_ns + self._feedback_period_ns

    def _started_by(self, goal: _Goal) -> bool:
        """Whether the goal's scheduled request was applied at this sample (a refused one, e.g.
        a grasp_schedule grasp took its place, ends the goal)."""
        res = self._sup.take_outcome(goal.token)
        if res is None:
            return False
        if not res.accepted:
            self._goal_ended(goal, "abort", res.message, self._sup.phase)
        return res.accepted

    def _finish_goal(self, goal: _Goal) -> None:
        if goal.outcome is not None:
            return
        phase = goal.final_phase
        m = goal.record.metrics(goal.grip_force)
        result = GraspAction.Result()
        result.final_phase.id = to_code(phase)
        result.start_time = ns_to_s(goal.started_ns or 0)
        result.end_time = ns_to_s(goal.end_ns or 0)
        result.position_rmse = m.position_rmse_m
        result.force_rmse = m.force_rmse_n
        result.overall_time = m.overall_time_s
        result.max_command_jump = m.max_command_jump_v
        result.max_in_phase_step = m.max_in_phase_step_v
        result.max_force = m.max_force_n
        result.hold_force_mean = m.hold_force_mean_n
        reason = "; ".join(filter(None, (goal.opening_reason, goal.end_event)))
        if goal.cancelled:
            state, reason = "canceled", f"cancelled: {reason}"
        elif phase is GraspPhase.OPEN:
            state = "succeed"
        else:
            state = "abort"
        result.success = state == "succeed"
        result.reason = reason
        self._resolve(goal, state, result)

    def _goal_ended(self, goal: _Goal, state: str, reason: str, phase: GraspPhase | None) -> None:
        """A goal that ends without a grasp (refused, or cancelled before it started)."""
        result = GraspAction.Result()
        result.success = False
        result.reason = reason
        result.final_phase.id = to_code(phase or self._sup.phase)
        for name in RESULT_FIGURES:
            setattr(result, name, math.nan)
        self._resolve(goal, state, result)

    def _resolve(self, goal: _Goal, state: str, result: Any) -> None:
        assert state in _RESULT_STATES
        if self._goal is goal:
            self._goal = None
        self._goal_busy = False
        goal.outcome = (state, result)
        self.get_logger().info(f"grasp goal {state}: {result.reason}")
        self._outcomes[bytes(goal.handle.goal_id.uuid)] = goal.outcome
        goal.handle.execute()  # -> _execute hands the result back

    # ---------------------------------------------------------------- service (alias)
    def _on_grasp(self, request: Any, response: Any) -> Any:
        action = _SERVICE_ACTIONS.get(request.action)
        if action is None:
            response.accepted = False
            response.message = f"unknown action code {request.action}: use GRASP, RELEASE, ABORT"
            return response
        reason = self._refusal() if action == "grasp" else None
        if reason is None and self._t_ns is None:
            reason = "no joint_states received yet"
        if reason is None and self._recovering:
            reason = "still reconstructing the phase after start"
        if reason is not None:
            response.accepted, response.message = False, f"refused: {reason}"
            return response
        assert self._t_ns is not None
        try:
            scheme = from_code(GraspScheme, request.scheme.id) if request.scheme.id else None
        except ValueError as exc:
            response.accepted, response.message = False, f"refused: {exc}"
            return response
        res = self._sup.request(
            action,
            t=ns_to_s(self._t_ns),
            position=self._x,
            scheme=scheme,
            force_target=request.force_target if request.force_target > 0 else None,
            hold_time=request.hold_time if request.hold_time >= 0 else None,
        )
        response.accepted, response.message = res.accepted, res.message
        self.get_logger().info(f"grasp service {action!r}: {res.message}")
        return response

    # ---------------------------------------------------------------- diagnostics
    def _report(self) -> tuple[int, str, dict[str, object]]:
        """Level and message for /diagnostics (people and aggregators; nodes use the topics)."""
        sup = self._sup
        values: dict[str, object] = {
            "phase": sup.phase.value,
            "scheme": sup.scheme.value,
            "sample_time_s": "none" if self._t_ns is None else f"{ns_to_s(self._t_ns):.6f}",
            "goal": "none" if self._goal is None else "running",
            "last_event": sup.event,
            "lost": ", ".join(sorted(self._lost)) or "none",
            "last_rejected_goal": self._last_rejected or "none",
        }
        if self._last_sample_wall is not None:
            values["wall_s_since_sample"] = f"{time.monotonic() - self._last_sample_wall:.2f}"
        if self._lost:
            what = ", ".join(_SOURCES[k] for k in sorted(self._lost))
            return ERROR, f"{what} lost: {sup.event}", values
        if self._recovering:
            return WARN, "reconstructing the phase after start", values
        if self._t_in_ns is None:
            return WARN, "no joint_states yet", values
        if sup.phase is GraspPhase.ABORTED:
            return WARN, f"last grasp aborted: {sup.event}", values
        if self._hold_fallback:
            return WARN, "controller ignores hold set-points: holding the position", values
        return OK, sup.phase.value, values

    # ---------------------------------------------------------------- start-up listening
    def _tick(self) -> None:
        """A restarted supervisor's listening window (wall time: a restart is not part of a
        reproducible run, and a listening node does not step samples)."""
        if not self._recovering:
            return
        now = time.monotonic()
        # listen at least recover_window from the first sample heard, and on until both the
        # controller (its mode) and the force observer (contact) have been heard: with the
        # relay, the controller only runs again once this node's relay is matched.
        # recover_timeout bounds the wait from the first sample heard: on a busy machine
        # discovering a restarted node's peers can take over 5 s, and deciding on the plant's
        # samples alone gave "idle" in the middle of a hold.  A graph silent that long from
        # start is a fresh start.
        window = self.get_parameter("recover_window").value
        bound = max(self.get_parameter("recover_timeout").value, window)
        first = self._first_heard
        # the observer: its state (contact) and the force topic the liveness check watches
        heard_both = (
            self._obs.get("algorithm") is not None
            and self._obs.get("contact") is not None
            and self._heard["force"]
        )
        if first is not None:
            if now - first >= window and (heard_both or now - first >= bound):
                self._recover()
        elif now - self._t_start_wall >= bound:
            self._recover()

    def _recover(self) -> None:
        self._recovering = False
        o = self._obs
        status = o.get("status")
        refs = list(o["refs"])
        slope = None
        if len(refs) >= 5:
            t, r = np.array(refs).T
            if np.ptp(t) > 0:
                slope = float(np.polyfit(t - t[0], r, 1)[0])
        age = math.inf
        if status is not None and self._t_ns is not None:
            age = max(0.0, ns_to_s(self._t_ns - status[3]))
        obs = Observed(
            status_phase=status[0] if status else None,
            status_scheme=status[1] if status else None,
            status_time_in_phase=status[2] if status else 0.0,
            status_age=age,
            controller_algorithm=o.get("algorithm"),
            controller_holding=o.get("holding"),
            reference_slope=slope,
            force=o.get("force", self._f if finite(self._f) else None),
            contact=o.get("contact"),
            position=self._x,
        )
        p = self._sup.params
        rec = reconstruct_phase(
            obs,
            contact_force=p.contact_force,
            home_position=p.home_position,
            home_tolerance=p.home_tolerance,
        )
        heard_any = any(self._heard.values())
        if not heard_any or (
            rec.phase is GraspPhase.IDLE and status is None and not o.get("algorithm")
        ):
            self.get_logger().info("fresh start: idle")
            return
        # IDLE too: restore() then holds the measured position (the reason says so); without it the
        # fresh IDLE targets home and the command jumps (test_reliability_gripper.py)
        t = ns_to_s(self._t_ns) if self._t_ns is not None else 0.0
        self._sup.restore(
            rec.phase,
            t=t,
            position=self._x if finite(self._x) else p.home_position,
            scheme=rec.scheme,
            time_in_phase=rec.time_in_phase,
            reason=rec.reason,
        )
        self.get_logger().warning(f"{rec.reason}")


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run piezo_ros supervisor_node`` (a bad parameter: one line, exit 1)."""
    return run_node(SupervisorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
