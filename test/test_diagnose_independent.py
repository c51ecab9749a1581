"""piezo-diagnose on the independent generator (real plants from physics.Plant), tuning seeds only.

The sealed seeds of ``piezo_ros.bench.diagnose_independent`` are never used here: they are run
whole by ``make bench-diagnose`` and reported separately.
"""

from __future__ import annotations

import numpy as np
import pytest

from piezo_ros.bench.diagnose import parts_summary, summarise_rows, wilson_interval
from piezo_ros.bench.diagnose_independent import FAMILIES, case_list, make_independent_case
from piezo_ros.cli.diagnose import output_unit
from piezo_ros.diagnose import diagnose
from piezo_ros.diagnose.report import write_report


def _seed(family: str) -> int:
    """The first tuning seed of a family (the case list cycles through FAMILIES)."""
    return list(FAMILIES).index(family)


def test_seed_parts_are_disjoint() -> None:
    """Tuning and sealed seeds never overlap, so tuning cannot touch the sealed part."""
    names = (
        "tuning",
        "sealed",
        "sealed_seen_1200k",
        "sealed_seen_1100k",
        "sealed_seen_1000k",
        "sealed_seen",
        "sealed_seen_old",
    )
    parts = [{s for s, _ in case_list(400, part)} for part in names]
    for i in range(len(parts)):
        for j in range(i):
            assert not parts[i] & parts[j], (names[i], names[j])


@pytest.mark.parametrize(("hits", "n"), [(15, 16), (0, 3), (0, 9), (48, 48), (7, 20)])
def test_wilson_interval_matches_scipy(hits: int, n: int) -> None:
    """The benchmark's binomial 95 % interval is Wilson's score interval: the same as a second
    implementation (scipy's binomtest), and for 0 of 9 the textbook upper bound 0.299."""
    from scipy.stats import binomtest

    ref = binomtest(hits, n).proportion_ci(confidence_level=0.95, method="wilson")
    got = wilson_interval(hits, n)
    assert got is not None
    assert got == pytest.approx((ref.low, ref.high), abs=2e-4)
    if (hits, n) == (0, 9):
        assert got[1] == pytest.approx(0.2991, abs=1e-3)
    assert wilson_interval(0, 0) is None


def test_sealed_summary_counts_cases_and_intervals() -> None:
    """The sealed part's figures at the top level: counts of scored and `none` cases, top-1 and
    false-alarm rates with their Wilson intervals, goals judged on the point values; an effect
    below the design's smallest size stays counted and is listed."""
    rows = [
        {"truth": ["creep"], "found": ["creep"], "top1": True, "top2": True, "exact": True}
        for _ in range(19)
    ]
    # the miss: an effect the generator left below the design's 1.5x the noise
    rows.append(
        {"truth": ["creep"], "found": [], "top1": False, "top2": False, "exact": False}
        | {"seed": 7, "effect_over_noise": 0.1}
    )
    rows += [{"truth": [], "found": [], "top1": True, "top2": True, "exact": True}] * 8
    rows.append({"truth": [], "found": ["creep"], "top1": False, "top2": False, "exact": False})
    for r in rows:
        r["holdout_reduction"] = 0.9
    out = parts_summary(summarise_rows(rows), {}, {})
    assert (out["n_effect_cases"], out["n_none_cases"]) == (20, 9)
    assert out["top1_accuracy"] == pytest.approx(0.95)
    assert out["false_alarm_rate_none"] == pytest.approx(1 / 9)
    assert out["top1_wilson95"] == pytest.approx(wilson_interval(19, 20))
    assert out["false_alarm_wilson95"] == pytest.approx(wilson_interval(1, 9))
    assert out["goals_met"] == {"top1": True, "false_alarms": False, "median_reduction": True}
    assert out["below_min_effect"] == [7]
    assert out["top1_accuracy_min_effect"] == 1.0


def test_none_case_differs_by_the_noise_only() -> None:
    """Open-loop `none`: real - sim is two independent noise draws of the stated RMS."""
    case = make_independent_case(_seed("none"), "none")
    d = case.real.y - case.sim.y
    assert np.std(d) == pytest.approx(np.sqrt(2) * case.noise_rms, rel=0.1)


@pytest.mark.parametrize("family", ["creep_log", "gain_error", "resonance_mode"])
def test_effect_size_hits_its_target(family: str) -> None:
    """The strength bisection sets the noise-free open-loop effect to the drawn multiple of the
    sensor noise (1.5-40x)."""
    case = make_independent_case(_seed(family), family)
    assert 1.5 <= case.target_ratio <= 40.0
    assert case.effect_rms == pytest.approx(case.target_ratio, rel=0.05)


def test_force_output_is_reported_in_newtons(tmp_path: object) -> None:
    """A gripper pair with the contact force as output: JSON in N, the report in mN; the
    force-sensor drift is found, and the floor (an upper bound from differences here: the
    command is broadband) stays within 2.5x the true force noise."""
    case = make_independent_case(_seed("gripper_force_drift"), "gripper_force_drift")
    assert case.unit == "N"
    res = diagnose(case.sim, case.real, unit=case.unit)
    data = res.to_json()
    assert data["unit"] == "N"
    assert 0.8 * case.noise_rms < data["noise_floor"] < 2.5 * case.noise_rms
    assert res.names[:1] == ["sensor_drift"]
    assert data["effects"][0]["units"]["rate"] == "N/s"
    md = write_report(res, tmp_path).read_text()  # type: ignore[arg-type]
    assert " mN" in md
    assert " nm" not in md and " um" not in md
    assert output_unit("/gripper/wrench.wrench.force.x") == "N"
    assert output_unit("/stage/joint_states.position[0]") == "m"


