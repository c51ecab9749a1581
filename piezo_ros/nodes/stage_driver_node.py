"""stage_driver_node: a stage behind a StageIO (hardware or LoopbackIO) on the plant's topics.

Where a lab's amplifier and sensors replace the simulated plant: the same topics and types as
plant_node (``joint_states``, ``applied_command``, ``force`` with a force sensor, ``command``
subscribed, ``plant_status``), in the hardware's time base (docs/hardware.md): every sample is
stamped with the system time ``StageIO.read`` took it at, no ``/clock`` (nodes run with
``use_sim_time: false``), samples published with the sensor-data QoS profile (best effort) unless
``sensor_qos`` is false.  An I/O thread runs the converter loop: ``read()`` (blocks until the
tick), publish, then write the command the :class:`~piezo_ros.hardware.CommandPipe` holds for
the next period: the one answering sample k - ``latency_steps`` (the controller's
``latency_steps`` must be the same).  Every write goes through
:class:`~piezo_ros.hardware.GuardedIO` (voltage range, slew rate, travel; a travel violation
latches the safe voltage).  ``io``: ``loopback`` (a physics preset in real time,
:class:`~piezo_ros.hardware.LoopbackIO`) or ``package.module:factory``, a callable with no
arguments that returns a StageIO (a DAQ or vendor-SDK driver, e.g. from DAQStageTemplate).
"""

from __future__ import annotations

import importlib
import math
import threading
from collections import deque
from collections.abc import Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState

from piezo_msgs.msg import Command
from piezo_ros.errors import ConfigError
from piezo_ros.hardware import CommandPipe, GuardedIO, LoopbackIO, SafetyLimits, StageIO
from piezo_ros.nodes.guards import finite
from piezo_ros.nodes.params import ParameterizedNode, ParamSpec
from piezo_ros.nodes.qos import SAMPLE_QOS, SENSOR_QOS, STATUS_QOS
from piezo_ros.nodes.run import run_node
from piezo_ros.physics.description import plant_from_name
from piezo_ros.timebase import set_stamp, stamp_to_ns

__all__ = ["StageDriverNode", "main", "make_io"]

_STAMPS_KEPT = 4096  # sample stamps remembered to key commands by the sample they answer

PARAMS = (
    ParamSpec("io", "loopback", "loopback (a physics preset in real time) or "
              "package.module:factory returning a StageIO", read_only=True),
    ParamSpec("plant", "ch4_stage", "loopback: plant preset name or YAML path", read_only=True),
    ParamSpec("rate", 0.0, "loopback: sample rate, 0 = the preset's sample time", "Hz",
              lo=0.0, hi=1.0e6, read_only=True),
    ParamSpec("seed", 0, "loopback: seed of the sensor noise", lo=0, hi=2**31 - 1,
              read_only=True),
    ParamSpec("latency_steps", 1, "samples from the sample a command answers to the tick it is "
              "output at (the controller's latency_steps)", lo=0, hi=1000, read_only=True),
    ParamSpec("sensor_qos", True, "publish joint_states and force with the sensor-data profile "
              "(best effort); false: reliable", read_only=True),
    ParamSpec("v_min", 0.0, "lowest voltage written (v_min = v_max = 0: the loopback preset's "
              "amplifier limits; a device needs them)", "V", lo=-1.0e4, hi=1.0e4, read_only=True),
    ParamSpec("v_max", 0.0, "highest voltage written", "V", lo=-1.0e4, hi=1.0e4,
              read_only=True),
    ParamSpec("slew_rate", 0.0, "largest voltage change per second written, 0 = no limit",
              "V/s", lo=0.0, hi=1.0e12, read_only=True),
    ParamSpec("travel_min", -1.0e-3, "lowest allowed position", "m", read_only=True),
    ParamSpec("travel_max", 1.0e-3, "highest allowed position", "m", read_only=True),
    ParamSpec("travel_samples", 3, "consecutive readings outside the travel that trip the "
              "guard (latched safe voltage)", lo=1, hi=10**6, read_only=True),
    ParamSpec("safe_voltage", 0.0, "voltage after a trip and at shutdown", "V", read_only=True),
    ParamSpec("joint_name", "axis", "joint name in joint_states", read_only=True),
    ParamSpec("frame_id", "stage", "frame_id of joint_states and force headers",
              read_only=True),
    ParamSpec("max_samples", 0, "stop after this many samples, 0 = never", lo=0, hi=2**62),
    ParamSpec("status_period", 0.5, "period of plant_status", "s", lo=0.01, hi=3600.0,
              read_only=True),
)  # fmt: skip


