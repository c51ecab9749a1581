"""recorder_node: ``ros2 bag record`` for pip-only installs (rosbags writer, raw subscriptions).

Subscribes the given topics, or by default every topic under this package's namespaces
(/stage, /gripper) plus /clock, including topics that appear later, with raw (serialized)
subscriptions whose QoS matches the publishers' and deep queues. Writes rosbag2: MCAP by
default, SQLite3 on request, metadata version 9. At most ``max_flush_interval`` seconds of
data are lost to a SIGKILL (MCAP chunk closed and flushed / SQLite committed that often);
SIGINT and SIGTERM close the bag with complete metadata. Logs the message counts at shutdown
and an error when two types are advertised on one topic.

Readiness: once every given topic (by default: every wanted topic that has a publisher, at
least one) is subscribed and matched to its publishers, the recorder advertises ``~/ready``
(std_msgs/String, latched, the bag directory).  A lock-step plant lists it in
``wait_for_publishers`` so that sample 0 is not published before the recorder can record it.
"""

from __future__ import annotations

import importlib
import sys
import time
from datetime import UTC, datetime
from functools import partial
from pathlib import Path
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.exceptions import ParameterUninitializedException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from piezo_ros.bag.selector import SelectorError, parse_selector
from piezo_ros.bag.writer import BagWriter, make_qos
from piezo_ros.errors import BagError
from piezo_ros.nodes.guards import make_event_callbacks
from piezo_ros.nodes.params import ParameterizedNode, ParamSpec
from piezo_ros.nodes.ready import READY_TOPIC, advertise_ready, all_matched
from piezo_ros.nodes.run import run_node

__all__ = ["DEFAULT_NAMESPACES", "READY_TOPIC", "RecorderNode", "main"]

DEFAULT_NAMESPACES = ("/stage", "/gripper")
DEFAULT_EXTRA = ("/clock",)
NODE_NAME = "recorder"


def _valid_topic(name: str) -> bool:
    try:
        return parse_selector(name).path == () and str(parse_selector(name)) == name
    except SelectorError:
        return False


def _output_check(value: str) -> str | None:
    if value and Path(value).exists():
        return "exists already; the recorder never overwrites a bag"
    return None


