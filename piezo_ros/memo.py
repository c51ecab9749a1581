"""A small bounded memo for pure functions of large arguments, safe to share between threads.

The diagnosis fits call a few costly, deterministic functions with the same arguments again
(the periodic data of one loop fit, its feature rows); the last few results are kept, the
oldest goes first.  Batch workers may run diagnoses in threads, so reads and writes take a lock.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Hashable
from typing import Generic, TypeVar

__all__ = ["BoundedMemo"]

V = TypeVar("V")


class BoundedMemo(Generic[V]):
    """The last ``size`` values by key, first in first out."""

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"BoundedMemo size must be >= 1, got {size}")
        self.size = size
        self._items: OrderedDict[Hashable, V] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Hashable) -> V | None:
        """The value stored under ``key``, or None."""
        with self._lock:
            return self._items.get(key)

    def put(self, key: Hashable, value: V) -> None:
        """Store ``value``; the oldest entries go while more than ``size`` are kept."""
        with self._lock:
            self._items[key] = value
            while len(self._items) > self.size:
                self._items.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()

    def __len__(self) -> int:
        with self._lock:  # never seen between a put's insertion and its eviction
            return len(self._items)