def make_io(spec: str, values: Mapping[str, Any]) -> tuple[StageIO, Any]:
    """The StageIO named by ``io`` and the plant description behind it (None for a device)."""
    if spec == "loopback":
        from piezo_ros.physics import Plant

        desc = plant_from_name(values["plant"], values["rate"])
        return LoopbackIO(Plant(desc, seed=values["seed"])), desc
    module, _, attr = spec.partition(":")
    try:
        factory = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError) as exc:
        msg = f"io = {spec!r}: not 'loopback' or an importable package.module:factory ({exc})"
        raise ConfigError(msg) from None
    io = factory()
    if not isinstance(io, StageIO):
        msg = f"io = {spec!r}: the factory returned {type(io).__name__}, not a StageIO"
        raise ConfigError(msg)
    return io, None


class StageDriverNode(ParameterizedNode):
    """Adapter: I/O thread (read -> publish -> write) + command callback -> CommandPipe."""

    PARAMS = PARAMS

    def __init__(self) -> None:
        super().__init__("stage_driver_node")
        v = self.values()
        qos = SENSOR_QOS if v["sensor_qos"] else SAMPLE_QOS
        self._js = JointState()
        self._js.header.frame_id = v["frame_id"]
        self._js.name = [v["joint_name"]]
        self._js.position = [0.0]
        self._js.velocity = [0.0]
        self._applied = Command()  # the voltage held over the period before the sample [V]
        self._wrench = WrenchStamped()
        self._wrench.header.frame_id = v["frame_id"]
        self._pub_js = self.watched_publisher(JointState, "joint_states", qos)
        self._pub_applied = self.watched_publisher(Command, "applied_command", qos)
        self._pub_force = (
            self.watched_publisher(WrenchStamped, "force", qos) if self._has_force else None
        )
        self._pub_status = self.create_publisher(DiagnosticArray, "plant_status", STATUS_QOS)
        self.watched_subscription(Command, "command", self._on_command)
        self.create_timer(
            v["status_period"], self._publish_status, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self._thread = threading.Thread(target=self._loop, name="stage_io", daemon=True)
        self._thread.start()
        self.get_logger().info(
            f"stage driver {v['io']!r}: {self._io.rate:g} Hz, latency {v['latency_steps']} "
            f"sample(s), {'sensor-data (best effort)' if v['sensor_qos'] else 'reliable'} QoS, "
            "system-time stamps"
        )

    def _configure(self, v: Mapping[str, Any]) -> None:
        raw, desc = make_io(v["io"], v)
        v_min, v_max = v["v_min"], v["v_max"]
        if v_min == v_max == 0.0:
            if desc is None:
                msg = f"node {self.get_name()!r}: io = {v['io']!r} needs v_min and v_max"
                raise ConfigError(msg)
            v_min, v_max = desc.amplifier.v_min, desc.amplifier.v_max
        limits = SafetyLimits(
            v_min=v_min,
            v_max=v_max,
            travel_min=v["travel_min"],
            travel_max=v["travel_max"],
            slew_rate=v["slew_rate"] if v["slew_rate"] > 0.0 else math.inf,
            travel_samples=v["travel_samples"],
            safe_voltage=v["safe_voltage"],
        )
        self._io = GuardedIO(raw, limits)
        self._has_force = (
            getattr(desc, "force_sensor", None) is not None
            if desc is not None
            else bool(getattr(raw, "has_force", True))  # a device says whether it has one
        )
        self._pipe = CommandPipe(v["latency_steps"], initial=v["safe_voltage"])
        self._lock = threading.Lock()  # the pipe: pushed by callbacks, applied by the I/O thread
        self._stamps: dict[int, int] = {}  # stamp [ns] -> sample index
        self._order: deque[int] = deque()
        self._max_samples = int(v["max_samples"])
        self._stop = threading.Event()
        self.k = -1  # index of the sample published last
        self.rejected_commands = 0
        self.unknown_commands = 0  # stamps that are no sample of this driver
        self.error = ""
        self.done = False

    # ---------------------------------------------------------------- commands
    def _on_command(self, msg: Command) -> None:
        u = msg.data
        if not finite(u):
            self.rejected_commands += 1
            return
        t_ns = stamp_to_ns(msg.header.stamp)
        with self._lock:
            k = self._stamps.get(t_ns, self.k if t_ns == 0 else None)
            if k is None:
                self.unknown_commands += 1
                return
            self._pipe.push(k, float(u))

    # ---------------------------------------------------------------- I/O thread
    def _loop(self) -> None:
        """read -> publish -> write the command held over the next period, until stopped."""
        io = self._io
        try:
            io.open()
            while not self._stop.is_set():
                r = io.read()
                with self._lock:
                    self.k += 1
                    k = self.k
                    self._stamps[r.stamp_ns] = k
                    self._order.append(r.stamp_ns)
                    if len(self._order) > _STAMPS_KEPT:
                        del self._stamps[self._order.popleft()]
                    u = self._pipe.apply(k)  # the command for sample k - latency_steps
                self._publish_sample(r, io.voltage)
                io.write(u)
                if self._max_samples and k + 1 >= self._max_samples:
                    self.done = True
                    break
        except Exception as exc:  # a device error ends the loop: reported, the node stops
            self.error = f"{type(exc).__name__}: {exc}"
            self.get_logger().error(f"stage I/O failed: {self.error}")
            self.done = True
        finally:
            io.close()

    def _publish_sample(self, r: Any, held: float) -> None:
        js = self._js
        set_stamp(js.header.stamp, r.stamp_ns)
        js.position[0] = r.position
        self._applied.header.stamp = js.header.stamp
        self._applied.data = float(held)  # the voltage held over the period before the sample
        self._pub_applied.publish(self._applied)
        self._pub_js.publish(js)
        if self._pub_force is not None:
            w = self._wrench
            w.header.stamp = js.header.stamp
            w.wrench.force.x = float(r.force)
            self._pub_force.publish(w)

    # ---------------------------------------------------------------- status
    def status_values(self) -> dict[str, str]:
        """The driver's counters (plant_status KeyValues)."""
        io = self._io
        with self._lock:
            pipe = self._pipe.status()
        vals = {
            "mode": "hardware",
            "sample": str(self.k),
            "u_applied": f"{io.voltage:.9g}",
            "rejected_commands": str(self.rejected_commands),
            "unknown_commands": str(self.unknown_commands),
            "command_stale": pipe.pop("stale_commands"),
            "overruns": str(getattr(io.io, "overruns", 0)),
            "clamped": str(io.clamped),
            "slewed": str(io.slewed),
            "tripped": str(io.tripped).lower(),
            "reason": io.reason or self.error,
            "done": str(self.done).lower(),
        }
        vals.update(pipe)
        return vals

    def _publish_status(self) -> None:
        vals = self.status_values()
        st = DiagnosticStatus()
        st.name = "stage_driver_node"
        st.hardware_id = self.get_parameter("io").value
        bad = self._io.tripped or bool(self.error)
        st.level = DiagnosticStatus.ERROR if bad else DiagnosticStatus.OK
        st.message = vals["reason"] or "ok"
        st.values = [KeyValue(key=k, value=val) for k, val in vals.items()]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self._pub_status.publish(arr)

    def close(self) -> None:
        """Stop the I/O thread (the guard writes the safe voltage on close)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run piezo_ros stage_driver_node``."""
    try:
        return run_node(StageDriverNode, args)
    except ConfigError as exc:
        print(f"stage_driver_node: {exc}")
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
