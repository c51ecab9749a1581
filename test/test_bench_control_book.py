"""The ch. 2 bench: the PID's stability boundary against the closed form, the references;
the ch. 10 bench's rule for the adaptation rate."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from piezo_ros.bench.control_book import (
    _CH2_TRAIN,
    CH2_BANDS_HZ,
    CH2_DRAW_AMPLITUDES,
    CH2_DRAW_FREQUENCIES,
    CH2_DRAWN_SEEDS,
    CH2_ENVELOPE_F_MAX,
    CH2_ENVELOPE_LEVELS,
    CH2_ENVELOPE_RATE,
    CH2_ENVELOPE_RATES,
    CH2_FLOOR_M,
    CH2_OTHER_PRESETS,
    CH2_PID_MARGIN,
    CH2_PRESET,
    CH2_VALIDATION_SEEDS,
    CH10_KS_BAND,
    _ch2_rows,
    _pid_spectral_radius,
    band_rms,
    ch2_drawn_reference,
    ch2_drawn_swings,
    ch2_envelope_swings,
    ch2_fourth_reference,
    ch2_goals,
    ch2_pid_gains,
    ch2_sealed_reference,
    ch2_test_reference,
    ch2_third_reference,
    ch2_training_input,
    ch2_validation_swings,
    ch10_band_gamma,
    ch10_book_comparison,
    ch10_layer,
    ch10_run,
)
from piezo_ros.control import ControllerModel
from piezo_ros.physics import ModifiedPI, Preisach, load_preset


@pytest.fixture(scope="module")
def model() -> ControllerModel:
    return ControllerModel.from_plant(load_preset("ch2_stage"))


def test_pure_integral_limit_is_two_zeta_wn_t(model: ControllerModel) -> None:
    # a lightly damped mode under integral control: K_I K_dc < 2 zeta wn T (small T)
    _, den = model.second_order()
    wn = math.sqrt(den[2] / den[0])
    zeta = den[1] / den[0] / (2.0 * wn)
    limit = 2.0 * zeta * wn * model.sample_time
    assert _pid_spectral_radius(model, 0.0, 0.98 * limit, 0.0) < 1.0
    assert _pid_spectral_radius(model, 0.0, 1.02 * limit, 0.0) > 1.0


def test_ch2_pid_keeps_its_margin_and_the_d_term_raises_the_integral_gain(
    model: ControllerModel,
) -> None:
    g = {k: v * model.dc_gain for k, v in ch2_pid_gains(model).items()}
    assert g["kp"] == 0.0
    assert g["kd"] > 0.0
    m = CH2_PID_MARGIN
    assert _pid_spectral_radius(model, 0.0, 0.99 * m * g["ki"], m * g["kd"]) < 1.0
    assert _pid_spectral_radius(model, 0.0, 1.05 * m * g["ki"], m * g["kd"]) > 1.0
    # the pure integral law with the same margin: 2 zeta wn T / margin
    _, den = model.second_order()
    i_only = den[1] / den[0] * model.sample_time / m
    assert g["ki"] > 1.3 * i_only


@pytest.mark.parametrize(
    ("make", "peak_fraction", "first_peak_s"),
    [
        (ch2_test_reference, 0.95, 0.5 + 4.0 + 2.0 + 0.2),
        (ch2_sealed_reference, 1.0, 3.5 + 0.4),
        (ch2_third_reference, 1.0, 0.5 + 2.4 + 3.0 + 1.0 / 3.0),
        (ch2_fourth_reference, 1.0, 0.5 + 2.4 + 0.25),
    ],
)
def test_ch2_references_ramp_to_the_floor_then_swing_to_their_peak(
    make, peak_fraction: float, first_peak_s: float
) -> None:
    # raised-cosine swings floor + a (range - floor) (1 - cos 2 pi f t) / 2: the largest a
    # peaks half a period into its segment
    r = make(88e-6)
    assert r(0.0) == 0.0
    assert r(0.25) == pytest.approx(5e-6, rel=1e-12)
    assert r(0.5) == pytest.approx(10e-6, rel=1e-12)
    assert r(first_peak_s) == pytest.approx(10e-6 + peak_fraction * 78e-6, rel=1e-9)
    t = np.arange(0.0, 10.0, 1e-3)
    assert np.max(r(t)) == pytest.approx(10e-6 + peak_fraction * 78e-6, rel=1e-6)


def test_ch2_training_turns_at_the_floor_command_and_peaks_where_it_did() -> None:
    """With ``u_floor`` the swings run u_floor -> a 8 V -> u_floor after a 0.5 s ramp; with
    none they are the swings from 0 V as before (no ramp)."""
    dt = 5e-4
    t = np.arange(round(10.0 / dt)) * dt
    u0 = ch2_training_input(t)
    u1 = ch2_training_input(t, 0.8)
    f0, a0 = _CH2_TRAIN[0]
    assert u0[0] == 0.0 and u0[round(0.5 / f0 / dt)] == pytest.approx(8.0 * a0, rel=1e-12)
    assert u1[round(0.25 / dt)] == pytest.approx(0.4, rel=1e-12)
    assert u1[round(0.5 / dt)] == pytest.approx(0.8, rel=1e-12)
    assert u1[round((0.5 + 0.5 / f0) / dt)] == pytest.approx(8.0 * a0, rel=1e-9)
    assert u1[round((0.5 + 1.0 / f0) / dt)] == pytest.approx(0.8, rel=1e-9)
    assert np.min(u1[round(0.5 / dt) :]) == pytest.approx(0.8, rel=1e-9)
    assert np.max(u1) == pytest.approx(np.max(u0), rel=1e-6)


def test_ch2_envelope_training_turns_at_every_level_at_every_rate_up_to_the_book_s() -> None:
    """Each turning level at CH2_ENVELOPE_RATES rates from 1 Hz; the command's steepest
    slope, read off the sampled command itself, reaches the book's 100 V/s (Fig. 2.11) and
    never exceeds it; no swing is faster than 5 Hz."""
    dt, u_floor = 5e-4, 0.8
    sw = ch2_envelope_swings(u_floor)
    t = np.arange(round(12.0 / dt)) * dt
    u = ch2_training_input(t, u_floor, swings=sw)
    rate = np.max(np.abs(np.diff(u))) / dt
    assert 0.999 * CH2_ENVELOPE_RATE <= rate <= 1.0001 * CH2_ENVELOPE_RATE
    assert {a for _, a in sw} == set(CH2_ENVELOPE_LEVELS)
    for level in CH2_ENVELOPE_LEVELS:
        fs = sorted(f for f, a in sw if a == level)
        assert len(fs) == CH2_ENVELOPE_RATES and fs[0] == 1.0
        assert len(set(fs)) == len(fs) and fs[-1] <= CH2_ENVELOPE_F_MAX
    # the peaks are where the levels say, from the floor
    assert np.max(u) == pytest.approx(8.0 * max(CH2_ENVELOPE_LEVELS), rel=1e-6)
    assert np.min(u[round(0.5 / dt) :]) == pytest.approx(u_floor, rel=1e-9)


def test_ch2_validation_records_stay_inside_the_training_envelope() -> None:
    """The drawn validation swings: the same every time, one whole period each, levels in the
    envelope's range, the sampled command's steepest slope within the book's 100 V/s."""
    dt, u_floor = 5e-4, 0.8
    t = np.arange(round(10.0 / dt)) * dt
    for seed in CH2_VALIDATION_SEEDS:
        sw = ch2_validation_swings(seed, u_floor)
        assert sw == ch2_validation_swings(seed, u_floor)
        assert sum(1.0 / f for f, _ in sw) >= 9.5
        assert all(min(CH2_ENVELOPE_LEVELS) <= a <= max(CH2_ENVELOPE_LEVELS) for _, a in sw)
        assert all(0.5 <= f <= CH2_ENVELOPE_F_MAX for f, _ in sw)
        u = ch2_training_input(t, u_floor, swings=sw)
        assert np.max(np.abs(np.diff(u))) / dt <= 1.0001 * CH2_ENVELOPE_RATE
    assert ch2_validation_swings(4001, u_floor) != ch2_validation_swings(4002, u_floor)


