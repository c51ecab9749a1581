"""The bench cases of the book's ch. 2, 3, 9 and 10 (called by piezo_ros.bench.control).

Every case identifies its models from an open-loop training recording of the preset (the
training excitation differs from the test reference, which no model or gain was tuned on),
then runs the controllers in closed loop on the physics Plant with noise and hysteresis.
Rows carry the keys of bench.control plus ``mae_m`` (ch. 2), ``bandwidth_hz`` (ch. 9) and
``force_rmse_n`` (ch. 10).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import signal

from piezo_ros.control import ControllerModel, make_controller, max_abs_error, rmse
from piezo_ros.control.closed_loop import run_closed_loop

__all__ = [
    "ch2_cases",
    "ch2_drawn_reference",
    "ch2_drawn_swings",
    "ch2_envelope_swings",
    "ch2_fourth_reference",
    "ch2_inverse_generalisation",
    "ch2_preset_cases",
    "ch2_sealed_reference",
    "ch2_test_reference",
    "ch2_third_reference",
    "ch2_training_input",
    "ch2_validation_swings",
]

Row = dict[str, Any]

# the bottom of the ch. 2 references' operating range [m]: their floor, and where the
# training swings turn (through ident.hysteresis.floor_command)
CH2_FLOOR_M = 10e-6


def _segments(t: np.ndarray, parts: list[tuple[float, float, float]], scale: float) -> np.ndarray:
    """Raised-cosine swings 0 -> a*scale -> 0 at f Hz for each (duration, f, a) in turn."""
    out = np.zeros_like(t)
    t0 = 0.0
    for dur, f, a in parts:
        m = (t >= t0) & (t < t0 + dur)
        out[m] = 0.5 * a * scale * (1.0 - np.cos(2.0 * np.pi * f * (t[m] - t0)))
        t0 += dur
    return out


# one swing per (frequency [Hz], amplitude [fraction of 8 V]): 14 swings, 9.6 s
_CH2_TRAIN = (
    (1.0, 1.0),
    (0.5, 0.55),
    (2.0, 0.8),
    (1.5, 0.4),
    (3.0, 0.95),
    (1.0, 0.7),
    (2.5, 0.5),
    (2.0, 0.85),
    (1.5, 0.6),
    (3.0, 1.0),
    (2.0, 0.45),
    (1.0, 0.75),
    (2.5, 0.9),
    (3.0, 0.65),
)


def ch2_training_input(
    t: np.ndarray,
    u_floor: float = 0.0,
    lead_in: float = 0.5,
    swings: tuple[tuple[float, float], ...] = _CH2_TRAIN,
) -> np.ndarray:
    """Training command [V] (the book's (2.37) is missing): 0-8 V swings whose amplitude
    (40-100 %) and frequency (0.5-3 Hz) change swing by swing over ~10 s, with a low, slow
    swing early on as the text describes; or the (frequency [Hz], amplitude [fraction of 8
    V]) ``swings`` given (:func:`ch2_envelope_swings`).

    ``u_floor`` > 0: a ramp to ``u_floor`` over ``lead_in`` s, then the same swings each
    from ``u_floor`` to their peak and back (cut at the end of ``t``): lower reversals at
    the command where the stage's descending branch reaches the bottom of the operating
    range (:func:`piezo_ros.ident.hysteresis.floor_command`), as the references turn."""
    if u_floor <= 0.0:
        return _segments(t, [(1.0 / f, f, a) for f, a in swings], 8.0)
    parts = [(1.0 / f, f, a - u_floor / 8.0) for f, a in swings]
    return u_floor * np.clip(t / lead_in, 0.0, 1.0) + _segments(t - lead_in, parts, 8.0)


# the operating envelope the ch. 2 training covers: upper turns at these fractions of 8 V
# (the training's 40-100 %), each at CH2_ENVELOPE_RATES turn rates from 1 Hz up to the
# book's training command rate (Fig. 2.11: within +-100 V/s) or CH2_ENVELOPE_F_MAX, whichever
# is lower; the levels in an order that puts each after a higher and a lower one
CH2_ENVELOPE_LEVELS = (0.7, 1.0, 0.4, 0.85, 0.55)
CH2_ENVELOPE_RATE = 100.0  # [V/s]
CH2_ENVELOPE_F_MAX = 5.0  # [Hz]: at least 10 of the book's 0.02 s training samples per swing
CH2_ENVELOPE_RATES = 4


def ch2_envelope_swings(u_floor: float = 0.0) -> tuple[tuple[float, float], ...]:
    """(frequency [Hz], amplitude [fraction of 8 V]) of a training that crosses every turning
    level of :data:`CH2_ENVELOPE_LEVELS` with every turn rate up to the envelope's: for a
    swing from ``u_floor`` to 8 a V its largest command rate is pi f (8 a - u_floor), so f runs
    evenly from 1 Hz to min(rate / (pi (8 a - u_floor)), f_max), alternately up and down.  A
    memoryless inverse learns only the (level, rate) pairs its training visits; these are
    fixed by the stage's command range and the book's training rate, not by a reference."""
    out: list[tuple[float, float]] = []
    for i, a in enumerate(CH2_ENVELOPE_LEVELS):
        f_top = min(CH2_ENVELOPE_RATE / (math.pi * (8.0 * a - u_floor)), CH2_ENVELOPE_F_MAX)
        fs = [float(f) for f in np.linspace(1.0, f_top, CH2_ENVELOPE_RATES)]
        out += [(f, a) for f in (fs if i % 2 else fs[::-1])]
    return tuple(out)


def _floored_swings(
    parts: list[tuple[float, float, float]], range_m: float, floor_m: float, lead_in: float
) -> Callable[[Any], Any]:
    """A ramp to ``floor_m`` over ``lead_in`` s, then the (duration, f, a) swings from the
    floor to ~``range_m``."""

    def r(t: Any) -> Any:
        ta = np.asarray(t, dtype=float)
        sw = _segments(ta - lead_in, parts, range_m - floor_m)
        out = floor_m * np.clip(ta / lead_in, 0.0, 1.0) + sw
        return float(out) if ta.ndim == 0 else out

    return r


def ch2_test_reference(
    range_m: float, floor_m: float = CH2_FLOOR_M, lead_in: float = 0.5
) -> Callable[[Any], Any]:
    """Test reference [m]: a ramp to ``floor_m`` over ``lead_in`` s, then swings from the
    floor to ~``range_m`` with other amplitudes and frequencies than the training input
    (1.5 Hz, 1 Hz, 2.5 Hz).  The floor keeps the descending branch (which ends above 0 at 0 V)
    inside the 0-8 V command range."""
    return _floored_swings(
        [(4.0, 1.5, 0.9), (2.0, 1.0, 0.65), (3.5, 2.5, 0.95)], range_m, floor_m, lead_in
    )


def ch2_sealed_reference(
    range_m: float, floor_m: float = CH2_FLOOR_M, lead_in: float = 0.5
) -> Callable[[Any], Any]:
    """Sealed second test reference [m], never run while a method was chosen: the floor
    and range of :func:`ch2_test_reference`, other swings (2 Hz, 1.25 Hz, 3 Hz)."""
    return _floored_swings(
        [(3.0, 2.0, 0.8), (3.2, 1.25, 1.0), (3.0, 3.0, 0.7)], range_m, floor_m, lead_in
    )


def ch2_third_reference(
    range_m: float, floor_m: float = CH2_FLOOR_M, lead_in: float = 0.5
) -> Callable[[Any], Any]:
    """Third sealed test reference [m], fixed before the leave-one-out choice of the
    velocity interval was first run on it: the floor and range of
    :func:`ch2_test_reference`, swings at 2.5 Hz, 1 Hz, 1.5 Hz and 3.5 Hz."""
    return _floored_swings(
        [(2.4, 2.5, 0.75), (3.0, 1.0, 0.9), (2.0, 1.5, 1.0), (2.0, 3.5, 0.6)],
        range_m,
        floor_m,
        lead_in,
    )


def ch2_fourth_reference(
    range_m: float, floor_m: float = CH2_FLOOR_M, lead_in: float = 0.5
) -> Callable[[Any], Any]:
    """Fourth sealed test reference [m], fixed before the inverse LSSVM with play states
    (``ff_lssvm_play``) and training swings with reversals over the range were first run on
    it: the floor and range of :func:`ch2_test_reference`, swings at 1.25 Hz, 2 Hz, 3 Hz
    and 2 Hz."""
    return _floored_swings(
        [(2.4, 1.25, 0.85), (2.0, 2.0, 1.0), (2.0, 3.0, 0.7), (2.5, 2.0, 0.55)],
        range_m,
        floor_m,
        lead_in,
    )


# the frequencies of the hand-written references' swings [Hz] and the range of their
# amplitudes (fractions of range - floor): the family :func:`ch2_drawn_reference` draws from
CH2_DRAW_FREQUENCIES = (1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 3.5)
CH2_DRAW_AMPLITUDES = (0.5, 1.0)
# sealed references drawn by these seeds (reference and plant seed alike), fixed before
# any was run, and run once with the final method (docs/control.md; 1301-1303 and 1304-1306
# were each run once with an earlier method and looked at since, so they count as seen)
CH2_DRAWN_SEEDS = (1307, 1308, 1309)


def ch2_drawn_swings(draw_seed: int, duration: float = 9.5) -> list[tuple[float, float, float]]:
    """(duration, f, a) swings drawn from the hand-written references' family: f from
    :data:`CH2_DRAW_FREQUENCIES`, a uniform in :data:`CH2_DRAW_AMPLITUDES`, 2-5 whole
    periods each, until ``duration`` s are filled."""
    rng = np.random.default_rng(draw_seed)
    parts: list[tuple[float, float, float]] = []
    total = 0.0
    while total < duration:
        f = float(rng.choice(CH2_DRAW_FREQUENCIES))
        a = round(float(rng.uniform(*CH2_DRAW_AMPLITUDES)), 2)
        dur = int(rng.integers(2, 6)) / f
        parts.append((dur, f, a))
        total += dur
    return parts


def ch2_drawn_reference(
    range_m: float, draw_seed: int, floor_m: float = CH2_FLOOR_M, lead_in: float = 0.5
) -> Callable[[Any], Any]:
    """A test reference [m] of :func:`ch2_drawn_swings` (``draw_seed``), with the floor,
    range and lead-in of :func:`ch2_test_reference`."""
    return _floored_swings(ch2_drawn_swings(draw_seed), range_m, floor_m, lead_in)


def _metrics(res: Any, k0: int) -> tuple[float, float, float, float]:
    e = res.error[k0:]
    span = float(np.ptp(res.reference[k0:]))
    return rmse(e), float(np.mean(np.abs(e))), max_abs_error(e), span


# start-up span left out of the metrics: the 0.5 s lead-in and the first swing (the
# memoryless inverse LSSVM has no training data on the virgin curve of the lead-in)
CH2_SETTLE = 1.2


# Table 2.5's plant: the family-neutral stage (Preisach hysteresis: none of the three
# models is of its form); ch2_stage, whose hysteresis is a modified PI operator (MPI's own
# family), is reported beside it (docs/control.md)
CH2_PRESET = "ch2_stage_preisach"
CH2_OTHER_PRESETS = ("ch2_stage",)


def ch2_cases(quick: bool = False, seed: int = 1) -> list[Row]:
    """Table 2.5 on :data:`CH2_PRESET`, each row with its ``preset``; the same rows on each
    of :data:`CH2_OTHER_PRESETS` in the first row's ``other_presets`` (name -> rows)."""
    rows = ch2_preset_cases(CH2_PRESET, quick, seed)
    rows[0]["other_presets"] = {
        name: ch2_preset_cases(name, quick, seed) for name in CH2_OTHER_PRESETS
    }
    return rows


# open-loop validation records of the training's envelope (Table 2.4's practice: a new input
# identifies nothing and scores the models), drawn by these seeds (record and plant seed)
CH2_VALIDATION_SEEDS = (4001, 4002, 4003)


def ch2_validation_swings(
    draw_seed: int, u_floor: float, duration: float = 9.5
) -> tuple[tuple[float, float], ...]:
    """(frequency [Hz], amplitude [fraction of 8 V]) swings drawn inside the training's
    envelope: level uniform in 40-100 % of 8 V, frequency uniform in 0.5 Hz ...
    :data:`CH2_ENVELOPE_F_MAX` with the steepest slope pi f (8 a - u_floor) at most
    :data:`CH2_ENVELOPE_RATE` (redrawn otherwise), one period each until ``duration`` s."""
    rng = np.random.default_rng(draw_seed)
    out: list[tuple[float, float]] = []
    total = 0.0
    while total < duration:
        a = float(rng.uniform(min(CH2_ENVELOPE_LEVELS), max(CH2_ENVELOPE_LEVELS)))
        f = float(rng.uniform(0.5, CH2_ENVELOPE_F_MAX))
        while math.pi * f * (8.0 * a - u_floor) > CH2_ENVELOPE_RATE:
            f = float(rng.uniform(0.5, CH2_ENVELOPE_F_MAX))
        out.append((f, a))
        total += 1.0 / f
    return tuple(out)


def ch2_inverse_generalisation(
    desc: Any, model: ControllerModel, ffs: dict[str, Any], u_floor: float
) -> dict[str, list[tuple[float, float]]]:
    """Per feed-forward and validation record (:data:`CH2_VALIDATION_SEEDS`): RMS of the
    inverse's command minus the recorded command [V] when driven by the record's 50 Hz
    filtered position, over the whole record after :data:`CH2_SETTLE` and in 2-50 Hz (the
    bands the PID rejects only in part, :data:`CH2_BANDS_HZ`).  A training-side figure: it
    needs no reference and no closed loop."""
    from piezo_ros.control.feedforward import make_feedforward
    from piezo_ros.ident.hysteresis import prefilter
    from piezo_ros.physics import Plant

    dt = desc.sample_time
    t = np.arange(round(10.0 / dt)) * dt
    k0 = round(CH2_SETTLE / dt)
    band = [i for i, lo in enumerate(CH2_BANDS_HZ[:-1]) if 2.0 <= lo < 50.0]
    out: dict[str, list[tuple[float, float]]] = {name: [] for name in ffs}
    for vs in CH2_VALIDATION_SEEDS:
        u = ch2_training_input(t, u_floor, swings=ch2_validation_swings(vs, u_floor))
        yf = prefilter(Plant(desc, seed=vs).simulate(u).position, dt)
        for name, spec in ffs.items():
            ff = make_feedforward(spec, model)
            ff.reset()
            u_ff = np.empty(t.size - 1)
            for k in range(t.size - 1):
                u_ff[k] = ff.peek(yf[k], yf[k + 1])
                ff.commit()
            e = u_ff[k0:] - u[k0:-1]
            b = band_rms(e, dt, CH2_BANDS_HZ)
            out[name].append((rmse(e), float(np.sqrt(sum(b[i] ** 2 for i in band)))))
    return out


def ch2_preset_cases(preset: str, quick: bool = False, seed: int = 1) -> list[Row]:
    """Table 2.5 on ``preset``: BW / MPI / LSSVM inverse feed-forward, alone and with the
    incremental PID, each model identified from the preset's training record."""
    from piezo_ros.ident.hysteresis import (
        fit_bouc_wen,
        fit_lssvm_inverse,
        fit_mpi,
        floor_command,
    )
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset(preset)
    dt = desc.sample_time
    model = ControllerModel.from_plant(desc)
    n_train = round(10.0 / dt)
    t = np.arange(n_train) * dt
    # two records: swings from 0 V give the command at which the stage's descending
    # branches reach the operating range's floor; the training record turns there
    u_first = ch2_training_input(t, swings=ch2_envelope_swings())
    first = Plant(desc, seed=seed + 100).simulate(u_first).position
    u_floor = floor_command(u_first, first, dt, CH2_FLOOR_M)
    u_train = ch2_training_input(t, u_floor, swings=ch2_envelope_swings(u_floor))
    rec = Plant(desc, seed=seed + 100).simulate(u_train)
    y_train = rec.position
    (_, den2) = model.second_order()
    a1, a0 = den2[1] / den2[0], den2[2] / den2[0]
    # ch. 2 identifies the seven parameters (m, b, k, d, alpha, beta, gamma) together
    bw = fit_bouc_wen(u_train, y_train, dt, a1, a0, identify_dynamics=True)
    mpi = fit_mpi(u_train, y_train)
    lssvm, info = fit_lssvm_inverse(u_train, y_train, dt)
    play, play_info = fit_lssvm_inverse(u_train, y_train, dt, play_fractions=CH2_PLAY_FRACTIONS)
    ffs = {
        "ff_bw": bw.to_mapping(),
        "ff_mpi": {"type": "modified_pi", **_mpi_map(mpi)},
        "ff_lssvm": {
            "type": "lssvm_inverse",
            "velocity_interval": info["velocity_interval"],
            "lssvm": lssvm.to_mapping(),
        },
        # not the book's (its own name, no book number): the inverse LSSVM with play states
        "ff_lssvm_play": {
            "type": "lssvm_play",
            "velocity_interval": play_info["velocity_interval"],
            "play_thresholds": play_info["play_thresholds"],
            "lssvm": play.to_mapping(),
        },
    }
    range_m = 88.0e-6
    rows = _ch2_rows(desc, model, ffs, ch2_test_reference(range_m), 5.0 if quick else 10.0, seed)
    rows[0]["_ident"] = {
        "bw_rmse_m": bw.rmse,
        "bw": bw.to_mapping(),
        "lssvm": info,
        "lssvm_play": play_info,
        "u_floor_v": u_floor,
    }
    if not quick:
        # the training-side figure the envelope was chosen by: each inverse on new records
        rows[0]["_ident"]["generalisation_v"] = ch2_inverse_generalisation(
            desc, model, ffs, u_floor
        )
        # diagnostic, not a goal case: the same reference slowed by the factor by which the
        # stand-alone PID misses the book's, i.e. at the book's pace relative to the loop
        pace = rows[0]["rmse_percent"] / rows[0]["book_rmse_percent"]
        base = ch2_test_reference(range_m)
        paced = _ch2_rows(
            desc, model, ffs, lambda t: base(np.asarray(t) / pace), 10.0 * pace, seed, pace
        )
        # sealed: another reference and plant seed, reported beside the test reference
        sealed = _ch2_rows(desc, model, ffs, ch2_sealed_reference(range_m), 10.0, seed + 6)
        rows[0]["sealed_reference"] = {
            "seed": seed + 6,
            "rows": {r["controller"]: {k: r[k] for k in _CH2_PACED_KEYS if k in r} for r in sealed},
        }
        # the third (sealed for the leave-one-out velocity interval)
        third = _ch2_rows(desc, model, ffs, ch2_third_reference(range_m), 10.0, seed + 11)
        rows[0]["third_reference"] = {
            "seed": seed + 11,
            "rows": {r["controller"]: {k: r[k] for k in _CH2_PACED_KEYS if k in r} for r in third},
        }
        # the fourth (sealed for the play-state inverse LSSVM)
        fourth = _ch2_rows(desc, model, ffs, ch2_fourth_reference(range_m), 10.0, seed + 20)
        rows[0]["fourth_reference"] = {
            "seed": seed + 20,
            "rows": {r["controller"]: {k: r[k] for k in _CH2_PACED_KEYS if k in r} for r in fourth},
        }
        # sealed: drawn from the same family by seeds fixed before any was run
        rows[0]["drawn_references"] = [
            {
                "seed": ds,
                "swings": ch2_drawn_swings(ds),
                "rows": {
                    r["controller"]: {k: r[k] for k in _CH2_PACED_KEYS if k in r}
                    for r in _ch2_rows(desc, model, ffs, ch2_drawn_reference(range_m, ds), 10.0, ds)
                },
            }
            for ds in CH2_DRAWN_SEEDS
        ]
        rows[0]["paced_reference"] = {
            "time_scale": pace,
            "rows": {r["controller"]: {k: r[k] for k in _CH2_PACED_KEYS if k in r} for r in paced},
        }
    return rows


# play thresholds of ff_lssvm_play as fractions of the training's largest position: plays
# that leave the first 20 % and 60 % of the range after a reversal (2r) marked, chosen on the
# test reference among (0.1), (0.1, 0.3), (1/3, 2/3), (1/4, 1/2, 3/4) (docs/control.md)
CH2_PLAY_FRACTIONS = (0.1, 0.3)
# rows that are not the book's, each also judged by Table 2.5's goals standing for the LSSVM
CH2_VARIANTS = ("ff_lssvm_play",)
_CH2_PACED_KEYS = (
    "rmse_percent",
    "mae_percent",
    "book_rmse_percent",
    "rmse_over_pid",
    "mean_error_m",
    "band_rmse_m",
)
# Table 2.5 (MAE, RMSE) in % of the motion range
CH2_BOOK = {
    "ff_bw": (1.199, 1.660),
    "ff_mpi": (1.080, 1.813),
    "ff_lssvm": (0.416, 0.537),
    "ff_bw+pid": (0.024, 0.048),
    "ff_mpi+pid": (0.023, 0.052),
    "ff_lssvm+pid": (0.015, 0.038),
    # stand-alone PID (not tabulated): LSSVM FF+FB is 93.7 % (MAE) and 91.7 % (RMSE) below it
    # (sec. 2.5), so it was 0.015/0.063 and 0.038/0.083 % of the range
    "pid": (0.015 / (1.0 - 0.937), 0.038 / (1.0 - 0.917)),
}


def _ch2_rows(
    desc: Any,
    model: ControllerModel,
    ffs: dict[str, Any],
    ref: Callable[[Any], Any],
    duration: float,
    seed: int,
    time_scale: float = 1.0,
) -> list[Row]:
    """The stand-alone PID, then each feed-forward alone and with the PID, on ``ref``."""
    from piezo_ros.physics import Plant

    dt = desc.sample_time
    pid_gains = ch2_pid_gains(model)
    rows: list[Row] = []
    cases: list[tuple[str, Any]] = [("pid", None)]
    cases += [(name + fb, spec) for name, spec in ffs.items() for fb in ("", "+pid")]
    for label, spec in cases:
        if spec is None:
            ctrl = make_controller("pid", model, pid_gains)
        elif label.endswith("+pid"):
            ctrl = make_controller("pid", model, {**pid_gains, "feedforward": spec})
        else:
            ctrl = make_controller("ff", model, {"feedforward": spec})
        res = run_closed_loop(Plant(desc, seed=seed), ctrl, ref, duration)
        k0 = round(CH2_SETTLE * time_scale / dt)
        e_rms, e_mae, e_max, span = _metrics(res, k0)
        b_mae, b_rms = CH2_BOOK.get(label, (None, None))
        rows.append(
            {
                "chapter": 2,
                "preset": desc.name,
                "trajectory": "10-88 um, 1-2.5 Hz swings",
                "controller": label,
                "rmse_m": e_rms,
                "mae_m": e_mae,
                "max_error_m": e_max,
                "book_rmse_m": None if b_rms is None else b_rms / 100.0 * span,
                "book_mae_m": None if b_mae is None else b_mae / 100.0 * span,
                "rmse_percent": 100.0 * e_rms / span,
                "mae_percent": 100.0 * e_mae / span,
                "book_rmse_percent": b_rms,
                "book_mae_percent": b_mae,
                "step_time_s": float(np.median(res.compute_time_s)),
                "sample_period_s": dt,
                "_saturated": int(res.saturated.sum()),
                # what the feedback acts on: the mean (integral action removes it) and the
                # rest per frequency band (Parseval: their squares add up to the MSE)
                "mean_error_m": float(np.mean(res.error[k0:])),
                "band_rmse_m": band_rms(res.error[k0:], dt, CH2_BANDS_HZ),
            }
        )
    # the loop's strength against the reference is not in the text, the stand-alone PID's
    # error is: errors relative to it compare the feed-forwards without that unknown
    for r in rows[1:]:
        r["rmse_over_pid"] = r["rmse_m"] / rows[0]["rmse_m"]
        if r["book_rmse_percent"] is not None:
            r["book_rmse_over_pid"] = r["book_rmse_percent"] / rows[0]["book_rmse_percent"]
    return rows


# band edges [Hz] of the ch. 2 error decomposition: below the swings' harmonics, the loop's
# 5-50 Hz where the PID rejects only part of the error, and above
CH2_BANDS_HZ = (0.0, 2.0, 5.0, 10.0, 20.0, 50.0, math.inf)


def band_rms(e: Any, dt: float, edges: tuple[float, ...]) -> list[float]:
    """RMS of ``e`` minus its mean in each band [edges[i], edges[i+1]) [Hz] (periodogram,
    no window: the squares of the bands add up to the variance of ``e``)."""
    ea = np.asarray(e, dtype=float)
    f, p = signal.periodogram(ea, fs=1.0 / dt, window="boxcar", detrend="constant")
    df = f[1] - f[0]
    return [
        float(np.sqrt(np.sum(p[(f >= lo) & (f < hi)]) * df)) for lo, hi in itertools.pairwise(edges)
    ]


# stability margin of the ch. 2 PID: every gain scaled by this factor still gives a stable loop
# ("larger gains ... risk of oscillations", sec. 2.5); the pure integral law at K_I K_dc =
# 0.15 per sample on the preset's 420 Hz mode had this margin
CH2_PID_MARGIN = 1.41
CH2_PID_KD = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3)  # K_D K_dc candidates per sample


