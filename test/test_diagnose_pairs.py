"""Several sim/real pairs diagnosed as one: the joined records and the per-pair held-out parts."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_ros.diagnose.align import Recording
from piezo_ros.diagnose.ident import periodic_blocks, split_index
from piezo_ros.diagnose.pairs import join_pairs
from piezo_ros.errors import DiagnosisError

T = 1e-3
P = 128  # samples a period


def _periodic(n_real: int, amp: float, seed: int, name: str) -> Recording:
    """Per realisation a warm-up period (invalid) and two valid periods of a random command."""
    rng = np.random.default_rng(seed)
    us, ok = [], []
    for _ in range(n_real):
        per = amp * rng.normal(size=(P, 2))
        us.append(np.tile(per, (3, 1)))
        ok.append(np.arange(3 * P) >= P)
    u = np.concatenate(us)
    y = u @ np.array([1.0, -0.5]) + 0.01 * rng.normal(size=u.shape[0])
    valid = np.concatenate(ok)
    return Recording(np.arange(u.shape[0]) * T, u, y, valid, T, name=name)


def test_joined_pairs_hold_out_the_same_share_of_every_pair() -> None:
    a = _periodic(2, 2.0, 1, "a")
    b = _periodic(2, 1.0, 2, "b")
    j = join_pairs([(a, a), (b, b)], 0.6)
    assert j.real.n == a.n + b.n and j.names == ("a", "b")
    # each pair cut where a realisation starts, at or before its 60 % point, fit parts first
    assert j.fit_spans == ((0, 3 * P), (3 * P, 6 * P))
    assert j.hold_spans == ((6 * P, 9 * P), (9 * P, 12 * P))
    assert j.fraction == pytest.approx(0.5)
    np.testing.assert_array_equal(j.real.u[3 * P : 6 * P], b.u[: 3 * P])
    np.testing.assert_array_equal(j.real.y[9 * P :], b.y[3 * P :])
    # the pipeline's split, for any start burn-in it may take (up to n // 10), falls inside
    # the invalid start of the first held-out segment: no held-out sample is fitted, none lost
    first_valid_hold = 6 * P + int(np.argmax(j.real.valid[6 * P :]))
    for burn in (0, j.real.n // 20, j.real.n // 10):
        split = split_index(j.real.n, burn, j.fraction)
        assert 6 * P <= split <= first_valid_hold
    assert np.sum(j.real.valid[6 * P :]) == np.sum(a.valid[3 * P :]) + np.sum(b.valid[3 * P :])
    # a periodic record stays periodic on the joined grid: four realisations of two periods
    layout = periodic_blocks(j.real)
    assert layout is not None and layout.period == P
    assert len(layout.starts) == 4 and layout.n_periods == 2


def test_joined_pairs_guard_every_join_of_a_record_without_periods() -> None:
    rng = np.random.default_rng(3)
    recs = []
    for n, name in ((1000, "a"), (700, "b")):
        u = rng.normal(size=(n, 1))
        recs.append(Recording(np.arange(n) * T, u, u[:, 0], np.ones(n, bool), T, name=name))
    j = join_pairs([(None, recs[0]), (None, recs[1])], 0.6)
    assert j.sim is None
    cuts = (600, 420)
    assert j.fit_spans == ((0, 600), (600, 1020)) and j.hold_spans == ((1020, 1420), (1420, 1700))
    guard = int(np.ceil((1700 // 10) * (1 - 1020 / 1700))) + 1
    for start in (600, 1020, 1420):  # every segment after the first starts invalid
        assert not np.any(j.real.valid[start : start + guard])
        assert j.real.valid[start + guard]
    assert j.real.valid[0] and sum(cuts) == 1020


def test_joined_pairs_refuse_what_cannot_share_one_grid() -> None:
    a = _periodic(2, 1.0, 1, "a")
    b = _periodic(2, 1.0, 2, "b")
    slow = Recording(b.t * 2, b.u, b.y, b.valid, 2 * T, name="slow")
    with pytest.raises(DiagnosisError, match="sample time"):
        join_pairs([(a, a), (slow, slow)])
    with pytest.raises(DiagnosisError, match="every pair"):
        join_pairs([(a, a), (None, b)])
    one = Recording(a.t, a.u[:, :1], a.y, a.valid, T, name="one")
    with pytest.raises(DiagnosisError, match="inputs"):
        join_pairs([(a, a), (one, one)])