def test_ch2_drawn_references_come_from_the_hand_written_family() -> None:
    """Seeded draws: the same swings every time, frequencies of the hand-written references,
    amplitudes in their range, whole periods, at least 9.5 s; floor and ramp as theirs."""
    for seed in (*CH2_DRAWN_SEEDS, 1301):
        parts = ch2_drawn_swings(seed)
        assert parts == ch2_drawn_swings(seed)
        assert sum(d for d, _, _ in parts) >= 9.5
        for d, f, a in parts:
            assert f in CH2_DRAW_FREQUENCIES
            assert CH2_DRAW_AMPLITUDES[0] <= a <= CH2_DRAW_AMPLITUDES[1]
            assert d * f == pytest.approx(round(d * f), abs=1e-9) and 2 <= round(d * f) <= 5
    assert ch2_drawn_swings(1301) != ch2_drawn_swings(1302)
    r = ch2_drawn_reference(88e-6, 1301)
    assert r(0.25) == pytest.approx(CH2_FLOOR_M / 2, rel=1e-12)
    d, f, a = ch2_drawn_swings(1301)[0]
    assert r(0.5 + 0.5 / f) == pytest.approx(CH2_FLOOR_M + a * (88e-6 - CH2_FLOOR_M), rel=1e-9)


def test_ch10_band_gamma_is_the_largest_rate_that_keeps_ks_in_the_band() -> None:
    """Fig. 10.7g's band (3000-5000 around 3800, times the starting K_S): the rule's rate
    keeps K_S inside it over the run, 3 % more leaves it."""
    ks0 = 2e-4  # ADSMGICParams' default bound (10.31)
    gamma = ch10_band_gamma({})
    lo, hi = ch10_run({"adaptive": True, "gamma": gamma})["ks_range"]
    assert CH10_KS_BAND[0] * ks0 <= lo and hi <= CH10_KS_BAND[1] * ks0 * (1 + 1e-9)
    lo, hi = ch10_run({"adaptive": True, "gamma": 1.03 * gamma})["ks_range"]
    assert hi > CH10_KS_BAND[1] * ks0 or lo < CH10_KS_BAND[0] * ks0