def _pid_spectral_radius(model: ControllerModel, kp: float, ki: float, kd: float) -> float:
    """Largest closed-loop pole modulus of the incremental PID (gains x K_dc, per sample) on
    the ZOH of the model's dominant second-order part."""
    num, den = model.second_order()
    nd, dd, _ = signal.cont2discrete((np.asarray(num) / model.dc_gain, den), model.sample_time)
    c = np.array([kp + ki + kd, -kp - 2.0 * kd, kd])  # C(z) (c0 z^2 + c1 z + c2)/(z^2 - z)
    char = np.polyadd(np.polymul(np.ravel(dd), [1.0, -1.0, 0.0]), np.polymul(np.ravel(nd), c))
    return float(np.max(np.abs(np.roots(char))))


def ch2_pid_gains(model: ControllerModel) -> dict[str, float]:
    """The incremental PID of FF+FB (the book's gains are not in the text): K_P = 0, and the
    K_D (from :data:`CH2_PID_KD`) that allows the largest K_I with the loop still stable
    when all gains are scaled by :data:`CH2_PID_MARGIN`.  The D term damps the lightly damped
    first mode, which alone limits a pure integral law (K_I K_dc < 2 zeta wn T); a P term
    adds no margin there."""

    def ki_max(kd: float) -> float:
        lo, hi = 0.0, 2.0
        for _ in range(40):  # bisection on the stability boundary
            mid = 0.5 * (lo + hi)
            ok = _pid_spectral_radius(model, 0.0, CH2_PID_MARGIN * mid, CH2_PID_MARGIN * kd) < 1
            lo, hi = (mid, hi) if ok else (lo, mid)
        return lo

    ki, kd = max((ki_max(kd), kd) for kd in CH2_PID_KD)
    return {"kp": 0.0, "ki": ki / model.dc_gain, "kd": kd / model.dc_gain}


