"""Join the messages of one sample by their stamp: decisions that never depend on arrival order.

In the node graph the messages of sample k (joint_states, force, force_estimate, reference ...)
come over different topics, and DDS only keeps the order *within* one topic.  A node that acts
on "the newest force" when joint_states arrives, or gives up after a wall-clock timeout, takes a
different decision on a loaded machine than on an idle one, so the same seeds give different
bags.  :class:`StampJoin` releases a sample only when every required channel has delivered its
message with that stamp; a sample is released incomplete only when a channel that lacks it has
already delivered a *later* stamp (so its message for this sample was lost, per-topic order),
or when more than ``depth`` samples wait.  Samples are released in stamp order.  Pure (no
rclpy, no clock): the nodes push what they receive and act on what comes out.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, NamedTuple

__all__ = ["Joined", "StampJoin", "needs_recovery"]

_NEVER = -(2**63)  # the newest stamp of a channel that delivered nothing


class Joined(NamedTuple):
    """One released sample: its stamp [ns], channel -> value (missing channels absent)."""

    stamp_ns: int
    values: dict[str, Any]
    complete: bool


class StampJoin:
    """Stamp-keyed join of ``channels``; ``required`` (default: all) must be present."""

    def __init__(
        self, channels: Iterable[str], required: Iterable[str] | None = None, depth: int = 64
    ) -> None:
        self.channels = tuple(channels)
        self.required = self._checked(self.channels if required is None else required)
        self._required_set = frozenset(self.required)
        if depth < 1:
            msg = f"depth = {depth!r}, must be >= 1"
            raise ValueError(msg)
        self.depth = int(depth)
        self._pending: dict[int, dict[str, Any]] = {}
        self._newest: dict[str, int] = {}  # channel -> newest stamp delivered
        self._released = -(2**63)  # stamps <= this were released
        self.late = 0  # messages for an already released sample
        self.incomplete = 0  # samples released with a channel missing

    def __len__(self) -> int:
        return len(self._pending)

    def _checked(self, required: Iterable[str]) -> tuple[str, ...]:
        req = tuple(required)
        unknown = set(req) - set(self.channels)
        if unknown or not req:
            msg = f"required channels {sorted(unknown) or '[]'} must be a non-empty subset"
            raise ValueError(msg)
        return req

    def set_required(self, required: Iterable[str]) -> list[Joined]:
        """Change which channels a sample waits for (a source appeared or went away); return
        the samples that this decides, oldest first."""
        req = tuple(required)
        if req == self.required:  # per sample in the nodes: the usual answer, checked once
            return []
        req = self._checked(req)
        self.required = req
        self._required_set = frozenset(req)
        return self._release()

    def push(self, channel: str, stamp_ns: int, value: Any) -> list[Joined]:
        """Add one message; return the samples that are now decided, oldest first."""
        if channel not in self.channels:
            msg = f"unknown channel {channel!r} (channels: {', '.join(self.channels)})"
            raise ValueError(msg)
        stamp = int(stamp_ns)
        if stamp > self._newest.get(channel, -(2**63)):
            self._newest[channel] = stamp
        if stamp <= self._released:
            self.late += 1
            return []
        self._pending.setdefault(stamp, {})[channel] = value
        return self._release()

    def _release(self) -> list[Joined]:
        # per message of every sample: the usual case (one complete sample) without generators
        out: list[Joined] = []
        pending = self._pending
        required = self._required_set
        while pending:
            stamp = min(pending) if len(pending) > 1 else next(iter(pending))
            values = pending[stamp]
            complete = required <= values.keys()
            if not complete and len(pending) <= self.depth:
                # it waits while a missing channel has not moved past its stamp (the
                # message may still come); released once every missing one has (lost)
                newest = self._newest
                for c in self.required:
                    if c not in values and newest.get(c, _NEVER) <= stamp:
                        return out
            out.append(self._pop(stamp, complete))
        return out

    def _pop(self, stamp: int, complete: bool | None = None) -> Joined:
        """Release the pending sample ``stamp`` as it is (counted when incomplete)."""
        values = self._pending.pop(stamp)
        self._released = stamp
        if complete is None:
            complete = self._required_set <= values.keys()
        if not complete:
            self.incomplete += 1
        return Joined(stamp, values, complete)

    def newest(self, channel: str) -> int | None:
        """The newest stamp ``channel`` has delivered [ns], None before its first message."""
        return self._newest.get(channel)

    def release_through(self, stamp_ns: int) -> list[Joined]:
        """Give up waiting for the samples stamped <= ``stamp_ns``: release them as they are
        (a wall-clock fallback decided by the caller)."""
        out = [self._pop(stamp) for stamp in sorted(s for s in self._pending if s <= stamp_ns)]
        return out + self._release()

    def reset(self) -> None:
        """Forget everything (a restart of simulated time)."""
        self._pending.clear()
        self._newest.clear()
        self._released = -(2**63)


def needs_recovery(first_stamp_ns: int, sample_time: float) -> bool:
    """Whether a node joins a running graph: its first sample is not the graph's sample 0.

    Decided from the stamp, so a fresh lock-step start never spends a wall-clock listening window
    (during which samples flow without the node stepping, a different number on every run).
    """
    return int(first_stamp_ns) >= round(0.5 * sample_time * 1e9)
