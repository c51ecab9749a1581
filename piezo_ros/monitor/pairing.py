"""Measurement / command pairing by stamp: the one rule the node and the bag replay share.

Why by stamp and not by arrival: a command carries the stamp of the sample it answers
(CONTRACTS.md, lock-step), so pairing on stamps gives the same pairs whatever the order in
which two topics' messages arrive.  Only the order within one topic is relied on (one
publisher, reliable: in order): a command for a later sample means the commands of the
samples before it will not come, and those samples go with the command held then.  A sample
whose command does not come while ``max_pending`` later samples arrive (a dead controller) goes
with the held command too.  An unstamped command (stamp 0) answers the newest sample (unless
it is sample 0's, stamped 0 in a sim-time run, waiting for it); a
command for a sample already paired (late) only replaces the held value, as the plant does.

Across topics nothing is assumed: the monitor and a recorder see the two topics interleaved
differently from the plant and from each other.  The price: a command that reached the plant
after its lock-step timeout but the monitor before the next command is paired with its sample,
where the plant stepped that one sample with the held command (the plant counts such
timeouts on ``plant_status``).
"""

from __future__ import annotations

from collections import deque

__all__ = ["SamplePairer", "stamp_key"]


def stamp_key(t_s: float) -> int:
    """A stamp [s] as an int key in microseconds (float seconds of epoch stamps keep that)."""
    return round(t_s * 1e6)


class SamplePairer:
    """Feed outputs and commands as they arrive; get (u, y) pairs in sample order."""

    def __init__(self, max_ahead: int = 10_000, max_pending: int = 1_000) -> None:
        self._pending: deque[tuple[int, float]] = deque()  # outputs waiting for a command
        self._ahead: dict[int, float] = {}  # commands whose output has not been paired yet
        self._max_ahead = max_ahead
        self._max_pending = max_pending
        self._newest_command = -(2**62)  # key of the newest stamped command
        self._released = -(2**62)  # key of the newest output paired
        self.held = 0.0  # the command the plant holds (at rest: 0 V)
        self.stale = 0

    def output(self, key: int, y: float) -> list[tuple[float, float]]:
        """A measurement stamped ``key``."""
        self._pending.append((key, y))
        return self._release()

    def command(self, key: int, u: float) -> list[tuple[float, float]]:
        """A command for the sample stamped ``key`` (0: the newest sample)."""
        if key == 0 and not (self._pending and self._pending[0][0] == 0):
            # unstamped (sample 0 of a sim-time run is stamped 0 too: that one waits for it)
            if not self._pending:
                self.held = u
                return []
            key = self._pending[-1][0]
        if key <= self._released:  # late: its sample already went with the held command
            self.held = u
            self.stale += 1
            return []
        if len(self._ahead) < self._max_ahead:
            self._ahead[key] = u
        self._newest_command = max(self._newest_command, key)
        return self._release()

    def _release(self) -> list[tuple[float, float]]:
        """Pair the oldest outputs whose command came or will not come, in sample order."""
        out = []
        while self._pending:
            key, y = self._pending[0]
            if key not in self._ahead and not (
                self._newest_command > key or len(self._pending) > self._max_pending
            ):
                break
            self._pending.popleft()
            for k in sorted(k for k in self._ahead if k < key):  # outputs that never came
                self.held = self._ahead.pop(k)
            if key in self._ahead:
                self.held = self._ahead.pop(key)
            self._released = key
            out.append((self.held, y))
        return out
