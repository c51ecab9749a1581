"""An in-process rclpy node that drives the gripper graph through the Grasp action.

``make demo`` sends one goal per scheme, each at a sample time (``start_time``: the first
grasp at :data:`FIRST_START`, each next one :data:`GAP` after the one before came to rest, so
the same samples every run) and waits for its result; the soak keeps asking through the
service alias (:meth:`GraspDriver.keep_grasping`).  Simulated time comes from the stamps of
``grasp_status`` (sample time), never from status strings; the plant's health is read from
``/diagnostics`` or, where a plant still publishes it, ``<ns>/plant_status``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from piezo_ros.errors import PiezoError
from piezo_ros.process import NodeGraph

__all__ = ["FIRST_START", "GAP", "NS", "SHORT_TIMINGS", "DemoError", "GraspDriver", "result_dict"]

NS = "gripper"
SHORT_TIMINGS = {"hold_time": 0.6, "approach_speed": 1.0e-4}  # 0.6 s hold, 100 um/s ramps
# Sample times: a composed graph runs faster than real time and does not wait for the driver,
# so these leave the driver (outside, reacting on wall-clock time) a margin to send each goal
# before the graph reaches its start: 0.2 s was passed at 2x real time on a loaded machine.
FIRST_START = 1.0  # [s] sample time of the demo's first grasp
GAP = 1.0  # [s] sample time at rest between two grasps
_SCHEMES = ("switching", "monitoring")
_RESTING = ("", "idle", "open", "aborted")


class DemoError(PiezoError, RuntimeError):
    """The graph did not start, did not answer, or produced no usable bag."""


def result_dict(result: Any) -> dict[str, Any]:
    """A Grasp action result as plain values (SI; phase as its name)."""
    from piezo_ros.grasp import GraspPhase
    from piezo_ros.nodes.grasp_codes import RESULT_FIGURES, name_of

    out: dict[str, Any] = {
        "success": bool(result.success),
        "reason": str(result.reason),
        "final_phase": name_of(GraspPhase, result.final_phase.id),
        "start_time_s": float(result.start_time),
        "end_time_s": float(result.end_time),
    }
    for name in RESULT_FIGURES:
        value = float(getattr(result, name))
        out[name] = value if math.isfinite(value) else None
    return out


class GraspDriver:
    """An in-process rclpy node: Grasp action client (and the service alias), follows
    grasp_status and the plant's health of the graph in ``namespace``."""

    def __init__(self, namespace: str = NS, name: str = "grasp_driver") -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.action import ActionClient

        from piezo_msgs.action import Grasp as GraspAction
        from piezo_msgs.msg import GraspStatus
        from piezo_msgs.srv import Grasp
        from piezo_ros.grasp import GraspPhase, GraspScheme
        from piezo_ros.nodes.diagnostics import DIAGNOSTICS_QOS
        from piezo_ros.nodes.grasp_codes import name_of, to_code
        from piezo_ros.nodes.qos import STATUS_QOS

        self.rclpy = rclpy
        rclpy.init(args=[name])
        self.node = rclpy.create_node(name)
        self.ns = namespace
        # advertised once the driver is wired (advertise_ready): a lock-step plant that lists it
        # in wait_for_publishers publishes sample 0 only then, so the first goal's start time
        # is not passed while this node is still discovering the graph
        self.ready_topic = f"/{namespace}/{name}/ready"
        self._ready_pub: Any = None
        self.Grasp = Grasp
        self.GraspAction = GraspAction
        self._name_of = name_of
        self._phase_enum = GraspPhase
        self._scheme_code = {s.value: to_code(s) for s in GraspScheme}
        self.client = self.node.create_client(Grasp, f"/{namespace}/grasp")
        self.action = ActionClient(self.node, GraspAction, f"/{namespace}/grasp")
        self.status: Any = None  # the newest GraspStatus
        self.phases: list[tuple[str, str]] = []  # (scheme, phase) at every change seen
        self.feedback: list[Any] = []  # Grasp action feedback, in arrival order
        self.plant: dict[str, str] = {}  # the newest plant health values
        # (wall [s], sample time [s]) of the first and the newest grasp_status
        self.clock: list[tuple[float, float]] = []
        self.status_msgs = {"grasp_status": 0, "plant_status": 0}
        self.requests = 0  # grasps accepted (keep_grasping)
        self.refused = 0
        self._future: Any = None
        self._next_request = 0.0
        self.node.create_subscription(
            GraspStatus, f"/{namespace}/grasp_status", self._on_status, STATUS_QOS
        )
        self.node.create_subscription(
            DiagnosticArray, f"/{namespace}/plant_status", self._on_plant, STATUS_QOS
        )
        self.node.create_subscription(
            DiagnosticArray, "/diagnostics", self._on_diagnostics, DIAGNOSTICS_QOS
        )

    # ---------------------------------------------------------------- what the graph says
    @property
    def phase(self) -> str:
        """The supervisor's phase ("" before its first status)."""
        return "" if self.status is None else self.phase_of(self.status)

    def phase_of(self, msg: Any) -> str:
        """The phase name of a GraspStatus or action feedback."""
        return self._name_of(self._phase_enum, msg.phase.id)

    def scheme_of(self, msg: Any) -> str:
        """The scheme name of a GraspStatus."""
        from piezo_ros.grasp import GraspScheme

        return self._name_of(GraspScheme, msg.scheme.id)

    @property
    def sim_time(self) -> float:
        """Sample time [s] of the newest grasp_status (NaN before the first)."""
        return self.clock[-1][1] if self.clock else math.nan

    def _on_status(self, msg: Any) -> None:
        self.status_msgs["grasp_status"] += 1
        self.status = msg
        stamp = msg.header.stamp
        now = (time.monotonic(), stamp.sec + stamp.nanosec * 1e-9)
        if self.clock:
            self.clock[-1] = now
        else:
            self.clock = [now, now]
        seen = (self.scheme_of(msg), self.phase_of(msg))
        if not self.phases or self.phases[-1] != seen:
            self.phases.append(seen)

    def _on_plant(self, msg: Any) -> None:
        self.status_msgs["plant_status"] += 1
        if msg.status:
            self.plant = {kv.key: kv.value for kv in msg.status[0].values}

    def _on_diagnostics(self, msg: Any) -> None:
        for st in msg.status:
            if st.hardware_id == self.ns and st.name.rstrip("/").endswith("plant_node"):
                self.plant = {kv.key: kv.value for kv in st.values}

    def realtime_factor(self) -> float:
        """Sample time over wall time between the first and the last grasp_status of the run
        (NaN with fewer than two): the graph's speed, start-up and shut-down left out."""
        if len(self.clock) < 2:
            return float("nan")
        (w0, t0), (w1, t1) = self.clock[0], self.clock[-1]
        return (t1 - t0) / (w1 - w0) if w1 > w0 else float("nan")

    # ---------------------------------------------------------------- spinning
    def spin(self, seconds: float) -> None:
        """Process callbacks for ``seconds`` of wall time."""
        end = time.monotonic() + seconds
        while True:
            self.rclpy.spin_once(self.node, timeout_sec=min(0.05, max(0.0, end - time.monotonic())))
            if time.monotonic() >= end:
                return

    def spin_until(
        self, cond: Callable[[], bool], timeout: float, what: str, graph: NodeGraph
    ) -> None:
        """Spin until ``cond()``; DemoError on timeout or when a node of ``graph`` exits."""
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                msg = f"timed out after {timeout:g} s waiting for {what}"
                raise DemoError(msg)
            dead = graph.crashed()
            if dead:
                msg = (
                    f"node(s) exited while waiting for {what}: {', '.join(dead)} "
                    f"(see {graph.log_dir})"
                )
                raise DemoError(msg)
            self.rclpy.spin_once(self.node, timeout_sec=0.05)

    def wired(self, recorder: bool = True, status: bool = True) -> bool:
        """Every subscriber of the graph is matched (so the recorder misses nothing), and
        (``status``) the supervisor's grasp_status came: it is published from the samples on."""
        n, r, ns = self.node, int(recorder), self.ns
        return (
            self.client.service_is_ready()
            and self.action.server_is_ready()
            and (self.status is not None or not status)
            and n.count_subscribers(f"/{ns}/joint_states") >= 2 + r
            and n.count_subscribers(f"/{ns}/joint_states_sync") >= 1
            and n.count_subscribers(f"/{ns}/force_estimate") >= 2 + r
            and n.count_subscribers(f"/{ns}/controller_state") >= 1 + r  # supervisor
            and n.count_subscribers(f"/{ns}/reference") >= 1 + r
            and n.count_subscribers(f"/{ns}/grasp_status") >= 2 + r
        )

    def advertise_ready(self) -> None:
        """Create :attr:`ready_topic` (latched): the plant waiting for it starts its samples."""
        if self._ready_pub is None:
            from piezo_ros.nodes.ready import advertise_ready

            self._ready_pub = advertise_ready(self.node, "driver wired", self.ready_topic)

    # ---------------------------------------------------------------- the Grasp action
    def send_grasp(
        self,
        scheme: str,
        graph: NodeGraph,
        timeout: float,
        *,
        start_time: float = 0.0,
        grip_force: float = 0.0,
        hold_time: float = -1.0,
        approach_speed: float = 0.0,
    ) -> Any:
        """Send one goal and wait for its acceptance; the goal handle (DemoError if rejected:
        the supervisor logs why)."""
        goal = self.GraspAction.Goal()
        goal.scheme.id = self._scheme_code[scheme]
        goal.grip_force = float(grip_force)
        goal.hold_time = float(hold_time)
        goal.approach_speed = float(approach_speed)
        goal.start_time = float(start_time)
        self.spin_until(self.action.server_is_ready, timeout, "the Grasp action server", graph)
        fut = self.action.send_goal_async(goal, feedback_callback=self._on_feedback)
        self.spin_until(fut.done, timeout, f"the {scheme} goal's acceptance", graph)
        handle = fut.result()
        if not handle.accepted:
            msg = (
                f"grasp goal ({scheme}, start {start_time:g} s) rejected at sample time "
                f"{self.sim_time:.3f} s (the reason is in the supervisor's log)"
            )
            raise DemoError(msg)
        return handle

    def _on_feedback(self, msg: Any) -> None:
        self.feedback.append(msg.feedback)

    def wait_result(
        self,
        handle: Any,
        graph: NodeGraph,
        timeout: float,
        what: str = "the grasp",
        on_spin: Callable[[], None] | None = None,
    ) -> tuple[int, Any]:
        """Wait for a goal's result: (action_msgs GoalStatus code, Grasp result)."""
        fut = handle.get_result_async()

        def done() -> bool:
            if on_spin is not None:
                on_spin()
            return bool(fut.done())

        self.spin_until(done, timeout, what, graph)
        res = fut.result()
        return int(res.status), res.result

    def cancel(self, handle: Any, graph: NodeGraph, timeout: float) -> None:
        """Ask to cancel a goal (the supervisor releases at its next sample)."""
        fut = handle.cancel_goal_async()
        self.spin_until(fut.done, timeout, "the cancel answer", graph)

    # ---------------------------------------------------------------- the service alias
    def _request(self, scheme: str) -> Any:
        req = self.Grasp.Request(action=self.Grasp.Request.GRASP, force_target=0.0, hold_time=-1.0)
        req.scheme.id = self._scheme_code[scheme]
        return self.client.call_async(req)

    def grasp(self, scheme: str, graph: NodeGraph, timeout: float) -> None:
        """Ask for one grasp through the service until the supervisor accepts it (it refuses
        while it starts)."""
        deadline = time.monotonic() + timeout
        while True:
            fut = self._request(scheme)
            self.spin_until(
                fut.done, max(1.0, deadline - time.monotonic()), "the grasp service", graph
            )
            res = fut.result()
            if res.accepted:
                return
            if time.monotonic() > deadline:
                msg = f"grasp ({scheme}) refused: {res.message}"
                raise DemoError(msg)
            time.sleep(0.2)  # e.g. still reconstructing the phase after start

    def keep_grasping(self) -> None:
        """Ask for the next grasp (alternating schemes) whenever the supervisor rests; call
        between spins, it never blocks."""
        if self._future is not None:
            if not self._future.done():
                return
            res = self._future.result()
            self._future = None
            if res is not None and res.accepted:
                self.requests += 1
                self.status = None  # until the supervisor reports the new grasp
            else:
                self.refused += 1
                self._next_request = time.monotonic() + 0.2
            return
        if self.phase in _RESTING and time.monotonic() >= self._next_request:
            self._future = self._request(_SCHEMES[self.requests % len(_SCHEMES)])

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        self.action.destroy()
        self.node.destroy_node()
        self.rclpy.try_shutdown()
