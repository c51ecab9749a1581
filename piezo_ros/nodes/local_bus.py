"""In-process delivery of the composed container: messages between its nodes skip the RMW.

In one container process every message from one node to another used to go down into the RMW
and back up again: serialise, take, deserialise, one executor event per subscriber.  That was
about two thirds of the composed graph's CPU time.  rclcpp's intra-process manager avoids it
by handing the message object to the subscriptions of the same process; this bus does the same
for rclpy nodes:

- every publisher and subscription the container's nodes create (``create_publisher``,
  ``create_subscription``, so ``watched_publisher`` / ``watched_subscription`` and rclpy's own
  /clock and /parameter_events endpoints too) is registered by resolved topic name and type;
- ``publish`` copies the message once (publishers refill their message objects) and queues
  ``(subscription, message)`` for every compatible subscription of the process, in a FIFO
  that the container's spin loop drains between executor events: a callback is never called
  from inside ``publish``;
- the message still goes to DDS when a reader outside the process matched the publisher.  The
  container's DDS participant ignores its own endpoints (Fast DDS ``ignore_local_endpoints``,
  :func:`ignore_local_profile`), so a publisher's matched count is of outside readers only and
  no in-process reader also gets the DDS copy; readers in the process still get what
  publishers outside it send, through DDS as before;
- QoS as DDS would apply it: incompatible pairs are not connected (logged, as the DDS event
  would be), KEEP_LAST depth N keeps the newest N queued messages per subscription, KEEP_ALL
  drops none, a TRANSIENT_LOCAL publisher hands its last ``depth`` messages to a
  TRANSIENT_LOCAL subscription created later (and always writes to DDS too, whose history
  serves late readers outside the process).  A raw subscription (the recorder) gets the CDR
  bytes, serialised once per message (:class:`CdrSerializer`);
- /clock to the TimeSources of several nodes (``use_sim_time``) subscribed one after the other
  is one delivery that sets each node's clocks in turn (:class:`_ClockRun`).

Services, actions, parameters, timers and the graph (``count_publishers``, ...) stay on the
executor and the RMW; the graph still lists every endpoint of the process.
"""

from __future__ import annotations

import importlib
import os
import struct
import tempfile
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSCompatibility, qos_check_compatible
from rclpy.serialization import deserialize_message
from rclpy.subscription import Subscription
from rclpy.time import Time
from rclpy.time_source import TimeSource
from rosidl_parser.definition import (  # type: ignore[import-untyped]
    AbstractNestedType,
    AbstractString,
    AbstractWString,
    Array,
    BasicType,
    NamespacedType,
)

__all__ = [
    "CdrSerializer",
    "LocalBus",
    "LocalPublisher",
    "LocalSubscription",
    "copy_message",
    "has_publishers",
    "has_subscribers",
    "ignore_local_profile",
]

# Fast DDS participant profile: endpoints of this participant never match each other
_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="piezo_container" is_default_profile="true">
      <rtps>
        <propertiesPolicy>
          <properties>
            <property><name>fastdds.ignore_local_endpoints</name><value>true</value></property>
          </properties>
        </propertiesPolicy>
      </rtps>
    </participant>
  </profiles>