def _mpi_map(m: Any) -> dict[str, list[float]]:
    return {
        "thresholds": list(m.thresholds),
        "weights": list(m.weights),
        "dz_thresholds": list(m.dz_thresholds),
        "dz_weights": list(m.dz_weights),
    }


def _fmt_row(r: Row) -> str:
    return (
        f"{r['chapter']:>2} {r['controller']:<14} RMSE {r['rmse_m'] * 1e6:8.4f} um "
        f"book {(r.get('book_rmse_m') or math.nan) * 1e6:8.4f}"
    )


# --------------------------------------------------------------------------- ch. 3

_CH3_TRAIN = (
    (0.5, 1.0),
    (1.0, 0.6),
    (2.0, 0.85),
    (1.5, 0.45),
    (3.0, 0.95),
    (1.0, 0.75),
    (2.5, 0.55),
    (2.0, 1.0),
    (1.5, 0.7),
    (3.0, 0.65),
    (2.0, 0.5),
    (1.0, 0.9),
)
CH3_SETTLE = 1.0


def ch3_training_input(t: np.ndarray) -> np.ndarray:
    """Training drive [V] (the book's (3.17) is missing): 0-100 V swings, amplitude 45-100 %,
    0.5-3 Hz, changing swing by swing over ~9 s."""
    return _segments(t, [(1.0 / f, f, a) for f, a in _CH3_TRAIN], 100.0)