def test_ch10_book_case_i_turns_on_the_force_increment_of_10_25() -> None:
    """The book's case I: fixed K_S at the bound (10.31) of a calibration run, adaptive from
    zero.  With F_k - F_{k-1} held (0), P~ carries (1 - Kf_ k_/K_) times the force's rise per
    sample, s keeps its sign, (10.33) takes K_S past the bound and adaptive loses; the K_5
    sweep trades (it weighs that slow s).  Estimated one step delayed, P~ is mostly noise, s
    changes sign about every other step, (10.33) settles below the bound and adaptive beats
    fixed on both errors; K_5 then only weighs noise and both errors rise with it."""
    held = ch10_book_comparison({}, seeds=(1,))
    delayed = ch10_book_comparison({"delayed_force_increment": True}, seeds=(1,))
    for bc in (held, delayed):
        assert bc["gamma"] == pytest.approx(bc["bound_n"] * 0.02 / 3.0, rel=1e-12)
    h, d = held["per_seed"][0], delayed["per_seed"][0]
    assert held["adaptive_beats_fixed_on_both"] == 0
    assert h["adaptive"]["ks_final"] > held["bound_n"]
    assert delayed["adaptive_beats_fixed_on_both"] == 1
    assert d["adaptive"]["ks_final"] < 0.8 * delayed["bound_n"]
    # the slow s of the held increment: several times the delayed one's (noise only)
    assert h["fixed"]["s_rms"] > 2.5 * d["fixed"]["s_rms"]
    pos_h = [s["position_relative"] for s in held["k5_sweep"]]
    force_h = [s["force_relative"] for s in held["k5_sweep"]]
    pos_d = [s["position_relative"] for s in delayed["k5_sweep"]]
    assert all(np.diff(pos_h) < 0) and all(np.diff(force_h) > 0)
    assert all(np.diff(pos_d) > 0)


