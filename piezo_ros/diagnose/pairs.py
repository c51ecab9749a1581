"""Several sim/real pairs of one experiment (e.g. at several amplitudes) diagnosed as one.

Why: an amplitude-dependent effect fitted on one amplitude only extrapolates its describing
function to the others (a loop fitted at 200 mV around a model identified at 100 mV adds its
100 mV effect on top of what that model already holds).  Seen at several amplitudes, the same
effect is fitted to all of them at once, and one patched model must hold for every pair.

The pairs are joined into one record per side, the fit part of every pair first, then the
held-out parts, so the pipeline's own time split holds out the same share of every pair, and
selection, fits and scores see every amplitude.  Each pair is cut at the start of a
realisation of its periodic command (the record stays periodic on the joined grid), and every
joined segment starts with samples marked invalid, as many as the pipeline's largest start
burn-in leaves after the split, so no model transient from the previous segment is scored.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from piezo_ros.diagnose.align import Recording
from piezo_ros.diagnose.ident import split_index
from piezo_ros.diagnose.result import DiagnosisResult
from piezo_ros.errors import DiagnosisError
from piezo_ros.ident import frequency as fq

__all__ = ["JoinedPairs", "diagnose_pairs", "join_pairs", "pair_scores"]


@dataclass(frozen=True)
class JoinedPairs:
    """The joined records, the fit share to give the pipeline, and per pair its fit and
    held-out segments [start, stop) in the joined real record."""

    sim: Recording | None
    real: Recording
    fraction: float
    names: tuple[str, ...]
    fit_spans: tuple[tuple[int, int], ...]
    hold_spans: tuple[tuple[int, int], ...]


def _cut(rec: Recording, fraction: float) -> int:
    """Where the pair's held-out part starts: at or before its fit share, at the start of a
    realisation of a periodic command (where a new block of periods begins), else at a whole
    period, else at the share itself."""
    split = split_index(rec.n, 0, fraction)
    period = fq.find_period(rec.u, min_period=64) if rec.n >= 128 else None
    cut = split
    if period is not None and rec.n >= 2 * period:
        nb = rec.n // period
        x = rec.u[: nb * period].reshape(nb, period, -1)
        span = float(np.ptp(rec.u)) or 1.0
        new = [k * period for k in range(1, nb) if np.max(np.abs(x[k] - x[k - 1])) >= 1e-3 * span]
        starts = [c for c in new if c <= split]
        cut = starts[-1] if starts else (split // period) * period
    if not 0 < cut < rec.n:
        raise DiagnosisError(f"{rec.name}: too short to split into fit and held-out parts")
    return cut


def _join(parts: Sequence[tuple[Recording, int, int]], guard: int, name: str) -> Recording:
    t_step = parts[0][0].sample_time
    us, ys, ok = [], [], []
    for k, (rec, a, b) in enumerate(parts):
        if not math.isclose(rec.sample_time, t_step, rel_tol=1e-9):
            raise DiagnosisError(
                f"{rec.name}: sample time {rec.sample_time} s differs from {t_step} s of the "
                f"first pair (pairs are joined on one grid)"
            )
        valid = rec.valid[a:b].copy()
        if k > 0:
            valid[:guard] = False  # the previous segment's transient
        us.append(rec.u[a:b])
        ys.append(rec.y[a:b])
        ok.append(valid)
    u = np.concatenate(us)
    valid = np.concatenate(ok)
    return Recording(
        np.arange(u.shape[0]) * t_step,
        u,
        np.concatenate(ys),
        valid,
        t_step,
        n_dropped=int(np.sum(~valid)),
        name=name,
    )


def join_pairs(
    pairs: Sequence[tuple[Recording | None, Recording]], fraction: float = 0.6
) -> JoinedPairs:
    """One sim and one real record from several pairs (see the module docstring)."""
    if not pairs:
        raise DiagnosisError("no sim/real pairs")
    if len({sim is None for sim, _ in pairs}) > 1:
        raise DiagnosisError("either every pair has a sim recording or none has")
    n_in = {rec.n_inputs for pair in pairs for rec in pair if rec is not None}
    if len(n_in) > 1:
        raise DiagnosisError(f"the pairs have different numbers of inputs: {sorted(n_in)}")
    cuts_real = [_cut(real, fraction) for _, real in pairs]
    n_total = sum(real.n for _, real in pairs)
    n_fit = sum(cuts_real)
    # the pipeline burns up to n // 10 samples at the start and splits at burn + share of the
    # rest: with share n_fit / n the split lies at most this far after the fit parts' end
    guard = math.ceil((n_total // 10) * (1.0 - n_fit / n_total)) + 1
    real_parts = [(real, 0, c) for (_, real), c in zip(pairs, cuts_real, strict=True)]
    real_parts += [(real, c, real.n) for (_, real), c in zip(pairs, cuts_real, strict=True)]
    real = _join(real_parts, guard, "+".join(r.name for _, r in pairs))
    sim = None
    if pairs[0][0] is not None:
        sims = [s for s, _ in pairs if s is not None]
        cuts_sim = [_cut(s, fraction) for s in sims]
        sim_parts = [(s, 0, c) for s, c in zip(sims, cuts_sim, strict=True)]
        sim_parts += [(s, c, s.n) for s, c in zip(sims, cuts_sim, strict=True)]
        sim_guard = math.ceil((sum(s.n for s in sims) // 10) * (1.0 - n_fit / n_total)) + 1
        sim = _join(sim_parts, sim_guard, "+".join(s.name for s in sims))
    fit_spans, hold_spans = [], []
    start = 0
    for c in cuts_real:
        fit_spans.append((start, start + c))
        start += c
    for (_, r), c in zip(pairs, cuts_real, strict=True):
        hold_spans.append((start, start + r.n - c))
        start += r.n - c
    return JoinedPairs(
        sim,
        real,
        n_fit / n_total,
        tuple(r.name for _, r in pairs),
        tuple(fit_spans),
        tuple(hold_spans),
    )


def pair_scores(result: DiagnosisResult, joined: JoinedPairs) -> list[dict[str, float | str]]:
    """Per pair: held-out RMS before / after the patch [output unit] and as a share of the
    pair's held-out output RMS (NRMSE), from the joined diagnosis's own error arrays."""
    a = result.arrays
    split = round(result.split_time / result.sample_time)
    idx = np.arange(a["y"].size)
    out: list[dict[str, float | str]] = []
    for name, (h0, h1) in zip(joined.names, joined.hold_spans, strict=True):
        m = a["valid"] & (idx >= max(h0, split)) & (idx < h1)
        if not np.any(m):
            raise DiagnosisError(f"{name}: no held-out samples left after the joins")
        y_rms = float(np.std(a["y"][m]))
        before = float(np.sqrt(np.mean(a["e_before"][m] ** 2)))
        after = float(np.sqrt(np.mean(a["e_after"][m] ** 2)))
        out.append(
            {
                "name": name,
                "holdout_samples": int(np.sum(m)),
                "holdout_rmse_before": before,
                "holdout_rmse_after": after,
                "holdout_nrmse_before": before / y_rms,
                "holdout_nrmse_after": after / y_rms,
            }
        )
    return out


def diagnose_pairs(
    pairs: Sequence[tuple[Recording | None, Recording]],
    fraction: float = 0.6,
    **kwargs: object,
) -> tuple[DiagnosisResult, list[dict[str, float | str]], JoinedPairs]:
    """Diagnose several pairs as one (``Diagnoser`` options in ``kwargs``): the result on the
    joined records, the per-pair held-out scores, and the joined records."""
    from piezo_ros.diagnose.pipeline import Diagnoser

    joined = join_pairs(pairs, fraction)
    model = kwargs.pop("model", None)
    diag = Diagnoser(fraction=joined.fraction, **kwargs)  # type: ignore[arg-type]  # options
    res = diag.fit(joined.sim, joined.real, model).result_  # type: ignore[arg-type]
    return res, pair_scores(res, joined), joined
