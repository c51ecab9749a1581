"""An in-process rclpy node that drives the gripper graph: asks for grasps, follows their status.

``make demo`` asks for one grasp per scheme and waits for each; the soak keeps asking
(:meth:`GraspDriver.keep_grasping`).  Both give the supervisor the same short timings in tests
(:data:`SHORT_TIMINGS`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from piezo_ros.errors import PiezoError
from piezo_ros.process import NodeGraph

__all__ = ["NS", "SHORT_TIMINGS", "DemoError", "GraspDriver"]

NS = "gripper"
SHORT_TIMINGS = {"hold_time": 0.6, "approach_speed": 1.0e-4}  # 0.6 s hold, 100 um/s ramps
_SCHEMES = ("switching", "monitoring")
_RESTING = ("", "idle", "open", "aborted")


class DemoError(PiezoError, RuntimeError):
    """The graph did not start, did not answer, or produced no usable bag."""


class GraspDriver:
    """An in-process rclpy node: calls the supervisor's grasp service, follows grasp_status and
    plant_status of the graph in ``namespace``."""

    def __init__(self, namespace: str = NS, name: str = "grasp_driver") -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray

        from piezo_msgs.msg import GraspStatus
        from piezo_msgs.srv import Grasp
        from piezo_ros.nodes.qos import STATUS_QOS

        self.rclpy = rclpy
        rclpy.init(args=[name])
        self.node = rclpy.create_node(name)
        self.ns = namespace
        self.Grasp = Grasp
        self.client = self.node.create_client(Grasp, f"/{namespace}/grasp")
        self.status: Any = None  # the newest GraspStatus
        self.phases: list[tuple[str, str]] = []  # (scheme, phase) at every change seen
        self.plant: dict[str, str] = {}  # the newest plant_status values
        self.clock: list[tuple[float, float]] = []  # (wall [s], simulated t [s]) per plant_status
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

    @property
    def phase(self) -> str:
        """The supervisor's phase ("" before its first status)."""
        return "" if self.status is None else str(self.status.phase)

    def _on_status(self, msg: Any) -> None:
        self.status_msgs["grasp_status"] += 1
        self.status = msg
        seen = (str(msg.scheme), str(msg.phase))
        if not self.phases or self.phases[-1] != seen:
            self.phases.append(seen)

    def finished(self, index: int, schemes: tuple[str, ...]) -> bool:
        """Grasp ``index`` of a grasp_sequence came to rest (open or aborted), or a later one of
        the sequence started (the rest between them may fall between two status messages)."""
        scheme, started = schemes[index], False
        for sch, phase in self.phases:
            if sch == scheme and phase not in _RESTING:
                started = True
            elif started and (sch != scheme or phase in ("open", "aborted")):
                return True
        return False

    def _on_plant(self, msg: Any) -> None:
        self.status_msgs["plant_status"] += 1
        if msg.status:
            self.plant = {kv.key: kv.value for kv in msg.status[0].values}
            if self.plant.get("sample", "0") != "0":
                self.clock.append((time.monotonic(), float(self.plant.get("t", "nan"))))

    def realtime_factor(self) -> float:
        """Simulated over wall time between the first and the last plant_status of the run
        (NaN with fewer than two): the graph's speed, start-up and shut-down left out."""
        if len(self.clock) < 2:
            return float("nan")
        (w0, t0), (w1, t1) = self.clock[0], self.clock[-1]
        return (t1 - t0) / (w1 - w0) if w1 > w0 else float("nan")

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

    def wired(self, recorder: bool = True) -> bool:
        """Every subscriber of the graph is matched (so the recorder misses nothing)."""
        n, r, ns = self.node, int(recorder), self.ns
        return (
            self.client.service_is_ready()
            and n.count_subscribers(f"/{ns}/joint_states") >= 2 + r
            and n.count_subscribers(f"/{ns}/joint_states_sync") >= 1
            and n.count_subscribers(f"/{ns}/force_estimate") >= 2 + r
            and n.count_subscribers(f"/{ns}/controller_state") >= 1 + r  # supervisor
            and n.count_subscribers(f"/{ns}/reference") >= 1 + r
            and n.count_subscribers(f"/{ns}/grasp_status") >= 2 + r
        )

    def _request(self, scheme: str) -> Any:
        req = self.Grasp.Request(action="grasp", scheme=scheme, force_target=0.0, hold_time=-1.0)
        return self.client.call_async(req)

    def grasp(self, scheme: str, graph: NodeGraph, timeout: float) -> None:
        """Ask for one grasp until the supervisor accepts it (it refuses while it starts)."""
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
        self.node.destroy_node()
        self.rclpy.try_shutdown()