def test_ch10_delayed_force_increment_is_unstable_without_the_force_term() -> None:
    """The delayed increment answers the force the arm's own motion makes (F = K_e x) with
    more voltage; the force term of (10.21) (K_f) takes back 1 - Kf_ k_/K_ of it.  Without
    it (case III of Table 10.2, K_f = 0) the loop runs to the voltage limit; held, it tracks."""
    held = ch10_run({"kf_ratio": 0.0})
    delayed = ch10_run({"kf_ratio": 0.0, "delayed_force_increment": True})
    assert held["rmse_m"] < 1e-6
    assert delayed["rmse_m"] > 10e-6
    assert ch10_run({"delayed_force_increment": True})["rmse_m"] < 0.3e-6  # K_f = K/5


def test_ch10_book_layer_case_i_adaptive_removes_the_fixed_gains_oscillation() -> None:
    """Table 10.2 case I in the book's layer, delta = 1e5 um/s^2 (Figs. 10.6f/10.7f) =
    0.1 m/s^2, the fixed gain at the bound (10.31) of the estimator alone (K_S = 0 run):
    that gain overshoots the layer, s crosses zero in most steps and the command
    oscillates sample to sample (Fig. 10.6h); the adaptive gain from zero settles below the
    bound ("a much smaller control gain"), the oscillation goes (Fig. 10.7h) and both errors
    fall, each within 2x of Table 10.2.  Case III (K_f = 0) stays bounded."""
    from piezo_ros.bench.control_book import CH10_BOOK, CH10_CASE_I, ch10_case_i_params

    bound, gamma, fixed_p, adapt_p = ch10_case_i_params(CH10_CASE_I)
    assert fixed_p["delta"] == adapt_p["delta"] == pytest.approx(1e5 * 1e-6)
    assert bound == ch10_run({**CH10_CASE_I, "ks": 0.0}, seed=100)["p_tilde_max_n"]
    assert gamma == pytest.approx(bound * 0.02 / 3.0, rel=1e-12)
    for sd in (1, 2):
        fx, ad = ch10_run(fixed_p, seed=sd), ch10_run(adapt_p, seed=sd)
        assert fx["contraction"] > 2.0  # a step of K_S leaves the layer
        assert fx["s_sign_change_fraction"] > 0.8 and ad["s_sign_change_fraction"] < 0.5
        assert fx["u_oscillation_v"] > 5.0 * ad["u_oscillation_v"]
        assert ad["ks_final"] < 0.6 * bound
        assert ad["rmse_m"] < fx["rmse_m"] and ad["force_rmse_n"] < fx["force_rmse_n"]
        for r, (b_pos, b_force) in (
            (fx, CH10_BOOK["adsmgic_fixed"]),
            (ad, CH10_BOOK["adsmgic_adaptive"]),
        ):
            assert 0.5 < r["rmse_m"] / b_pos < 2.0 and 0.5 < r["force_rmse_n"] / b_force < 2.0
    for p in (fixed_p, adapt_p):
        case_iii = ch10_run({**p, "kf_ratio": 0.0})
        assert case_iii["rmse_m"] < 1e-6 and case_iii["force_rmse_n"] < 5e-3


def test_ch10_book_layer_k5_trades_position_against_force_with_the_fixed_gain() -> None:
    """Fig. 10.8 in the book's layer, fixed gain of Fig. 10.6 (mean of two runs): from
    K_5 = 0.1 to 0.9 the position error falls and the force error rises.  The position's
    share is small here (about 7 % of it over the sweep, against 37 % for the force)."""
    from piezo_ros.bench.control_book import CH10_CASE_I, ch10_case_i_params, ch10_k5_sweep

    _, _, fixed_p, _ = ch10_case_i_params(CH10_CASE_I)
    lo, hi = ch10_k5_sweep(fixed_p, (0.1, 0.9), (1, 2))
    assert hi["position_relative"] < lo["position_relative"]
    assert hi["force_relative"] > 1.2 * lo["force_relative"]