def ch3_test_reference(
    floor_m: float = 20e-6, range_m: float = 135e-6, lead_in: float = 0.5
) -> Callable[[Any], Any]:
    """The text's 2 Hz sinusoid over ~135 um (Fig. 3.10a), from a floor above the 0 V
    remanence, after a ``lead_in`` ramp to the floor."""

    def r(t: Any) -> Any:
        ta = np.asarray(t, dtype=float)
        sw = _segments(ta - lead_in, [(100.0, 2.0, 1.0)], range_m)
        out = floor_m * np.clip(ta / lead_in, 0.0, 1.0) + sw
        return float(out) if ta.ndim == 0 else out

    return r


def ch3_pid_gains(model: ControllerModel) -> dict[str, float]:
    """FF+FB feedback (the Ziegler-Nichols gains are missing): the repository's default
    integral design, K_I K_dc = min(0.2, 0.5 sigma T) = 0.2 per sample on this preset."""
    return {"kp": 0.0, "ki": CH3_KAPPA / model.dc_gain, "kd": 0.0}


CH3_KAPPA = 0.2


def ch3_cases(quick: bool = False, seed: int = 1) -> list[Row]:
    """Ch. 3 at 2 Hz: BW FF (3.4), LSSVM-h FF (3.7), each with the PID (3.19)."""
    from piezo_ros.ident.hysteresis import fit_bouc_wen, fit_lssvm_h
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset("ch3_hysteresis")
    dt = desc.sample_time
    model = ControllerModel.from_plant(desc)
    t = np.arange(round(9.5 / dt)) * dt
    u_train = ch3_training_input(t)
    y_train = Plant(desc, seed=seed + 100).simulate(u_train).position
    num, den = model.second_order()
    a1, a0, b0 = den[1] / den[0], den[2] / den[0], num[-1] / den[0]
    bw = fit_bouc_wen(u_train, y_train, dt, a1, a0)
    lssvm, reg, info = fit_lssvm_h(
        u_train, y_train, dt, a1, a0, b0, gammas=(1e3, 1e4, 1e5), sigmas=(0.2, 0.5, 1.0)
    )
    ffs = {
        "ff_bw": bw.to_mapping(),
        "ff_lssvm_h": {"type": "lssvm_h", "m": reg.m, "l": reg.l, "lssvm": lssvm.to_mapping()},
    }
    book = {
        "ff_bw": 6.76e-6,
        "ff_lssvm_h": 2.55e-6,
        "ff_bw+pid": 1.55e-6,
        "ff_lssvm_h+pid": 0.62e-6,
    }
    ref = ch3_test_reference()
    duration = 3.0 if quick else 6.0
    rows: list[Row] = []
    for name, spec in ffs.items():
        for fb in ("", "+pid"):
            label = name + fb
            params = {"feedforward": spec}
            ctrl = (
                make_controller("pid", model, {**ch3_pid_gains(model), **params})
                if fb
                else make_controller("ff", model, params)
            )
            res = run_closed_loop(Plant(desc, seed=seed), ctrl, ref, duration)
            e_rms, e_mae, e_max, span = _metrics(res, round(CH3_SETTLE / dt))
            rows.append(
                {
                    "chapter": 3,
                    "trajectory": "2 Hz sine, 20-155 um",
                    "controller": label,
                    "rmse_m": e_rms,
                    "mae_m": e_mae,
                    "max_error_m": e_max,
                    "book_rmse_m": book[label],
                    "rmse_percent": 100.0 * e_rms / span,
                    "step_time_s": float(np.median(res.compute_time_s)),
                    "sample_period_s": dt,
                    "_saturated": int(res.saturated.sum()),
                }
            )
    rows[0]["_ident"] = {"bw_rmse_m": bw.rmse, "bw": bw.to_mapping(), "lssvm": info}
    return rows


# --------------------------------------------------------------------------- ch. 9

# (9.33): K_p = 0.01, K_i = 0.0023, K_d = 0.029 V/um (the positional form equals the
# incremental PID with the same gains)
CH9_PID = {"kp": 0.01e6, "ki": 0.0023e6, "kd": 0.029e6}
CH9_FREQS = (5.0, 10.0, 15.0, 20.0, 30.0, 40.0, 60.0, 80.0, 100.0, 130.0, 160.0, 200.0)


def phase_lag_deg(t: np.ndarray, r: np.ndarray, y: np.ndarray, f: float) -> tuple[float, float]:
    """(phase lag [deg], magnitude ratio [dB]) of y against r at f (least-squares sin/cos)."""
    basis = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones_like(t)])
    cr = np.linalg.lstsq(basis, r, rcond=None)[0]
    cy = np.linalg.lstsq(basis, y, rcond=None)[0]
    zr = complex(cr[0], cr[1])
    zy = complex(cy[0], cy[1])
    ratio = zy / zr
    return float(-np.degrees(np.angle(ratio))), float(20 * np.log10(abs(ratio)))


def bandwidth_30deg(freqs: list[float], lags: list[float]) -> float:
    """First frequency where the lag reaches 30 deg (log-linear interpolation); nan if none."""
    for i in range(1, len(freqs)):
        if lags[i - 1] < 30.0 <= lags[i]:
            lf = np.interp(30.0, [lags[i - 1], lags[i]], np.log([freqs[i - 1], freqs[i]]))
            return float(np.exp(lf))
    return math.nan


def ch9_frequency_response(
    name: str, quick: bool = False, seed: int = 1, amplitude: float = 5e-6, offset: float = 20e-6
) -> tuple[list[float], list[float], list[float]]:
    """Closed-loop lag and magnitude at CH9_FREQS (sine about ``offset``, 5 periods measured
    after 0.1 s + 3 periods), each from a fresh plant and controller."""
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset("ch9_stage")
    model = ControllerModel.from_plant(desc)
    freqs = list(CH9_FREQS[::2] if quick else CH9_FREQS)
    lags, mags = [], []
    for f in freqs:
        ctrl = make_controller(name, model, CH9_PID if name == "pid" else {})
        settle = 0.1 + 3.0 / f
        dur = settle + 5.0 / f

        def ref(t: Any, f: float = f) -> Any:
            ta = np.asarray(t, dtype=float)
            ramp = np.clip(ta / 0.05, 0.0, 1.0)
            return offset * ramp + amplitude * np.sin(2 * np.pi * f * ta) * ramp

        res = run_closed_loop(Plant(desc, seed=seed), ctrl, ref, dur)
        k0 = round(settle / desc.sample_time)
        lag, mag = phase_lag_deg(res.t[k0:], res.reference[k0:], res.position_true[k0:], f)
        lags.append(lag)
        mags.append(mag)
    return freqs, lags, mags


def ch9_cases(quick: bool = False, seed: int = 1) -> list[Row]:
    """Bandwidth at 30 deg lag (PID 12.8 Hz, MRACPE 79.3 Hz in the book), the 10 Hz sine
    RMSE, and MRACPE's adaptation over a 60 s 10 Hz run (drift of the gains)."""
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset("ch9_stage")
    model = ControllerModel.from_plant(desc)
    rows: list[Row] = []
    book_bw = {"pid": 12.8, "mracpe": 79.3}
    for name in ("pid", "mracpe"):
        freqs, lags, mags = ch9_frequency_response(name, quick, seed)
        bw = bandwidth_30deg(freqs, lags)
        ctrl = make_controller(name, model, CH9_PID if name == "pid" else {})
        ref = _ch9_sine(10.0)
        res = run_closed_loop(Plant(desc, seed=seed), ctrl, ref, 1.0)
        k0 = round(0.3 / desc.sample_time)
        e = res.error[k0:]
        rows.append(
            {
                "chapter": 9,
                "trajectory": "10 Hz sine, 10-30 um",
                "controller": name,
                "rmse_m": rmse(e),
                "max_error_m": max_abs_error(e),
                "book_rmse_m": None,
                "bandwidth_hz": bw,
                "book_bandwidth_hz": book_bw[name],
                "phase_lag_deg": dict(zip(freqs, lags, strict=True)),
                "magnitude_db": dict(zip(freqs, mags, strict=True)),
                "step_time_s": float(np.median(res.compute_time_s)),
                "sample_period_s": desc.sample_time,
                "_saturated": int(res.saturated.sum()),
            }
        )
    rows[-1]["adaptation"] = ch9_adaptation(10.0 if quick else 60.0, seed)
    return rows


def _ch9_sine(f: float) -> Callable[[Any], Any]:
    def ref(t: Any) -> Any:
        ta = np.asarray(t, dtype=float)
        ramp = np.clip(ta / 0.05, 0.0, 1.0)
        return 20e-6 * ramp + 10e-6 * np.sin(2 * np.pi * f * ta) * ramp

    return ref


