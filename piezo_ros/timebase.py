"""The one place where int nanoseconds (ROS, bags) and float seconds (the core) meet.

Stamps (builtin_interfaces/Time: ``sec``, ``nanosec``) are read and filled here too, for message
objects of rclpy and of rosbags alike (bags are read without rclpy).  Nodes read low-rate stamps
with ``rclpy.time.Time.from_msg``; per-sample callbacks use :func:`stamp_to_ns` and
:func:`set_stamp`: ``Time.from_msg(stamp).nanoseconds`` takes about 13 us against 3 us here,
and a lock-step sample leaves the plant about 16 us of Python.
"""

from __future__ import annotations

from typing import Any

__all__ = ["NS_PER_S", "format_ns", "ns_to_s", "s_to_ns", "set_stamp", "split_ns", "stamp_to_ns"]

NS_PER_S = 1_000_000_000


def s_to_ns(t_s: float) -> int:
    """Seconds -> int nanoseconds, rounded to the nearest nanosecond."""
    return round(t_s * NS_PER_S)


def ns_to_s(t_ns: int) -> float:
    """Int nanoseconds -> float seconds."""
    return t_ns / NS_PER_S


def split_ns(t_ns: int) -> tuple[int, int]:
    """Int nanoseconds -> (sec, nanosec) as in builtin_interfaces/Time."""
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    return sec, nanosec


def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time-like object (``sec``, ``nanosec``) -> int nanoseconds.

    An rclpy message is read through its slots (``_sec``): its properties are Python calls,
    and the graph reads a dozen stamps per sample (0.39 -> 0.22 us a call)."""
    try:
        return int(stamp._sec) * NS_PER_S + int(stamp._nanosec)
    except AttributeError:  # rosbags' messages, other Time-likes
        return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def set_stamp(stamp: Any, t_ns: int) -> None:
    """Fill a builtin_interfaces/Time-like object in place from int nanoseconds."""
    stamp.sec, stamp.nanosec = split_ns(t_ns)


def format_ns(t_ns: int) -> str:
    """Int nanoseconds as exact decimal seconds text (``12.000500000``)."""
    sec, nanosec = split_ns(t_ns)
    return f"{sec}.{nanosec:09d}"