def test_u_oscillation_is_the_sample_to_sample_part_in_the_close_up_window() -> None:
    """About its centred 5-sample mean: a line leaves nothing, a +-b alternation 4b/5 (the
    mean of five alternating samples is +-b/5); only 6-7 s counts."""
    from piezo_ros.bench.control_book import u_oscillation

    dt = 0.02
    k = np.arange(501)
    line = 0.9 + 1e-3 * k
    assert u_oscillation(line, dt) == pytest.approx(0.0, abs=1e-15)
    b = 4e-3
    alt = line + b * (-1.0) ** k
    assert u_oscillation(alt, dt) == pytest.approx(0.8 * b, rel=1e-12)
    outside = alt.copy()
    outside[:290] += 0.1 * np.sin(k[:290])  # before the window (and its 5-sample edge)
    assert u_oscillation(outside, dt) == pytest.approx(0.8 * b, rel=1e-12)


def test_band_rms_splits_the_error_by_frequency_and_adds_up_to_its_variance() -> None:
    """Sines with whole periods in the record: each lands in its band with RMS a / sqrt 2,
    the mean in none; Parseval: the bands' squares add up to the variance."""
    dt = 5e-4
    t = np.arange(20000) * dt  # 10 s
    e = 3e-7 + 2e-6 * np.sin(2 * np.pi * 3.0 * t) + 5e-7 * np.sin(2 * np.pi * 15.0 * t + 1.0)
    bands = band_rms(e, dt, CH2_BANDS_HZ)
    expect = [0.0, 2e-6 / math.sqrt(2), 0.0, 5e-7 / math.sqrt(2), 0.0, 0.0]
    np.testing.assert_allclose(bands, expect, atol=1e-15)
    noise = np.random.default_rng(3).normal(0.0, 1e-8, t.size)
    total = np.sum(np.square(band_rms(e + noise, dt, CH2_BANDS_HZ)))
    assert total == pytest.approx(np.var(e + noise), rel=1e-9)


def test_ch10_layer_gives_the_requested_contraction() -> None:
    """delta for a contraction c = K_ K_S / (k_ delta), from ADSMGICParams' own values: the
    defaults' delta gives the defaults' contraction back, and c scales as 1 / delta."""
    from piezo_ros.control.adsmgic import ADSMGIC, ADSMGICParams

    p = ADSMGICParams()
    c0 = ADSMGIC(p, 0.02, -1.0, 1.0).contraction
    assert ch10_layer(c0) == pytest.approx(p.delta, rel=1e-12)
    delta = ch10_layer(1.5)
    assert delta == pytest.approx(p.delta * c0 / 1.5, rel=1e-12)
    assert ADSMGIC(ADSMGICParams(delta=delta), 0.02, -1.0, 1.0).contraction == pytest.approx(1.5)
    with pytest.raises(ValueError, match="contraction"):
        ch10_layer(0.0)


def test_ch10_adaptive_gain_in_the_default_layer_acts_as_a_larger_fixed_gain() -> None:
    """With the defaults' layer s keeps its sign in most steps, so (10.33) raises K_S;
    a larger fixed K_S lowers the position error and raises the force error, and the
    adaptive run lands on that trade-off (not below it): it cannot beat the fixed gain on
    both errors."""
    ks0 = 2e-4
    fixed = [ch10_run({"ks": f * ks0}) for f in (1.0, 1.1, 1.2)]
    ad = ch10_run({"adaptive": True})
    assert ad["s_sign_change_fraction"] < 0.5
    assert ad["ks_range"][0] > 0.99 * ks0 and ad["ks_mean"] > 1.05 * ks0
    pos = [r["rmse_m"] for r in fixed]
    force = [r["force_rmse_n"] for r in fixed]
    assert pos[0] > pos[1] > pos[2] and force[0] < force[1] < force[2]
    # the fixed curve's force error at the adaptive run's position error (linear between
    # the two bracketing gains): the adaptive force error is not below it
    assert pos[2] < ad["rmse_m"] < pos[0]
    f_curve = float(np.interp(ad["rmse_m"], pos[::-1], force[::-1]))
    assert ad["force_rmse_n"] >= 0.99 * f_curve