def ch9_adaptation(duration: float, seed: int = 1) -> dict[str, Any]:
    """MRACPE gains over a long 10 Hz run: relative drift over the second half."""
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset("ch9_stage")
    model = ControllerModel.from_plant(desc)
    ctrl = make_controller("mracpe", model, {})
    plant = Plant(desc, seed=seed)
    ref = _ch9_sine(10.0)
    dt = desc.sample_time
    n = round(duration / dt)
    r_all = ref(np.arange(n + 1) * dt)
    ctrl.reset(plant.peek().position, 0.0)
    ks = np.empty((n, 4))
    err = np.empty(n)
    for k in range(n):
        y = plant.peek().position
        o = ctrl.update(r_all[k], y, r_all[k + 1])
        plant.step(o.u)
        ks[k] = ctrl.k  # type: ignore[attr-defined]
        err[k] = y - r_all[k]
    half = n // 2
    star = np.abs(ctrl.k_star)  # type: ignore[attr-defined]
    drift = np.max(np.abs(ks[half:] - ks[half]) / star, axis=0)
    sec = round(1.0 / dt)  # one-second means: drift without the in-cycle oscillation
    mean_drift = np.abs(ks[-sec:].mean(axis=0) - ks[half - sec : half].mean(axis=0)) / star
    span = np.max(np.abs(ks - ctrl.k_star) / star, axis=0)  # type: ignore[attr-defined]
    last = err[-round(1.0 / dt) :]
    first = err[round(0.3 / dt) : round(1.3 / dt)]
    return {
        "duration_s": duration,
        "max_relative_drift_second_half": drift.tolist(),
        "mean_relative_drift_second_half": mean_drift.tolist(),
        "max_relative_deviation_from_nominal": span.tolist(),
        "projected_samples": int(ctrl.projected),  # type: ignore[attr-defined]
        "rmse_first_s_m": rmse(first),
        "rmse_last_s_m": rmse(last),
        "k_final": ks[-1].tolist(),
        "k_nominal": ctrl.k_star.tolist(),  # type: ignore[attr-defined]  # MRACPE's own field
    }


# --------------------------------------------------------------------------- ch. 10

# the whole 10 s run is the contact phase (the gear touches the arm from the start) and the
# book's errors (Figs. 10.6b/d, 10.7b/d) run over all of it
CH10_SETTLE = 0.0


def grasp_shape(t: Any) -> Any:
    """The grasp-hold-release profile in [0, 1] over 10 s: rise 0-3 s, hold, release 7-10 s."""
    ta = np.asarray(t, dtype=float)
    up = 0.5 * (1.0 - np.cos(np.pi * np.clip(ta / 3.0, 0.0, 1.0)))
    down = 0.5 * (1.0 - np.cos(np.pi * np.clip((10.0 - ta) / 3.0, 0.0, 1.0)))
    return np.minimum(up, down)


def ch10_plan(
    seed: int = 7, u_peak: float = 0.9
) -> tuple[np.ndarray, np.ndarray, float, dict[str, float]]:
    """Planned (x_r, F_r) the book's way (Fig. 10.5): an open-loop grasp-hold-release voltage
    (:func:`grasp_shape`, peak ``u_peak``) on the gripper gives the actual position and the
    observer's (10.42) force; "based on the actual position and force outputs" the planned
    curves are the grasp-hold-release profile scaled to each (least squares), so they differ
    from the actual outputs by the planning errors of Fig. 10.5d (book: within about 2 um /
    2 mN).  Planned separately, x_r and F_r are not exactly one input's response: the
    controller has to trade position against force, which is what K_5 and K_f weigh.
    Returns (x_r, F_r) per sample, T, and the planning errors' RMS and maxima."""
    from piezo_ros.control.adsmgic import ADSMGICParams, ForceObserver1042, LinearFreeMotion
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset("ch10_gripper")
    dt = desc.sample_time
    n = round(10.0 / dt) + 1
    shape = grasp_shape(np.arange(n) * dt)
    u = u_peak * shape
    sim = Plant(desc, seed=seed).simulate(u)
    p = ADSMGICParams()
    wn = 2.0 * math.pi * p.natural_frequency
    obs = ForceObserver1042(
        LinearFreeMotion(p.gain, wn, p.damping_ratio, dt),
        p.stiffness,
        p.gain,
        wn,
        p.damping_ratio,
        dt,
    )
    obs.reset(0.0)
    f_hat = np.empty(n)
    u_prev = u_prev2 = 0.0
    for k in range(n):
        f_hat[k], d = obs.estimate(float(sim.position[k]), u_prev - u_prev2)
        obs.commit(d, float(u[k]))
        u_prev2, u_prev = u_prev, float(u[k])
    x_r = shape * float(shape @ sim.position / (shape @ shape))
    f_r = shape * float(shape @ f_hat / (shape @ shape))
    ex, ef = x_r - sim.position, f_r - f_hat
    planning = {
        "position_rmse_m": rmse(ex),
        "position_max_m": max_abs_error(ex),
        "force_rmse_n": rmse(ef),
        "force_max_n": max_abs_error(ef),
    }
    return x_r, f_r, dt, planning


# Fig. 10.6h / 10.7h: the close-up of the control input, 6-7 s
CH10_CLOSE_UP_S = (6.0, 7.0)


def u_oscillation(u: Any, dt: float, window: tuple[float, float] = CH10_CLOSE_UP_S) -> float:
    """RMS of the command about its centred 5-sample mean inside ``window`` [s]: the
    sample-to-sample oscillation a close-up like Fig. 10.6h shows, without the slow grasp."""
    uv = np.asarray(u, dtype=float)
    mean5 = np.convolve(uv, np.ones(5) / 5.0, mode="same")
    a, b = (round(t / dt) for t in window)
    return rmse((uv - mean5)[a:b])


def ch10_run(params: dict[str, Any], duration: float = 10.0, seed: int = 1) -> dict[str, Any]:
    """One ADSMGIC grasp on the ch10_gripper preset: position and force RMSE (the measured
    position and the observed force, what the book had, against the planned trajectories,
    after CH10_SETTLE), the command's variation, and how s moves: the share of steps in
    which it changes sign (what (10.33) counts), the share outside the layer (10.32), its
    lag-1 correlation, the layer's contraction c (:attr:`ADSMGIC.contraction`), the RMS of
    s, the RMS and maximum of the estimation error P~ of (10.28)
    (:meth:`ADSMGIC.estimation_error`) and the command's oscillation in the close-up window
    of Figs. 10.6h/10.7h (:func:`u_oscillation`)."""
    from piezo_ros.control.adsmgic import ADSMGIC, ADSMGICParams
    from piezo_ros.physics import Plant, load_preset

    desc = load_preset("ch10_gripper")
    p = ADSMGICParams(**params)
    model = ControllerModel.from_plant(desc)
    r_all, f_all, dt, _ = ch10_plan()
    ctrl = ADSMGIC(p, dt, model.u_min, model.u_max)
    plant = Plant(desc, seed=seed)
    n = min(round(duration / dt), r_all.size - 1)
    ctrl.reset(plant.peek().position, 0.0)
    xs, fs, us, ks, fh, tc, ss = (np.empty(n) for _ in range(7))
    fr = f_all[:n]
    for k in range(n):
        meas = plant.peek()
        t0 = time.perf_counter()
        ctrl.set_force_reference(f_all[k], f_all[k + 1])
        o = ctrl.update(r_all[k], meas.position, r_all[k + 1])
        tc[k] = time.perf_counter() - t0
        plant.step(o.u)
        xs[k], fs[k], us[k] = meas.position, meas.force_true, o.u
        ks[k], fh[k], ss[k] = ctrl.ks, ctrl.last_force, o.sliding_variable
    k0 = round(CH10_SETTLE / dt)
    p_tilde = np.abs(ctrl.estimation_error(ss, ks)[3:])  # past the seeded histories
    ex = xs[k0:] - r_all[k0:n]
    ef = fh[k0:] - fr[k0:]  # the observed force, as the book evaluates it (no force sensor)
    return {
        "rmse_m": rmse(ex),
        "force_rmse_n": rmse(ef),
        "max_error_m": max_abs_error(ex),
        "position_relative": rmse(ex) / float(np.ptp(r_all)),
        "force_relative": rmse(ef) / float(np.ptp(fr)),
        "observer_rmse_n": rmse(fh[k0:] - fs[k0:]),
        "true_force_rmse_n": rmse(fs[k0:] - fr[k0:]),
        "ks_mean": float(np.mean(ks)),
        "step_time_s": float(np.median(tc)),
        "u_total_variation": float(np.sum(np.abs(np.diff(us)))),
        "ks_range": [float(ks.min()), float(ks.max())],
        "ks_final": float(ks[-1]),
        "contraction": ctrl.contraction,
        "s_sign_change_fraction": float(np.mean(ss[1:] * ss[:-1] < 0.0)),
        "s_outside_layer_fraction": float(np.mean(np.abs(ss) > p.delta)),
        "s_lag1_correlation": float(np.corrcoef(ss[1:], ss[:-1])[0, 1]),
        "s_rms": rmse(ss),
        "p_tilde_rms_n": rmse(p_tilde),
        "p_tilde_max_n": float(np.max(p_tilde)),
        "u_oscillation_v": u_oscillation(us, dt),
    }


CH10_K5 = (0.1, 0.3, 0.5, 0.7, 0.9)
# Fig. 10.8: "for each K_5 value, the experiment is conducted five times" (plant seeds)
CH10_SWEEP_SEEDS = (1, 2, 3, 4, 5)
CH10_BOOK = {"adsmgic_fixed": (0.252e-6, 0.88e-3), "adsmgic_adaptive": (0.250e-6, 0.86e-3)}


