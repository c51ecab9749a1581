"""The composed container's in-process bus (piezo_ros.nodes.local_bus).

The first tests drive the bus with stand-ins for rclpy's endpoints (no DDS): delivery only
when drained, in publish order, never from inside ``publish``; KEEP_LAST depth and KEEP_ALL;
copies a publisher may refill; latched history; QoS pairs DDS would refuse; CDR for raw
subscriptions.  The last one runs real nodes in a subprocess whose participant ignores its own
endpoints (as the container's): the in-process subscriber gets each message once, and DDS
carries them only while a reader outside the participant listens.
"""

from __future__ import annotations

import ast
import textwrap
from typing import Any

import pytest

from conftest import run_code

pytestmark = pytest.mark.ros  # imports rclpy and the message packages


class _Logger:
    def __init__(self) -> None:
        self.errors: list[str] = []

    def error(self, text: str) -> None:
        self.errors.append(text)


class _Node:
    def __init__(self, name: str = "n") -> None:
        self.name = name
        self.logger = _Logger()

    def get_logger(self) -> _Logger:
        return self.logger

    def get_name(self) -> str:
        return self.name


class _RealPub:
    """Stands in for rclpy's Publisher: ``outside`` readers matched; what went to DDS."""

    def __init__(self, topic: str, msg_type: type, qos: Any, outside: int = 0) -> None:
        self.topic_name, self.msg_type, self.qos_profile = topic, msg_type, qos
        self.outside = outside
        self.sent: list[Any] = []

    def get_subscription_count(self) -> int:
        return self.outside

    def publish(self, msg: Any) -> None:
        self.sent.append(msg)


class _RealSub:
    def __init__(self, topic: str, msg_type: type, qos: Any, raw: bool = False) -> None:
        from rclpy.subscription import Subscription

        self.topic_name, self.msg_type, self.qos_profile, self.raw = topic, msg_type, qos, raw
        self._callback_type = Subscription.CallbackType.MessageOnly

    def get_publisher_count(self) -> int:
        return 0


def _qos(depth: int = 10, *, keep_all: bool = False, latched: bool = False, best: bool = False):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if keep_all else HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if best else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _pub(bus: Any, topic: str, qos: Any = None, outside: int = 0, msg_type: Any = None) -> Any:
    from std_msgs.msg import String

    real = _RealPub(topic, msg_type or String, qos or _qos(), outside)
    return bus.add_publisher(_Node("pub"), real)


def _sub(bus: Any, topic: str, callback: Any, qos: Any = None, **kw: Any) -> Any:
    from std_msgs.msg import String

    real = _RealSub(topic, kw.pop("msg_type", String), qos or _qos(), **kw)
    return bus.add_subscription(_Node("sub"), real, callback)


def _s(text: str) -> Any:
    from std_msgs.msg import String

    return String(data=text)


def test_delivery_waits_for_the_drain_and_keeps_publish_order() -> None:
    from piezo_ros.nodes.local_bus import LocalBus

    bus, log = LocalBus(), []
    pa, pb = _pub(bus, "/a"), _pub(bus, "/b")
    _sub(bus, "/a", lambda m: log.append(("a", m.data)))
    _sub(bus, "/b", lambda m: log.append(("b", m.data)))
    pa.publish(_s("1"))
    pb.publish(_s("2"))
    pa.publish(_s("3"))
    assert log == []  # nothing from inside publish
    assert bus.drain() == 3
    assert log == [("a", "1"), ("b", "2"), ("a", "3")]


def test_a_callback_that_publishes_is_not_reentered() -> None:
    """A message published from a callback waits for the next drain (the executor's turn
    comes between the two)."""
    from piezo_ros.nodes.local_bus import LocalBus

    bus, log = LocalBus(), []
    pb = _pub(bus, "/b")
    pa = _pub(bus, "/a")
    _sub(bus, "/a", lambda m: (log.append("a"), pb.publish(_s("x"))))
    _sub(bus, "/b", lambda m: log.append("b"))
    pa.publish(_s("go"))
    assert bus.drain() == 1
    assert log == ["a"]
    assert len(bus) == 1
    assert bus.drain() == 1
    assert log == ["a", "b"]