@pytest.mark.parametrize(
    ("family", "name"), [("creep_log", "creep"), ("resonance_mode", "resonance")]
)
def test_independent_cases_are_named(family: str, name: str) -> None:
    """Tuning cases outside the candidates' parametrisation (log-law creep from seven terms, an
    extra mode in the modal sum) are named first and the held-out error falls by >= 80 %."""
    case = make_independent_case(_seed(family), family)
    res = diagnose(case.sim, case.real, unit=case.unit)
    assert res.names[:1] == [name]
    s = res.summary
    assert 1 - (s.holdout_rmse_after / s.holdout_rmse_before) ** 2 >= 0.8


@pytest.mark.parametrize(
    ("seed", "family", "name"),
    [(101, "saturation_clip", "saturation"), (102, "delay_fractional", "time_delay")],
)
def test_small_clip_and_fractional_delay_are_named(seed: int, family: str, name: str) -> None:
    """Tuning cases the method missed: a clip the training span barely touches while the
    held-out span goes far beyond it (was: nothing), a delay of a fraction of a sample (was:
    a resonance at the band edge). Named first, held-out error down by >= 80 %."""
    case = make_independent_case(seed, family)
    res = diagnose(case.sim, case.real, unit=case.unit)
    assert res.names[:1] == [name]
    s = res.summary
    assert 1 - (s.holdout_rmse_after / s.holdout_rmse_before) ** 2 >= 0.8


def test_contact_stiffness_change_on_the_force_is_named() -> None:
    """A changed object stiffness with the contact force as output (the physics core's contact,
    force fed back onto the tip): the nominal model identified from the sim holds the switched
    contact and reproduces the sim to its noise, the change is named contact_stiffness, and the
    fitted stiffness ratio is the generator's to 5 %.  (The second tuning case of the family:
    2 kHz, a contact mode near 1 kHz, where the tip bounces; in the first, at 1 kHz, a linear
    part with a dead zone already reproduces the sim.)"""
    case = make_independent_case(_seed("gripper_contact") + len(FAMILIES), "gripper_contact")
    assert case.unit == "N"
    res = diagnose(case.sim, case.real, unit=case.unit)
    assert "switched_contact" in res.nominal_source
    assert res.nominal_misfit < 1.5 * case.noise_rms
    assert res.names[:1] == ["contact_stiffness"]
    ratio = res.effects[0].parameters["stiffness_ratio"]
    assert ratio == pytest.approx(float(case.info["stiffness_ratio"]), rel=0.05)


def test_bouc_wen_exponent_two_keeps_its_loop_at_small_strength() -> None:
    """The n = 2 loop's shape does not depend on its strength: on a triangle command, what a
    gain and an offset cannot explain of the loop's output change is the same share at s = 0.02
    and s = 1 (with beta fixed instead, a small s leaves a pure gain change: share ~ 0), and
    the rising and falling branches split at equal command."""
    from piezo_ros.bench.diagnose_independent import _Spec, _stage, _with_effect

    desc = _stage(np.random.default_rng(0), 1e-3, 1)
    span = 6.0
    v = 3.0 * np.abs(((np.arange(4000) / 1000.0) % 2.0) - 1.0) * 2.0 - 3.0
    d = {"span_c": span}
    shares = []
    for s in (0.02, 1.0):
        spec, _ = _with_effect(_Spec(desc), "hysteresis_bw2", s, d, 1e-3, 4.0)
        assert spec.pre is not None
        h = v - spec.pre(v)
        a = np.column_stack([v, np.ones_like(v)])
        r = h - a @ np.linalg.lstsq(a, h, rcond=None)[0]
        shares.append(float(np.std(r) / np.std(h)))
        up, down = slice(2100, 2900), slice(3100, 3900)  # the same command range, both ways
        assert np.mean(h[up]) - np.mean(h[down]) != pytest.approx(0.0, abs=0.02 * np.ptp(h))
    assert shares[0] == pytest.approx(shares[1], rel=0.1)
    assert shares[0] > 0.05


@pytest.mark.parametrize(
    ("seed", "family", "name"),
    [
        (10, "dead_zone_asym", "dead_zone"),
        (22, "creep_log", "creep"),
        (23, "creep_two_tau", "creep"),
        (40, "hysteresis_bw2", "hysteresis"),
    ],
)
def test_closed_loop_tuning_misses_are_named(seed: int, family: str, name: str) -> None:
    """Tuning cases under feedback the method missed: a dead zone whose offset, once the
    command has left zero, a settling drift fits as well (was: sensor_drift), log-law and
    two-time-constant creep whose time scales the fixed two-term starts missed (was:
    hysteresis; sensor_drift + hysteresis), a Bouc-Wen n = 2 loop at a small strength (was:
    gain_mismatch, when the generator's loop at that strength was a pure gain change). Named
    first, held-out error down by >= 80 %."""
    case = make_independent_case(seed, family)
    res = diagnose(case.sim, case.real, unit=case.unit)
    assert res.names[:1] == [name]
    s = res.summary
    assert 1 - (s.holdout_rmse_after / s.holdout_rmse_before) ** 2 >= 0.8
