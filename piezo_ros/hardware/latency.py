"""CommandPipe: a free-running plant (or driver) applies each command with a declared latency.

A free-running plant that applies "the newest command received" has a latency of 0 or 1 sample,
whichever way the race between the controller and the next tick went; no controller can be
designed for that.  The pipe makes it fixed: the command answering sample j (its stamp) is
applied at tick j + ``latency_steps``, never earlier, even if it came early.  One that has not
come by then is *late*: the last command is held (zero-order hold), and the late one is applied
at the next tick if nothing newer is due.  The pipe reports the latency it saw (``seen_max``,
``late``, a histogram of applied latencies) for the plant's status.  Pure: the node calls
``push`` from the command callback and ``apply`` from its tick.
"""

from __future__ import annotations

from collections import Counter

__all__ = ["CommandPipe"]


class CommandPipe:
    """Commands keyed by the sample they answer; ``apply(k)`` gives the one for tick k."""

    def __init__(self, latency_steps: int = 1, initial: float = 0.0) -> None:
        if int(latency_steps) != latency_steps or latency_steps < 0:
            msg = f"latency_steps = {latency_steps!r}, must be an integer >= 0"
            raise ValueError(msg)
        self.latency_steps = int(latency_steps)
        self._pending: dict[int, float] = {}
        self.applied = float(initial)
        self.applied_for = -1  # sample the applied command answers (-1: initial)
        self.late = 0  # ticks at which the due command had not come
        self.stale = 0  # commands never applied (a newer one was due first)
        self.seen = Counter[int]()  # applied latency [samples] -> count
        self.seen_max = 0

    def push(self, sample: int, volts: float) -> None:
        """A command answering sample ``sample`` (its stamp / T) arrived."""
        if sample <= self.applied_for:
            self.stale += 1  # a newer one is already out: applying it would go back
            return
        self._pending[int(sample)] = float(volts)

    def apply(self, tick: int) -> float:
        """The command to hold over [t_tick, t_tick+1): the one for sample tick - latency."""
        due = tick - self.latency_steps
        ready = [j for j in self._pending if j <= due]
        if due in self._pending:
            j = due
        elif ready:
            j = max(ready)  # came late: the newest of those, one tick (or more) late
        else:
            if due >= 0:
                self.late += 1
            return self.applied
        self.applied = self._pending[j]
        self.applied_for = j
        for old in ready:
            del self._pending[old]
        self.stale += len(ready) - 1  # late ones overtaken by the one applied now
        lag = tick - j
        self.seen[lag] += 1
        self.seen_max = max(self.seen_max, lag)
        return self.applied

    def status(self) -> dict[str, str]:
        """The figures a plant status reports (strings, as diagnostic KeyValues want)."""
        hist = ", ".join(f"{lag}: {n}" for lag, n in sorted(self.seen.items()))
        return {
            "latency_steps": str(self.latency_steps),
            "latency_seen_max": str(self.seen_max),
            "latency_seen": hist,
            "late_ticks": str(self.late),
            "stale_commands": str(self.stale),
        }