def test_keep_last_keeps_the_newest_depth_and_keep_all_keeps_every_message() -> None:
    from piezo_ros.nodes.local_bus import LocalBus

    bus, last, every = LocalBus(), [], []
    pub = _pub(bus, "/a", _qos(10))
    _sub(bus, "/a", lambda m: last.append(m.data), _qos(2))
    _sub(bus, "/a", lambda m: every.append(m.data), _qos(2, keep_all=True))
    for i in range(5):
        pub.publish(_s(str(i)))
    bus.drain()
    assert last == ["3", "4"]
    assert every == ["0", "1", "2", "3", "4"]
    assert bus.dropped == 3


def test_a_refilled_message_does_not_change_what_was_published() -> None:
    from sensor_msgs.msg import JointState

    from piezo_ros.nodes.local_bus import LocalBus

    bus, got = LocalBus(), []
    pub = _pub(bus, "/js", msg_type=JointState)
    _sub(bus, "/js", got.append, msg_type=JointState)
    js = JointState(name=["tip"], position=[1.0], velocity=[2.0])
    js.header.frame_id = "g"
    js.header.stamp.sec = 3
    pub.publish(js)
    js.position[0] = 9.0  # as the plant refills its message for the next sample
    js.name[0] = "other"
    js.header.stamp.sec = 4
    bus.drain()
    (m,) = got
    assert list(m.position) == [1.0] and m.name == ["tip"] and m.header.stamp.sec == 3
    assert list(m.velocity) == [2.0] and m.header.frame_id == "g"


def _mutable_parts(msg: Any) -> list[Any]:
    """Every message object, list and array inside ``msg`` (``msg`` included), by walking
    its slots (not the copier's field list)."""
    import array

    out = [msg]
    for slot in getattr(type(msg), "__slots__", ()):
        value = getattr(msg, slot)
        if hasattr(type(value), "__slots__") and hasattr(value, "get_fields_and_field_types"):
            out += _mutable_parts(value)
        elif isinstance(value, (list, array.array)):
            out.append(value)
            for item in value:
                if hasattr(item, "get_fields_and_field_types"):
                    out += _mutable_parts(item)
    return out


def test_a_copy_equals_the_message_and_shares_no_mutable_part_with_it() -> None:
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import Vector3, WrenchStamped
    from sensor_msgs.msg import JointState

    from piezo_msgs.msg import ControllerState, GraspStatus
    from piezo_ros.nodes.local_bus import copy_message

    w = WrenchStamped()
    w.header.stamp.sec, w.header.frame_id = 7, "g"
    w.wrench.force.x, w.wrench.torque.z = 1.5, -2.0
    js = JointState(name=["a", "b"], position=[1.0, 2.0], velocity=[3.0, 4.0])
    diag = DiagnosticArray(status=[DiagnosticStatus(name="s", values=[KeyValue(key="k")])])
    state = ControllerState(status="ok", error=0.25)
    status = GraspStatus(event="e")
    status.phase.id = 3

    class Vector3Plus(Vector3):  # a nested value of another class than its field's
        pass

    odd = WrenchStamped()
    odd.wrench.force = Vector3Plus(x=5.0)
    for msg in (w, js, diag, state, status, odd):
        copy = copy_message(msg)
        assert copy == msg and type(copy) is type(msg)
        ids = {id(x) for x in _mutable_parts(msg)}
        assert not ids & {id(x) for x in _mutable_parts(copy)}, type(msg).__name__
    assert type(copy_message(odd).wrench.force) is Vector3Plus


def test_dds_gets_the_message_only_while_a_reader_outside_listens() -> None:
    from piezo_ros.nodes.local_bus import LocalBus

    bus, got = LocalBus(), []
    pub = _pub(bus, "/a")
    _sub(bus, "/a", got.append)
    pub.publish(_s("1"))
    assert pub.real.sent == []
    assert pub.get_subscription_count() == 1  # the one in the process
    pub.real.outside = 2
    assert pub.get_subscription_count() == 3  # asks the RMW now
    pub.publish(_s("2"))
    assert [m.data for m in pub.real.sent] == ["2"]
    bus.drain()
    assert [m.data for m in got] == ["1", "2"]


