"""BoundedMemo: the last few values by key, oldest (or least recently used) out first, shared
safely between threads."""

from __future__ import annotations

import threading

import pytest

from piezo_ros.memo import BoundedMemo, clear_all


def test_keeps_the_last_size_values_and_drops_the_oldest_first() -> None:
    memo: BoundedMemo[int] = BoundedMemo(2)
    memo.put("a", 1)
    memo.put("b", 2)
    memo.put("c", 3)
    assert (memo.get("a"), memo.get("b"), memo.get("c")) == (None, 2, 3)
    assert len(memo) == 2
    memo.clear()
    assert len(memo) == 0 and memo.get("b") is None


def test_a_negative_size_is_refused_and_size_zero_keeps_nothing() -> None:
    with pytest.raises(ValueError, match="size"):
        BoundedMemo(-1)
    memo: BoundedMemo[int] = BoundedMemo(0)
    memo.put("a", 1)
    assert memo.get("a") is None and len(memo) == 0


def test_lru_keeps_the_value_last_asked_for_and_fifo_does_not() -> None:
    for lru, kept in ((True, "a"), (False, "b")):
        memo: BoundedMemo[int] = BoundedMemo(2, lru=lru)
        memo.put("a", 1)
        memo.put("b", 2)
        assert memo.get("a") == 1  # a use: under LRU "b" is now the oldest
        memo.put("c", 3)
        assert memo.get(kept) is not None
        assert memo.get("b" if lru else "a") is None
        assert memo.get("c") == 3
        # a put of a key already held is a use under LRU only
        memo = BoundedMemo(2, lru=lru)
        memo.put("a", 1)
        memo.put("b", 2)
        memo.put("a", 10)
        memo.put("c", 3)
        assert (memo.get("a") is not None) is lru


def test_threads_putting_at_once_never_break_it_nor_exceed_its_size() -> None:
    memo: BoundedMemo[int] = BoundedMemo(4)
    errors: list[BaseException] = []
    start = threading.Barrier(8)

    def work(offset: int) -> None:
        try:
            start.wait()
            for i in range(5000):
                memo.put((offset, i), i)
                hit = memo.get((offset, i))
                assert hit is None or hit == i
                assert len(memo) <= 4
        except BaseException as exc:  # reported to the main thread
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert len(memo) == 4


def test_clear_all_empties_every_memo_the_diagnosis_keeps() -> None:
    """A timing run clears them all before each repeat: the package's own module-level memos
    are among those cleared, and a new one too."""
    from piezo_ros.diagnose import feedback, model

    mine: BoundedMemo[int] = BoundedMemo(2)
    mine.put("a", 1)
    model._BW_RUNS.put(("probe",), None)  # type: ignore[arg-type]
    feedback._FITS.put(("probe",), 1)  # type: ignore[arg-type]
    clear_all()
    assert len(mine) == 0 and len(model._BW_RUNS) == 0 and len(feedback._FITS) == 0