</dds>
"""
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def ignore_local_profile(environ: dict[str, str] | None = None) -> Path | None:
    """Write the Fast DDS profile that makes this process's participant ignore its own
    endpoints and point ``environ`` (os.environ) at it; call before ``rclpy.init``.

    Returns the file (the caller removes it), or None when the bus cannot be used: another RMW
    than Fast DDS, or a profiles file the user chose (it is not overridden).
    """
    env = os.environ if environ is None else environ
    rmw = env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if rmw not in ("rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp"):
        return None
    if any(env.get(v) for v in PROFILE_VARS):
        return None
    fd, name = tempfile.mkstemp(prefix="piezo_container_", suffix=".xml")
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(_PROFILE)
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = name
    return Path(name)


def copy_message(msg: Any) -> Any:
    """A copy of a ROS message that shares no mutable part with it (what DDS's serialisation
    gives a subscriber): nested messages, lists, array('d') and numpy arrays are copied.

    The copy function of each message class is generated once from its field types (a
    generic per-value walk took twice as long: it is on every in-process message).
    """
    return copier(type(msg))(msg)


def copier(cls: type) -> Callable[[Any], Any]:
    """The copy function of message class ``cls`` (made once; a publisher keeps its own)."""
    copy = _COPIERS.get(cls)
    if copy is None:
        copy = _COPIERS[cls] = _make_copier(cls)
    return copy


_COPIERS: dict[type, Callable[[Any], Any]] = {}


def _make_copier(cls: type) -> Callable[[Any], Any]:
    """The copy function of ``cls``; nested message fields (a Header and its Time, a Wrench
    and its two Vector3) are copied inline, not by a call each (a WrenchStamped made six); a
    nested value of another class than its field's goes through :func:`copy_message`."""
    lines = ["def copy(m):"]
    scope: dict[str, Any] = {"copy_message": copy_message}
    names = iter(range(1 << 30))  # local variable numbers

    def emit(c: type, src: str, dst: str, indent: str) -> None:
        """``dst = copy of src``, ``src`` known to be a ``c``."""
        i = next(names)
        scope[f"C{i}"], scope[f"new{i}"] = c, c.__new__
        lines.append(f"{indent}{dst} = new{i}(C{i})")
        slots = list(c.__slots__)  # type: ignore[attr-defined]
        types = dict(zip(slots, c.SLOT_TYPES, strict=False))  # type: ignore[attr-defined]
        for slot in slots:
            t = types.get(slot)  # _check_fields has none: a bool
            if isinstance(t, NamespacedType):
                sub = _message_class(t)
                j, v, n = next(names), f"v{next(names)}", f"n{next(names)}"
                scope[f"T{j}"] = sub
                lines.append(f"{indent}{v} = {src}.{slot}")
                lines.append(f"{indent}if type({v}) is T{j}:")
                emit(sub, v, n, indent + "    ")
                lines.append(f"{indent}else:")
                lines.append(f"{indent}    {n} = copy_message({v})")
                lines.append(f"{indent}{dst}.{slot} = {n}")
                continue
            if isinstance(t, AbstractNestedType):
                if isinstance(t.value_type, NamespacedType):
                    expr = f"[copy_message(x) for x in {src}.{slot}]"
                elif isinstance(t, Array):
                    expr = f"{src}.{slot}.copy()"  # numpy array, or list of strings
                else:
                    expr = f"{src}.{slot}[:]"  # array.array or list
            else:
                expr = f"{src}.{slot}"
            lines.append(f"{indent}{dst}.{slot} = {expr}")

    emit(cls, "m", "n", "    ")
    lines.append("    return n")
    exec("\n".join(lines), scope)  # code from the message's own field list
    copier: Callable[[Any], Any] = scope["copy"]
    return copier


_BASIC = {  # rosidl basic type -> struct format (little endian)
    "double": "d",
    "float": "f",
    "int8": "b",
    "uint8": "B",
    "char": "B",
    "int16": "h",
    "uint16": "H",
    "int32": "i",
    "uint32": "I",
    "int64": "q",
    "uint64": "Q",
    "boolean": "?",
}
_PAD = [bytes(n) for n in range(8)]
_CDR_LE = b"\x00\x01\x00\x00"  # encapsulation header: CDR, little endian


def _write_cdr(msg: Any, buf: bytearray) -> None:
    """Append ``msg`` as CDR (alignment relative to the byte after the 4-byte header)."""
    cls = type(msg)
    write = _WRITERS.get(cls)
    if write is None:
        write = _WRITERS[cls] = _make_writer(cls)
    write(msg, buf)


_WRITERS: dict[type, Callable[[Any, bytearray], None]] = {}


