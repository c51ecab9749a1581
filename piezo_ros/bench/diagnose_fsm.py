"""The real-data proof of piezo-diagnose on the CubeSpec fine steering mirror (shipped data).

sim  = what a simulator built from the 100 mV data gives for the 200 mV inputs: a linear model
       identified on the 100 mV training set (frequency domain, order by held-out
       realisations), run in periodic steady state as the lab ran the experiment;
real = the 200 mV recording.
The pair is diagnosed with defaults (no ``--model``: the nominal model is identified from the
sim); the one patched model is then driven by the 100 mV test inputs.  A model that fits both
amplitudes is the proof that the physics, not a re-fit, was found.

    python -m piezo_ros.bench.diagnose_fsm [--realisations 6] [--warmup-periods 2] [--output 0]
                                           [--lfr [STEPS]]

``--lfr`` runs instead feedback-hysteresis models (``diagnose.feedback``) fitted on the 200 mV
training set alone (what the diagnosis sees) or on both amplitudes, scored on both test sets
with the loop closed.

Each realisation becomes four periods in the record: two warm-up copies of its last period with
the measurement marked invalid (the model's transient from the previous realisation dies there,
it is never scored), then its two measured periods.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence

import numpy as np

from piezo_ros.data import load_fsm
from piezo_ros.diagnose.align import Recording
from piezo_ros.diagnose.feedback import RADII_OF_RMS
from piezo_ros.diagnose.model import ChainModel, DiscreteLinear
from piezo_ros.ident import frequency as fq

__all__ = [
    "FSM_BASELINES",
    "fsm_amplitude_evidence",
    "fsm_feedback_lfr",
    "fsm_proof",
    "fsm_recording",
    "fsm_simulator",
]

FSM_BASELINES = {  # Floren et al., ISMA-USD 2024 (data README): test NRMSE [%] per output
    "bla_28th_order_300mV": [4.54, 7.02, 5.35],
    "single_linear_all_amplitudes_300mV": [11.5, 18.0, 13.2],
    "nonlinear_lfr_300mV": [3.50, 5.43, 3.64],
}
GOALS = {"nrmse_200_after_pct": 6.0, "nrmse_100_after_pct": 7.0}
SIM_ORDERS = (16, 20, 24, 28, 32, 36, 40)
ROUTE_LEVELS = ("200mV", "100mV")  # the shipped route: both pairs diagnosed as one


def fsm_recording(
    u: np.ndarray,
    y: np.ndarray,
    sample_time: float,
    name: str,
    realisations: Sequence[int] | None = None,
    warmup: int = 1,
) -> Recording:
    """FSM arrays u (N, 3, R, P), y (N, R, P) as one record: per realisation ``warmup`` copies
    of its last period (y invalid) and the measured periods.

    Why more than one: a model's slowest pole (the 100 mV model's 0.9998, 0.8 s) leaves 19 %
    of the step between two realisations after one 1.28 s warm-up period, 4 % after two."""
    reals = range(u.shape[2]) if realisations is None else realisations
    us, ys, ok = [], [], []
    for r in reals:
        periods = [u.shape[3] - 1] * warmup + list(range(u.shape[3]))
        for k, p in enumerate(periods):
            us.append(u[:, :, r, p])
            ys.append(y[:, r, p])
            ok.append(np.full(u.shape[0], k >= warmup))
    uu = np.concatenate(us)
    n = uu.shape[0]
    return Recording(
        np.arange(n) * sample_time,
        uu,
        np.concatenate(ys),
        np.concatenate(ok),
        sample_time,
        n_dropped=int(n - np.sum(np.concatenate(ok))),
        name=name,
    )


def fsm_simulator(
    output: int = 0, orders: Sequence[int] = SIM_ORDERS
) -> tuple[DiscreteLinear, dict[int, float]]:
    """The 100 mV linear model: fitted on 4 training realisations, order chosen on the other 2,
    refitted on all 6."""
    tr = load_fsm("100mV", "train")
    sp = fq.periodic_spectra(tr.u, tr.y[:, output], 1.0 / tr.sample_rate_hz)
    chosen, tried = fq.select_order(sp.select(slice(0, 4)), sp.select(slice(4, None)), list(orders))
    final = fq.fit_miso(sp, chosen.order)
    if np.any(np.abs(np.roots(final.a)) >= 1.0):
        final = chosen
    return DiscreteLinear(final.b, final.a, 1.0 / tr.sample_rate_hz), tried


def fsm_amplitude_evidence(output: int = 0) -> dict:
    """What the data alone say about amplitude dependence (nonparametric MIMO BLAs, no model).

    NRMSE of each amplitude's BLA on each test set, the BLA gain ratio 200/100 mV per input
    below 300 Hz, and where the 100 mV BLA's error on the 200 mV test set lies in frequency.
    """
    sets = {lvl: load_fsm(lvl, "train") for lvl in ("100mV", "200mV")}
    tests = {lvl: load_fsm(lvl, "test") for lvl in ("100mV", "200mV")}
    T = 1.0 / 6400.0
    g = {}
    lines = None
    for lvl, d in sets.items():
        sp = fq.periodic_spectra(d.u, d.y, T, lines=lines)
        lines = sp.lines
        g[lvl] = fq.frf_mimo(sp)[:, output, :]
    assert lines is not None
    n = 8192
    freq = lines / (n * T)

    def predict(gl: np.ndarray, u: np.ndarray) -> np.ndarray:
        uf = np.fft.rfft(u, axis=0)
        yf = np.zeros((n // 2 + 1, *u.shape[2:]), dtype=complex)
        yf[lines] = np.einsum("ki,ki...->k...", gl, uf[lines])
        return np.fft.irfft(yf, n=n, axis=0)

    out: dict = {}
    for glvl in g:
        for tlvl, d in tests.items():
            e = d.y[:, output] - predict(g[glvl], d.u)
            out[f"bla_{glvl}_on_{tlvl}_test_nrmse_pct"] = float(
                100 * np.sqrt(np.mean(e**2)) / np.std(d.y[:, output])
            )
    low = freq < 300.0
    out["gain_ratio_200_over_100_below_300Hz"] = [
        float(np.median(np.abs(g["200mV"][low, j]) / np.abs(g["100mV"][low, j]))) for j in range(3)
    ]
    d = tests["200mV"]
    ef = np.fft.rfft((d.y[:, output] - predict(g["100mV"], d.u)).mean(axis=2), axis=0)[lines]
    power = np.sum(np.abs(ef) ** 2, axis=1)
    band = (freq >= 800.0) & (freq < 1500.0)
    out["error_share_800_1500Hz"] = float(power[band].sum() / power.sum())
    return out


def _nrmse(rec: Recording, y_model: np.ndarray, mask: np.ndarray | None = None) -> float:
    m = rec.valid if mask is None else rec.valid & mask
    e = rec.y[m] - y_model[m]
    return float(100.0 * np.sqrt(np.mean(e**2)) / np.std(rec.y[m]))


def _periodic_sim(model: DiscreteLinear, u: np.ndarray) -> np.ndarray:
    """Periodic steady-state response y (N, R, P) of the model to FSM inputs u (N, 3, R, P)."""
    return fq.periodic_predict(model.b, model.a, u)


def fsm_pairs(
    levels: Sequence[str],
    sim_model: DiscreteLinear,
    realisations: int,
    output: int,
    noise: float,
    seed: int,
    warmup: int = 1,
) -> list[tuple[Recording, Recording]]:
    """Per level a pair: sim = the simulator driven by that level's training inputs plus
    seeded white noise of the 100 mV periods' level, real = that level's recording."""
    T = 1.0 / 6400.0
    picks = list(range(realisations))
    out = []
    for k, level in enumerate(levels):
        tr = load_fsm(level, "train")
        y_sim = _periodic_sim(sim_model, tr.u)
        y_sim = y_sim + np.random.default_rng(seed + k).normal(0.0, noise, y_sim.shape)
        sim = fsm_recording(tr.u, y_sim, T, f"fsm-sim-{level}", picks, warmup)
        real = fsm_recording(tr.u, tr.y[:, output], T, f"fsm-{level}", picks, warmup)
        out.append((sim, real))
    return out


def fsm_proof(
    realisations: int = 6,
    output: int = 0,
    sim_orders: Sequence[int] = SIM_ORDERS,
    seed: int = 11,
    levels: Sequence[str] = ROUTE_LEVELS,
    warmup: int = 2,
    **diagnose_kwargs: object,
) -> dict:
    """Run the proof; the figures of the ``"fsm"`` key of bench_output/diagnose.json.

    ``levels``: the pairs diagnosed, the first is the 200 mV one (``("200mV",)``: the single
    pair; with "100mV" too the pairs are diagnosed as one, ``diagnose.pairs``).
    ``nrmse_200_*``: held-out span of the 200 mV recording (the diagnosis's own split);
    ``nrmse_100_after_pct``: the patched model on all three 100 mV test realisations.
    """
    from piezo_ros.diagnose import diagnose
    from piezo_ros.diagnose.pairs import diagnose_pairs

    t0 = time.perf_counter()
    T = 1.0 / 6400.0
    sim_model, sim_tried = fsm_simulator(output, sim_orders)
    t_sim = time.perf_counter() - t0
    # the simulator's sensor noise: what the 100 mV periods show (seeded, white)
    noise = float(fq.period_noise_std(load_fsm("100mV", "train").y[:, output])[0])
    pairs = fsm_pairs(levels, sim_model, realisations, output, noise, seed, warmup)
    t1 = time.perf_counter()
    if len(pairs) == 1:
        sim, real = pairs[0]
        res = diagnose(sim, real, **diagnose_kwargs)  # type: ignore[arg-type]
        split = round(res.split_time / res.sample_time)
        hold = np.arange(real.n) >= split
        patched: ChainModel = res.patched
        nominal: ChainModel = res.nominal
        before = _nrmse(real, nominal.simulate(real.u), hold)
        after = _nrmse(real, patched.simulate(real.u), hold)
        per_pair: list[dict] = []
    else:
        res, per_pair, _ = diagnose_pairs(pairs, **diagnose_kwargs)  # type: ignore[arg-type]
        patched, nominal = res.patched, res.nominal
        before = 100.0 * float(per_pair[0]["holdout_nrmse_before"])
        after = 100.0 * float(per_pair[0]["holdout_nrmse_after"])
    t_diag = time.perf_counter() - t1
    te1 = load_fsm("100mV", "test")
    te2 = load_fsm("200mV", "test")
    r100 = fsm_recording(te1.u, te1.y[:, output], T, "fsm-100mV-test", warmup=warmup)
    r200 = fsm_recording(te2.u, te2.y[:, output], T, "fsm-200mV-test", warmup=warmup)
    out = {
        "route": "one pair (200 mV)"
        if len(pairs) == 1
        else f"{len(pairs)} pairs diagnosed as one ({' + '.join(levels)})",
        "pairs": list(levels),
        "effects": res.names,
        "nrmse_200_before_pct": before,
        "nrmse_200_after_pct": after,
        "nrmse_100_after_pct": _nrmse(r100, patched.simulate(r100.u)),
        "nrmse_100_nominal_pct": _nrmse(r100, nominal.simulate(r100.u)),
        "nrmse_200_test_before_pct": _nrmse(r200, nominal.simulate(r200.u)),
        "nrmse_200_test_after_pct": _nrmse(r200, patched.simulate(r200.u)),
        "nrmse_100_simulator_pct": _nrmse(r100, sim_model.simulate(r100.u)),
        "per_pair_holdout": per_pair,
        "simulator_order": int(sim_model.a.size - 1),
        "simulator_noise_m": noise,
        "simulator_orders_tried_rmse_m": {int(k): float(v) for k, v in sim_tried.items()},
        "nominal_source": res.nominal_source,
        "nominal_fit_rmse_m": float(res.nominal_fit_rmse),
        "noise_floor_m": float(res.noise_floor),
        "warnings": list(res.warnings),
        "mismatch": bool(res.mismatch),
        "output": output,
        "realisations": realisations,
        "warmup_periods": warmup,
        "samples": int(sum(real.n for _, real in pairs)),
        "goals": GOALS,
        "simulator_seconds": t_sim,
        "diagnosis_seconds": t_diag,
        "amplitude_evidence": fsm_amplitude_evidence(output),
        "published_baselines_test_nrmse_pct": FSM_BASELINES,
        "credit": "Floren et al., ISMA-USD 2024 (CC BY 4.0), CubeSpec FSM data",
    }
    return out


def fsm_feedback_lfr(
    output: int = 0,
    order: int = 28,
    steps: int = 12,
    variants: Sequence[tuple[str, tuple[str, ...], Sequence[float], bool | str]] = (
        ("own_response_both", ("200mV", "100mV"), RADII_OF_RMS, "own"),
        ("play_absq_inputs_both", ("200mV", "100mV"), RADII_OF_RMS, True),
        ("own_response_200", ("200mV",), RADII_OF_RMS, "own"),
        ("play_absq_inputs_200", ("200mV",), RADII_OF_RMS, True),
        ("absq_inputs_200", ("200mV",), (), True),
        ("play_absq_200", ("200mV",), RADII_OF_RMS, False),
    ),
    fit_realisations: Sequence[int] | None = None,
) -> dict:
    """Feedback-hysteresis models (``diagnose.feedback``) around the order-``order`` 100 mV
    linear model, fitted on the training sets (period means) of the given levels, scored with
    the loop closed on the first period of each test realisation of both levels.

    A variant: (name, levels, play radii in units of the 200 mV output RMS, input features:
    x|x| if True, also the own-response features (``own_response_options``) if "own").
    ``*_200`` variants see only the 200 mV recording.  ``fit_realisations``: fit on these
    training realisations only and score also on the other training realisations
    (``held_out_*``: where a structure is chosen, never on the test sets)."""
    from piezo_ros.diagnose import feedback as fb

    tr = load_fsm("100mV", "train")
    lin = fq.fit_miso(fq.periodic_spectra(tr.u, tr.y, 1.0 / tr.sample_rate_hz), order, output)

    def data(level: str, split: str, reals: Sequence[int] | None = None) -> fb.PeriodicData:
        d = load_fsm(level, split)
        pick = slice(None) if reals is None else list(reals)
        u = d.u[:, :, pick].mean(axis=3) if split == "train" else d.u[:, :, :, 0]
        y = d.y[:, output][:, pick].mean(axis=2) if split == "train" else d.y[:, output, :, 0]
        v = fq.periodic_predict(lin.b, lin.a, u)
        return fb.PeriodicData(v, y, 1.0 / float(np.std(y)), u)

    n_train = load_fsm("100mV", "train").u.shape[2]
    train = {lvl: data(lvl, "train", fit_realisations) for lvl in ("200mV", "100mV")}
    tests = {lvl: data(lvl, "test") for lvl in ("200mV", "100mV")}
    if fit_realisations is not None:
        rest = [r for r in range(n_train) if r not in set(fit_realisations)]
        for lvl in ("200mV", "100mV"):
            tests[f"held_out_{lvl}"] = data(lvl, "train", rest)
    rms = train["200mV"].rms
    assert train["200mV"].x is not None
    x_rms = np.sqrt(np.mean(train["200mV"].x ** 2, axis=(0, 2)))
    out: dict = {"order": order, "output_rms_200mV_m": rms}
    for lvl, t in tests.items():
        out[f"linear_100mV_model_on_{lvl}_test_nrmse_pct"] = _nrmse_periodic(t.y, t.v)
    for name, levels, radii, inputs in variants:
        t0 = time.perf_counter()
        own = {}
        if inputs == "own":
            own = fb.own_response_options(lin.b, lin.a, train["200mV"].x)
        fit = fb.fit_feedback(
            lin.a,
            [train[lvl] for lvl in levels],
            rms * np.asarray(radii, dtype=float),
            order,
            rms,
            input_scale=x_rms if inputs else None,
            steps=steps,
            **own,  # type: ignore[arg-type]  # the own-response feature options
        )
        dt = time.perf_counter() - t0
        row: dict = {
            "fitted_on": list(levels),
            "radii_m": [float(r) for r in fit.block.radii],
            "input_features": str(inputs),
            "closed_loop_steps": len(fit.costs) - 1,
            "costs": [float(c) for c in fit.costs],
            "fit_seconds": dt,
            "seconds_per_step": dt / len(fit.costs),
        }
        for kind, block in (("equation_error", fit.equation_error), ("closed_loop", fit.block)):
            assert block is not None
            for lvl, t in tests.items():
                y = block.close_periodic(t.v, t.x)
                row[f"{kind}_{lvl}_test_nrmse_pct"] = (
                    _nrmse_periodic(t.y, y) if y is not None else float("nan")
                )
        out[name] = row
    out["goals"] = GOALS
    return out


def _nrmse_periodic(y: np.ndarray, y_model: np.ndarray) -> float:
    return float(100.0 * np.sqrt(np.mean((y - y_model) ** 2)) / np.std(y))


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m piezo_ros.bench.diagnose_fsm", description=__doc__.split("\n\n")[0]
    )
    p.add_argument(
        "--realisations",
        type=int,
        default=6,
        help="training realisations per pair (1-6; the diagnosis holds out the last ~40 %%)",
    )
    p.add_argument("--output", type=int, default=0, help="mirror output channel (0-2)")
    p.add_argument(
        "--warmup-periods",
        type=int,
        default=2,
        help="warm-up periods per realisation (measurement invalid; default 2)",
    )
    p.add_argument(
        "--pairs",
        default=",".join(ROUTE_LEVELS),
        help="levels of the sim/real pairs, the 200 mV one first (200mV: the single pair; "
        f"default {','.join(ROUTE_LEVELS)}: diagnosed as one)",
    )
    p.add_argument(
        "--lfr",
        type=int,
        nargs="?",
        const=12,
        default=None,
        metavar="STEPS",
        help="fit feedback-hysteresis models instead (closed-loop steps at most)",
    )
    p.add_argument("--order", type=int, default=28, help="--lfr: order of the 100 mV model")
    p.add_argument(
        "--fit-realisations",
        default=None,
        metavar="R,R,...",
        help="--lfr: fit on these training realisations, score the others as held out",
    )
    args = p.parse_args(argv)
    from piezo_ros.diagnose._blas import single_thread_blas

    single_thread_blas()
    result = (
        fsm_proof(
            args.realisations,
            args.output,
            levels=tuple(args.pairs.split(",")),
            warmup=args.warmup_periods,
        )
        if args.lfr is None
        else fsm_feedback_lfr(
            args.output,
            order=args.order,
            steps=args.lfr,
            fit_realisations=None
            if args.fit_realisations is None
            else [int(r) for r in args.fit_realisations.split(",")],
        )
    )
    print(json.dumps(result, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