class RecorderNode(ParameterizedNode):
    """Record raw messages into a rosbag2 bag; ``housekeeping()`` flushes and discovers."""

    SPIN_PERIOD = 0.05  # housekeeping (flush, discovery) at least this often
    HELP_EXTRA = "topics  string[]  []  (see above)"

    PARAMS = (
        ParamSpec("output", "", "bag directory to create ('' = piezo_<UTC time> in the cwd)",
                  read_only=True, check=_output_check),
        ParamSpec("storage", "mcap", "storage plugin", choices=("mcap", "sqlite3"),
                  read_only=True),
        ParamSpec("max_flush_interval", 1.0,
                  "longest time between flushes: the most a SIGKILL can lose", unit="s",
                  lo=0.01, hi=60.0),
        # 10000: a keep-last reader drops what it holds unread beyond its depth; 1000 lost 39
        # force_observer_state messages in a 180 s soak when this process was starved for a while
        ParamSpec("queue_depth", 10000, "subscription history depth (deep: no loss at kHz rates)",
                  lo=1, hi=100000, read_only=True),
        ParamSpec("discovery_period", 0.5, "how often the graph is polled for new topics",
                  unit="s", lo=0.05, hi=60.0),
        ParamSpec("executor", "events", "executor driving the callbacks",
                  choices=("events", "single"), read_only=True),
    )  # fmt: skip

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.declare_parameter(
            "topics",
            [""],
            ParameterDescriptor(
                name="topics",
                type=ParameterType.PARAMETER_STRING_ARRAY,
                description="topics to record, relative names in the node's namespace "
                "(empty = every topic under /stage, /gripper and /clock, also those appearing "
                "later)",
                read_only=True,
            ),
        )
        values = self.values()
        try:
            topics = self.get_parameter("topics").value or []
        except ParameterUninitializedException:  # `topics:=[]` from the command line
            topics = []
        self.topics = tuple(self._resolve(t) for t in topics if t)
        bad = [t for t in self.topics if not _valid_topic(t)]
        if bad:
            msg = (
                f"node {NODE_NAME!r}: parameter topics = {bad!r}: "
                "must be absolute ROS topic names like /stage/command"
            )
            raise BagError(msg)
        output = values["output"] or datetime.now(UTC).strftime("piezo_%Y%m%d_%H%M%S")
        self.output = Path(output)
        self.depth = int(values["queue_depth"])
        self.discovery_period = float(values["discovery_period"])
        self.writer = BagWriter(
            self.output,
            storage=values["storage"],
            max_flush_interval=float(values["max_flush_interval"]),
        ).open()
        self._subs: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self._warned: set[tuple[str, ...]] = set()
        self._last_discovery = 0.0
        self._closed = False
        self._ready_pub: Any = None
        self.get_logger().info(
            f"recording to {self.output} ({values['storage']}, flush every "
            f"{values['max_flush_interval']:g} s): "
            + (
                ", ".join(self.topics)
                if self.topics
                else "all topics under " + ", ".join(DEFAULT_NAMESPACES) + " and /clock"
            )
        )
        self.discover()
        self._check_ready()

    def _resolve(self, name: str) -> str:
        """A relative name (``joint_states``) in the node's namespace, as ROS resolves it."""
        if name.startswith("/"):
            return name
        try:
            return self.resolve_topic_name(name)
        except Exception:  # invalid names are reported by the caller
            return name

    # ----------------------------------------------------------------- parameters
    def _apply(self, changed: set[str]) -> None:
        values = self.values()
        if "max_flush_interval" in changed:
            self.writer.max_flush_interval = float(values["max_flush_interval"])
        if "discovery_period" in changed:
            self.discovery_period = float(values["discovery_period"])

    # ----------------------------------------------------------------- discovery
    def wanted(self, topic: str) -> bool:
        """Whether ``topic`` is to be recorded."""
        if self.topics:
            return topic in self.topics
        if topic in DEFAULT_EXTRA:
            return True
        return any(topic.startswith(ns + "/") for ns in DEFAULT_NAMESPACES)

    def discover(self) -> None:
        """Subscribe every wanted topic now in the graph; log type conflicts once."""
        self._last_discovery = time.monotonic()
        for topic, types in self.get_topic_names_and_types():
            if not self.wanted(topic):
                continue
            if len(types) > 1 or (topic in self._types and types[0] != self._types[topic]):
                key = (topic, *sorted(types))
                if key not in self._warned:
                    self._warned.add(key)
                    keep = self._types.get(topic, types[0])
                    self.get_logger().error(
                        f"type mismatch on {topic}: advertised as {', '.join(types)}; "
                        f"recording only {keep}"
                    )
            # Wait for a publisher: its QoS decides ours (a topic seen only through a
            # subscriber would get a best-effort subscription and could drop samples).
            if topic not in self._subs and types and self.count_publishers(topic) > 0:
                self._subscribe(topic, types[0])

    @property
    def ready(self) -> bool:
        """Every topic to record is subscribed and matched (``~/ready`` is advertised)."""
        return self._ready_pub is not None

    def _check_ready(self) -> None:
        """Advertise ``~/ready`` once every given topic (or every wanted topic seen with a
        publisher, at least one) has a subscription matched to a publisher.

        Created only then, so the publisher's existence is the signal a plant waits on (a graph
        query, no subscription in the plant); the latched message names the bag."""
        if self._ready_pub is not None or self._closed:
            return
        if self.topics:
            wanted = list(self.topics)
        else:
            wanted = [
                t for t, _ in self.get_topic_names_and_types()
                if self.wanted(t) and self.count_publishers(t) > 0
            ]  # fmt: skip
        if not all_matched(self._subs.get(t) for t in wanted):
            return
        self._ready_pub = advertise_ready(self, str(self.output))
        self.get_logger().info(f"ready: {len(wanted)} topics subscribed")

    def _qos_for(self, topic: str) -> tuple[QoSProfile, list[Any]]:
        infos = self.get_publishers_info_by_topic(topic)
        profiles = [i.qos_profile for i in infos]
        reliable = bool(profiles) and all(
            p.reliability == ReliabilityPolicy.RELIABLE for p in profiles
        )
        latched = bool(profiles) and all(
            p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in profiles
        )
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        )
        offered = [
            make_qos(
                reliable=p.reliability == ReliabilityPolicy.RELIABLE,
                transient_local=p.durability == DurabilityPolicy.TRANSIENT_LOCAL,
                depth=int(p.depth),
            )
            for p in profiles
        ]
        return qos, offered

    def _subscribe(self, topic: str, type_name: str) -> None:
        try:
            pkg, kind, name = type_name.split("/")
            msg_cls = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
        except (ValueError, ImportError, AttributeError) as err:
            key = (topic, "import", type_name)
            if key not in self._warned:
                self._warned.add(key)
                self.get_logger().error(f"cannot record {topic}: type {type_name}: {err}")
            return
        qos, offered = self._qos_for(topic)
        try:
            self.writer.add_topic(topic, type_name, qos=offered)
        except BagError as err:
            key = (topic, "add", type_name)
            if key not in self._warned:
                self._warned.add(key)
                self.get_logger().error(f"cannot record {topic}: {err}")
            return
        self._types[topic] = type_name
        self._subs[topic] = self.create_subscription(
            msg_cls,
            topic,
            partial(self._on_message, topic),
            qos,
            raw=True,
            event_callbacks=make_event_callbacks(self, topic, publisher=False),
        )
        self.get_logger().info(
            f"recording {topic} [{type_name}] "
            f"({'reliable' if qos.reliability == ReliabilityPolicy.RELIABLE else 'best effort'}"
            f", depth {self.depth})"
        )

    # ----------------------------------------------------------------- data
    def _on_message(self, topic: str, data: bytes) -> None:
        if not self._closed:
            self.writer.write_raw(topic, time.time_ns(), data)

    def executor_kind(self) -> str:
        """The ``executor`` parameter (or PIEZO_EXECUTOR=single)."""
        return "single" if self.values()["executor"] == "single" else super().executor_kind()

    def housekeeping(self) -> None:
        """Flush when due; poll the graph for new topics when due."""
        now = time.monotonic()
        if not self._closed:
            self.writer.maybe_flush(now)
        # until ready, discover often: a lock-step plant waits for it
        period = self.discovery_period if self.ready else min(self.discovery_period, 0.05)
        if now - self._last_discovery >= period:
            self.discover()
            self._check_ready()

    def close(self) -> None:
        """Close the bag (index, footer, metadata.yaml) and log the counts."""
        if self._closed:
            return
        self._closed = True
        self.writer.close()
        counts = ", ".join(f"{t}: {n}" for t, n in sorted(self.writer.counts.items())) or "none"
        total = sum(self.writer.counts.values())
        text = f"closed {self.output}: {total} messages ({counts})"
        try:
            self.get_logger().info(text)
        except Exception:  # logging may already be shut down
            print(f"[INFO] [{NODE_NAME}]: {text}", file=sys.stderr, flush=True)

    def destroy_node(self) -> None:
        """Close the bag before the node goes."""
        try:
            self.close()
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run piezo_ros recorder_node``: the bag is closed on SIGINT/SIGTERM."""
    return run_node(RecorderNode, args)


if __name__ == "__main__":
    sys.exit(main())
