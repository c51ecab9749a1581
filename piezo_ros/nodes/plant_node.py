"""plant_node: the simulated piezo stage or gripper, and the time master of the graph.

Subscribes ``command`` (piezo_msgs/Command: volts at the amplifier input, stamped with the sample
it answers), publishes ``joint_states`` (sensor_msgs/JointState: position [m] and velocity [m/s] of
the named joint), ``applied_command`` (piezo_msgs/Command, stamped with the sample: the command the
amplifier held over the period before it [V], after the amplifier's clamp), ``force``
(geometry_msgs/WrenchStamped, only for a plant with a force sensor or contact model), ``/clock``
and ``plant_status`` (diagnostic_msgs/DiagnosticArray). In lock-step mode the plant advances one
sample per command for the sample it waits on (timing out and holding the last command, with a
warning, when none arrives; a command that answers an earlier sample only updates the held value,
so a late command never shifts the loop by a sample); in free-running mode a wall-clock timer
advances it and each command is applied through a :class:`piezo_ros.hardware.CommandPipe`: the
command answering sample j is held from tick j + ``latency_steps`` on (zero-order hold), a fixed
latency the controller is designed for (one sample by default, as a DAQ that writes at the next
tick), and the latency seen is reported in ``plant_status``.  ``lockstep_latency`` advances one
sample per command as lock-step does and applies each command through the same pipe: the
free-running loop with exactly its declared latency, whatever the load (a deterministic run of a
latency-aware controller).

A stage with several joints (``plant`` a stage file with ``joints``, physics.joints) runs one
``Plant`` per joint in the same loop: each sample advances every joint, ``joint_states`` names
them all, and ``command`` / ``applied_command`` / ``held_command`` carry ``name`` and
``joint_data`` per joint (a command naming a subset leaves the other joints' held commands
unchanged; one naming an unknown joint is rejected with a logged reason).  Joint j's sensor
noise is seeded ``seed + j``, so the N-joint loop equals the one-joint loop run per joint.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from piezo_msgs.msg import Command
from piezo_ros.errors import ConfigError
from piezo_ros.hardware import CommandPipe
from piezo_ros.nodes.diagnostics import OK, WARN, DiagnosticsReporter
from piezo_ros.nodes.guards import TopicTypeGuard, finite
from piezo_ros.nodes.joint_commands import by_name, command_message, fill_command
from piezo_ros.nodes.local_bus import has_subscribers
from piezo_ros.nodes.managed import AUTOSTART, ManagedNode
from piezo_ros.nodes.params import ParamSpec
from piezo_ros.nodes.qos import CLOCK_QOS, STATUS_QOS
from piezo_ros.nodes.ready import matches_every_reader
from piezo_ros.nodes.run import run_node
from piezo_ros.physics.joints import stage_from_name
from piezo_ros.timebase import s_to_ns, set_stamp, stamp_to_ns

__all__ = ["PlantNode", "main"]

PARAMS = (
    AUTOSTART,
    ParamSpec(
        "plant",
        "ch4_stage",
        "plant preset name (config/plant_<name>.yaml) or YAML path",
        read_only=True,
    ),
    ParamSpec(
        "mode",
        "lockstep",
        "lockstep: one sample per command; free_running: wall-clock timer; lockstep_latency: "
        "one sample per command, each applied latency_steps samples after the sample it "
        "answers (the free-running loop without its race with the wall clock)",
        choices=("lockstep", "free_running", "lockstep_latency"),
        read_only=True,
    ),
    ParamSpec(
        "rate",
        0.0,
        "sample rate, 0 = the plant description's sample time",
        "Hz",
        lo=0.0,
        hi=1.0e6,
        read_only=True,
    ),
    ParamSpec(
        "lockstep_timeout",
        0.5,
        "wall time to wait for a command before holding the last one (free-running: "
        "command silence reported after this long)",
        "s",
        lo=1.0e-4,
        hi=3600.0,
    ),
    ParamSpec(
        "latency_steps",
        1,
        "free_running, lockstep_latency: samples from the sample a command answers to the tick "
        "it is applied at "
        "(the controller's `latency_steps` must be the same)",
        lo=0,
        hi=1000,
        read_only=True,
    ),
    ParamSpec("seed", 0, "seed of the sensor noise", lo=0, hi=2**31 - 1, read_only=True),
    ParamSpec("publish_clock", True, "publish /clock (the plant is the time master)"),
    ParamSpec(
        "joint_name",
        "axis",
        "joint name in joint_states (a stage with several joints names its own)",
        read_only=True,
    ),
    ParamSpec("frame_id", "stage", "frame_id of joint_states and force headers", read_only=True),
    ParamSpec(
        "max_samples",
        0,
        "stop advancing and exit after this many samples, 0 = never",
        lo=0,
        hi=2**62,
    ),
    ParamSpec(
        "status_period",
        0.5,
        "period of plant_status (also sent on every new event)",
        "s",
        lo=0.01,
        hi=3600.0,
    ),
    ParamSpec(
        "safe_after_timeouts",
        0,
        "consecutive timeouts before safe_command replaces the held command, 0 = hold the "
        "last command",
        lo=0,
        hi=2**31 - 1,
    ),
    ParamSpec(
        "safe_command",
        0.0,
        "command applied after safe_after_timeouts timeouts",
        "V",
        lo=-1.0e4,
        hi=1.0e4,
    ),
    ParamSpec(
        "wait_for_peers",
        True,
        "lock-step: publish sample 0 only once joint_states has a subscriber and command a "
        "publisher, and the joint_states and /clock writers have matched every reader the graph "
        "shows",
    ),
    ParamSpec(
        "wait_for_nodes",
        (),
        "lock-step: node names (relative to the plant's namespace, or absolute) that must be "
        "up before sample 0, e.g. [controller_node, reference_node]",
        read_only=True,
        item=str,
    ),
    ParamSpec(
        "wait_for_topics",
        (),
        "lock-step: topics (relative or absolute) that must each have a publisher and a "
        "subscriber before sample 0, e.g. [reference]: a node being up does not mean its topics "
        "are discovered (3-5 s later on a loaded machine)",
        read_only=True,
        item=str,
    ),
    ParamSpec(
        "wait_for_publishers",
        (),
        "lock-step: topics (relative or absolute) that must have a publisher before sample 0, "
        "e.g. [recorder_node/ready]: a recorder advertises it once it records every topic it "
        "was given (its subscriptions alone are not visible to the plant)",
        read_only=True,
        item=str,
    ),
)


def _names(names: Sequence[str], namespace: str) -> list[str]:
    """Names -> absolute names (relative ones in ``namespace``)."""
    return [n if n.startswith("/") else f"{namespace}/{n}" for n in (x.strip() for x in names) if n]


class PlantNode(ManagedNode):
    """Adapter: command callback / timer -> ``Plant.step`` -> messages."""

    PARAMS = PARAMS

    def __init__(self) -> None:
        super().__init__("plant_node")
        # /diagnostics in every state (an unconfigured node says so)
        self._diagnostics = DiagnosticsReporter(self, self._diagnostic_report)
        self.start()

    def _open(self) -> None:
        """Endpoints and timers of the configured plant (closed again at cleanup)."""
        v = self.values()
        # Messages allocated once, refilled per sample.
        self._js = JointState()
        self._js.header.frame_id = self._frame_id
        self._js.name = list(self._joints)
        self._js.position = [0.0] * len(self._joints)
        self._js.velocity = [0.0] * len(self._joints)
        self._js_pos = self._js.position  # array('d'): refilled in place (saves ~5 us)
        self._js_vel = self._js.velocity
        self._applied_msg = command_message(
            self._joints
        )  # what the amplifier held before the sample
        self._wrench = WrenchStamped()
        self._wrench.header.frame_id = self._frame_id
        self._clock_msg = ClockMsg()
        self._held_msg = command_message(self._joints)

        self._pub_js = self.watched_publisher(JointState, "joint_states")
        self._pub_applied = self.watched_publisher(Command, "applied_command")
        self._pub_force = (
            self.watched_publisher(WrenchStamped, "force") if self._has_force else None
        )
        self._pub_clock = self.create_publisher(ClockMsg, "/clock", CLOCK_QOS)
        self._pub_status = self.create_publisher(DiagnosticArray, "plant_status", STATUS_QOS)
        # the command the amplifier holds, latched: a (re)started or re-activated controller
        # starts from it (no jump) without parsing diagnostics
        self._pub_held = self.create_publisher(Command, "held_command", STATUS_QOS)
        self._sub_cmd = self.watched_subscription(Command, "command", self._on_command)

        topics: dict[str, type] = {
            "command": Command,
            "joint_states": JointState,
            "applied_command": Command,
            "held_command": Command,
        }
        if self._has_force:
            topics["force"] = WrenchStamped
        self._type_guard = TopicTypeGuard(self, topics)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._status_timer = self.create_timer(
            self._status_period, self._publish_status, clock=wall
        )
        if self._lockstep:
            self._y_next: Any = None
            self._published_at = time.monotonic()
            self._supervise_timer = self.create_timer(
                min(0.005, self._timeout / 4.0), self._supervise, clock=wall
            )
        else:
            self._t0_wall = time.monotonic()
            self._free_timer = self.create_timer(self._T, self._free_tick, clock=wall)
        joints = f", joints {', '.join(self._joints)}" if self._multi else ""
        self.get_logger().info(
            f"plant {self._desc.name!r}: {self._mode}, T = {self._T * 1e6:.1f} us, "
            f"seed {v['seed']}, force {'on' if self._has_force else 'off'}{joints}"
        )

    def _activate(self) -> None:
        """Run the loop from where it stopped: lock-step steps the held command into the next
        sample at once (so the controller has a sample to answer); free-running restarts its
        wall clock at the current sample (no burst of catch-up samples)."""
        now = time.monotonic()
        self._last_command_wall = now
        if self._lockstep:
            self._published_at = now
            if self._started and not self.done:
                self.active = True  # _advance publishes
                self._advance(self._held_command())
        else:
            self._t0_wall = now - (self.k + (1 if self._started else 0)) * self._T

    def _deactivate(self) -> None:
        """Stop stepping and hold the safe command (reported at once)."""
        self._u = [self._safe_command] * len(self._joints)
        self._u_stamp_ns = s_to_ns(self.k * self._T)
        if self._piped:
            for pipe, u in zip(self._pipes, self._u, strict=True):
                pipe.push(self.k, u)
        self._event("deactivated: holding the safe command")

    # ---------------------------------------------------------------- parameters
    def _configure(self, v: Mapping[str, Any]) -> None:
        from piezo_ros.physics import Plant

        self._desc = stage_from_name(v["plant"], v["rate"], v["joint_name"])
        self._joints = self._desc.joints
        self._multi = len(self._joints) > 1
        self._T = self._desc.sample_time
        # one plant per joint, joint j seeded seed + j (the one-joint loop run per joint)
        self._plants = [Plant(d, seed=v["seed"] + j) for j, d in enumerate(self._desc.plants)]
        self._mode = v["mode"]
        self._lockstep = self._mode != "free_running"  # one sample per command
        self._piped = self._mode != "lockstep"  # commands applied through the CommandPipe
        self._copy_values(v)
        # `force` is the force-sensor reading (CONTRACTS.md): only a plant with a sensor has it
        self._has_force = self._desc.plants[0].force_sensor is not None
        if self._multi and any(d.force_sensor is not None for d in self._desc.plants):
            msg = f"stage {self._desc.name!r}: a force sensor needs a one-joint plant"
            raise ConfigError(msg)
        n = len(self._joints)

        # Counters (reported in plant_status).
        self.k = 0  # index of the sample published last
        self._u = [0.0] * n  # last valid command per joint [V]
        self._u_stamp_ns = 0  # the sample it answers (or when the plant chose it itself)
        self._u_applied = [0.0] * n
        # free-running: the declared latency, per joint
        self._pipes = [CommandPipe(v["latency_steps"]) for _ in range(n)]
        self._saturated = False
        self._sat_since_status = False  # saturated at least once since the last status
        self.saturated_samples = 0
        self.rejected_commands = 0
        self.timeouts = 0
        self.stale_commands = 0  # lock-step: commands for a sample already passed
        self.late_commands = 0  # free-running: commands answering a sample >= 2 periods old
        self.command_lag_max = 0  # free-running: largest such lag [samples]
        self._consecutive_timeouts = 0
        self.late_samples = 0
        self._last_command_wall = time.monotonic()
        self._silent = False
        self._events: list[str] = []
        self._last_event_status = -1.0
        self.done = False
        self._started = False

    def _copy_values(self, v: Mapping[str, Any]) -> None:
        """The plain settings, from the parameter values (start-up and every accepted set)."""
        self._timeout = v["lockstep_timeout"]
        self._publish_clock = v["publish_clock"]
        self._joint_name = v["joint_name"]
        self._frame_id = v["frame_id"]
        self._max_samples = v["max_samples"]
        self._status_period = v["status_period"]
        self._safe_after = v["safe_after_timeouts"]
        self._safe_command = v["safe_command"]
        self._wait_for_peers = v["wait_for_peers"]
        ns = self.get_namespace().rstrip("/")
        self._wait_for_nodes = _names(v["wait_for_nodes"], ns)
        self._wait_for_topics = _names(v["wait_for_topics"], ns)
        self._wait_for_publishers = _names(v["wait_for_publishers"], ns)

    def _apply(self, changed: set[str]) -> None:
        self._copy_values(self.values())
        if "status_period" in changed:
            self._status_timer.timer_period_ns = s_to_ns(self._status_period)

    # ---------------------------------------------------------------- inputs
    def _valid_command(self, msg: Command) -> list[float] | None:
        """The command per joint (the held one for joints it does not name), or None with
        the reason logged: not finite, an unknown joint, or a one-joint ``data`` sent to a
        stage with several joints."""
        reason = None
        u = list(self._u)
        if not self._multi and not len(msg.name):
            u[0] = msg.data
        else:
            got = by_name(self._joints, msg.name, msg.joint_data, u, what="joint_data")
            if isinstance(got, str):
                reason = got
            elif not len(msg.name):
                reason = f"no joint names (joints: {', '.join(self._joints)})"
            else:
                u = got
        if reason is None and not all([finite(x) for x in u]):
            reason = "not finite"
        if reason is not None:
            self.rejected_commands += 1
            n = self.rejected_commands
            shown = msg.data if not len(msg.name) else list(msg.joint_data)
            if n <= 10 or n % 1000 == 0:  # a flood of NaNs must not flood the log
                self.get_logger().error(
                    f"command {shown!r} rejected ({reason}); holding {self._volts(self._u)} V "
                    f"({n} rejected)"
                )
            self._event(f"rejected command {shown!r}")
            return None
        return [float(x) for x in u]

    def _volts(self, u: Sequence[float]) -> str:
        """Commands for a log line: one number per joint."""
        return ", ".join(f"{x:.6g}" for x in u)

    def _on_command(self, msg: Command) -> None:
        if not self.active:
            return  # inactive: the safe command is held
        lockstep = self._lockstep and self._started and not self.done
        which = self._which_sample(msg) if lockstep else "current"
        if not self._lockstep:
            self._note_command_lag(msg)
        if which == "ahead":
            return
        u = self._valid_command(msg)
        if u is not None:  # a rejected (NaN/inf) command is no sign of life: silence goes on
            self._u = u
            self._u_stamp_ns = stamp_to_ns(msg.header.stamp) or s_to_ns(self.k * self._T)
            if self._piped:
                t_c = stamp_to_ns(msg.header.stamp)  # unstamped: answers the newest sample
                sample = round(t_c / (self._T * 1e9)) if t_c else self.k
                for pipe, u_j in zip(self._pipes, u, strict=True):
                    pipe.push(sample, u_j)
            self._last_command_wall = time.monotonic()
            self._consecutive_timeouts = 0
            if self._silent:
                self._silent = False
                self.get_logger().info("commands resumed")
        if lockstep and which == "current":
            self._advance(self._u if u is not None else self._held_command())

    def _note_command_lag(self, msg: Command) -> None:
        """Free-running: how many samples behind the newest one the command was computed.

        Lag 0 or 1 is the normal latency (the next tick may come first); more means the
        controller works through a backlog (starved for CPU): counted and reported, since the
        command is still the newest the controller has sent, and held (zero-order hold).
        """
        t_c = stamp_to_ns(msg.header.stamp)
        if t_c == 0:
            return  # unstamped
        lag = self.k - round(t_c / (self._T * 1e9))
        if lag >= 2:
            self.late_commands += 1
            if lag > self.command_lag_max:
                self.command_lag_max = lag

    def _which_sample(self, msg: Command) -> str:
        """Lock-step: ``current`` if ``msg`` answers the sample published last (stamp t_k or 0).

        ``stale``: stamped with an earlier sample, it arrived after a timeout moved the plant on.
        Applying it to sample k would run the loop one sample late from then on (the stamp is
        what keeps plant and controller in step), so its value only becomes the held command and
        the plant waits on for the command of sample k.  ``ahead``: a stamp after t_k answers no
        sample of this plant (a controller still on a previous run): rejected.
        """
        t_c = stamp_to_ns(msg.header.stamp)
        t_k = s_to_ns(self.k * self._T)
        if t_c in (0, t_k):
            return "current"
        if t_c < t_k:
            self.stale_commands += 1
            n = self.stale_commands
            if n <= 10 or n % 1000 == 0:
                self.get_logger().warning(
                    f"command for t = {t_c * 1e-9:.6f} s arrived while waiting on sample {self.k} "
                    f"(t = {t_k * 1e-9:.6f} s): held, not applied to sample {self.k} "
                    f"({n} stale)"
                )
            return "stale"
        self.rejected_commands += 1
        self.get_logger().error(
            f"command for t = {t_c * 1e-9:.6f} s is ahead of sample {self.k} "
            f"(t = {t_k * 1e-9:.6f} s): rejected ({self.rejected_commands} rejected)",
            throttle_duration_sec=1.0,
        )
        self._event(f"rejected command ahead of sample {self.k}")
        return "ahead"

    # ---------------------------------------------------------------- lock-step
    def _peers_ready(self) -> bool:
        if self._wait_for_nodes:
            up = {f"{ns.rstrip('/')}/{name}" for name, ns in self.get_node_names_and_namespaces()}
            missing = [n for n in self._wait_for_nodes if n not in up]
            if missing:
                return False
        for topic in self._wait_for_topics:
            if not (self.count_publishers(topic) and self.count_subscribers(topic)):
                return False
        if not all(self.count_publishers(t) for t in self._wait_for_publishers):
            return False
        if not self._wait_for_peers:
            return True
        if not (self._pub_js.get_subscription_count() > 0 and self._sub_cmd.get_publisher_count()):
            return False
        # the writers' side too: a volatile writer sends only to the readers it has matched, and
        # a peer's ~/ready says that its readers matched us, not that we matched them (a
        # reference node that missed the first /clock messages started its trajectory late)
        writers = [self._pub_js, self._pub_clock] if self._publish_clock else [self._pub_js]
        return all(matches_every_reader(self, pub) for pub in writers)

    def _supervise(self) -> None:
        now = time.monotonic()
        if self.done or not self.active:
            return
        if not self._started:
            if not self._peers_ready():
                self._published_at = now
                return
            if now - self._published_at < 0.3:  # let the reverse match settle
                return
            self._started = True
            self._y_next = [plant.peek() for plant in self._plants]
            self._publish_sample(self._y_next)
            self._published_at = time.monotonic()
            return
        if now - self._published_at >= self._timeout:
            self.timeouts += 1
            self._consecutive_timeouts += 1
            u = self._held_command()
            k = self.k
            self.get_logger().warning(
                f"no command for sample {k} within {self._timeout:g} s; "
                f"holding {self._volts(u)} V (timeout {self.timeouts})"
            )
            self._advance(u)
            self._event(f"timeout at sample {k}")  # after the step: sample and timeouts agree

    def _held_command(self, held: Sequence[float] | None = None) -> list[float]:
        """The command per joint held during silence: ``held`` (default the last valid one)
        or, after safe_after_timeouts timeouts, the safe command."""
        if self._safe_after > 0 and self._consecutive_timeouts >= self._safe_after:
            return [self._safe_command] * len(self._joints)
        return list(self._u if held is None else held)

    def _advance(self, u: Sequence[float]) -> None:
        if self._piped:  # lockstep_latency: the command answering sample k - latency_steps
            u = self._held_command([pipe.apply(self.k) for pipe in self._pipes])
        outs = [plant.step(u_j) for plant, u_j in zip(self._plants, u, strict=True)]
        self._note_output(outs)
        if self._max_samples and self.k + 1 >= self._max_samples:
            self._finish()
            return
        self.k += 1
        self._y_next = [plant.peek() for plant in self._plants]
        self._publish_sample(self._y_next)
        self._published_at = time.monotonic()

    # ---------------------------------------------------------------- free-running
    def _free_tick(self) -> None:
        if self.done or not self.active:
            return
        now = time.monotonic()
        due = int((now - self._t0_wall) / self._T)  # samples 0..due are due by now
        if self._max_samples:
            due = min(due, self._max_samples - 1)
        n = due - self.k + (0 if self._started else 1)
        if n <= 0:
            return
        if n > 1:
            self.late_samples += n - 1
        silent = now - self._last_command_wall > self._timeout
        if silent:  # whole timeouts of silence, so safe_after_timeouts works here too
            self._consecutive_timeouts = int((now - self._last_command_wall) / self._timeout)
        if silent and not self._silent:
            self._silent = True
            self.timeouts += 1
            self.get_logger().warning(
                f"no command for {self._timeout:g} s; holding {self._volts(self._held_command())} V"
            )
            self._event("command timeout")
        for _ in range(n):
            if self._started:
                self.k += 1
            self._started = True
            u = [pipe.apply(self.k) for pipe in self._pipes]  # for sample k - latency_steps
            if self._silent:
                u = self._held_command(u)
            held_before = self._u_applied  # the command held over [t_k-1, t_k)
            outs = [plant.step(u_j) for plant, u_j in zip(self._plants, u, strict=True)]
            self._note_output(outs)
            self._publish_sample(outs, held_before)
        if self._max_samples and self.k + 1 >= self._max_samples:
            self._finish()

    # ---------------------------------------------------------------- outputs
    def _note_output(self, outs: Sequence[Any]) -> None:
        self._u_applied = [float(out.u_applied) for out in outs]
        sat = any([out.saturated for out in outs])
        was = self._saturated
        self._saturated = sat
        if sat:
            self.saturated_samples += 1
            self._sat_since_status = True
            if not was:
                self.get_logger().warning(
                    f"command {self._volts(self._u)} V beyond the amplifier limits; clamped to "
                    f"{self._volts(self._u_applied)} V"
                )
                self._event(f"saturated at sample {self.k}")

    def _publish_sample(
        self, outs: Sequence[Any], held_before: Sequence[float] | None = None
    ) -> None:
        """Publish sample k; ``applied_command`` carries the command held over the period
        before it (``held_before``; default the last applied one, as in lock-step, where
        sample k is published after the step that held it)."""
        t_ns = s_to_ns(self.k * self._T)
        # /clock first, so sim-time nodes see t_k before sample k; skipped while nobody
        # listens (the count is a cheap local lookup, the publish is not).
        if self._publish_clock and has_subscribers(self._pub_clock):
            set_stamp(self._clock_msg.clock, t_ns)
            self._pub_clock.publish(self._clock_msg)
        js = self._js
        set_stamp(js.header.stamp, t_ns)
        # the applied command first (a reader of both has it when the sample comes); skipped
        # while nobody listens, as /clock
        if has_subscribers(self._pub_applied):
            applied = self._applied_msg
            applied.header.stamp = js.header.stamp
            fill_command(applied, self._u_applied if held_before is None else held_before)
            self._pub_applied.publish(applied)
        for j, out in enumerate(outs):
            self._js_pos[j] = out.position
            self._js_vel[j] = out.velocity
        self._pub_js.publish(js)
        if self._pub_force is not None:
            w = self._wrench
            w.header.stamp = js.header.stamp
            # passed on as measured (a NaN reading is the force observer's to flag)
            w.wrench.force.x = float(outs[0].force)
            self._pub_force.publish(w)

    def _event(self, text: str) -> None:
        """Remember an event and publish the status now (at most every 20 ms)."""
        self._events.append(text)
        del self._events[:-5]
        now = time.monotonic()
        if now - self._last_event_status >= 0.02:
            self._last_event_status = now
            self._publish_status()
            self._diagnostics.publish_now()

    def _finish(self) -> None:
        self.done = True
        self.get_logger().info(f"max_samples = {self._max_samples} reached; stopping")
        self._publish_status()

    def status_values(self) -> dict[str, str]:
        """The figures reported in plant_status (strings, as KeyValue wants)."""
        holding = self._consecutive_timeouts > 0 or self._silent
        vals = {
            "mode": self._mode,
            "sample": str(self.k),
            "t": f"{self.k * self._T:.9f}",
            "command": ", ".join(f"{u:.9g}" for u in self._u),
            "u_applied": ", ".join(f"{u:.9g}" for u in self._u_applied),
            "saturated": str(self._saturated or self._sat_since_status).lower(),
            "saturated_samples": str(self.saturated_samples),
            "rejected_commands": str(self.rejected_commands),
            "timeouts": str(self.timeouts),
            "consecutive_timeouts": str(self._consecutive_timeouts),
            "stale_commands": str(self.stale_commands),
            "holding": str(holding).lower(),
            "late_samples": str(self.late_samples),
            "late_commands": str(self.late_commands),
            "command_lag_max": str(self.command_lag_max),
            "done": str(self.done).lower(),
            "events": "; ".join(self._events),
        }
        if self._piped:
            pipe = self._pipes[0].status()  # the same latency for every joint
            vals["command_stale"] = pipe.pop("stale_commands")  # not lock-step's stale count
            vals.update(pipe)
        return vals

    def held(self) -> tuple[list[float], int]:
        """(command held now per joint [V], stamp [ns]): the stamp is the sample the command
        answered, or the sample at which the plant chose it itself (timeouts, deactivation)."""
        u = self._held_command()
        if u != self._u:  # the safe command after safe_after_timeouts timeouts
            return u, s_to_ns(self.k * self._T)
        return u, self._u_stamp_ns

    def _publish_held(self) -> None:
        u, stamp_ns = self.held()
        set_stamp(self._held_msg.header.stamp, stamp_ns)
        fill_command(self._held_msg, u)
        self._pub_held.publish(self._held_msg)

    def _problems(self, vals: Mapping[str, str]) -> list[str]:
        problems = []
        if vals["saturated"] == "true":
            problems.append("saturated")
        if vals["holding"] == "true":
            problems.append("holding last command (timeout)")
        if self.rejected_commands:
            problems.append(f"{self.rejected_commands} commands rejected")
        return problems

    def _diagnostic_report(self) -> tuple[int, str, Mapping[str, object]]:
        """/diagnostics: the lifecycle state, and once configured the plant_status figures."""
        state = self.lifecycle_state()
        if not self.configured:
            return WARN, f"{state}: {self.last_error or 'not configured'}", {"state": state}
        vals = {"state": state, "plant": str(self._desc.name), **self.status_values()}
        problems = self._problems(vals)
        if not self.active:
            problems.insert(0, f"{state}: holding the safe command")
        return (WARN if problems else OK), (", ".join(problems) or "ok"), vals

    def _publish_status(self) -> None:
        self._publish_held()
        vals = self.status_values()
        st = DiagnosticStatus()
        st.name = f"plant_node: {self._desc.name}"
        st.hardware_id = str(self._desc.name)
        problems = self._problems(vals)
        st.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        st.message = ", ".join(problems) if problems else "ok"
        st.values = [KeyValue(key=k, value=val) for k, val in vals.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self._pub_status.publish(arr)
        self._sat_since_status = False


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run piezo_ros plant_node``."""
    try:
        return run_node(PlantNode, args)
    except ConfigError as exc:  # raised before rclpy.init (e.g. --help of a broken config)
        print(f"plant_node: {exc}")
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
