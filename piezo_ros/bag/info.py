"""``piezo-bag info``: what ``ros2 bag info`` prints, plus per-topic rates, gaps and drops.

Why: a recording of a 2 kHz loop that silently lost samples looks fine in ``ros2 bag info``;
the period statistics show it. Drops are estimated from the header stamps (sample times) where a
topic has them, else from log (arrival) times, which also count scheduler hiccups.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal, NamedTuple

import numpy as np

from piezo_ros.bag.reader import open_bag
from piezo_ros.errors import BagError
from piezo_ros.timebase import NS_PER_S, format_ns, stamp_to_ns

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = [
    "GAP_FACTOR",
    "BagInfo",
    "TopicStats",
    "bag_info",
    "cdr_header_stamp",
    "format_info",
    "period_stats",
]

GAP_FACTOR = 3.0
"""An interval longer than this many median periods is a gap."""


@dataclass(frozen=True, slots=True)
class TopicStats:
    """Counts and timing of one topic.

    ``rate_hz`` is 1 / median period; ``gaps`` counts intervals > GAP_FACTOR periods;
    ``drops`` estimates missing samples as round(span / period) + 1 - count (a burst after a
    stall in arrival times is not a drop); ``metadata_count`` is what metadata.yaml claims
    (-1: none).
    """

    name: str
    msgtype: str
    count: int
    metadata_count: int
    stamp_source: str
    rate_hz: float
    period_s: float
    max_interval_s: float
    gaps: int
    drops: int
    decodable: bool
    reason: str = ""


@dataclass(frozen=True, slots=True)
class BagInfo:
    """A bag's summary: storage, files, times, per-topic statistics and any problems."""

    path: Path
    storage_id: str
    version: int | None
    ros_distro: str
    files: tuple[Path, ...]
    size_bytes: int
    start_ns: int
    end_ns: int
    message_count: int
    topics: tuple[TopicStats, ...]
    problems: tuple[str, ...]

    @property
    def duration_s(self) -> float:
        """End minus start log time [s]."""
        return max(0, self.end_ns - self.start_ns) / NS_PER_S

    @property
    def complete(self) -> bool:
        """True when the bag read without problems."""
        return not self.problems


def period_stats(t_ns: np.ndarray) -> tuple[float, float, int, int]:
    """(median period [s], max interval [s], gaps, drops) of sorted int-ns times."""
    if t_ns.size < 2:
        return float("nan"), float("nan"), 0, 0
    dt = np.diff(np.sort(t_ns)).astype(np.float64) / NS_PER_S
    positive = dt[dt > 0]
    if positive.size == 0:
        return float("nan"), 0.0, 0, 0
    period = float(np.median(positive))
    gaps = int(np.count_nonzero(dt > GAP_FACTOR * period))
    span = float(np.sum(dt))
    drops = max(0, round(span / period) + 1 - int(t_ns.size))
    return period, float(dt.max()), gaps, drops


def bag_info(path: str | Path, *, typestore: Typestore | None = None) -> BagInfo:
    """Summarise a bag by reading every message once (headers decoded for stamps).

    Never raises on a damaged bag: the problems are listed in ``problems``.

    Raises
    ------
    BagError
        The path does not exist or is not a bag.
    """
    bag = open_bag(path, typestore=typestore)
    log: dict[str, list[int]] = {}
    stamp: dict[str, list[int]] = {}
    types: dict[str, str] = {}
    stamped: dict[str, bool] = {}
    for conn, t_ns, data in bag.raw_messages():
        log.setdefault(conn.topic, []).append(t_ns)
        types.setdefault(conn.topic, conn.msgtype)
        if conn.topic not in stamped:
            store, _ = bag.decoder(conn)
            stamped[conn.topic] = store is not None and _header_first(store, conn.msgtype)
        if stamped[conn.topic]:
            ns = cdr_header_stamp(data)
            if ns is not None:
                stamp.setdefault(conn.topic, []).append(ns)
    metas = bag.topics()
    stats: list[TopicStats] = []
    for name, meta in metas.items():
        times = np.asarray(log.get(name, []), dtype=np.int64)
        stamps = np.asarray(stamp.get(name, []), dtype=np.int64)
        use_header = stamps.size == times.size and stamps.size > 1 and bool(np.any(stamps > 0))
        period, _max_dt, gaps, drops = period_stats(stamps if use_header else times)
        _, max_log, log_gaps, _ = period_stats(times)
        stats.append(
            TopicStats(
                name=name,
                msgtype=meta.msgtype,
                count=int(times.size),
                metadata_count=meta.count,
                stamp_source="header" if use_header else "log",
                rate_hz=1.0 / period if np.isfinite(period) and period > 0 else float("nan"),
                period_s=period,
                max_interval_s=max_log,
                gaps=log_gaps if not use_header else gaps,
                drops=drops,
                decodable=meta.decodable,
                reason=meta.reason,
            )
        )
    all_times = [x for v in log.values() for x in (min(v), max(v))]
    problems = list(bag.problems)
    for st in stats:
        if st.metadata_count >= 0 and st.metadata_count != st.count:
            problems.append(
                f"{st.name}: metadata.yaml says {st.metadata_count} messages, read {st.count}"
            )
    try:
        size = sum(f.stat().st_size for f in bag.files)
    except OSError as err:
        msg = f"{path}: cannot stat storage files: {err.strerror}"
        raise BagError(msg) from None
    return BagInfo(
        path=Path(path),
        storage_id=bag.storage_id,
        version=bag.version,
        ros_distro=bag.ros_distro,
        files=tuple(bag.files),
        size_bytes=size,
        start_ns=min(all_times) if all_times else 0,
        end_ns=max(all_times) if all_times else 0,
        message_count=sum(len(v) for v in log.values()),
        topics=tuple(sorted(stats, key=lambda s: s.name)),
        problems=tuple(problems),
    )