def _make_writer(cls: type) -> Callable[[Any, bytearray], None]:
    """A CDR writer for one message class, generated from its field types.

    Fixed-size fields in a row (nested messages flattened: a Header's stamp, a Time, the
    doubles and bools of a state message), and the uint32 length before each string and
    sequence, are written by one precompiled ``struct.Struct`` per start offset modulo 8,
    padding included: one pack call instead of one pack and one alignment test per field.
    Fields are read through the message's slots (``m._header``), not its properties: a
    property is a Python call, and the recorder's copies of every sample were a tenth of the
    composed graph's time.
    """
    lines = ["def write(m, b):"]
    run: list[tuple[str, str]] = []  # fixed-size fields not yet written: (expression, format)
    structs: list[list[struct.Struct]] = []  # per run: one Struct per start offset mod 8
    names = iter(range(1 << 30))  # local variable numbers

    def local(expr: str, indent: str = "    ") -> str:
        name = f"v{next(names)}"
        lines.append(f"{indent}{name} = {expr}")
        return name

    def flush() -> None:
        if not run:
            return
        structs.append([struct.Struct(_run_format(run, start)) for start in range(8)])
        args = ", ".join(e for e, _ in run)
        lines.append(f"    b += runs[{len(structs) - 1}][(len(b) - 4) & 7].pack({args})")
        run.clear()

    def fields(c: type, prefix: str) -> None:
        names_ = list(c.get_fields_and_field_types())  # type: ignore[attr-defined]
        if not names_:
            run.append(("0", "B"))  # an empty message holds one dummy byte
        for name, t in zip(names_, c.SLOT_TYPES, strict=True):  # type: ignore[attr-defined]
            v = f"{prefix}._{name}"
            if isinstance(t, BasicType) and t.typename != "octet":
                run.append((v, _BASIC[t.typename]))
            elif isinstance(t, NamespacedType):
                fields(_message_class(t), v)
            elif isinstance(t, BasicType):  # octet
                flush()
                lines.append(f"    b += {v}")
            elif isinstance(t, AbstractNestedType):
                sequence(c, name, t, v)
            elif isinstance(t, AbstractString) and not isinstance(t, AbstractWString):
                e = local(f"{v}.encode()")
                run.append((f"len({e}) + 1", "I"))  # the length joins the run
                flush()
                lines.append(f"    b += {e}; b += nul")
            else:
                msg = f"{c.__name__}.{name}: no CDR writer for {type(t).__name__}"
                raise TypeError(msg)

    def sequence(c: type, name: str, t: Any, v: str) -> None:
        vt = t.value_type
        seq = local(v)
        if not isinstance(t, Array):
            run.append((f"len({seq})", "I"))
        flush()
        if isinstance(vt, BasicType) and vt.typename == "octet":
            lines.append(f"    b += b''.join({seq})")
        elif isinstance(vt, BasicType) and vt.typename == "boolean":
            lines.append(f"    b += bytes({seq})")
        elif isinstance(vt, BasicType):
            size = struct.calcsize(_BASIC[vt.typename])
            lines.append(f"    if len({seq}):")
            if size > 1:
                lines.append(f"        b += pad[(4 - len(b)) & {size - 1}]")
            lines.append(f"        b += {seq}.tobytes()")  # array.array / numpy, native LE
        elif isinstance(vt, NamespacedType):
            lines.append(f"    for x in {seq}: cdr(x, b)")
        elif isinstance(vt, AbstractString) and not isinstance(vt, AbstractWString):
            lines.append(f"    for x in {seq}:")
            lines.append("        e = x.encode()")
            lines.append("        b += pad[-len(b) & 3]; b += u32(len(e) + 1); b += e; b += nul")
        else:
            msg = f"{c.__name__}.{name}: no CDR writer for {type(vt).__name__}"
            raise TypeError(msg)

    fields(cls, "m")
    flush()
    scope: dict[str, Any] = {
        "u32": struct.Struct("<I").pack,
        "pad": _PAD,
        "nul": b"\x00",
        "cdr": _write_cdr,
        "runs": structs,
    }
    exec("\n".join(lines), scope)  # code from the message's own field list
    write: Callable[[Any, bytearray], None] = scope["write"]
    return write