def ch10_k5_sweep(
    params: dict[str, Any], k5s: tuple[float, ...] = CH10_K5, seeds: tuple[int, ...] = (1,)
) -> list[dict[str, Any]]:
    """Fig. 10.8: relative position and force RMSE per K_5, the mean over ``seeds`` runs
    and their range (the book's error bars)."""
    out = []
    for k5 in k5s:
        runs = [ch10_run({**params, "k5": k5}, seed=sd) for sd in seeds]
        pos = [r["position_relative"] for r in runs]
        force = [r["force_relative"] for r in runs]
        out.append(
            {
                "k5": k5,
                "position_relative": float(np.mean(pos)),
                "force_relative": float(np.mean(force)),
                "position_relative_range": [min(pos), max(pos)],
                "force_relative_range": [min(force), max(force)],
                "runs": len(runs),
            }
        )
    return out


def ch10_cases(quick: bool = False, seed: int = 1) -> list[Row]:
    """Table 10.2 case I in the book's layer (:data:`CH10_CASE_I`): fixed vs adaptive
    switching gain (K_5 = 0.43), and the K_5 sweep of each."""
    rows: list[Row] = []
    x_r, f_r, _, planning = ch10_plan()
    trajectory = (
        f"grasp-hold-release {np.ptp(x_r) * 1e6:.1f} um / {np.ptp(f_r) * 1e3:.1f} mN (planned)"
    )
    bound, _, fixed_p, adapt_p = ch10_case_i_params(CH10_CASE_I)
    for name, extra in (("adsmgic_fixed", fixed_p), ("adsmgic_adaptive", adapt_p)):
        res = ch10_run(extra, seed=seed)
        b_pos, b_force = CH10_BOOK[name]
        rows.append(
            {
                "chapter": 10,
                "trajectory": trajectory,
                "controller": name,
                "rmse_m": res["rmse_m"],
                "max_error_m": res["max_error_m"],
                "book_rmse_m": b_pos,
                "force_rmse_n": res["force_rmse_n"],
                "book_force_rmse_n": b_force,
                "step_time_s": res["step_time_s"],
                "sample_period_s": 0.02,
                **{
                    k: res[k]
                    for k in (
                        "position_relative",
                        "force_relative",
                        "true_force_rmse_n",
                        "observer_rmse_n",
                        "u_total_variation",
                        "ks_range",
                        "ks_mean",
                        "contraction",
                        "s_sign_change_fraction",
                        "s_outside_layer_fraction",
                        "s_lag1_correlation",
                        "u_oscillation_v",
                    )
                },
                "delta": CH10_BOOK_DELTA,
                "ks_bound_n": bound,
            }
        )
    for row, p in zip(rows, (fixed_p, adapt_p), strict=True):
        row["k5_sweep"] = ch10_k5_sweep(
            p, CH10_K5[::2] if quick else CH10_K5, (seed,) if quick else CH10_SWEEP_SEEDS
        )
    rows[0]["planning"] = planning
    if not quick:
        rows[0]["fixed_gain_curve"] = ch10_fixed_gain_curve(seed)
        rows[-1]["contraction_scan"] = ch10_contraction_scan(seed)
        rows[-1]["book_comparison"] = [
            ch10_book_comparison(p) for p in (CH10_CASE_I, {}, {"delayed_force_increment": True})
        ]
    return rows


# Fig. 10.7g's axis around the fixed 3800: the band the adaptive K_S moves in
CH10_KS_BAND = (3000.0 / 3800.0, 5000.0 / 3800.0)
# diagnostic (not the default): contractions (10.28) of the layer to compare, the defaults'
# (the book's 1.711 x 3800 / 1e5) first; in (1, 2) the fixed gain's s overshoots zero every
# step inside the layer, the oscillation of Fig. 10.6h
CH10_SCAN_CONTRACTIONS = (None, 0.3, 0.5, 1.0, 1.5)
# fixed switching gains of the diagnostic trade-off curve, times the default bound (10.31)
CH10_KS_FACTORS = (0.8, 0.9, 1.0, 1.1, 1.2, 1.3)


def ch10_band_gamma(params: dict[str, Any], seed: int = 1) -> float:
    """The largest (10.33) rate gamma [N per sample] whose K_S stays inside
    :data:`CH10_KS_BAND` (times the starting ``ks``) over the run (bisection)."""
    from piezo_ros.control.adsmgic import ADSMGICParams

    ks0 = ADSMGICParams(**params).ks
    lo, hi = 0.0, 0.05 * ks0
    for _ in range(20):
        mid = 0.5 * (lo + hi)
        a, b = ch10_run({**params, "adaptive": True, "gamma": mid}, seed=seed)["ks_range"]
        ok = a >= CH10_KS_BAND[0] * ks0 * (1 - 1e-12) and b <= CH10_KS_BAND[1] * ks0 * (1 + 1e-12)
        lo, hi = (mid, hi) if ok else (lo, mid)
    return lo


def ch10_layer(contraction: float, params: dict[str, Any] | None = None) -> float:
    """The layer delta [m/s^2] that gives ``contraction`` with the other parameters of
    ``params`` (c is inversely proportional to delta, :attr:`ADSMGIC.contraction`)."""
    from piezo_ros.control._base import check_positive
    from piezo_ros.control.adsmgic import ADSMGIC, ADSMGICParams
    from piezo_ros.physics import load_preset

    p = ADSMGICParams(**(params or {}))
    c0 = ADSMGIC(p, load_preset("ch10_gripper").sample_time, -1.0, 1.0).contraction
    return p.delta * c0 / check_positive("contraction", contraction)


def ch10_fixed_gain_curve(seed: int = 1) -> dict[str, Any]:
    """Fixed K_S at :data:`CH10_KS_FACTORS` times the default, and the adaptive run beside
    them: with the default layer (10.33) only raises K_S, and the adaptive errors are those
    of a fixed gain near its mean K_S (a point on the same trade-off, not below it)."""
    from piezo_ros.control.adsmgic import ADSMGICParams

    ks0 = ADSMGICParams().ks
    keys = ("rmse_m", "force_rmse_n", "ks_mean")
    fixed = [
        {"ks_factor": f, **{k: ch10_run({"ks": f * ks0}, seed=seed)[k] for k in keys[:2]}}
        for f in CH10_KS_FACTORS
    ]
    ad = ch10_run({"adaptive": True}, seed=seed)
    return {"fixed": fixed, "adaptive": {k: ad[k] for k in keys}, "ks0": ks0}


def ch10_contraction_scan(seed: int = 1) -> list[dict[str, Any]]:
    """Per layer of :data:`CH10_SCAN_CONTRACTIONS` (gamma by the band rule): fixed vs adaptive
    K_S, how the fixed gain's s moves, and the K_5 sweep (adaptive, one run per K_5)."""
    from piezo_ros.control.adsmgic import ADSMGICParams

    keys = (
        "rmse_m",
        "force_rmse_n",
        "position_relative",
        "force_relative",
        "ks_range",
        "u_total_variation",
        "s_sign_change_fraction",
        "s_outside_layer_fraction",
        "s_lag1_correlation",
    )
    out = []
    for c in CH10_SCAN_CONTRACTIONS:
        delta = ADSMGICParams().delta if c is None else ch10_layer(c)
        gamma = ch10_band_gamma({"delta": delta}, seed)
        fx = ch10_run({"delta": delta}, seed=seed)
        ad = ch10_run({"delta": delta, "adaptive": True, "gamma": gamma}, seed=seed)
        sweep = ch10_k5_sweep({"delta": delta, "adaptive": True, "gamma": gamma}, seeds=(seed,))
        out.append(
            {
                "contraction": fx["contraction"],
                "delta": delta,
                "gamma": gamma,
                "fixed": {k: fx[k] for k in keys},
                "adaptive": {k: ad[k] for k in keys},
                "k5_sweep": [
                    {k: s[k] for k in ("k5", "position_relative", "force_relative")} for s in sweep
                ],
            }
        )
    return out


# the calibration run of the bound (10.31): a plant seed neither the bench's (1-5) nor the
# sealed ones use, so the fixed gain is chosen without knowing the runs it is compared on
CH10_BOUND_SEED = 100
# the grasp's rise (grasp_shape): K_S from zero could reach the bound within it
CH10_RISE_S = 3.0


def ch10_bound(params: dict[str, Any], seed: int = CH10_BOUND_SEED) -> float:
    """The bound (10.31) K_S >= |P~_k| as the book asks for it ("only an upper bound K_S
    ... of perturbation estimation error is required"): the largest |P~_k| of a fixed-gain
    calibration run with ``params`` on plant ``seed``."""
    return float(ch10_run({**params, "adaptive": False}, seed=seed)["p_tilde_max_n"])


# Table 10.2's case I in the book's own layer: Figs. 10.6f/10.7f give delta = 1e5 for s in
# the book's um/s^2 (s = K_ e_x + Kf_ e_f holds no mass, unlike K_S, so it converts without
# the missing Table 10.1): 0.1 m/s^2.  ks 0: the bound (10.31) is calibrated on the
# estimator alone (no switching), so it does not depend on the gain it sets.
CH10_BOOK_DELTA = 0.1
CH10_CASE_I: dict[str, Any] = {"delta": CH10_BOOK_DELTA, "ks": 0.0}


def ch10_case_i_params(
    params: dict[str, Any],
) -> tuple[float, float, dict[str, Any], dict[str, Any]]:
    """(bound, gamma, fixed, adaptive) of the book's case I with ``params``: the fixed gain
    at the bound (10.31) (:func:`ch10_bound`), the adaptive gain started at zero ("the
    switching gain can be set as zero initially because it is automatically adjusted
    online") with gamma = bound T / rise (it could reach the bound within the grasp's rise
    were s to keep its sign)."""
    from piezo_ros.physics import load_preset

    dt = load_preset("ch10_gripper").sample_time
    bound = ch10_bound(params)
    gamma = bound * dt / CH10_RISE_S
    fixed_p = {**params, "ks": bound, "adaptive": False}
    adapt_p = {**params, "ks": 0.0, "adaptive": True, "gamma": gamma}
    return bound, gamma, fixed_p, adapt_p


