"""Measurement / command pairing by stamp: the one rule the node and the bag replay share.

Why by stamp and not by arrival: a command carries the stamp of the sample it answers
(CONTRACTS.md, lock-step), so pairing on stamps gives the same pairs whatever the order in
which two topics' messages arrive.  A sample whose command never came (a timeout) is paired
with the command the plant held; an unstamped command (stamp 0) answers the newest sample;
a command for a sample already paired (late) only replaces the held value, as the plant does.
"""

from __future__ import annotations

from collections import deque

__all__ = ["SamplePairer", "stamp_key"]


def stamp_key(t_s: float) -> int:
    """A stamp [s] as an int key in microseconds (float seconds of epoch stamps keep that)."""
    return round(t_s * 1e6)


class SamplePairer:
    """Feed outputs and commands as they arrive; get (u, y) pairs in sample order."""

    def __init__(self, max_ahead: int = 10_000) -> None:
        self._pending: deque[tuple[int, float]] = deque()  # outputs waiting for a command
        self._ahead: dict[int, float] = {}  # commands whose output has not come yet
        self._max_ahead = max_ahead
        self._last_out = -(2**62)
        self.held = 0.0  # the command the plant holds (at rest: 0 V)
        self.stale = 0

    def output(self, key: int, y: float) -> list[tuple[float, float]]:
        """A measurement stamped ``key``; earlier samples still waiting take the held command."""
        out = self._flush_before(key)
        self._last_out = max(self._last_out, key)
        if key in self._ahead:
            self.held = self._ahead.pop(key)
            out.append((self.held, y))
        else:
            self._pending.append((key, y))
        return out

    def command(self, key: int, u: float) -> list[tuple[float, float]]:
        """A command for the sample stamped ``key`` (0: the newest sample)."""
        if key == 0:
            if not self._pending:
                self.held = u
                return []
            key = self._pending[-1][0]
        if any(k == key for k, _ in self._pending):
            out = self._flush_before(key)
            _, y = self._pending.popleft()
            self.held = u
            out.append((u, y))
            return out
        if key <= self._last_out:  # late: its sample already went with the held command
            self.held = u
            self.stale += 1
            return []
        if len(self._ahead) < self._max_ahead:
            self._ahead[key] = u
        return []

    def _flush_before(self, key: int) -> list[tuple[float, float]]:
        out = []
        while self._pending and self._pending[0][0] < key:
            _, y = self._pending.popleft()
            out.append((self.held, y))
        return out