def _run_format(run: list[tuple[str, str]], start: int) -> str:
    """struct format of fixed-size fields written from offset ``start`` (mod 8): each field
    aligned to its size, as CDR does, by pad bytes ("x")."""
    fmt, offset = "<", start
    for _, f in run:
        size = struct.calcsize(f)
        gap = -offset % size
        fmt += "x" * gap + f
        offset += gap + size
    return fmt


def _message_class(t: Any) -> type:
    """The Python class of a rosidl NamespacedType (``builtin_interfaces/msg/Time`` -> Time)."""
    module = importlib.import_module(".".join(t.namespaces))
    msg_class: type = getattr(module, t.name)
    return msg_class


class CdrSerializer:
    """CDR bytes of rclpy messages for a raw subscription (the recorder) in the process.

    rclpy's ``serialize_message`` is no substitute for what DDS hands a raw reader: its buffer
    is the estimated size, with uninitialised padding bytes, so bags would hold trailing
    garbage that rosbags refuses.  A writer generated per message class (struct, zero padding)
    gives the bytes Fast DDS gives (``test_nodes_local_bus.py`` compares them for the graph's
    types); the rosbags typestore's serialiser did too, at three times the cost (a quarter of
    the composed graph's CPU time went into the recorder's copies).
    """

    def __call__(self, msg: Any) -> bytes:
        """The CDR message (little endian, with its encapsulation header)."""
        buf = bytearray(_CDR_LE)
        _write_cdr(msg, buf)
        return bytes(buf)


OUTSIDE_RECHECK = 0.05
"""[s] A publisher asks the RMW for readers outside the process at most this often (and on
``get_subscription_count``): a reader outside gets messages from this long after its match on."""


def has_publishers(sub: Any) -> bool:
    """``sub.get_publisher_count() > 0``; a publisher in the process answers without asking
    the RMW (nodes ask it per sample).  Any rclpy Subscription, on the bus or not."""
    return bool(getattr(sub, "local_publishers", 0)) or sub.get_publisher_count() > 0


def has_subscribers(pub: Any) -> bool:
    """``pub.get_subscription_count() > 0``, answered in the process when it can (as
    :func:`has_publishers`)."""
    return bool(getattr(pub, "local", None)) or pub.get_subscription_count() > 0


def _can_connect(pub_qos: Any, sub_qos: Any) -> bool:
    compat, _ = qos_check_compatible(pub_qos, sub_qos)
    return bool(compat != QoSCompatibility.ERROR)


def _time_source(callback: Callable[..., Any]) -> Any:
    """The rclpy TimeSource whose ``clock_callback`` ``callback`` is (None for any other)."""
    owner = getattr(callback, "__self__", None)
    if not isinstance(owner, TimeSource) or getattr(callback, "__func__", None) is not (
        TimeSource.clock_callback
    ):
        return None
    if not hasattr(owner, "_associated_clocks") or not hasattr(Time(), "_time_handle"):
        return None  # another rclpy: one delivery each
    return owner


class _ClockRun:
    """Consecutive TimeSource subscriptions of one /clock publisher in the process (every node
    with ``use_sim_time``), delivered as one: one Time for all, then each member's clocks set
    as its own ``TimeSource.clock_callback`` sets them, members in order.  Five nodes took a
    delivery, a Time and a callback each per sample (6 % of the composed graph's time)."""

    raw = False
    with_info = False

    def __init__(self, bus: LocalBus, members: list[LocalSubscription]) -> None:
        self._bus = bus
        self.members = members
        self.depth = members[0].depth
        self.pending: deque[list[Any]] = deque()
        self.received = 0
        self.dispatch = self.callback  # what the drain calls with a queued message

    @property
    def count(self) -> int:
        """Callbacks per delivery (the members)."""
        return len(self.members)

    def callback(self, msg: Any) -> None:
        """TimeSource.clock_callback of every member, the Time made once.  Each clock is set
        through its rcl handle, as ``Clock.set_ros_time_override`` does after its type check
        and use count (1.8 -> 0.5 us a clock; the executor runs the nodes in one thread)."""
        t = Time.from_msg(msg.clock)
        handle = t._time_handle
        for sub in self.members:
            source = sub.clock_source
            source._last_time_set = t
            for clock in source._associated_clocks:
                clock.handle.set_ros_time_override(handle)
        self._bus.delivered += len(self.members) - 1

    def deliver(self, msg: Any) -> None:
        """As LocalSubscription.deliver."""
        self.received += 1
        self.callback(msg)


