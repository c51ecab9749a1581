"""piezo_ros.diagnose on concealed effects: feedback, masking by a modelled effect, pairs."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_ros.diagnose import diagnose, make_case


def test_closed_loop_concealed_creep_is_found() -> None:
    """Under feedback the commands differ; replaying the real command exposes the creep."""
    case = make_case(8, "closed:creep", n=8000)
    res = diagnose(*case.recordings())
    assert res.names[:1] == ["creep"]
    tau = res.effects[0].parameters["time_constant"]
    assert tau == pytest.approx(case.real_model.creep[1], rel=0.3)


@pytest.mark.parametrize(
    ("seed", "pair"), [(9, "resonance+sensor_drift"), (1028, "creep+time_delay")]
)
def test_two_missing_effects_are_both_reported(seed: int, pair: str) -> None:
    """A pair of concealed effects yields both names (beam search + joint refit), and the
    patched model's held-out error comes down to the noise plus the nominal model's own misfit
    on the sim (the floor is the sensor noise alone; the patch inherits that misfit)."""
    case = make_case(seed, f"pair:{pair}", n=8000)
    res = diagnose(*case.recordings())
    assert sorted(res.names) == sorted(pair.split("+"))
    reachable = np.hypot(res.noise_floor, res.nominal_misfit)
    assert res.summary.holdout_rmse_after < 1.5 * reachable


def test_closed_loop_saturation_is_not_taken_for_contact() -> None:
    """Under feedback the controller winds up against the limit; the limits are recovered."""
    case = make_case(1014, "closed:saturation", n=8000)
    res = diagnose(*case.recordings())
    assert res.names[:1] == ["saturation"]
    lo, hi = case.real_model.limits
    gain = case.real_model.amp_gain  # the nominal model's actuator signal is in command volts
    p = res.effects[0].parameters
    assert p["upper_limit"] == pytest.approx(hi / gain, abs=0.02 * (hi - lo) / gain)


def test_creep_masked_by_modelled_hysteresis_is_found() -> None:
    """The sim models Bouc-Wen hysteresis (identified first, Hammerstein fit); the real plant
    adds creep, whose error is far smaller than the hysteresis the nominal model must carry."""
    case = make_case(1022, "masked:creep", n=8000)
    res = diagnose(*case.recordings())
    assert "hysteresis" in res.nominal_source
    assert res.names == ["creep"]
    assert res.effects[0].parameters["time_constant"] == pytest.approx(
        case.real_model.creep[1], rel=0.4
    )
