"""The one place where int nanoseconds (ROS, bags) and float seconds (the core) meet."""
from __future__ import annotations

from typing import Any

__all__ = ["NS_PER_S", "ns_to_s", "s_to_ns", "split_ns", "stamp_to_ns"]

NS_PER_S = 1_000_000_000


def s_to_ns(t_s: float) -> int:
    """Seconds -> int nanoseconds, rounded to the nearest nanosecond."""
    return int(round(t_s * NS_PER_S))


def ns_to_s(t_ns: int) -> float:
    """Int nanoseconds -> float seconds."""
    return t_ns / NS_PER_S


def split_ns(t_ns: int) -> tuple[int, int]:
    """Int nanoseconds -> (sec, nanosec) as in builtin_interfaces/Time."""
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    return sec, nanosec


def stamp_to_ns(stamp: Any) -> int:
    """builtin_interfaces/Time-like object (``sec``, ``nanosec``) -> int nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)