class LocalSubscription:
    """An rclpy Subscription of a container node with its in-process queue.

    ``real`` is the DDS subscription (for publishers outside the process); attributes not
    defined here are the real one's.
    """

    def __init__(self, bus: LocalBus, node: Any, real: Any, callback: Callable[..., Any]):
        self._bus = bus
        self.node = node
        self.real = real
        self.callback = callback
        self.topic = real.topic_name
        self.msg_type = real.msg_type
        self.raw = bool(real.raw)
        qos = real.qos_profile
        self.qos = qos
        self.depth = qos.depth if qos.history != HistoryPolicy.KEEP_ALL else 0
        # queued [message, alive, pending, dispatch] entries (LocalBus.enqueue), oldest first
        self.pending: deque[list[Any]] = deque()
        self.local_publishers = 0  # connected in-process publishers
        self.with_info = real._callback_type == Subscription.CallbackType.WithMessageInfo
        self.received = 0  # messages given with a MessageInfo (its sequence numbers)
        # what the drain calls with a queued message: the callback itself, one call less
        self.dispatch: Callable[[Any], None] = self.deliver if self.with_info else callback
        self.count = 1  # callbacks per delivery
        # a node's TimeSource on /clock: consecutive ones share one delivery (_ClockRun)
        self.clock_source: Any = (
            _time_source(callback) if not self.raw and not self.with_info else None
        )
        self.runs: list[_ClockRun] = []  # the runs this subscription is a member of

    def __getattr__(self, name: str) -> Any:
        return getattr(self.real, name)

    def get_publisher_count(self) -> int:
        """Matched publishers: those of the process on this topic plus those outside."""
        return self.local_publishers + int(self.real.get_publisher_count())

    def destroy(self) -> bool:
        """Destroy the DDS subscription and leave the bus (as Subscription.destroy)."""
        self._bus.remove_subscription(self)
        return bool(self.node.destroy_subscription(self.real))

    def deliver(self, msg: Any) -> None:
        """Run the callback on one queued message (the drain calls ``dispatch``: this for a
        callback that takes a MessageInfo, the callback itself for any other)."""
        if self.with_info:
            self.received += 1
            now = time.time_ns()
            info = {
                "source_timestamp": now,
                "received_timestamp": now,
                "publication_sequence_number": self.received,
                "reception_sequence_number": self.received,
            }
            self.callback(msg, info)
        else:
            self.callback(msg)