def _header_first(store: Typestore, msgtype: str) -> bool:
    definition = store.fielddefs.get(msgtype)
    if not definition or not definition[1]:
        return False
    name, (_kind, detail) = definition[1][0]
    return name == "header" and detail == "std_msgs/msg/Header"


class _Stamp(NamedTuple):
    sec: int
    nanosec: int


def cdr_header_stamp(data: bytes | memoryview) -> int | None:
    """The header stamp of a CDR message whose first field is std_msgs/Header (4-byte
    encapsulation, then int32 sec, uint32 nanosec) without decoding the rest."""
    if len(data) < 12:
        return None
    little = data[1] == 1
    order: Literal["little", "big"] = "little" if little else "big"
    stamp = _Stamp(
        int.from_bytes(data[4:8], order, signed=True),
        int.from_bytes(data[8:12], order, signed=False),
    )
    return None if stamp.nanosec >= NS_PER_S else stamp_to_ns(stamp)


def _size_text(n: int) -> str:
    value = float(n)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.1f} {unit}" if unit != "B" else f"{n} B"
        value /= 1024
    return f"{n} B"


def format_info(info: BagInfo) -> str:
    """Text in the layout of ``ros2 bag info``, then a rates/gaps/drops table."""
    lines = [
        f"Files:             {', '.join(f.name for f in info.files)}",
        f"Bag size:          {_size_text(info.size_bytes)}",
        f"Storage id:        {info.storage_id}",
        f"Metadata version:  {info.version if info.version is not None else 'none (not closed)'}",
        f"ROS distro:        {info.ros_distro or '-'}",
        f"Duration:          {info.duration_s:.9f}s",
        f"Start:             {format_ns(info.start_ns)}",
        f"End:               {format_ns(info.end_ns)}",
        f"Messages:          {info.message_count}",
        "Topic information:",
    ]
    for st in info.topics:
        lines.append(
            f"  Topic: {st.name} | Type: {st.msgtype} | Count: {st.count} | "
            "Serialization Format: cdr"
        )
    header = (
        f"  {'topic':<32} {'count':>8} {'rate[Hz]':>10} {'period[ms]':>11} "
        f"{'max dt[ms]':>11} {'gaps':>5} {'drops':>6}  time"
    )
    lines += ["Timing (gap: interval > 3 periods; drops from header stamps where present):", header]
    for st in info.topics:
        rate = f"{st.rate_hz:.2f}" if np.isfinite(st.rate_hz) else "-"
        period = f"{st.period_s * 1e3:.3f}" if np.isfinite(st.period_s) else "-"
        max_dt = f"{st.max_interval_s * 1e3:.3f}" if np.isfinite(st.max_interval_s) else "-"
        lines.append(
            f"  {st.name:<32} {st.count:>8} {rate:>10} {period:>11} {max_dt:>11} "
            f"{st.gaps:>5} {st.drops:>6}  {st.stamp_source}"
        )
        if not st.decodable:
            lines.append(f"    cannot decode: {st.reason}")
    if info.problems:
        lines.append("Problems:")
        lines += [f"  {p}" for p in info.problems]
    return "\n".join(lines)