def test_table_2_5_runs_on_the_family_neutral_stage_and_reports_mpis_own_beside_it() -> None:
    """The headline preset's hysteresis is none of the three candidates' forms; the preset
    beside it is the same stage with a modified PI loop (MPI's own family): every other
    block is identical, so the two rows differ by the hysteresis alone."""
    head = load_preset(CH2_PRESET)
    assert isinstance(head.hysteresis, Preisach)
    for name in CH2_OTHER_PRESETS:
        other = load_preset(name)
        assert isinstance(other.hysteresis, ModifiedPI)
        same = dataclasses.replace(
            head, name=other.name, source=other.source, hysteresis=other.hysteresis
        )
        assert same == other


def _rows(ff: tuple[float, float, float], fb: tuple[float, float, float]) -> dict:
    book = {"ff_bw": 0.048, "ff_mpi": 0.052, "ff_lssvm": 0.038}
    out = {}
    for (n, b), f, g in zip(book.items(), ff, fb, strict=True):
        out[n] = {"rmse_percent": f, "book_rmse_percent": None}
        out[n + "+pid"] = {"rmse_percent": g, "book_rmse_percent": b}
    return out


def test_ch2_goals_name_each_of_table_2_5s_claims() -> None:
    """LSSVM best FF and FF+FB, FF+FB >= 10x below FF, each FF+FB within 2x of the book."""
    met = ch2_goals(_rows((3.9, 2.1, 1.9), (0.09, 0.059, 0.050)))
    assert [ok for _, ok in met] == [True, True, True, True]
    # MPI best FF+FB, BW's FF+FB 2.15x the book's and only 8x below its FF
    met = ch2_goals(_rows((0.83, 2.1, 1.9), (0.103, 0.049, 0.050)))
    assert [ok for _, ok in met] == [False, False, False, False]
    # a variant row stands for the LSSVM, judged against ff_lssvm's book value
    rows = _rows((3.9, 2.1, 1.9), (0.09, 0.059, 0.080))
    rows["ff_lssvm_acc"] = {"rmse_percent": 1.5, "book_rmse_percent": None}
    rows["ff_lssvm_acc+pid"] = {"rmse_percent": 0.05, "book_rmse_percent": None}
    assert [ok for _, ok in ch2_goals(rows)] == [True, False, True, False]
    assert [ok for _, ok in ch2_goals(rows, "ff_lssvm_acc")] == [True, True, True, True]
    rows["ff_lssvm_acc+pid"]["rmse_percent"] = 0.077  # > 2 x 0.038
    assert [ok for _, ok in ch2_goals(rows, "ff_lssvm_acc")] == [True, False, True, False]


def test_ch2_rows_keep_their_keys_and_name_their_preset() -> None:
    """The rows of bench_output/control.json keep the keys they had, plus ``preset``."""
    desc = load_preset(CH2_PRESET)
    model = ControllerModel.from_plant(desc)
    (row,) = _ch2_rows(desc, model, {}, ch2_test_reference(88e-6), 1.5, 1)
    keys = {
        "chapter", "trajectory", "controller", "rmse_m", "mae_m", "max_error_m", "book_rmse_m",
        "book_mae_m", "rmse_percent", "mae_percent", "book_rmse_percent", "book_mae_percent",
        "step_time_s", "sample_period_s", "mean_error_m", "band_rmse_m",
    }  # fmt: skip
    assert keys <= set(row)
    assert row["preset"] == CH2_PRESET
    assert row["controller"] == "pid"