class LocalPublisher:
    """An rclpy Publisher of a container node: in-process subscriptions get the message through
    the bus, DDS only when a reader outside the process matched (``real`` is the DDS one)."""

    def __init__(self, bus: LocalBus, node: Any, real: Any) -> None:
        self._bus = bus
        self.node = node
        self.real = real
        self.topic = real.topic_name
        self.msg_type = real.msg_type
        self.qos = real.qos_profile
        latched = self.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        self.history: deque[Any] | None = deque(maxlen=max(1, self.qos.depth)) if latched else None
        self._copy = copier(self.msg_type)
        self.local: list[LocalSubscription] = []  # connected in-process subscriptions
        # what one publish queues: ``local``, consecutive TimeSource subscriptions as one run
        self.plan: list[LocalSubscription | _ClockRun] = []
        self._lifecycle = hasattr(real, "is_activated")  # a LifecyclePublisher
        self._outside = 0  # DDS-matched readers (outside the process), as last asked
        self._ask_at = 0.0  # monotonic time [s] from which publish asks the RMW again

    def __getattr__(self, name: str) -> Any:
        return getattr(self.real, name)

    def get_subscription_count(self) -> int:
        """Matched subscriptions: those of the process on this topic plus those outside."""
        return len(self.local) + self._outside_readers(time.monotonic(), ask=True)

    def _outside_readers(self, now: float, *, ask: bool = False) -> int:
        """The RMW's matched count (readers outside), asked at most every OUTSIDE_RECHECK
        seconds by publish: the question costs 3-9 us, a dozen publishes per sample."""
        if ask or now >= self._ask_at:
            self._outside = int(self.real.get_subscription_count())
            self._ask_at = now + OUTSIDE_RECHECK
        return self._outside

    def publish(self, msg: Any) -> None:
        """Queue a copy for the in-process subscriptions; publish to DDS if anyone outside
        listens.  Like rclpy's publish, a message of another type is a TypeError."""
        if self._lifecycle and not self.real.is_activated:
            self.real.publish(msg)  # an inactive lifecycle publisher: rclpy logs and drops
            return
        history = self.history
        if self.local or history is not None:
            if type(msg) is self.msg_type:
                local = self._copy(msg)
            elif isinstance(msg, self.msg_type):
                local = copy_message(msg)
            elif isinstance(msg, bytes):
                local = deserialize_message(msg, self.msg_type)
            else:
                text = f"Expected {self.msg_type}, got {type(msg)}"
                raise TypeError(text)
            if history is not None:
                history.append(local)
            if self.local:
                self._bus.enqueue(self.plan, local)
        # a latched publisher always writes: its DDS history serves late readers outside
        if history is not None or self._outside_readers(time.monotonic()):
            self.real.publish(msg)

    def destroy(self) -> bool:
        """Destroy the DDS publisher and leave the bus (as Publisher.destroy)."""
        self._bus.remove_publisher(self)
        return bool(self.node.destroy_publisher(self.real))


