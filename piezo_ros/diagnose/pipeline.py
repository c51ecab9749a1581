"""The diagnosis pipeline: nominal model -> noise floor -> locate -> select -> result.

Compare the *model* with the *real plant* under the *same input*: the real run's recorded command
is replayed through the nominal model (open loop), and everything is judged on the free-run
simulation error e = y_real - y_model(u_real), split in time into a fit and a held-out span.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from piezo_ros.diagnose._blas import single_thread_blas
from piezo_ros.diagnose.align import Recording, resample
from piezo_ros.diagnose.candidates import (
    QUANTILES,
    Candidate,
    Evidence,
    format_quantity,
    make_library,
)
from piezo_ros.diagnose.ident import identify_linear, split_index
from piezo_ros.diagnose.locate import lag_estimate, locate, spectral_peaks
from piezo_ros.diagnose.model import ChainModel
from piezo_ros.diagnose.noise import NoiseEstimate, estimate_noise
from piezo_ros.diagnose.result import DiagnosisResult, Effect, FitSummary
from piezo_ros.diagnose.select import Scorer, SelectionSettings, Step, select_effects
from piezo_ros.errors import DiagnosisError, IdentificationError, ModelError

__all__ = ["Diagnoser", "diagnose"]

Progress = Callable[[str], None]
# held-out RMS / measured noise up to which the linear nominal model needs no further block
_LINEAR_REPRODUCES = 1.1


def _masks(rec: Recording, burn: int, fraction: float) -> tuple[np.ndarray, np.ndarray, int]:
    split = split_index(rec.n, burn, fraction)
    idx = np.arange(rec.n)
    fit = rec.valid & (idx >= burn) & (idx < split)
    hold = rec.valid & (idx >= split)
    if fit.sum() < 50 or hold.sum() < 50:
        msg = f"{rec.name}: too few valid samples ({rec.valid.sum()}) after the settling time"
        raise DiagnosisError(msg)
    return fit, hold, split


def _evidence(
    model: ChainModel,
    rec: Recording,
    e: np.ndarray,
    floor: float,
    y_model: np.ndarray,
    unit: str = "m",
    fit_mask: np.ndarray | None = None,
) -> Evidence:
    # the signal where saturation and dead zone act: the amplifier output (before hysteresis)
    x = model.amp_gain * np.asarray(rec.u, dtype=float).reshape(rec.n, -1)
    # level starts come from the span the fit sees: a level the training span never reaches
    # (a held-out span driven further) has no gradient there and the fit cannot move it
    seen = rec.valid if fit_mask is None else rec.valid & fit_mask
    if seen.sum() < 20:
        seen = rec.valid
    return Evidence(
        sample_time=rec.sample_time,
        duration=rec.duration(),
        x_min=float(np.min(x)),
        x_max=float(np.max(x)),
        y_min=float(np.min(y_model)),
        y_max=float(np.max(y_model)),
        n_inputs=rec.n_inputs,
        peaks_hz=spectral_peaks(np.where(rec.valid, e, 0.0), 1.0 / rec.sample_time, floor),
        lag_s=lag_estimate(rec.y, y_model, rec.valid, rec.sample_time),
        stiffness=model.stiffness,
        x_low=_levels(x[:, 0], seen, low=True),
        x_high=_levels(x[:, 0], seen, low=False),
        y_high=_levels(y_model, seen, low=False),
        abs_x=_levels(np.abs(x[:, 0]), seen, low=True),
        x_fit_min=float(np.min(x[seen, 0])),
        x_fit_max=float(np.max(x[seen, 0])),
        unit=unit,
        **(_force_onset(x[:, 0], rec.y, rec.valid, floor) if unit == "N" else {}),
    )


def _force_onset(x: np.ndarray, y: np.ndarray, valid: np.ndarray, floor: float) -> dict:
    """Where a contact force leaves zero (actuator voltage) and its static slope above it:
    the starts of the switched contact block (empty when the force never clearly rises)."""
    on = valid & (y > 5.0 * floor)
    if on.sum() < 20 or (valid & ~on).sum() < 20:
        return {}
    slope = np.polyfit(x[on], y[on], 1)[0]
    return {"x_onset": float(np.quantile(x[on], 0.01)), "force_slope": float(slope)}


def _require_finite(rec: Recording) -> None:
    """Refuse a recording with inf/NaN in its valid samples (a diverged simulation, a broken
    sensor): every fit would fail on it in some numerical routine far from the cause."""
    bad = int(np.sum(rec.valid & ~np.isfinite(rec.y)))
    bad += int(np.sum(~np.isfinite(rec.u)))
    if bad:
        msg = f"{rec.name}: {bad} non-finite values (inf/NaN) in the command or valid output"
        raise DiagnosisError(msg)


def _levels(v: np.ndarray, valid: np.ndarray, low: bool) -> tuple[float, ...]:
    """Levels exceeded by the QUANTILES shares of the valid samples (from below or above)."""
    vv = v[valid] if np.any(valid) else v
    q = np.asarray(QUANTILES)
    return tuple(float(x) for x in np.quantile(vv, q if low else 1.0 - q))


def _rms(x: float) -> float:
    return float(np.sqrt(max(x, 0.0)))


def _evidence_text(step: Step, ev: Evidence, floor: float) -> str:
    """The candidate's own explanation, then the held-out gain in the output's report units."""
    f = step.fit
    gain = step.hold_mse_before - f.hold_mse
    p = f.candidate.report(f.model, f.theta, ev)
    base = (
        f"held-out error {format_quantity(_rms(step.hold_mse_before), ev.unit)} -> "
        f"{format_quantity(_rms(f.hold_mse), ev.unit)} "
        f"({gain / max(step.hold_mse_before, 1e-300):.0%} of the MSE; noise floor "
        f"{format_quantity(floor, ev.unit)})"
    )
    runner = max(step.runner_up_gain, 0.0)
    return (
        f"{f.candidate.explain(p, ev)}; {base}; runner-up explains "
        f"{runner / max(gain, 1e-300):.0%} as much"
    )


@dataclass
class Diagnoser:
    """Hyperparameters of the diagnosis; ``fit(sim, real)`` returns self with ``result_`` set."""

    fraction: float = 0.6
    max_order: int = 40  # the order search stops early when held-out error stops falling
    settings: SelectionSettings = field(default_factory=SelectionSettings)
    library: tuple[Candidate, ...] | None = None
    progress: Progress | None = None
    unit: str = "m"  # of the output: "m" (position) or "N" (force)

    def fit(
        self,
        sim: Recording | None,
        real: Recording,
        model: ChainModel | None = None,
        nominal_source: str = "",
    ) -> Diagnoser:
        self.result_ = self._run(sim, real, model, nominal_source)
        return self

    def _tick(self, text: str) -> None:
        if self.progress is not None:
            self.progress(text)

    def _noise(self, rec: Recording, e: np.ndarray, skip: int) -> NoiseEstimate:
        est = estimate_noise(rec.y, e, rec.u, rec.valid, rec.sample_time, skip=skip)
        floor = max(est.rms, 1e-9 * max(float(np.std(rec.y[rec.valid])), 1e-300), 1e-15)
        return NoiseEstimate(floor, est.method, est.period_samples, est.n_used, est.band_hz)

    def _nominal_from_sim(
        self, sim: Recording
    ) -> tuple[ChainModel, float, NoiseEstimate, list[str]]:
        """Identify the nominal chain from the sim recording; return it with its held-out RMS
        on the sim and the sim's noise (measured from the data, not from the fit)."""
        self._tick("nominal: linear")
        lin = identify_linear(sim, max_order=self.max_order, fraction=self.fraction)
        model = ChainModel(lin.model)
        burn = min(model.settle_samples(), sim.n // 10)
        fit_m, hold_m, _ = _masks(sim, burn, self.fraction)
        scorer = Scorer(sim, fit_m, hold_m, max(float(np.std(sim.y)), 1e-300))
        e = scorer.error(model)
        noise = self._noise(sim, e, burn)
        scorer.scale = noise.rms
        y_model = sim.y - e
        ev = _evidence(model, sim, e, noise.rms, y_model, self.unit, fit_m)
        notes: list[str] = []
        _, hold_lin = scorer.mse(e)
        if _rms(hold_lin) <= _LINEAR_REPRODUCES * noise.rms:
            # the linear model already reproduces the sim to its measured noise: no nominal
            # block can be significant, so the costly block search is skipped
            return model, _rms(hold_lin), noise, notes
        library = tuple(c for c in make_library(ev) if c.nominal_block)
        steps = select_effects(
            model,
            scorer,
            ev,
            library,
            noise.rms,
            self.settings,
            lambda n: self._tick(f"nominal: {n}"),
            joint_linear=True,
            beam=1,
        )
        for st in steps:
            model = st.fit.model
            notes.append(st.fit.candidate.name)
        _, hold = scorer.mse(scorer.error(model))
        return model, _rms(hold), noise, notes

    def _sim_check(
        self,
        sim: Recording | None,
        nominal: ChainModel,
        steps: list[Step],
        sim_noise: NoiseEstimate | None,
    ) -> int:
        """Index of the first step whose effect improves the *sim* recording as well (it
        repairs the nominal model's own misfit, not a sim/real difference); len(steps) if
        none.  Each effect's block, with its real-fitted parameters, is put alone on the
        nominal model and replayed on the sim command (one simulation per step); it counts as
        misfit when the sim's MSE falls by more than half its real held-out gain and by a
        significant amount against the sim's noise."""
        if sim is None or sim_noise is None or not steps:
            return len(steps)
        burn = min(nominal.settle_samples(), sim.n // 10)
        fit_m, hold_m, _ = _masks(sim, burn, self.fraction)
        sc = Scorer(sim, fit_m, hold_m, 1.0)
        both = fit_m | hold_m
        try:
            base = nominal.resampled(sim.sample_time)
            mse0 = float(np.mean(sc.error(base)[both] ** 2))
            for k, st in enumerate(steps):
                alone = st.fit.candidate.apply(nominal, st.fit.theta).resampled(sim.sample_time)
                gain_sim = mse0 - float(np.mean(sc.error(alone)[both] ** 2))
                gain_real = st.hold_mse_before - st.fit.hold_mse
                if gain_sim > max(0.5 * gain_real, self.settings.accept_abs * sim_noise.rms**2):
                    return k
        except ModelError:
            return len(steps)
        return len(steps)

    def _run(
        self, sim: Recording | None, real: Recording, model: ChainModel | None, nominal_source: str
    ) -> DiagnosisResult:
        t_start = time.perf_counter()
        for rec in (sim, real):
            if rec is not None:
                _require_finite(rec)
        single_thread_blas()
        warnings: list[str] = []
        sim_noise: NoiseEstimate | None = None
        u = self.unit
        if model is None:
            if sim is None:
                raise DiagnosisError("need a sim recording or a model")
            if sim.n_inputs != real.n_inputs:
                msg = f"sim has {sim.n_inputs} inputs, real has {real.n_inputs}"
                raise DiagnosisError(msg)
            try:
                nominal, nominal_rmse, sim_noise, blocks = self._nominal_from_sim(sim)
            except IdentificationError as exc:
                msg = f"cannot identify a nominal model from the sim recording: {exc}"
                raise DiagnosisError(msg) from None
            nominal_source = (
                "identified from the sim recording: linear order "
                f"{nominal.linear.a.size - 1}" + (f" + {', '.join(blocks)}" if blocks else "")
            )
        else:
            nominal = model
            nominal_rmse = float("nan")
            if model.n_inputs != real.n_inputs:
                msg = f"model has {model.n_inputs} inputs, real recording has {real.n_inputs}"
                raise DiagnosisError(msg)
            if sim is not None:
                e_sim = sim.y - nominal.resampled(sim.sample_time).simulate(sim.u)
                sim_noise = self._noise(sim, e_sim, min(nominal.settle_samples(), sim.n // 10))
                nominal_rmse = float(np.sqrt(np.mean(e_sim[sim.valid] ** 2)))
        misfit = float("nan")
        if sim_noise is not None and np.isfinite(nominal_rmse):
            misfit = float(np.sqrt(max(nominal_rmse**2 - sim_noise.rms**2, 0.0)))
            if nominal_rmse > 1.5 * sim_noise.rms:
                warnings.append(
                    f"NOMINAL MODEL MISFIT: it reproduces the sim recording only to "
                    f"{format_quantity(nominal_rmse, u)} RMS against the sim's measured noise "
                    f"{format_quantity(sim_noise.rms, u)} ({nominal_rmse / sim_noise.rms:.1f}x); "
                    f"effects that also improve the sim are treated as this misfit, not as "
                    f"sim/real differences"
                )
        try:
            nominal = nominal.resampled(real.sample_time)
        except ModelError:
            warnings.append("nominal model cannot be re-discretised; real recording resampled")
            real = resample(real, nominal.sample_time)
        burn = min(nominal.settle_samples(), real.n // 10)
        fit_m, hold_m, split = _masks(real, burn, self.fraction)
        self._tick("noise floor")
        scorer = Scorer(real, fit_m, hold_m, 1.0)
        e0 = scorer.error(nominal)
        noise = self._noise(real, e0, burn)
        if (
            noise.method == "near_nyquist"
            and sim_noise is not None
            and 0.1 * noise.rms <= sim_noise.rms < noise.rms
        ):
            # the command excites the whole band (feedback of the noise), so the real error's
            # level near Nyquist is only an upper bound; the sim has the same sensor and, when
            # the nominal model fits it, a lower bound of that kind is the better estimate
            noise = NoiseEstimate(
                sim_noise.rms,
                f"{sim_noise.method} (sim recording)",
                sim_noise.period_samples,
                sim_noise.n_used,
                sim_noise.band_hz,
            )
        floor = noise.rms
        scorer.scale = floor
        y_model = real.y - e0
        ev = _evidence(nominal, real, e0, floor, y_model, u, fit_m)
        x_act = nominal.actuator(real.u)[:, 0]
        locations = locate(e0, x_act, real.valid, real.sample_time, floor, start=burn, unit=u)
        library = self.library if self.library is not None else make_library(ev)
        library = tuple(c for c in library if not getattr(c, "nominal_only", False))
        steps = select_effects(nominal, scorer, ev, library, floor, self.settings, self._tick)
        bad = self._sim_check(sim, nominal, steps, sim_noise)
        if bad < len(steps):
            repaired = steps[bad].fit
            warnings.append(
                f"{repaired.candidate.name} improves the sim recording as well: it repairs the "
                f"nominal model's own misfit and is kept in the patched model, not reported as "
                f"a sim/real difference"
            )
            base = repaired.model
            kept = steps[:bad]
            rest = tuple(c for c in library if c.name != repaired.candidate.name)
            more = select_effects(base, scorer, ev, rest, floor, self.settings, self._tick)
            more = more[: self._sim_check(sim, base, more, sim_noise)]
            steps = kept + more if more else kept
            repaired_model = more[-1].fit.model if more else base
        else:
            repaired_model = None
        fit0, hold0 = scorer.mse(e0)
        excess = max(hold0 - floor**2, 1e-300)
        effects = []
        for st in steps:
            f = st.fit
            gain = st.hold_mse_before - f.hold_mse
            share = min(max(gain / excess, 0.0), 1.0)
            distinct = 1.0 - min(max(st.runner_up_gain, 0.0) / max(gain, 1e-300), 1.0)
            conf = round(share * (0.5 + 0.5 * distinct), 4)
            params = f.candidate.report(st.fit.model, f.theta, ev)
            sig = dict(zip(f.candidate.param_names, map(float, f.sigma), strict=False))
            units = f.candidate.param_units(ev)
            effects.append(
                Effect(
                    f.candidate.name,
                    conf,
                    params,
                    sig,
                    units,
                    _evidence_text(st, ev, floor),
                    FitSummary(
                        _rms(st.fit_mse_before),
                        _rms(f.fit_mse),
                        _rms(st.hold_mse_before),
                        _rms(f.hold_mse),
                    ),
                )
            )
        patched = (
            repaired_model
            if repaired_model is not None
            else (steps[-1].fit.model if steps else nominal)
        )
        e1 = scorer.error(patched)
        fit1, hold1 = scorer.mse(e1)
        summary = FitSummary(_rms(fit0), _rms(fit1), _rms(hold0), _rms(hold1))
        arrays = {
            "t": real.t,
            "u": real.u,
            "y": real.y,
            "valid": real.valid,
            "y_nominal": real.y - e0,
            "y_patched": real.y - e1,
            "e_before": e0,
            "e_after": e1,
            "x": x_act,
        }
        if not effects and hold0 < 1.5 * floor**2:
            locations = []
        return DiagnosisResult(
            mismatch=bool(effects),
            noise_floor=floor,
            effects=tuple(effects),
            locations=tuple(locations),
            nominal=nominal,
            patched=patched,
            summary=summary,
            nominal_source=nominal_source or "given model",
            nominal_fit_rmse=nominal_rmse,
            warnings=tuple(warnings),
            arrays=arrays,
            sample_time=real.sample_time,
            split_time=float(split * real.sample_time),
            elapsed_s=time.perf_counter() - t_start,
            unit=u,
            noise=noise,
            sim_noise=sim_noise,
            nominal_misfit=misfit,
        )


def diagnose(
    sim: Recording | None,
    real: Recording,
    model: ChainModel | None = None,
    progress: Progress | None = None,
    **kwargs: object,
) -> DiagnosisResult:
    """Diagnose ``real`` against the nominal model from ``sim`` (or ``model``)."""
    return Diagnoser(progress=progress, **kwargs).fit(sim, real, model).result_  # type: ignore[arg-type]