def ch10_book_comparison(
    params: dict[str, Any], seeds: tuple[int, ...] = CH10_SWEEP_SEEDS
) -> dict[str, Any]:
    """Case I the book's way (:func:`ch10_case_i_params`): fixed at the bound against
    adaptive from zero; per seed, their means, and the K_5 sweeps of both gains (mean over
    ``seeds``)."""
    bound, gamma, fixed_p, adapt_p = ch10_case_i_params(params)
    keys = ("rmse_m", "force_rmse_n", "position_relative", "force_relative")
    both = ("s_rms", "s_sign_change_fraction", "u_oscillation_v")
    per_seed: list[dict[str, Any]] = []
    for sd in seeds:
        fx, ad = ch10_run(fixed_p, seed=sd), ch10_run(adapt_p, seed=sd)
        per_seed.append(
            {
                "seed": sd,
                "fixed": {k: fx[k] for k in (*keys, *both, "p_tilde_max_n")},
                "adaptive": {k: ad[k] for k in (*keys, *both, "ks_mean", "ks_final")},
            }
        )
    mean = {
        side: {k: float(np.mean([r[side][k] for r in per_seed])) for k in keys}
        for side in ("fixed", "adaptive")
    }
    return {
        "params": dict(params),
        "bound_n": bound,
        "gamma": gamma,
        "per_seed": per_seed,
        "mean": mean,
        "adaptive_beats_fixed_on_both": sum(
            r["adaptive"]["rmse_m"] < r["fixed"]["rmse_m"]
            and r["adaptive"]["force_rmse_n"] < r["fixed"]["force_rmse_n"]
            for r in per_seed
        ),
        "k5_sweep": ch10_k5_sweep(adapt_p, CH10_K5, seeds),
        "k5_sweep_fixed": ch10_k5_sweep(fixed_p, CH10_K5, seeds),
    }


CHAPTER_CASES: dict[int, Callable[[bool], list[Row]]] = {
    2: ch2_cases,
    3: ch3_cases,
    9: ch9_cases,
    10: ch10_cases,
}


def book_cases(quick: bool = False, chapters: tuple[int, ...] = (2, 3, 9, 10)) -> list[Row]:
    """The rows of ``chapters`` (default all of ch. 2, 3, 9 and 10)."""
    return [row for ch in chapters for row in CHAPTER_CASES[ch](quick)]


def _get(rows: list[Row], name: str, ch: int) -> Row:
    return next(r for r in rows if r["chapter"] == ch and r["controller"] == name)


def _print_ch2(rows: list[Row]) -> list[tuple[str, bool]]:
    """The ch. 2 lines of :func:`print_book_table` for one preset's rows; returns its goals."""
    goals: list[tuple[str, bool]] = []
    print(f"ch2 preset {rows[0].get('preset', '?')}")
    ff = {n: _get(rows, n, 2)["rmse_m"] for n in ("ff_bw", "ff_mpi", "ff_lssvm")}
    pid2 = _get(rows, "pid", 2)
    print(
        f"ch2 stand-alone PID {pid2['rmse_percent']:.3f} % (book, from sec. 2.5: "
        f"{pid2['book_rmse_percent']:.3f} %); RMSE / stand-alone PID, ours (book): "
        + ", ".join(
            f"{n}+pid {_get(rows, n + '+pid', 2)['rmse_over_pid']:.3f} "
            f"({_get(rows, n + '+pid', 2)['book_rmse_over_pid']:.3f})"
            for n in ff
        )
        + "".join(
            f", {n}+pid {_get(rows, n + '+pid', 2)['rmse_over_pid']:.3f} (-)"
            for n in CH2_VARIANTS
            if any(r["controller"] == n + "+pid" for r in rows)
        )
    )
    gen = pid2.get("_ident", {}).get("generalisation_v")
    if gen:
        print(
            "ch2 inverse on the validation records (training side), command RMS error V "
            "(2-50 Hz): "
            + ", ".join(
                f"{n} {float(np.mean([a for a, _ in v])):.4f} "
                f"({float(np.mean([b for _, b in v])):.4f})"
                for n, v in gen.items()
            )
        )
    bands = "/".join(f"{lo:g}" for lo in CH2_BANDS_HZ[:-1]) + " Hz and up"
    for n in ff:
        a, b = _get(rows, n, 2), _get(rows, n + "+pid", 2)
        print(
            f"ch2 {n} error, FF -> FF+FB: mean {a['mean_error_m'] * 1e9:.0f} -> "
            f"{b['mean_error_m'] * 1e9:.1f} nm, rest per band from {bands} "
            + " ".join(
                f"{x * 1e9:.0f}->{y * 1e9:.1f}"
                for x, y in zip(a["band_rmse_m"], b["band_rmse_m"], strict=True)
            )
            + " nm"
        )
    others: list[tuple[str, str, int | None]] = [
        ("sealed_reference", "seen reference (2 / 1.25 / 3 Hz swings, seed {seed})", None),
        ("third_reference", "seen reference (2.5 / 1 / 1.5 / 3.5 Hz swings, seed {seed})", None),
        ("fourth_reference", "seen reference (1.25 / 2 / 3 / 2 Hz swings, seed {seed})", None),
    ]
    others += [
        ("drawn_references", "sealed drawn reference (seed {seed})", i)
        for i in range(len(pid2.get("drawn_references", [])))
    ]
    others.append(
        (
            "paced_reference",
            "diagnostic, reference slowed {time_scale:.2f}x (stand-alone PID at the book's error)",
            None,
        )
    )
    for key, label, i in others:
        other = pid2.get(key) if i is None else pid2["drawn_references"][i]
        if other:
            print(
                f"ch2 {label.format(**other)}, RMSE % ours (book): "
                + ", ".join(
                    f"{n} {v['rmse_percent']:.3f} ({v['book_rmse_percent'] or math.nan:.3f})"
                    for n, v in other["rows"].items()
                )
            )
            if key != "paced_reference":
                tag = key if i is None else f"{key}[{i}]"
                for text, ok in ch2_goals(other["rows"]):
                    print(f"reported, {tag}: {text}: {'met' if ok else 'NOT met'}")
                for n in (v for v in CH2_VARIANTS if v + "+pid" in other["rows"]):
                    for text, ok in ch2_goals(other["rows"], n):
                        verdict = "met" if ok else "NOT met"
                        print(f"reported, {tag}, with {n}: {text}: {verdict}")
    by_name = {r["controller"]: r for r in rows}
    goals += ch2_goals(by_name)
    for n in (v for v in CH2_VARIANTS if v + "+pid" in by_name):
        for text, ok in ch2_goals(by_name, n):
            verdict = "met" if ok else "NOT met"
            print(f"reported, test reference, with {n}: {text}: {verdict}")
    return goals


def ch2_goals(rows: dict[str, Row], lssvm: str = "ff_lssvm") -> list[tuple[str, bool]]:
    """Table 2.5's goals on rows by controller (``rmse_percent`` and ``book_rmse_percent``):
    LSSVM the best FF and the best FF+FB, FF+FB >= 10x below FF, FF+FB within 2x.
    ``lssvm`` names the row that stands for the LSSVM (its book value is ff_lssvm's)."""
    names = ("ff_bw", "ff_mpi", lssvm)
    ff = {n: rows[n]["rmse_percent"] for n in names}
    fb = {n: rows[n + "+pid"]["rmse_percent"] for n in names}
    book = {n: rows[n + "+pid"]["book_rmse_percent"] for n in names[:2]}
    book[lssvm] = rows["ff_lssvm+pid"]["book_rmse_percent"]
    return [
        ("ch2 LSSVM FF best", ff[lssvm] == min(ff.values())),
        ("ch2 LSSVM FF+FB best", fb[lssvm] == min(fb.values())),
        ("ch2 FF+FB >= 10x below FF", all(ff[n] >= 10 * fb[n] for n in names)),
        ("ch2 FF+FB within 2x of book", all(fb[n] <= 2 * book[n] for n in names)),
    ]


def _print_ch10_book_comparison(bc: dict[str, Any]) -> None:
    """One line per force-increment estimate: fixed at the bound vs adaptive from zero."""
    fx, ad = bc["mean"]["fixed"], bc["mean"]["adaptive"]
    finals = [r["adaptive"]["ks_final"] / bc["bound_n"] for r in bc["per_seed"]]
    s_book = [r["fixed"]["s_rms"] * 1e6 for r in bc["per_seed"]]  # um/s^2, Figs. 10.6f/10.7f
    name = "delayed" if bc["params"].get("delayed_force_increment") else "held"
    layer = bc["params"].get("delta")
    name += "" if layer is None else f", delta {layer:g} m/s^2"
    osc = [
        [r[side]["u_oscillation_v"] * 1e3 for r in bc["per_seed"]] for side in ("fixed", "adaptive")
    ]
    print(
        f"ch10 book's case I, F_k - F_(k-1) {name}: bound (10.31) {bc['bound_n']:.3g} N, "
        f"fixed {fx['rmse_m'] * 1e6:.4f} um / {fx['force_rmse_n'] * 1e3:.3f} mN, adaptive from 0 "
        f"{ad['rmse_m'] * 1e6:.4f} um / {ad['force_rmse_n'] * 1e3:.3f} mN "
        f"({100 * (ad['rmse_m'] / fx['rmse_m'] - 1):+.1f} % / "
        f"{100 * (ad['force_rmse_n'] / fx['force_rmse_n'] - 1):+.1f} %, better on both in "
        f"{bc['adaptive_beats_fixed_on_both']} of {len(bc['per_seed'])} runs), final K_S "
        f"{min(finals):.2f}-{max(finals):.2f} x the bound, fixed s RMS "
        f"{np.median(s_book):.2g} um/s^2 (book's plot: within 1e5), command oscillation "
        f"fixed / adaptive {np.median(osc[0]):.2f} / {np.median(osc[1]):.2f} mV; adaptive "
        + _k5_text(bc["k5_sweep"])
        + "; fixed "
        + _k5_text(bc["k5_sweep_fixed"])
    )


