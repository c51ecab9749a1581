"""controller_node: one command per received measurement, from a pure piezo_ros.control core.

Subscribes ``reference`` (piezo_msgs/Reference: ``position`` [m]; a finite ``force`` is a
force set-point [N] and switches to force mode; ``hold`` keeps the last command), ``joint_states``
(sensor_msgs/JointState, the measured position), ``applied_command`` (until the first sample:
the command the plant holds, so a (re)started controller starts from it) and, in force mode,
``force_estimate`` (geometry_msgs/WrenchStamped).  Publishes ``command``
(piezo_msgs/Command [V], stamped with the measurement it answers) and ``controller_state``
(piezo_msgs/ControllerState), and ``~/ready`` once its sample subscriptions are matched (a
lock-step plant can wait for it before sample 0).  ``algorithm`` and
``gains`` change at run time without a command jump (the new controller starts from the last
command and measurement).  A wall-clock watchdog holds a safe command and reports when no
measurement arrives for ``watchdog_periods`` sample periods (at least
``watchdog_min_timeout``); NaN/inf and out-of-order inputs are rejected with a logged error.
``latency_steps`` designs the law for a plant that applies each command that many samples late
(a free-running plant or a DAQ: the plant's ``latency_steps``), and a divergence guard
(``guard_periods`` > 0, :mod:`piezo_ros.control.guard`) holds the safe command, reporting why,
when the commands sit on the limits or the position leaves the travel; changing
``guard_reset`` clears it.

A stage with several joints (``plant`` a stage file with ``joints``, physics.joints) runs one
controller core per joint, each designed on its joint's model, with the gains shared: each
joint reads its measurement from ``joint_states`` and its set-point from ``reference`` by name
(a Reference naming a subset of the joints leaves the others' set-points as they were; one
naming an unknown joint is rejected with a logged reason), and one ``command`` per sample
carries every joint's voltage (``name``, ``joint_data``).  The no-jump rule, hold requests, the
stuck-sensor watchdog and the divergence guard act per joint; position control only.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections import deque
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Any

from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState

from piezo_msgs.msg import Command, ControllerState, Reference
from piezo_ros.config import find_config
from piezo_ros.control import ControllerKind
from piezo_ros.errors import ConfigError, PiezoError
from piezo_ros.grasp.sync import needs_recovery
from piezo_ros.nodes.diagnostics import ERROR, OK, WARN, DiagnosticsReporter
from piezo_ros.nodes.gains import (
    gain_name,
    gain_specs,
    gains_of,
    kind_of_gain,
    old_gain_keys_reason,
)
from piezo_ros.nodes.guards import TopicTypeGuard, finite
from piezo_ros.nodes.joint_commands import by_name, command_message, fill_command
from piezo_ros.nodes.local_bus import has_subscribers
from piezo_ros.nodes.managed import AUTOSTART, ManagedNode
from piezo_ros.nodes.params import ParamSpec
from piezo_ros.nodes.qos import SAMPLE_QOS, SENSOR_QOS, STATUS_QOS
from piezo_ros.nodes.ready import advertise_ready, all_matched, matches_every_reader
from piezo_ros.nodes.run import run_node
from piezo_ros.physics.description import plant_from_name
from piezo_ros.physics.joints import stage_from_name
from piezo_ros.timebase import ns_to_s, s_to_ns, stamp_to_ns

__all__ = ["ControllerNode", "ReferenceBuffer", "main"]

# Every controller kind is a choice; a new ControllerKind member appears here unedited.
_FORCE_ALGORITHMS = tuple(k.value for k in ControllerKind if k.value.startswith("force_"))
_ALGORITHMS = tuple(k.value for k in ControllerKind if k.value not in _FORCE_ALGORITHMS)
# `feedforward` choices -> the model type of make_feedforward (and of piezo-ident hysteresis)
_FEEDFORWARD_TYPES = {
    "none": "",
    "bw": "bouc_wen",
    "mpi": "modified_pi",
    "lssvm": "lssvm_inverse",
    "lssvm_play": "lssvm_play",
    "lssvm_h": "lssvm_h",
}
# A stamp this far behind the newest one is a restart of simulated time, not a late message.
_TIME_RESET_NS = 1_000_000_000
# a (re)started controller's first sample waits this long at most (wall) for the plant's held or
# applied command (the endpoints of a new process match one by one, the samples' may be first)
_START_WAIT_S = 5.0
# a change of any of these rebuilds (and so clears) the divergence guard
_GUARD_KEYS = frozenset(
    {
        "guard_periods",
        "guard_limit_fraction",
        "guard_travel_min",
        "guard_travel_max",
        "guard_reset",
        "safe_command",
    }
)
# the state of one joint's loop; a stage with several joints keeps one set per joint and swaps
# it in for that joint's part of a sample (_each_joint), so every joint runs the one-joint code
_JOINT_ATTRS = (
    "_model",
    "_y_last",
    "_u",
    "_force_mode",
    "_needs_reseed",
    "_held",
    "_applied",
    "_pos_ctrl",
    "_force_ctrl",
    "_guard",
    "_guard_logged",
    "_refs",
    "_stuck_count",
    "_u_stuck_start",
)


PARAMS = (
    AUTOSTART,
    ParamSpec("algorithm", "pid", "position controller", choices=_ALGORITHMS),
    ParamSpec(
        "force_algorithm", "force_pid", "controller used in force mode", choices=_FORCE_ALGORITHMS
    ),
    ParamSpec(
        "config",
        "",
        "controller YAML (model + gains per algorithm, config/controller_*.yaml): its gains "
        "replace the declared defaults not given as parameters; empty = model from `plant`",
        read_only=True,
    ),
    ParamSpec(
        "plant",
        "ch4_stage",
        "plant preset or YAML path the model comes from when `config` is empty",
        read_only=True,
    ),
    ParamSpec(
        "watchdog_periods",
        100,
        "sample periods without a measurement before the watchdog holds",
        lo=1,
        hi=10**9,
    ),
    ParamSpec(
        "watchdog_min_timeout",
        0.25,
        "lower bound of the watchdog timeout (wall time; lock-step runs slower than real time)",
        "s",
        lo=1.0e-3,
        hi=3600.0,
    ),
    ParamSpec(
        "watchdog_action",
        "hold_last",
        "hold_last: keep the last command (the plant holds it); safe_command: publish safe_command",
        choices=("hold_last", "safe_command"),
    ),
    ParamSpec(
        "safe_command",
        0.0,
        "command published when the watchdog trips with watchdog_action = safe_command",
        "V",
        lo=-1.0e4,
        hi=1.0e4,
    ),
    ParamSpec(
        "stuck_samples",
        0,
        "identical consecutive measurements that count as a stuck sensor, 0 = off",
        lo=0,
        hi=10**9,
    ),
    ParamSpec(
        "sync_inputs",
        False,
        "lock-step graphs: compute sample k only once the set-point for k + 1 and (when "
        "force_estimate has a publisher) the force estimate stamped t_k have come (and, "
        "before the first sample, the plant's held or applied command), so the command never "
        "depends on arrival order; a sample still waiting is computed when the next one comes",
        read_only=True,
    ),
    ParamSpec(
        "latency_steps",
        0,
        "samples from a measurement to the tick its command is applied at (free-running: the "
        "plant's latency_steps); the law is designed with it",
        lo=0,
        hi=1000,
        read_only=True,
    ),
    ParamSpec(
        "guard_periods",
        0,
        "divergence guard window [samples]: trips when the command sits at a limit for "
        "guard_limit_fraction of it or the position stays outside the travel for all of it; "
        "0 = off",
        lo=0,
        hi=10**9,
    ),
    ParamSpec(
        "guard_limit_fraction",
        0.5,
        "share of the guard window at a command limit that counts as diverged",
        lo=1.0e-6,
        hi=1.0,
    ),
    ParamSpec(
        "guard_travel_min",
        0.0,
        "lower end of the travel the guard watches (equal ends = from the model's static range)",
        "m",
        lo=-1.0,
        hi=1.0,
    ),
    ParamSpec(
        "guard_travel_max", 0.0, "upper end of the travel the guard watches", "m", lo=-1.0, hi=1.0
    ),
    ParamSpec(
        "guard_reset",
        0,
        "change it (e.g. increment) to clear a tripped guard; control resumes bumplessly",
        lo=0,
        hi=2**62,
    ),
    ParamSpec("reference_buffer", 20000, "set-points kept for stamp matching", lo=2, hi=10**7),
    ParamSpec(
        "position_limit",
        1.0e-3,
        "position set-points with |r| above this are rejected",
        "m",
        lo=0.0,
        hi=1.0,
    ),
    ParamSpec(
        "force_limit",
        1.0,
        "force set-points with |f| above this are rejected",
        "N",
        lo=0.0,
        hi=1.0e3,
    ),
    ParamSpec(
        "feedforward",
        "none",
        "hysteresis feed-forward added to the feedback law (ch. 2-3; with algorithm ff it "
        "runs alone): bw Bouc-Wen, mpi modified Prandtl-Ishlinskii, lssvm inverse LSSVM, "
        "lssvm_play inverse LSSVM with play-operator memory (not the book's), lssvm_h LSSVM "
        "of h (3.7); its model is feedforward_file",
        choices=tuple(_FEEDFORWARD_TYPES),
    ),
    ParamSpec(
        "feedforward_file",
        "",
        "feed-forward model YAML written by `piezo-ident hysteresis` (path, or a name in "
        "config/); its type must be the one `feedforward` names",
    ),
    *gain_specs(),
)


class ReferenceBuffer:
    """Stamped set-points; for a measurement at t, the newest with stamp <= t (CONTRACTS.md)."""

    def __init__(self, maxlen: int) -> None:
        self._buf: deque[tuple[int, float, float, bool]] = deque(maxlen=maxlen)

    def __len__(self) -> int:
        return len(self._buf)

    @property
    def newest_stamp(self) -> int | None:
        return self._buf[-1][0] if self._buf else None

    def clear(self) -> None:
        """Forget every set-point (after a time reset)."""
        self._buf.clear()

    def push(self, t_ns: int, position: float, force: float, hold: bool = False) -> str | None:
        """Add a set-point (or a hold request); reason string if rejected (older than newest)."""
        if self._buf and t_ns < self._buf[-1][0]:
            return f"stamp {t_ns} ns older than the newest set-point {self._buf[-1][0]} ns"
        entry = (t_ns, position, force, hold)
        if self._buf and t_ns == self._buf[-1][0]:
            self._buf[-1] = entry
        else:
            self._buf.append(entry)
        return None

    def lookup(self, t_ns: int, period_ns: int) -> tuple[float, float, float]:
        """(position, force, next position) for time t; NaNs when empty.  Drops older entries."""
        r, f, r_next, _ = self.lookup_hold(t_ns, period_ns)
        return r, f, r_next

    def lookup_hold(self, t_ns: int, period_ns: int) -> tuple[float, float, float, bool]:
        """As :meth:`lookup`, plus whether the chosen entry is a hold request."""
        r, f, r_next, _f_next, hold = self.lookup_full(t_ns, period_ns)
        return r, f, r_next, hold

    def lookup_full(self, t_ns: int, period_ns: int) -> tuple[float, float, float, float, bool]:
        """(position, force, next position, next force, hold) for time t (the next ones: the
        set-point due one period later, for laws that look ahead, e.g. ADSMGIC's F_r)."""
        buf = self._buf
        if not buf:
            return math.nan, math.nan, math.nan, math.nan, False
        while len(buf) > 1 and buf[1][0] <= t_ns:
            buf.popleft()
        first = buf[0]
        if first[0] > t_ns:
            last = buf[-1]  # everything is in the future: newest received
            return last[1], last[2], last[1], last[2], last[3]
        nxt = buf[1] if len(buf) > 1 and buf[1][0] <= t_ns + period_ns else first
        if nxt[3]:
            nxt = first  # a hold request carries no position to look ahead to
        return first[1], first[2], nxt[1], nxt[2], first[3]


_NO_LAW = object()  # no law looked up yet (_impedance_target)


class ControllerNode(ManagedNode):
    """Adapter: measurement callback -> Controller.update -> command + state."""

    PARAMS = PARAMS
    _deferred: JointState | None  # sync_inputs: the sample waiting for inputs
    _last_meas_wall: float | None  # wall time of the last measurement (watchdog)
    _impedance_of: Any = _NO_LAW  # the law _impedance was found in
    _impedance: Any = None

    def __init__(self) -> None:
        super().__init__("controller_node")
        self._diagnostics = DiagnosticsReporter(self, self._diagnostic_report)
        self.start()

    def _open(self) -> None:
        """Endpoints and timers of the configured controller (closed again at cleanup)."""
        self._cmd = command_message(self._joints)
        self._state = ControllerState()
        self._pub_cmd = self.watched_publisher(Command, "command")
        self._pub_state = self.create_publisher(ControllerState, "controller_state", SAMPLE_QOS)
        self._sub_js = self.watched_subscription(JointState, "joint_states", self._on_measurement)
        self._sub_ref = self.watched_subscription(Reference, "reference", self._on_reference)
        self._ready_pub: Any = None  # ~/ready, once the sample subscriptions are matched
        # best effort: matches a simulated plant and a hardware driver's sensor-data publisher
        # alike (only the samples before the first one answered are wanted)
        self._sub_applied = self.create_subscription(
            Command, "applied_command", self._on_applied, SENSOR_QOS
        )
        self._sub_force = self.watched_subscription(WrenchStamped, "force_estimate", self._on_force)
        self._type_guard = TopicTypeGuard(
            self,
            {
                "command": Command,
                "joint_states": JointState,
                "reference": Reference,
                "applied_command": Command,
                "force_estimate": WrenchStamped,
                "controller_state": ControllerState,
                "held_command": Command,
            },
        )
        # held_command is latched: a (re)started or re-activated controller learns the command
        # the plant holds and starts from it, so neither gives a command jump.
        self._sub_held = self.create_subscription(
            Command, "held_command", self._on_held_command, STATUS_QOS
        )
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog_timer = self.create_timer(
            self._watchdog_period(), self._watchdog, clock=wall
        )
        v = self.values()
        for j in self._each_joint():
            joint = f"joint {self._joints[j]}: " if self._multi else ""
            self.get_logger().info(
                f"{joint}{v['algorithm']} on model {self._model.name!r}, "
                f"T = {self._T * 1e6:.1f} us, "
                f"limits [{self._model.u_min:g}, {self._model.u_max:g}] V, "
                f"watchdog {self._watchdog_timeout * 1e3:.0f} ms"
            )

    # ---------------------------------------------------------------- joints
    def _save_joint(self, j: int) -> None:
        self._joint_state[j] = {name: getattr(self, name) for name in _JOINT_ATTRS}

    def _load_joint(self, j: int) -> None:
        for name, value in self._joint_state[j].items():
            setattr(self, name, value)
        self._joint_index = j

    def _each_joint(self) -> Iterable[int]:
        """Run the loop body once per joint with that joint's state in place (one joint:
        once, nothing swapped; a tuple, not a generator: it runs several times a sample).
        Between samples joint 0's state is in place."""
        return _ONE_JOINT if not self._multi else self._joints_swapped()

    def _joints_swapped(self) -> Iterator[int]:
        """:meth:`_each_joint` of a stage with several joints."""
        self._save_joint(0)
        try:
            for j in range(len(self._joints)):
                self._load_joint(j)
                yield j
                self._save_joint(j)
        finally:
            self._load_joint(0)

    def _joint_values(self, names: Sequence[str], values: Sequence[float]) -> list[float] | str:
        """Several joints: a message's values per joint (NaN for joints it does not name), or
        why it is rejected (an unknown name, or arrays of other lengths)."""
        return by_name(self._joints, names, values, [math.nan] * len(self._joints))

    def _send_command(self, us: Sequence[float]) -> None:
        """Publish the command of every joint (the stamp of ``self._cmd`` as it is)."""
        fill_command(self._cmd, us)
        self._pub_cmd.publish(self._cmd)

    def _activate(self) -> None:
        """Resume from the command the plant holds (its latched held_command), no jump."""
        self._last_meas_wall = None  # the watchdog counts from the first measurement
        self._tripped = False
        self._deferred = None
        self._first_waiting: JointState | None = None
        for _ in self._each_joint():
            self._needs_reseed = True
            if self._held is not None:
                self._adopt_held(*self._held, on_activate=True)

    def _deactivate(self) -> None:
        """Stop answering measurements; send the safe command once, stamped with the last
        sample answered (a lock-step plant holds it without advancing)."""
        us = []
        for _ in self._each_joint():
            if self._t_last_ns is not None:
                self._u = min(max(self._safe_command, self._model.u_min), self._model.u_max)
            us.append(self._u)
            self._needs_reseed = True
        if self._t_last_ns is not None:
            self._send_command(us)
        self._diagnostics.publish_now()

    def _diagnostic_report(self) -> tuple[int, str, Mapping[str, object]]:
        """/diagnostics: lifecycle state, algorithm, mode, counters, and why it holds."""
        state = self.lifecycle_state()
        if not self.configured:
            return WARN, f"{state}: {self.last_error or 'not configured'}", {"state": state}
        values: dict[str, object] = {
            "state": state,
            "algorithm": self._force_algorithm if self._force_mode else self._algorithm,
            "mode": "force" if self._force_mode else "position",
            "command": ", ".join(f"{u:.9g}" for u in self._commands()),
            "samples": self.samples,
            "rejected_references": self.rejected_references,
            "rejected_measurements": self.rejected_measurements,
            "watchdog_trips": self.watchdog_trips,
        }
        if self._multi:
            values["joints"] = ", ".join(self._joints)
        guard = any(self._guard is not None and self._guard.tripped for _ in self._each_joint())
        if guard:
            return ERROR, "divergence guard tripped: holding the safe command", values
        if not self.active:
            return WARN, f"{state}: not controlling", values
        if self._tripped:
            return WARN, "watchdog: no measurement, holding", values
        if self._stuck_samples and any(
            self._stuck_count >= self._stuck_samples for _ in self._each_joint()
        ):
            return WARN, "measurement stuck, holding", values
        return OK, "ok", values

    def _commands(self) -> list[float]:
        """The last command of every joint [V]."""
        return [self._u for _ in self._each_joint()]

    # ---------------------------------------------------------------- configuration
    def _configure(self, v: Mapping[str, Any]) -> None:
        models, config_gains = self._load_models(v["config"], v["plant"])
        self._multi = len(self._joints) > 1
        self._model = models[0].replace(latency_steps=v["latency_steps"])
        v = self._design_gains(v, config_gains)  # shared gains, designed on joint 0's model
        self._T = float(self._model.sample_time)
        self._period_ns = round(self._T * 1e9)
        self._f_last = math.nan
        self._start_wait: float | None = None  # wall time the first sample began to wait
        self._first_waiting = None  # that sample (without sync_inputs)
        self._copy_values(v)
        self._joint_state: list[dict[str, Any]] = []
        for model in models:
            self._model = model.replace(latency_steps=v["latency_steps"])
            self._y_last = math.nan
            self._u = 0.0
            self._force_mode = False
            self._needs_reseed = False
            self._held: tuple[float, int] | None = None  # the plant's held_command (u, stamp)
            self._applied: dict[int, float] = {}  # before the first sample: applied by stamp
            self._pos_ctrl = self._build(v["algorithm"], v)
            self._force_ctrl: Any = None
            self._guard = self._make_guard(v)
            self._guard_logged = False
            self._refs = ReferenceBuffer(v["reference_buffer"])
            self._stuck_count = 0
            self._u_stuck_start = 0.0  # command when the identical readings began
            self._joint_state.append({name: getattr(self, name) for name in _JOINT_ATTRS})
        self._load_joint(0)

        self._sync = v["sync_inputs"]
        self._deferred = None  # sync_inputs: the sample waiting for inputs
        self._forces: deque[tuple[int, float]] = deque(maxlen=256)  # (stamp, force estimate)
        self._t_last_ns: int | None = None
        self._last_meas_wall = None
        self._tripped = False
        self.rejected_references = 0
        self.rejected_measurements = 0
        self.samples = 0
        self.watchdog_trips = 0

    def _load_models(self, config: str, plant: str) -> tuple[list[Any], dict[str, dict[str, Any]]]:
        """One model per joint (sets ``_joints``): the config file's for a one-joint stage,
        else designed from each joint's plant description."""
        from piezo_ros.control import ControllerModel, load_controller_config

        stage = stage_from_name(plant)
        if len(stage.joints) > 1:
            if config:
                msg = (
                    f"config {config!r}: plant {plant!r} has joints {', '.join(stage.joints)}; "
                    "a stage with several joints takes each joint's model from `plant` (leave "
                    "`config` empty, give the gains as parameters)"
                )
                raise ConfigError(msg)
            self._joints: tuple[str, ...] = stage.joints
            return [ControllerModel.from_plant(d) for d in stage.plants], {}
        self._joints = ()
        if config:
            model, gains = load_controller_config(find_config(config, what="controller config"))
            return [model], gains
        return [ControllerModel.from_plant(plant_from_name(plant))], {}

    def _check_overrides(self, names: set[str]) -> str | None:
        return old_gain_keys_reason(names, (spec.name for spec in PARAMS))

    def _design_gains(
        self, v: Mapping[str, Any], config_gains: Mapping[str, Mapping[str, Any]]
    ) -> dict[str, Any]:
        """Gains not given as parameters: the config file's, else the model's design
        (``default_params``: PID, ADSMGIC), else the declared (core) default.  They are set on
        the parameters, so ``ros2 param get`` shows what runs.  Returns the updated values."""
        from piezo_ros.control.factory import default_params

        given = self._given_parameters()
        chosen: dict[str, Any] = {}
        for kind in ControllerKind:
            designed = {**default_params(kind, self._model), **config_gains.get(kind.value, {})}
            for key, value in designed.items():
                name = gain_name(kind.value, key)
                if name in given:
                    continue
                if name not in self._specs:
                    msg = f"{kind.value} gain {key!r} (from `config`) is not a {kind.value} gain"
                    raise ConfigError(msg)
                spec = self._specs[name]
                if spec.kind is float and isinstance(value, str):
                    # YAML 1.1 reads 1.0e7 (no sign in the exponent) as a string; the cores
                    # take float(text), and so does this
                    with contextlib.suppress(ValueError):  # else the spec's check names it
                        value = float(value)
                chosen[name] = value
        self.set_values(chosen, source=v["config"] or "the model's design")
        return self.values()

    def _build(self, algorithm: str, values: Mapping[str, Any]) -> Any:
        from piezo_ros.control import make_controller

        kind = ControllerKind.parse(algorithm)
        gains: dict[str, Any] = gains_of(values, kind.value)
        if kind is not ControllerKind.FORCE_PID and values["feedforward"] != "none":
            gains["feedforward"] = self._feedforward_spec(values)
        try:
            return make_controller(kind, self._model, gains)
        except PiezoError as exc:
            msg = f"{algorithm} gains {gains!r}: {exc}"
            raise ConfigError(msg) from None
        except (TypeError, ValueError) as exc:
            msg = f"{algorithm} gains {gains!r}: {exc}"
            raise ConfigError(msg) from None

    @staticmethod
    def _feedforward_spec(values: Mapping[str, Any]) -> dict[str, Any]:
        """``{file: path}`` of the feed-forward model, checked to be of the chosen type."""
        import yaml

        choice, name = values["feedforward"], values["feedforward_file"]
        want = _FEEDFORWARD_TYPES[choice]
        if not name:
            msg = (
                f"feedforward = {choice!r} needs feedforward_file: the model YAML that "
                f"`piezo-ident hysteresis REC --model {want}` writes"
            )
            raise ConfigError(msg)
        path = find_config(name, what="feed-forward model")
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, yaml.YAMLError) as exc:
            msg = f"feedforward_file {path}: {exc}".splitlines()[0]
            raise ConfigError(msg) from None
        got = data.get("type") if isinstance(data, Mapping) else None
        if got != want:
            msg = f"feedforward_file {path}: type {got!r}, feedforward = {choice!r} needs {want!r}"
            raise ConfigError(msg)
        return {"file": str(path)}

    def _cross_check(self, values: Mapping[str, Any]) -> str | None:
        # Build every controller the proposed values could run: the current algorithm, any
        # algorithm whose gains change, and the force controller once it is configured.
        current = self.values()
        kinds = {values["algorithm"]}
        kinds |= {
            k
            for name, val in values.items()
            if (k := kind_of_gain(name)) is not None and val != current.get(name)
        }
        try:
            for _ in self._each_joint():
                joint_kinds = set(kinds)
                if self._force_ctrl is not None:
                    joint_kinds.add(values["force_algorithm"])
                for kind in sorted(joint_kinds):
                    self._build(kind, values)
                self._make_guard(values)
        except ConfigError as exc:
            return str(exc)
        return None

    def _watchdog_period(self) -> float:
        return max(self._watchdog_timeout / 4.0, 1e-3)

    def _make_guard(self, v: Mapping[str, Any]) -> Any:
        """The divergence guard of the parameters (None when guard_periods = 0)."""
        from piezo_ros.control.guard import DivergenceGuard, GuardParams

        if v["guard_periods"] <= 0:
            return None
        kw = {
            "periods": v["guard_periods"],
            "limit_fraction": v["guard_limit_fraction"],
            "safe_command": min(max(v["safe_command"], self._model.u_min), self._model.u_max),
        }
        lo, hi = v["guard_travel_min"], v["guard_travel_max"]
        if lo == hi:
            return DivergenceGuard(GuardParams.for_model(self._model, **kw))
        return DivergenceGuard(GuardParams.from_model(self._model, lo, hi, **kw))

    def _copy_values(self, v: Mapping[str, Any]) -> None:
        """The plain settings, from the parameter values (start-up and every accepted set)."""
        self._watchdog_timeout = max(v["watchdog_periods"] * self._T, v["watchdog_min_timeout"])
        self._watchdog_action = v["watchdog_action"]
        self._safe_command = v["safe_command"]
        self._stuck_samples = v["stuck_samples"]
        self._algorithm = v["algorithm"]
        self._position_limit = v["position_limit"]
        self._force_limit = v["force_limit"]
        self._force_algorithm = v["force_algorithm"]

    def _apply(self, changed: set[str]) -> None:
        v = self.values()
        self._copy_values(v)
        self._watchdog_timer.timer_period_ns = s_to_ns(self._watchdog_period())
        for _ in self._each_joint():
            self._apply_joint(changed, v)

    def _apply_joint(self, changed: set[str], v: Mapping[str, Any]) -> None:
        """A parameter change in one joint's loop: guard, controllers (no jump)."""
        if changed & _GUARD_KEYS:
            tripped = self._guard is not None and self._guard.tripped
            self._guard = self._make_guard(v)  # new limits or a reset: cleared
            if tripped:
                self._needs_reseed = True  # resume from the safe command without a jump
                self.get_logger().info("divergence guard cleared; control resumes")
        kinds = {kind_of_gain(name) for name in changed}
        if changed & {"algorithm", "feedforward", "feedforward_file"} or v["algorithm"] in kinds:
            self._pos_ctrl = self._swap(self._build(v["algorithm"], v), self._y_last)
            self.get_logger().info(
                f"now {v['algorithm']} ({gains_of(v, v['algorithm'])}), continuing from "
                f"{self._u:.6g} V"
            )
        if ("force_algorithm" in changed or v["force_algorithm"] in kinds) and (
            self._force_ctrl is not None
        ):
            self._force_ctrl = self._swap(self._build(v["force_algorithm"], v), self._f_last)

    def _swap(self, ctrl: Any, y: float) -> Any:
        """Seed a new controller from the last measurement and command: no jump.

        Without a finite measurement the seeding waits for the next one (``_needs_reseed``).
        """
        if math.isfinite(y):
            ctrl.reset(y, self._u)
        else:
            self._needs_reseed = True
        return ctrl

    # ---------------------------------------------------------------- inputs
    def _on_reference(self, msg: Reference) -> None:
        if self._multi:
            self._on_joint_reference(msg)
            return
        pos = msg.position[0] if len(msg.position) else math.nan
        force = msg.force[0] if len(msg.force) else math.nan
        hold = bool(len(msg.hold) and msg.hold[0])
        if self._push_reference(stamp_to_ns(msg.header.stamp), pos, force, hold):
            self._try_deferred()

    def _on_joint_reference(self, msg: Reference) -> None:
        """Several joints: each named joint's set-point into its buffer; the joints the
        message does not name keep theirs (their buffers are not touched)."""
        n = len(msg.name)
        reason = None
        columns = {}
        for field in ("position", "force", "hold"):
            values = [float(x) for x in getattr(msg, field)]
            if len(values) not in (0, n):
                reason = f"{n} names, {len(values)} {field} values"
                break
            got = self._joint_values(msg.name, values or [math.nan] * n)
            if isinstance(got, str):
                reason = got
                break
            columns[field] = got
        if reason is None and not n:
            reason = f"no joint names (joints: {', '.join(self._joints)})"
        if reason is None and any(finite(f) for f in columns["force"]):
            reason = "force set-points need a one-joint stage (position control only)"
        if reason is not None:
            self.rejected_references += 1
            self.get_logger().error(
                f"reference rejected: {reason} ({self.rejected_references} rejected)",
                throttle_duration_sec=1.0,
            )
            return
        named = set(msg.name)
        t_ns = stamp_to_ns(msg.header.stamp)
        pushed = False
        for j in self._each_joint():
            if self._joints[j] in named:
                hold = columns["hold"][j] == 1.0
                pushed |= self._push_reference(t_ns, columns["position"][j], math.nan, hold)
        if pushed:
            self._try_deferred()

    def _push_reference(self, t_ns: int, pos: float, force: float, hold: bool) -> bool:
        """Check one joint's set-point (or hold request) and store it; the reason is logged
        when rejected.  True when a set-point was stored or came out of order (a sample
        waiting on inputs may go on)."""
        joint = f" for joint {self._joints[self._joint_index]}" if self._multi else ""
        if hold:
            # CONTRACTS.md hold request: keep the last command from this stamp on.
            reason = self._refs.push(t_ns, math.nan, math.nan, hold=True)
            if reason is not None:
                self.rejected_references += 1
                self.get_logger().error(
                    f"hold request{joint} rejected: out of order, {reason}",
                    throttle_duration_sec=1.0,
                )
            return False
        pos_ok, force_ok = finite(pos), finite(force)
        if not pos_ok and not force_ok:
            self.rejected_references += 1
            self.get_logger().error(
                f"reference{joint} rejected: position {pos!r} not finite (set-point ignored, "
                f"{self.rejected_references} rejected)",
                throttle_duration_sec=1.0,
            )
            return False
        if (pos_ok and abs(pos) > self._position_limit) or (
            force_ok and abs(force) > self._force_limit
        ):
            self.rejected_references += 1
            self.get_logger().error(
                f"reference{joint} rejected: position {pos!r} m / force {force!r} N beyond the "
                f"limits {self._position_limit:g} m / {self._force_limit:g} N",
                throttle_duration_sec=1.0,
            )
            return False
        reason = self._refs.push(t_ns, float(pos), float(force) if force_ok else math.nan)
        if reason is not None:
            self.rejected_references += 1
            self.get_logger().error(
                f"reference{joint} rejected: out of order, {reason}", throttle_duration_sec=1.0
            )
        return True

    def _plant_commands(self, msg: Command) -> list[float] | None:
        """A plant's command message (applied or held) per joint, None when unusable."""
        if not self._multi:
            return [float(msg.data)] if finite(msg.data) else None
        got = self._joint_values(msg.name, list(msg.joint_data))
        if isinstance(got, str) or not all(finite(u) for u in got):
            return None
        return got

    def _on_applied(self, msg: Command) -> None:
        """Before the first sample: remember what the plant applied (a few stamps)."""
        if self.samples:
            return
        us = self._plant_commands(msg)
        if us is None:
            return
        for j in self._each_joint():
            self._applied[stamp_to_ns(msg.header.stamp)] = us[j]
            while len(self._applied) > 8:
                del self._applied[next(iter(self._applied))]
        self._try_deferred()
        self._answer_first_waiting()

    def _adopt_held_command(self, t_ns: int) -> None:
        """First measurement: start from the command the plant applied before it
        (applied_command of its stamp; else the latched held_command already adopted)."""
        u = self._applied.get(t_ns, math.nan)
        self._applied.clear()
        if finite(u) and self.samples == 0:
            if u != self._u:
                self.get_logger().info(f"plant holds {u:.6g} V: starting from it")
            self._u = float(u)
            source = "applied_command"
        elif self._held is not None and self._held[0] == self._u:
            source = "held_command"
        else:
            source = "this node's own; the plant's is unknown"
        joint = f"joint {self._joints[self._joint_index]}: " if self._multi else ""
        self.get_logger().info(
            f"{joint}first sample t = {ns_to_s(t_ns):.6f} s: starting from {self._u:.6g} V "
            f"({source})"
        )

    def _on_held_command(self, msg: Command) -> None:
        us = self._plant_commands(msg)
        if us is None:
            return
        for j in self._each_joint():
            self._held = (us[j], stamp_to_ns(msg.header.stamp))
            if self.active and not self.samples:
                self._adopt_held(*self._held)  # a (re)started controller: before its first sample
        if self.active and not self.samples:
            self._try_deferred()
            self._answer_first_waiting()

    def _adopt_held(self, u: float, t_ns: int, on_activate: bool = False) -> None:
        """Start from the plant's held command when it is news: before the first sample, or
        on re-activation when the plant chose it at or after the last sample answered (our
        own safe command, or the plant's after its timeouts).  An older one is a command of
        ours in flight.  While running, the controller's own command history rules (a
        watchdog resume continues from what the controller last sent)."""
        if self.samples and (self._t_last_ns is None or t_ns < self._t_last_ns):
            return
        if u == self._u:
            return
        self.get_logger().info(f"plant holds {u:.6g} V: starting from it")
        self._u = u
        if self.samples or on_activate:
            self._needs_reseed = True

    def _on_force(self, msg: WrenchStamped) -> None:
        f = msg.wrench.force.x
        self._f_last = float(f) if finite(f) else math.nan
        if self._sync:
            self._forces.append((stamp_to_ns(msg.header.stamp), self._f_last))
            self._try_deferred()

    def _force_at(self, t_ns: int) -> float:
        """sync_inputs: the force estimate stamped t (else the newest before it)."""
        for stamp, f in reversed(self._forces):
            if stamp <= t_ns:
                return f
        return self._f_last

    def _inputs_ready(self, t_ns: int) -> bool:
        if not self.samples and self._awaits_plant_command_at(t_ns):
            # a (re)started controller's samples may come from another node (the supervisor's
            # relay) whose endpoints matched first: wait until the plant's held or applied
            # command is known, so the first command starts from it (no jump)
            return False
        if self._multi:
            stamps = [s for _ in self._each_joint() if (s := self._refs.newest_stamp) is not None]
            newest = max(stamps) if stamps else None  # a set-point for any of the joints
        else:
            newest = self._refs.newest_stamp
        if newest is None or newest < t_ns + self._period_ns:
            return False  # r_next still in flight
        if not self._forces and not self._sub_force.get_publisher_count():
            return True  # no force estimate in the graph: position control only
        return bool(self._forces) and self._forces[-1][0] >= t_ns

    def _try_deferred(self) -> None:
        m = self._deferred
        if m is not None and self._inputs_ready(stamp_to_ns(m.header.stamp)):
            self._deferred = None
            self._handle_measurement(m)

    def _on_measurement(self, msg: JointState) -> None:
        if not self.active:
            return  # inactive: the plant holds the safe command
        if not self._sync:
            if not self.samples and self._awaits_plant_command(msg):
                self._first_waiting = msg  # answered once the command is known (or not at all)
                return
            self._first_waiting = None
            self._handle_measurement(msg)
            return
        prev, self._deferred = self._deferred, None
        if prev is not None and (self.samples or not self._awaits_plant_command(prev)):
            self._handle_measurement(prev)  # its inputs never came: computed with what is here
        # else the plant moved on from a first sample whose command it never got: this one
        # replaces it (answering it would start from this node's own command, a jump)
        self._deferred = msg
        self._try_deferred()

    def _awaits_plant_command(self, msg: JointState) -> bool:
        """:meth:`_awaits_plant_command_at` the sample ``msg``."""
        return self._awaits_plant_command_at(stamp_to_ns(msg.header.stamp))

    def _awaits_plant_command_at(self, t_ns: int) -> bool:
        """Before the first sample of a controller that joins a running plant (the sample is not
        the graph's sample 0): whether it must wait for the plant's held or applied command, so
        the first command starts from it (both modes; a newer sample replaces a waiting one).
        While the graph has a publisher of either, it waits for as long as that takes: the
        latched held_command comes once matched, so the no-jump start does not depend on
        timing.  A plant that publishes neither (a bare hardware driver): start from this
        node's own command after _START_WAIT_S.  At sample 0 the plant has applied nothing yet:
        no wait."""
        if self._held is not None or t_ns in self._applied or not needs_recovery(t_ns, self._T):
            return False
        if self._plant_publishes_command():
            return True
        now = time.monotonic()
        if self._start_wait is None:
            self._start_wait = now
        if now - self._start_wait < _START_WAIT_S:
            return True
        if self._start_wait > 0:
            self._start_wait = -1.0  # warned once
            self.get_logger().warning(
                f"no held_command or applied_command from the plant in {_START_WAIT_S:g} s: "
                f"starting from {self._u:g} V"
            )
        return False

    def _plant_publishes_command(self) -> bool:
        """The graph has a publisher of held_command or applied_command (a plant that says what
        it holds)."""
        return any(
            self.count_publishers(sub.topic_name) for sub in (self._sub_held, self._sub_applied)
        )

    def _answer_first_waiting(self) -> None:
        """The plant's command came: answer the first sample that waited for it."""
        m = self._first_waiting
        if m is not None and self.active and not self._awaits_plant_command(m):
            self._first_waiting = None
            self._handle_measurement(m)

    def _handle_measurement(self, msg: JointState) -> None:
        now = time.monotonic()
        t_ns = stamp_to_ns(msg.header.stamp)
        if self._t_last_ns is not None and t_ns < self._t_last_ns - _TIME_RESET_NS:
            # far back in time: the plant was restarted (sim time from 0), not a late sample
            self.get_logger().warning(
                f"measurement time jumped back {ns_to_s(self._t_last_ns - t_ns):.3f} s: plant "
                "restarted; clearing set-points and continuing from the last command"
            )
            for _ in self._each_joint():
                self._refs.clear()
                self._needs_reseed = True
            self._t_last_ns = None
        if self._t_last_ns is not None and t_ns <= self._t_last_ns:
            self.rejected_measurements += 1
            self.get_logger().error(
                f"measurement stamp {t_ns} ns not after the previous {self._t_last_ns} ns; ignored",
                throttle_duration_sec=1.0,
            )
            return
        self._t_last_ns = t_ns
        self._last_meas_wall = now
        ys = self._positions(msg)
        if self._sync:
            self._f_last = self._force_at(t_ns)
        tripped = self._tripped
        if tripped:
            self._tripped = False
            self.get_logger().info("measurements resumed; control continues from the last command")
        results = [self._joint_sample(ys[j], t_ns, tripped) for j in self._each_joint()]
        self.samples += 1
        self._cmd.header.stamp = msg.header.stamp  # the sample this command answers
        self._send_command([r[2] for r in results])
        for j, (ref, meas, u, out, stuck, status, requested) in enumerate(results):
            joint = self._joints[j] if self._multi else ""
            self._publish_state(
                msg.header.stamp, ref, meas, u, out, stuck, status, requested, joint
            )

    def _positions(self, msg: JointState) -> list[float]:
        """The measured position of every joint (NaN for one the message lacks or that is not
        finite): index 0 for a one-joint stage, by name for several joints."""
        if not self._multi:
            y = msg.position[0] if len(msg.position) else math.nan
            return [float(y) if finite(y) else math.nan]
        index = {name: i for i, name in enumerate(msg.name)}
        ys = []
        for joint in self._joints:
            i = index.get(joint)
            y = msg.position[i] if i is not None and i < len(msg.position) else math.nan
            ys.append(float(y) if finite(y) else math.nan)
        return ys

    def _joint_sample(self, y: float, t_ns: int, tripped: bool) -> tuple[Any, ...]:
        """One joint's command for sample t (its state in place): (reference, measurement,
        command, core output, holding, status, hold requested)."""
        if tripped:
            if not (self._sync and self._watchdog_action == "hold_last"):
                # lock-step with hold_last: nothing was sent meanwhile, the law goes on as it was
                self._reseed_active(y)
        elif (self.samples == 0 or self._needs_reseed) and math.isfinite(y):
            if self.samples == 0:
                self._adopt_held_command(t_ns)
            self._reseed_active(y)  # bumpless start from the plant's held command
        stuck = self._update_stuck(y)
        r, f_ref, r_next, f_next, hold = self._refs.lookup_full(t_ns, self._period_ns)
        # an impedance law (ADSMGIC, ch. 10) takes the force beside the position as its F_r
        impedance = self._impedance_target() if math.isfinite(r) else None
        if not hold:
            self._select_mode(math.nan if impedance is not None else f_ref)
        if self._force_mode:
            ctrl, meas, ref, ref_next = self._force_ctrl, self._f_last, f_ref, f_ref
        else:
            ctrl, meas, ref, ref_next = self._pos_ctrl, y, r, r_next
            if impedance is not None and math.isfinite(f_ref):
                impedance.set_force_reference(f_ref, f_next if math.isfinite(f_next) else f_ref)
        requested = hold and not stuck
        if requested:
            # NaN set-point: the core holds u_last and keeps its histories on the measurement,
            # so the next real set-point resumes without a jump.
            out = ctrl.update(math.nan, meas)
            u = self._u
            status = "hold requested"
        elif stuck:
            out = None
            # hold the command from before the reading froze: the law acted on a frozen value for
            # stuck_samples samples meanwhile (a PID winds up; test_reliability_stage.py)
            u = self._u_stuck_start if self._watchdog_action == "hold_last" else self._safe_command
            status = f"watchdog: measurement stuck for {self._stuck_count} samples"
        else:
            out = ctrl.update(ref, meas, ref_next)
            u = self._u if out.holding else float(out.u)  # a hold repeats what was sent
            status = out.status
            if out.holding and not math.isfinite(meas):
                what = "force estimate" if self._force_mode else "measurement"
                self.get_logger().error(
                    f"{what} {meas!r} not finite; holding {u:.6g} V", throttle_duration_sec=1.0
                )
            elif out.holding and len(self._refs) == 0:
                status = "hold: no reference yet"
        if self._guard is not None:
            # named by the plant's sample index (from the stamp), not this node's count: a
            # controller that joined a running plant or skipped samples names the same sample
            dec = self._guard.check(round(t_ns / self._period_ns), u, y)
            if dec.tripped:
                u, status, stuck, out = dec.u, dec.reason, True, None  # state: holding, why
                requested = False
                if not self._guard_logged:
                    self._guard_logged = True
                    self.get_logger().error(dec.reason)
            else:
                self._guard_logged = False
        if ctrl is not None and u != ctrl.u_last:
            self._needs_reseed = True  # the core resumes from what was really sent
        self._y_last = y
        self._u = u
        return ref, meas, u, out, stuck, status, requested

    def _impedance_target(self) -> Any:
        """:func:`_force_reference_target` of the position law, looked up once per law object
        (the walk probes the wrappers' attributes: it ran every sample)."""
        ctrl = self._pos_ctrl
        if self._impedance_of is not ctrl:
            self._impedance_of = ctrl
            self._impedance = _force_reference_target(ctrl)
        return self._impedance

    def _update_stuck(self, y: float) -> bool:
        if self._stuck_samples <= 0:
            return False
        if math.isfinite(y) and y == self._y_last:
            if self._stuck_count == 0:
                self._u_stuck_start = self._u
            self._stuck_count += 1
        else:
            if self._stuck_count >= self._stuck_samples:
                self.get_logger().info("measurement changes again; control resumes")
                self._reseed_active(y)
            self._stuck_count = 0
        if self._stuck_count == self._stuck_samples:
            self.get_logger().error(
                f"measurement stuck at {y:.9g} m for {self._stuck_count} samples; holding"
            )
        return self._stuck_count >= self._stuck_samples

    def _select_mode(self, f_ref: float) -> None:
        want_force = math.isfinite(f_ref)
        if want_force == self._force_mode:
            return
        v = self.values()
        if want_force:
            if self._force_ctrl is None:
                try:
                    self._force_ctrl = self._build(v["force_algorithm"], v)
                except ConfigError as exc:
                    self.get_logger().error(
                        f"force set-point ignored: {exc}", throttle_duration_sec=1.0
                    )
                    return
            self._force_ctrl = self._swap(self._force_ctrl, self._f_last)
            self.get_logger().info("force set-point received: force mode")
        else:
            self._pos_ctrl = self._swap(self._pos_ctrl, self._y_last)
            self.get_logger().info("position set-point received: position mode")
        self._force_mode = want_force

    def _reseed_active(self, y: float) -> None:
        self._needs_reseed = False
        if self._force_mode and self._force_ctrl is not None:
            self._swap(self._force_ctrl, self._f_last)
        else:
            self._swap(self._pos_ctrl, y)

    def _hold_command(self) -> float:
        if self._watchdog_action == "safe_command":
            return self._safe_command
        return self._u

    # ---------------------------------------------------------------- watchdog
    def _advertise_ready(self) -> None:
        """``~/ready`` once active with joint_states, reference and (when it has a publisher)
        force_estimate matched, and command and controller_state matched to every reader the
        graph shows.  A reliable volatile writer drops what it sends before it has matched a
        reader, and in lock-step a lost sample stalls the loop until the plant's timeout: a
        plant that waits for this topic (``wait_for_publishers``) publishes sample 0 only once
        this node can receive it, also when it comes through another node (the supervisor's
        relay), which the plant's own matches do not show, and a recorder gets its answer (a
        reader that has matched its writers, as the recorder's ``~/ready`` says, may not yet be
        matched by them)."""
        if self._ready_pub is not None or not self.active:
            return
        subs = [self._sub_js, self._sub_ref]
        if self.count_publishers(self._sub_force.topic_name):
            subs.append(self._sub_force)
        if all_matched(subs) and all(
            matches_every_reader(self, pub) for pub in (self._pub_cmd, self._pub_state)
        ):
            self._ready_pub = advertise_ready(self, "samples")

    def _watchdog(self) -> None:
        """No measurement for the watchdog time (wall): hold, and report it once.  The report
        answers no sample: it carries the stamp of the last sample answered (the newest this
        node knows), marked by ``holding`` and its status ``watchdog: no measurement ...``, so a
        reader keyed on stamps tells it from that sample's answer (in lock-step it means the
        loop stalled or lost a message; the plant holds the command meanwhile)."""
        self._advertise_ready()
        if self._last_meas_wall is None or self._tripped or not self.active:
            return
        silent = time.monotonic() - self._last_meas_wall
        if silent < self._watchdog_timeout:
            return
        self._tripped = True
        self.watchdog_trips += 1
        status = f"watchdog: no measurement for {silent:.3f} s"
        held = [self._hold_command() for _ in self._each_joint()]
        self.get_logger().warning(f"{status}; holding {', '.join(f'{u:.6g}' for u in held)} V")
        changed = False
        for j in self._each_joint():
            if self._watchdog_action == "safe_command" and held[j] != self._u:
                self._u = held[j]
                changed = True
        if changed:
            # hold_last publishes nothing: the plant already holds it.  This one keeps the
            # stamp of the last sample answered, so a lock-step plant holds it without advancing.
            self._send_command(self._commands())
        stamp = self._state.header.stamp
        for j in self._each_joint():
            joint = self._joints[j] if self._multi else ""
            self._publish_state(
                stamp, math.nan, self._y_last, self._u, None, True, status, joint=joint
            )

    # ---------------------------------------------------------------- outputs
    def _publish_state(
        self,
        stamp: Any,
        ref: float,
        meas: float,
        u: float,
        out: Any,
        holding: bool,
        status: str,
        hold_requested: bool = False,
        joint: str = "",
    ) -> None:
        if not has_subscribers(self._pub_state):
            return  # nobody listens: skip the fill and the heaviest publish
        s = self._state
        s.header.stamp = stamp
        s.algorithm = self._force_algorithm if self._force_mode else self._algorithm
        s.reference = float(ref)
        s.measurement = float(meas)
        s.command = float(u)
        if out is not None:
            s.error = float(out.error)
            s.sliding_variable = float(out.sliding_variable)
            s.equivalent_control = float(out.equivalent)
            s.switching_control = float(out.switching)
            s.disturbance_estimate = float(out.disturbance)
            s.saturated = bool(out.saturated)
            s.holding = bool(out.holding)
        else:
            s.error = float(meas - ref) if math.isfinite(meas - ref) else math.nan
            s.saturated = False
            s.holding = holding
        s.hold_requested = hold_requested  # typed: the supervisor checks its hold took effect
        s.status = status
        s.joint = joint
        self._pub_state.publish(s)


_ONE_JOINT = (0,)  # _each_joint of a one-joint stage


def _force_reference_target(ctrl: Any) -> Any:
    """The law inside ``ctrl`` (behind a predictor or beside a feed-forward) that takes a
    planned force (ADSMGIC's ``set_force_reference``), or None."""
    seen = 0
    while ctrl is not None and seen < 4:
        if hasattr(ctrl, "set_force_reference"):
            return ctrl
        ctrl = getattr(ctrl, "inner", None) or getattr(ctrl, "fb", None)
        seen += 1
    return None


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run piezo_ros controller_node``."""
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