def test_publish_asks_for_readers_outside_at_most_every_recheck_period(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Within OUTSIDE_RECHECK of the last question a publish uses the count it got; after it,
    the next publish asks again (a reader that left gets nothing more)."""
    from piezo_ros.nodes import local_bus

    clock = [100.0]
    monkeypatch.setattr(local_bus.time, "monotonic", lambda: clock[0])
    bus = local_bus.LocalBus()
    pub = _pub(bus, "/a", outside=1)
    pub.publish(_s("1"))  # asks: one reader outside
    pub.real.outside = 0
    clock[0] += 0.5 * local_bus.OUTSIDE_RECHECK
    pub.publish(_s("2"))  # the count of the last question
    clock[0] += local_bus.OUTSIDE_RECHECK
    pub.publish(_s("3"))  # asks again: nobody outside
    assert [m.data for m in pub.real.sent] == ["1", "2"]
    pub.real.outside = 1
    assert pub.get_subscription_count() == 1  # asks at once, and publish uses it
    pub.publish(_s("4"))
    assert [m.data for m in pub.real.sent] == ["1", "2", "4"]


def test_has_publishers_and_subscribers_answer_in_process_first() -> None:
    """The per-sample questions of the nodes: true from the bus's own endpoints, else the
    RMW's counts (rclpy endpoints outside the bus too)."""
    from std_msgs.msg import String

    from piezo_ros.nodes.local_bus import LocalBus, has_publishers, has_subscribers

    bus = LocalBus()
    pub = _pub(bus, "/a")
    lonely = _pub(bus, "/b")
    sub = _sub(bus, "/a", lambda m: None)
    assert has_subscribers(pub) and has_publishers(sub)
    assert not has_subscribers(lonely)
    lonely.real.outside = 1
    assert has_subscribers(lonely)
    assert has_subscribers(lonely.real) and not has_subscribers(_RealPub("/c", String, _qos()))


def test_a_late_latched_subscription_gets_the_history_a_volatile_one_does_not() -> None:
    from piezo_ros.nodes.local_bus import LocalBus

    bus, latched, volatile = LocalBus(), [], []
    pub = _pub(bus, "/status", _qos(2, latched=True))
    for i in range(3):
        pub.publish(_s(str(i)))
    assert [m.data for m in pub.real.sent] == ["0", "1", "2"]  # DDS history for outside
    _sub(bus, "/status", lambda m: latched.append(m.data), _qos(10, latched=True))
    _sub(bus, "/status", lambda m: volatile.append(m.data), _qos(10))
    bus.drain()
    assert latched == ["1", "2"]  # the publisher's depth
    assert volatile == []


def test_a_pair_dds_would_refuse_is_not_connected_and_is_logged() -> None:
    from piezo_ros.nodes.local_bus import LocalBus

    bus, got = LocalBus(), []
    pub = _pub(bus, "/a", _qos(best=True))
    sub = _sub(bus, "/a", got.append, _qos())  # reliable reader, best-effort writer
    pub.publish(_s("1"))
    bus.drain()
    assert got == []
    assert sub.get_publisher_count() == 0
    assert "QoS mismatch on '/a'" in sub.node.logger.errors[0]


def test_a_raw_subscription_gets_cdr_that_decodes_to_the_message() -> None:
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from piezo_ros.bag import make_typestore
    from piezo_ros.nodes.local_bus import LocalBus

    bus, got = LocalBus(), []
    pub = _pub(bus, "/js", msg_type=JointState)
    _sub(bus, "/js", got.append, msg_type=JointState, raw=True)
    js = JointState(name=["tip"], position=[1.5e-5], velocity=[-2.0], effort=[])
    js.header.stamp.nanosec = 500_000
    pub.publish(js)
    bus.drain()
    (data,) = got
    assert isinstance(data, bytes)
    assert deserialize_message(data, JointState) == js
    back = make_typestore().deserialize_cdr(data, "sensor_msgs/msg/JointState")  # exact size
    assert back.name == ["tip"] and back.position.tolist() == [1.5e-5]


def test_removed_subscription_gets_nothing_queued_for_it() -> None:
    from piezo_ros.nodes.local_bus import LocalBus

    bus, got = LocalBus(), []
    pub = _pub(bus, "/a")
    sub = _sub(bus, "/a", got.append)
    pub.publish(_s("1"))
    bus.remove_subscription(sub)
    pub.publish(_s("2"))
    bus.drain()
    assert got == []
    assert pub.get_subscription_count() == 0


_DDS_SCRIPT = textwrap.dedent("""
    import time
    import rclpy
    from std_msgs.msg import String
    from rclpy.executors import SingleThreadedExecutor
    from piezo_ros.nodes.container import _composed
    from piezo_ros.nodes.local_bus import LocalBus, ignore_local_profile
    from piezo_ros.nodes.params import ParameterizedNode

    profile = ignore_local_profile()
    assert profile is not None
    rclpy.init()
    bus = LocalBus()

    class Talker(ParameterizedNode):
        def __init__(self):
            super().__init__("talker")
            self.pub = self.create_publisher(String, "/bus_test", 10)

    class Listener(ParameterizedNode):
        def __init__(self):
            super().__init__("listener")
            self.got = []
            self.create_subscription(String, "/bus_test", lambda m: self.got.append(m.data), 10)

    talker = _composed(Talker, [], bus)()
    listener = _composed(Listener, [], bus)()
    ex = SingleThreadedExecutor()
    ex.add_node(talker)
    ex.add_node(listener)

    def spin(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            bus.drain()
            ex.spin_once(timeout_sec=0.01)

    for i in range(5):
        talker.pub.publish(String(data=f"in{i}"))
    spin(1.0)
    dds = talker.pub.real.get_subscription_count()
    print("graph", talker.count_subscribers("/bus_test"), "dds", dds)
    print("local", listener.got)

    outside_ctx = rclpy.Context()
    rclpy.init(context=outside_ctx)
    outside = rclpy.create_node("outside", context=outside_ctx)
    heard = []
    outside.create_subscription(String, "/bus_test", lambda m: heard.append(m.data), 10)
    out_pub = outside.create_publisher(String, "/bus_test", 10)
    out_ex = SingleThreadedExecutor(context=outside_ctx)
    out_ex.add_node(outside)
    end = time.monotonic() + 20
    while talker.pub.real.get_subscription_count() < 1 and time.monotonic() < end:
        spin(0.05)
    while out_pub.get_subscription_count() < 1 and time.monotonic() < end:
        out_ex.spin_once(timeout_sec=0.05)
    for i in range(5):
        talker.pub.publish(String(data=f"both{i}"))
    out_pub.publish(String(data="from_outside"))
    end = time.monotonic() + 20
    while (len(heard) < 5 or len(listener.got) < 11) and time.monotonic() < end:
        spin(0.02)
        out_ex.spin_once(timeout_sec=0.01)
    spin(0.5)
    print("local", listener.got)
    print("outside", heard)
    profile.unlink()
""")


def test_in_process_delivery_once_and_dds_only_for_readers_outside() -> None:
    """In the container's participant: 5 messages reach the in-process listener once each
    and DDS has no reader for them (the graph still lists the listener); with a reader in
    another participant, it gets the next 5 through DDS while the listener still gets each
    once, and a message from outside reaches the listener through DDS."""
    proc = run_code(_DDS_SCRIPT, timeout=120.0)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.splitlines()
    assert lines[0] == "graph 1 dds 0", lines
    assert lines[1] == "local " + str([f"in{i}" for i in range(5)]), lines
    local = ast.literal_eval(lines[2].removeprefix("local "))
    outside = ast.literal_eval(lines[3].removeprefix("outside "))
    both = [f"both{i}" for i in range(5)]
    assert sorted(local) == sorted([f"in{i}" for i in range(5)] + both + ["from_outside"])
    assert [m for m in local if m.startswith("both")] == both  # once each, in order
    assert outside == both  # its own message is not echoed back to it


_CDR_SCRIPT = textwrap.dedent("""
    import time
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import WrenchStamped
    from piezo_msgs.msg import Command, ControllerState, ForceEstimate, GraspStatus, Reference
    from sensor_msgs.msg import JointState
    from piezo_ros.nodes.local_bus import CdrSerializer

    rclpy.init()
    node = rclpy.create_node("cdr")
    cdr = CdrSerializer()
    w = WrenchStamped()
    w.wrench.force.x = 0.02
    kv = KeyValue(key="k", value="v")
    msgs = [
        JointState(name=["tip"], position=[1e-5], velocity=[-0.5]),
        Command(data=2.5),
        Reference(name=["tip"], position=[1e-5], force=[float("nan")], hold=[True]),
        ControllerState(algorithm="dsmc", command=1.0, saturated=True),
        ForceEstimate(),
        GraspStatus(),
        w,
        DiagnosticArray(status=[DiagnosticStatus(level=b"\\x01", name="p", values=[kv])]),
    ]
    for i, msg in enumerate(msgs):
        got = []
        pub = node.create_publisher(type(msg), f"/cdr{i}", 10)
        node.create_subscription(type(msg), f"/cdr{i}", got.append, 10, raw=True)
        end = time.monotonic() + 10
        while not got and time.monotonic() < end:
            pub.publish(msg)
            rclpy.spin_once(node, timeout_sec=0.05)
        print(type(msg).__name__, got[0] == cdr(msg))
""")


def test_cdr_of_the_graphs_types_is_what_dds_hands_a_raw_reader() -> None:
    """The recorder's bytes are the same composed (bus) as in processes (DDS)."""
    proc = run_code(_CDR_SCRIPT, timeout=120.0)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [line.split() for line in proc.stdout.splitlines()]
    assert len(rows) == 8
    assert all(ok == "True" for _, ok in rows), rows


_CLOCK_SCRIPT = textwrap.dedent("""
    import rclpy
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from piezo_ros.nodes.local_bus import LocalBus, _ClockRun

    rclpy.init()
    bus = LocalBus()

    class BusNode(Node):  # as the container's nodes: every endpoint on the bus
        def create_publisher(self, *a, **k):
            return bus.add_publisher(self, super().create_publisher(*a, **k))

        def create_subscription(self, t, topic, cb, *a, **k):
            real = super().create_subscription(t, topic, cb, *a, **k)
            return bus.add_subscription(self, real, cb)

    sim = [Parameter("use_sim_time", value=True)]
    a = BusNode("a", parameter_overrides=sim)
    b = BusNode("b", parameter_overrides=sim)
    seen = []
    c = BusNode("c")  # its own /clock callback, between b's and d's TimeSource
    def clocks():
        return [n.get_clock().now().nanoseconds for n in (a, b, d)]

    c.create_subscription(Clock, "/clock", lambda m: seen.append(clocks()), 1)
    d = BusNode("d", parameter_overrides=sim)
    plant = BusNode("plant")
    pub = plant.create_publisher(Clock, "/clock", 10)
    print("plan", [type(x).__name__ for x in pub.plan])
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = 1, 500_000_000
    pub.publish(msg)
    print("before", clocks())
    print("drained", bus.drain(), bus.delivered)
    print("after", clocks())
    print("seen", seen)
    bus.remove_node(a)
    msg.clock.sec = 2
    pub.publish(msg)
    bus.drain()
    print("removed", clocks())
""")


def test_time_sources_in_a_row_share_one_clock_delivery() -> None:
    """Nodes with use_sim_time on the bus: consecutive TimeSource subscriptions of /clock are
    one delivery (a _ClockRun), another /clock subscriber between them keeps its place (it sees
    the clocks of the nodes before it set, those after it not yet), every node's clock reads
    the message's time, and a removed node's clock stays where it was."""
    proc = run_code(_CLOCK_SCRIPT, timeout=120.0)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = dict(line.split(" ", 1) for line in proc.stdout.splitlines())
    assert ast.literal_eval(out["plan"]) == ["_ClockRun", "LocalSubscription", "LocalSubscription"]
    assert ast.literal_eval(out["before"]) == [0, 0, 0]
    assert out["drained"] == "3 4"  # three deliveries, four callbacks (a and b as one)
    assert ast.literal_eval(out["after"]) == [1_500_000_000] * 3
    assert ast.literal_eval(out["seen"]) == [[1_500_000_000, 1_500_000_000, 0]]
    assert ast.literal_eval(out["removed"]) == [1_500_000_000, 2_500_000_000, 2_500_000_000]