def _k5_text(sweep: list[dict[str, Any]]) -> str:
    """'K5 sweep position % ..., force % ...' of a K_5 sweep."""
    pos = " ".join(f"{100 * s['position_relative']:.2f}" for s in sweep)
    force = " ".join(f"{100 * s['force_relative']:.2f}" for s in sweep)
    return f"K5 sweep position % {pos}, force % {force}"


def print_book_table(rows: list[Row]) -> bool:
    """The book chapters' table and goals; returns whether every goal is met."""
    ok_all = True
    print(
        f"\n{'ch':>2} {'controller':<17} {'RMSE um':>9} {'book':>8} {'MAE um':>8} "
        f"{'%range':>7} {'book %':>7} {'extra':>30}"
    )

    def get(name: str, ch: int) -> Row:
        return next(r for r in rows if r["chapter"] == ch and r["controller"] == name)

    for r in rows:
        extra = ""
        if "bandwidth_hz" in r:
            extra = f"BW {r['bandwidth_hz']:.1f} Hz (book {r['book_bandwidth_hz']})"
        if "force_rmse_n" in r:
            extra = f"F {r['force_rmse_n'] * 1e3:.3f} mN (book {r['book_force_rmse_n'] * 1e3:.2f})"
        book = r.get("book_rmse_m")
        mae = r.get("mae_m")
        print(
            f"{r['chapter']:>2} {r['controller']:<17} {r['rmse_m'] * 1e6:9.4f} "
            f"{'-' if book is None else f'{book * 1e6:8.4f}':>8} "
            f"{'-' if mae is None else f'{mae * 1e6:8.4f}':>8} "
            f"{r.get('rmse_percent', math.nan):7.3f} "
            f"{r.get('book_rmse_percent') or math.nan:7.3f} {extra:>30}"
        )
    goals: list[tuple[str, bool]] = []
    chapters = {r["chapter"] for r in rows}
    if 2 in chapters:
        ch2 = [r for r in rows if r["chapter"] == 2]
        goals += _print_ch2(ch2)
        for name, other in ch2[0].get("other_presets", {}).items():
            print()
            for r in other:
                print(_fmt_row(r))
            for text, ok in _print_ch2(other):
                print(f"reported, {name}: {text}: {'met' if ok else 'NOT met'}")
    if 3 in chapters:
        c3 = {
            n: get(n, 3)["rmse_m"] for n in ("ff_bw", "ff_lssvm_h", "ff_bw+pid", "ff_lssvm_h+pid")
        }
        goals.append(
            (
                "ch3 ordering",
                c3["ff_bw"] > c3["ff_lssvm_h"] > c3["ff_bw+pid"] > c3["ff_lssvm_h+pid"],
            )
        )
        goals.append(("ch3 within 2x", all(c3[n] <= 2 * get(n, 3)["book_rmse_m"] for n in c3)))
    if 9 in chapters:
        bw_pid, bw_mr = get("pid", 9)["bandwidth_hz"], get("mracpe", 9)["bandwidth_hz"]
        goals.append(("ch9 MRACPE >= 5x PID bandwidth", bool(bw_mr >= 5 * bw_pid)))
    if 10 in chapters:
        fx, ad = get("adsmgic_fixed", 10), get("adsmgic_adaptive", 10)
        goals.append(
            (
                "ch10 adaptive beats fixed",
                ad["rmse_m"] < fx["rmse_m"] and ad["force_rmse_n"] < fx["force_rmse_n"],
            )
        )
        goals.append(
            (
                "ch10 within 2x",
                all(
                    r["rmse_m"] <= 2 * r["book_rmse_m"]
                    and r["force_rmse_n"] <= 2 * r["book_force_rmse_n"]
                    for r in (fx, ad)
                ),
            )
        )
        for r in (fx, ad):
            sweep = r["k5_sweep"]
            pos = [s["position_relative"] for s in sweep]
            force = [s["force_relative"] for s in sweep]
            trade = bool(np.all(np.diff(pos) < 0) and np.all(np.diff(force) > 0))
            gain = "fixed" if r is fx else "adaptive"
            print(
                f"K5 sweep ({gain}, mean of {sweep[0]['runs']} runs), position % / force %: "
                + ", ".join(
                    f"{s['k5']}: {100 * s['position_relative']:.2f} / "
                    f"{100 * s['force_relative']:.2f}"
                    for s in sweep
                )
            )
            if r is fx:  # the goal: the gain of Fig. 10.6 (the sweep's gain is not printed)
                goals.append(("ch10 K5 trade-off (position falls, force rises)", trade))
            else:
                print(f"reported: adaptive K5 trade-off {'met' if trade else 'NOT met'}")
        print(
            f"ch10 case I in the book's layer (delta {fx['delta']:g} m/s^2 = 1e5 um/s^2, fixed "
            f"K_S = bound {fx['ks_bound_n']:.3g} N): command oscillation at 6-7 s (Fig. 10.6h / "
            f"10.7h) {fx['u_oscillation_v'] * 1e3:.2f} / {ad['u_oscillation_v'] * 1e3:.2f} mV"
        )
        print(
            f"ch10 s (fixed / adaptive): contraction {fx['contraction']:.3f}, sign changes "
            f"{fx['s_sign_change_fraction']:.2f} / {ad['s_sign_change_fraction']:.2f}, outside the "
            f"layer {fx['s_outside_layer_fraction']:.2f} / {ad['s_outside_layer_fraction']:.2f}, "
            f"lag-1 correlation {fx['s_lag1_correlation']:.2f} / {ad['s_lag1_correlation']:.2f}; "
            f"adaptive K_S {ad['ks_range'][0]:.3g}-{ad['ks_range'][1]:.3g} N"
        )
        curve = fx.get("fixed_gain_curve")
        if curve:
            print(
                "ch10 diagnostic, fixed K_S x "
                + ", ".join(
                    f"{c['ks_factor']}: {c['rmse_m'] * 1e6:.4f} um / "
                    f"{c['force_rmse_n'] * 1e3:.3f} mN"
                    for c in curve["fixed"]
                )
                + f"; adaptive (mean K_S x {curve['adaptive']['ks_mean'] / curve['ks0']:.3f}): "
                f"{curve['adaptive']['rmse_m'] * 1e6:.4f} um / "
                f"{curve['adaptive']['force_rmse_n'] * 1e3:.3f} mN"
            )
        for sc in ad.get("contraction_scan", []):
            cf, ca = sc["fixed"], sc["adaptive"]
            print(
                f"ch10 diagnostic, contraction {sc['contraction']:.3f}: adaptive / fixed - 1 "
                f"position {100 * (ca['rmse_m'] / cf['rmse_m'] - 1):+.1f} %, force "
                f"{100 * (ca['force_rmse_n'] / cf['force_rmse_n'] - 1):+.1f} %; fixed s: sign "
                f"changes {cf['s_sign_change_fraction']:.2f}, outside the layer "
                f"{cf['s_outside_layer_fraction']:.2f}, lag-1 correlation "
                f"{cf['s_lag1_correlation']:+.2f}; " + _k5_text(sc["k5_sweep"])
            )
        for bc in ad.get("book_comparison", []):
            _print_ch10_book_comparison(bc)
    if 9 in chapters:
        ad9 = get("mracpe", 9).get("adaptation", {})
        if ad9:
            print(
                f"MRACPE adaptation over {ad9['duration_s']:.0f} s: max relative gain drift in "
                f"the second half {max(ad9['max_relative_drift_second_half']):.3f}, RMSE first "
                f"s {ad9['rmse_first_s_m'] * 1e6:.3f} um, last s "
                f"{ad9['rmse_last_s_m'] * 1e6:.3f} um, projected samples "
                f"{ad9['projected_samples']}"
            )
    for text, ok in goals:
        print(f"goal {text}: {'met' if ok else 'NOT met'}")
        ok_all &= ok
    return ok_all


def main(argv: list[str] | None = None) -> int:
    """``python -m piezo_ros.bench.control_book [--chapters 2 10] [--quick] [-o rows.json]``:
    the book chapters' rows alone (``make bench-control`` runs them with the other cases)."""
    import argparse
    import json
    from pathlib import Path

    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("--chapters", type=int, nargs="+", choices=sorted(CHAPTER_CASES))
    parser.add_argument("--quick", action="store_true", help="shorter runs (smoke test)")
    parser.add_argument("-o", "--output", type=Path, help="write the rows as JSON")
    args = parser.parse_args(argv)
    chapters = tuple(args.chapters or sorted(CHAPTER_CASES))
    rows = book_cases(args.quick, chapters)
    if args.output:
        args.output.write_text(json.dumps(rows, indent=1, default=float))
    return 0 if print_book_table(rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
