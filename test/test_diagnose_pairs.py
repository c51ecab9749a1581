"""Several sim/real pairs diagnosed as one: the joined records and the per-pair held-out parts."""

from __future__ import annotations

import json
from pathlib import Path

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


def _csv(path: Path, u: np.ndarray, y: np.ndarray) -> str:
    t = np.arange(u.size) * T
    np.savetxt(path, np.column_stack([t, u, y]), delimiter=",", header="t,u,y", comments="")
    return str(path)


def test_cli_pairs_fit_one_effect_to_both_amplitudes(tmp_path: Path) -> None:
    """--pair adds a second amplitude: one gain error fitted to both, held out per pair."""
    from scipy import signal

    from piezo_ros.cli.diagnose import main
    from piezo_ros.diagnose.model import ChainModel, DiscreteLinear

    w = 2 * np.pi * 40.0
    num, den, _ = signal.cont2discrete(([w * w * 1e-6], [1.0, 2 * 0.3 * w, w * w]), T)
    nominal = ChainModel(DiscreteLinear(np.atleast_2d(np.ravel(num)), np.ravel(den), T))
    real_model = nominal.replace(input_gains=(1.08,))
    rng = np.random.default_rng(5)
    files = []
    for k, amp in enumerate((1.0, 0.4)):
        u = amp * signal.lfilter([0.1], [1.0, -0.9], rng.normal(size=3000))
        u[0] = 0.0
        y_sim = nominal.simulate(u[:, None]) + rng.normal(0.0, 2e-9, u.size)
        y_real = real_model.simulate(u[:, None]) + rng.normal(0.0, 2e-9, u.size)
        files.append(
            (_csv(tmp_path / f"s{k}.csv", u, y_sim), _csv(tmp_path / f"r{k}.csv", u, y_real))
        )
    out = tmp_path / "o.json"
    rc = main(
        ["--sim", files[0][0], "--real", files[0][1], "--pair", *files[1], "--input", "u",
         "--output", "y", "--json", str(out), "--report", str(tmp_path / "r"),
         "--max-order", "3"]
    )  # fmt: skip
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["effects"][0]["name"] == "gain_mismatch"
    assert data["effects"][0]["parameters"]["gain_ratio"] == pytest.approx(1.08, rel=0.01)
    pairs = data["pairs"]
    assert [p["real"] for p in pairs] == [files[0][1], files[1][1]]
    for p in pairs:  # the 8 % gain error is ~8 % of each pair's output before, noise after
        assert p["holdout_nrmse_before"] == pytest.approx(0.08 / 1.08, rel=0.2)
        assert p["holdout_rmse_after"] < 1.3 * 2e-9  # the sensor noise