class LocalBus:
    """The publishers and subscriptions of the container's nodes, and the delivery FIFO."""

    def __init__(self) -> None:
        self.publishers: list[LocalPublisher] = []
        self.subscriptions: list[LocalSubscription] = []
        # [message, alive, the subscription's pending, its dispatch] per delivery, in publish
        # order; the subscription's ``pending`` holds the same lists (KEEP_LAST marks its
        # oldest dead)
        self._fifo: deque[list[Any]] = deque()
        self.delivered = 0
        self.dropped = 0  # KEEP_LAST overflow, over all subscriptions
        self._cdr: CdrSerializer | None = None  # made for the first raw subscription
        self._wake: Callable[[bool], None] | None = None
        self._scheduled = False  # the wake-up timer runs

    # -- registration ------------------------------------------------------------------
    def add_publisher(self, node: Any, real: Any) -> LocalPublisher:
        """Wrap a new rclpy Publisher and connect it to the compatible subscriptions."""
        pub = LocalPublisher(self, node, real)
        self.publishers.append(pub)
        for sub in self.subscriptions:
            self._connect(pub, sub, latched=False)
        return pub

    def add_subscription(
        self, node: Any, real: Any, callback: Callable[..., Any]
    ) -> LocalSubscription:
        """Wrap a new rclpy Subscription; a TRANSIENT_LOCAL one gets the latched history."""
        sub = LocalSubscription(self, node, real, callback)
        self.subscriptions.append(sub)
        for pub in self.publishers:
            self._connect(pub, sub, latched=True)
        return sub

    def _connect(self, pub: LocalPublisher, sub: LocalSubscription, *, latched: bool) -> None:
        if pub.topic != sub.topic or pub.msg_type is not sub.msg_type:
            return  # another topic, or a type mismatch (TopicTypeGuard reports those)
        if not _can_connect(pub.qos, sub.qos):
            sub.node.get_logger().error(
                f"QoS mismatch on {sub.topic!r}: the publisher of node "
                f"{pub.node.get_name()!r} in this process is incompatible"
            )
            return
        pub.local.append(sub)
        self._replan(pub)
        sub.local_publishers += 1
        if (
            latched
            and pub.history is not None
            and sub.qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        ):
            for msg in pub.history:
                self.enqueue([sub], msg)

    def _replan(self, pub: LocalPublisher) -> None:
        """``pub.plan`` from ``pub.local``: each stretch of consecutive TimeSource
        subscriptions with one depth becomes one :class:`_ClockRun` (same order of effects)."""
        plan: list[LocalSubscription | _ClockRun] = []
        stretch: list[LocalSubscription] = []

        def close() -> None:
            if len(stretch) > 1:
                run = _ClockRun(self, list(stretch))
                for member in stretch:
                    member.runs.append(run)
                plan.append(run)
            else:
                plan.extend(stretch)
            stretch.clear()

        for sub in pub.local:
            if sub.clock_source is None or (stretch and sub.depth != stretch[0].depth):
                close()
            if sub.clock_source is None:
                plan.append(sub)
            else:
                stretch.append(sub)
        close()
        pub.plan = plan

    def remove_publisher(self, pub: LocalPublisher) -> None:
        """Disconnect a publisher (its node destroys the DDS one)."""
        if pub in self.publishers:
            self.publishers.remove(pub)
        for sub in pub.local:
            sub.local_publishers -= 1
        pub.local = []
        pub.plan = []

    def remove_subscription(self, sub: LocalSubscription) -> None:
        """Disconnect a subscription; what is queued for it is dropped."""
        if sub in self.subscriptions:
            self.subscriptions.remove(sub)
        for pub in self.publishers:
            if sub in pub.local:
                pub.local.remove(sub)
                self._replan(pub)
        for run in sub.runs:  # queued clock deliveries go on for the other members
            run.members.remove(sub)
            if not run.members:
                for entry in run.pending:
                    entry[1] = False
        sub.runs = []
        for entry in sub.pending:
            entry[1] = False
        sub.pending.clear()

    def remove_node(self, node: Any) -> None:
        """Disconnect every endpoint of ``node`` (before it is destroyed)."""
        for sub in [s for s in self.subscriptions if s.node is node]:
            self.remove_subscription(sub)
        for pub in [p for p in self.publishers if p.node is node]:
            self.remove_publisher(pub)

    # -- delivery ----------------------------------------------------------------------
    def enqueue(
        self, subs: list[LocalSubscription] | list[LocalSubscription | _ClockRun], msg: Any
    ) -> None:
        """Queue ``msg`` for each of ``subs`` (KEEP_LAST: drop that subscription's oldest)."""
        raw: bytes | None = None
        append = self._fifo.append
        for sub in subs:
            pending = sub.pending
            if sub.raw:
                if raw is None:
                    if self._cdr is None:
                        self._cdr = CdrSerializer()
                    raw = self._cdr(msg)
                entry = [raw, True, pending, sub.dispatch]
            else:
                entry = [msg, True, pending, sub.dispatch]
            if sub.depth and len(pending) >= sub.depth:
                pending.popleft()[1] = False
                self.dropped += sub.count
            pending.append(entry)
            append(entry)
        if not self._scheduled and self._wake is not None:
            self._scheduled = True
            self._wake(True)

    def set_wake(self, wake: Callable[[bool], None] | None) -> None:
        """``wake(True)`` is called when deliveries are queued and no drain is due yet,
        ``wake(False)`` when the queue is empty again: the container starts and stops a
        timer whose events run :meth:`run`."""
        self._wake = wake

    def run(self, budget: float = 0.01) -> None:
        """Drain rounds for up to ``budget`` [s] (the container's timer callback): the
        executor's other events queued meanwhile come before the next slice."""
        end = time.monotonic() + budget
        while self._fifo:
            self.drain()
            if time.monotonic() >= end:
                return
        if self._wake is not None:
            self._scheduled = False
            self._wake(False)

    def __len__(self) -> int:
        """Queued deliveries (dropped ones included until the drain passes them)."""
        return len(self._fifo)

    def drain(self) -> int:
        """Deliver what is queued now, in publish order; returns the number of callbacks.

        Messages published by these callbacks wait for the next drain, so the executor gets
        its turn (timers, services, DDS) between rounds of a chain of in-process messages.
        """
        fifo = self._fifo
        popleft = fifo.popleft
        n = 0
        for _ in range(len(fifo)):
            msg, alive, pending, dispatch = popleft()
            if not alive:
                continue
            pending.popleft()
            dispatch(msg)
            n += 1
        self.delivered += n
        return n
