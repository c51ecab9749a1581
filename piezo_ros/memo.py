"""A small bounded memo for pure functions of large arguments, safe to share between threads.

The diagnosis fits call a few costly, deterministic functions with the same arguments again
(the periodic data of one loop fit, its feature rows, the Bouc-Wen loops of a command); the
last few results are kept.  Batch workers may run diagnoses in threads, so reads and writes
take a lock.
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict
from collections.abc import Hashable
from typing import Generic, TypeVar

__all__ = ["BoundedMemo", "clear_all"]

V = TypeVar("V")

_ALL: weakref.WeakSet[BoundedMemo] = weakref.WeakSet()  # every memo, for clear_all


class BoundedMemo(Generic[V]):
    """The last ``size`` values by key: first in first out, or least recently used first
    with ``lru`` (a hit counts as a use).  ``size`` 0 keeps nothing (the memo switched off:
    every call computes).

    Why both orders: most memos see each key in one burst (a fit's steps); the Bouc-Wen
    loops of one input are asked for again while the other inputs' loops come and go."""

    def __init__(self, size: int, lru: bool = False) -> None:
        if size < 0:
            raise ValueError(f"BoundedMemo size must be >= 0, got {size}")
        self.size = size
        self.lru = lru
        self._items: OrderedDict[Hashable, V] = OrderedDict()
        self._lock = threading.Lock()
        _ALL.add(self)

    def get(self, key: Hashable) -> V | None:
        """The value stored under ``key``, or None."""
        with self._lock:
            hit = self._items.get(key)
            if hit is not None and self.lru:
                self._items.move_to_end(key)
            return hit

    def put(self, key: Hashable, value: V) -> None:
        """Store ``value``; the first to go (oldest, or least recently used) go while more
        than ``size`` are kept."""
        with self._lock:
            self._items[key] = value
            if self.lru:
                self._items.move_to_end(key)
            while len(self._items) > self.size:
                self._items.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()

    def __len__(self) -> int:
        with self._lock:  # never seen between a put's insertion and its eviction
            return len(self._items)


def clear_all() -> None:
    """Empty every memo: a timing run starts cold, as a user's first diagnosis does (the memos
    are keyed by content, so a repeat of the same pair would find its results kept)."""
    for memo in list(_ALL):
        memo.clear()
