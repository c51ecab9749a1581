"""piezo_ros.diagnose: each vocabulary effect recovered, by name, on a generated case."""

from __future__ import annotations

import pytest

from piezo_ros.diagnose import VOCABULARY, diagnose, make_case


@pytest.mark.parametrize("effect", VOCABULARY)
def test_each_effect_is_named_first(effect: str) -> None:
    """An open-loop case with one concealed effect (1-10x noise) is diagnosed with that name."""
    case = make_case(21, f"open:{effect}", n=8000)
    res = diagnose(*case.recordings())
    assert res.mismatch
    assert res.names[0] == effect
    assert res.summary.holdout_rmse_after < 0.6 * res.summary.holdout_rmse_before
