"""The diagnosis pipeline: nominal model -> noise floor -> locate -> select -> result.

Compare the *model* with the *real plant* under the *same input*: the real run's recorded command
is replayed through the nominal model (open loop), and everything is judged on the free-run
simulation error e = y_real - y_model(u_real), split in time into a fit and a held-out span.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from piezo_ros.diagnose._blas import single_thread_blas
from piezo_ros.diagnose.align import Recording, resample
from piezo_ros.diagnose.candidates import QUANTILES, Candidate, Evidence, make_library
from piezo_ros.diagnose.ident import identify_linear, split_index
from piezo_ros.diagnose.locate import hf_noise_rms, lag_estimate, locate, spectral_peaks
from piezo_ros.diagnose.model import ChainModel
from piezo_ros.diagnose.result import DiagnosisResult, Effect, FitSummary
from piezo_ros.diagnose.select import Scorer, SelectionSettings, Step, select_effects
from piezo_ros.errors import DiagnosisError, IdentificationError, ModelError

__all__ = ["Diagnoser", "diagnose"]

Progress = Callable[[str], None]

# Blocks the nominal identification may add to the linear model (linear effects such as creep,
# an extra mode or a delay are already absorbed by the linear order).
NOMINAL_BLOCKS = ("hysteresis", "saturation", "dead_zone", "contact_stiffness", "sensor_drift")


def _masks(rec: Recording, burn: int, fraction: float) -> tuple[np.ndarray, np.ndarray, int]:
    split = split_index(rec.n, burn, fraction)
    idx = np.arange(rec.n)
    fit = rec.valid & (idx >= burn) & (idx < split)
    hold = rec.valid & (idx >= split)
    if fit.sum() < 50 or hold.sum() < 50:
        msg = f"{rec.name}: too few valid samples ({rec.valid.sum()}) after the settling time"
        raise DiagnosisError(msg)
    return fit, hold, split


def _evidence(model: ChainModel, rec: Recording, e: np.ndarray, floor: float,
              y_model: np.ndarray) -> Evidence:
    # the signal where saturation and dead zone act: the amplifier output (before hysteresis)
    x = model.amp_gain * np.asarray(rec.u, dtype=float).reshape(rec.n, -1)
    return Evidence(
        sample_time=rec.sample_time, duration=rec.duration(), x_min=float(np.min(x)),
        x_max=float(np.max(x)), y_min=float(np.min(y_model)), y_max=float(np.max(y_model)),
        n_inputs=rec.n_inputs, peaks_hz=spectral_peaks(np.where(rec.valid, e, 0.0),
                                                       1.0 / rec.sample_time, floor),
        lag_s=lag_estimate(rec.y, y_model, rec.valid, rec.sample_time),
        stiffness=model.stiffness,
        x_low=_levels(x[:, 0], rec.valid, low=True), x_high=_levels(x[:, 0], rec.valid, low=False),
        y_high=_levels(y_model, rec.valid, low=False), abs_x=_levels(np.abs(x[:, 0]), rec.valid,
                                                                    low=True),
    )


def _levels(v: np.ndarray, valid: np.ndarray, low: bool) -> tuple[float, ...]:
    """Levels exceeded by the QUANTILES shares of the valid samples (from below or above)."""
    vv = v[valid] if np.any(valid) else v
    q = np.asarray(QUANTILES)
    return tuple(float(x) for x in np.quantile(vv, q if low else 1.0 - q))


def _rms(x: float) -> float:
    return float(np.sqrt(max(x, 0.0)))


def _evidence_text(step: Step, ev: Evidence, floor: float) -> str:
    f = step.fit
    name = f.candidate.name
    gain = step.hold_mse_before - f.hold_mse
    p = dict(zip(f.candidate.param_names, f.theta))
    base = (f"held-out error {_rms(step.hold_mse_before) * 1e9:.1f} -> {_rms(f.hold_mse) * 1e9:.1f}"
            f" nm ({gain / max(step.hold_mse_before, 1e-300):.0%} of the MSE; noise floor "
            f"{floor * 1e9:.1f} nm)")
    detail = {
        "hysteresis": "rising and falling branches split at equal command (a gain error would not)",
        "gain_mismatch": f"error proportional to the model output (gain x{p.get('gain_ratio', 1):.4f}),"
                         " same on both branches",
        "creep": f"error follows the input history, time constant {p.get('time_constant', 0):.3g} s",
        "resonance": f"error rings at {p.get('frequency', 0):.1f} Hz (damping "
                     f"{p.get('damping_ratio', 0):.3f}); PSD peaks at "
                     + ", ".join(f"{x:.0f}" for x in ev.peaks_hz) + " Hz",
        "time_delay": f"real output lags the model by {p.get('delay', 0) * 1e3:.3f} ms "
                      f"(cross-correlation peak {ev.lag_s * 1e3:.3f} ms)",
        "sensor_drift": f"error trend {p.get('rate', 0) * 1e9:.2f} nm/s independent of the command",
        "saturation": f"output stops following the command outside "
                      f"[{p.get('lower_limit', 0):.3g}, {p.get('upper_limit', 0):.3g}] V",
        "dead_zone": f"no motion within +/-{p.get('half_width', 0):.3g} V of zero actuator voltage",
        "contact_stiffness": f"motion compressed above {p.get('position', 0) * 1e6:.3f} um "
                             f"(compliance ratio {p.get('compliance_ratio', 0):.3f})",
    }[name]
    runner = max(step.runner_up_gain, 0.0)
    return f"{detail}; {base}; runner-up explains {runner / max(gain, 1e-300):.0%} as much"


@dataclass
class Diagnoser:
    """Hyperparameters of the diagnosis; ``fit(sim, real)`` returns self with ``result_`` set."""

    fraction: float = 0.6
    max_order: int = 6
    settings: SelectionSettings = SelectionSettings()
    library: tuple[Candidate, ...] | None = None
    progress: Progress | None = None

    def fit(self, sim: Recording | None, real: Recording, model: ChainModel | None = None,
            nominal_source: str = "") -> Diagnoser:
        self.result_ = self._run(sim, real, model, nominal_source)
        return self

    def _tick(self, text: str) -> None:
        if self.progress is not None:
            self.progress(text)

    def _nominal_from_sim(self, sim: Recording) -> tuple[ChainModel, float, float, list[str]]:
        """Identify the nominal chain from the sim recording; return it with its fit quality."""
        self._tick("nominal: linear")
        lin = identify_linear(sim, max_order=self.max_order, fraction=self.fraction)
        model = ChainModel(lin.model)
        burn = min(model.settle_samples(), sim.n // 10)
        fit_m, hold_m, _ = _masks(sim, burn, self.fraction)
        scorer = Scorer(sim, fit_m, hold_m, max(float(np.std(sim.y)), 1e-300))
        e = scorer.error(model)
        sigma_sim = hf_noise_rms(np.where(sim.valid, e, 0.0), 1.0 / sim.sample_time)
        floor = max(sigma_sim, 1e-6 * float(np.std(sim.y)), 1e-15)
        y_model = sim.y - e
        ev = _evidence(model, sim, e, floor, y_model)
        notes: list[str] = []
        library = tuple(c for c in make_library(ev) if c.name in NOMINAL_BLOCKS)
        steps = select_effects(model, scorer, ev, library, floor, self.settings,
                               lambda n: self._tick(f"nominal: {n}"), joint_linear=True,
                               beam=1)
        for st in steps:
            model = st.fit.model
            notes.append(st.fit.candidate.name)
        e_final = scorer.error(model)
        if steps:  # the white level of what the nominal blocks left, not of the linear misfit
            sigma_sim = hf_noise_rms(np.where(sim.valid, e_final, 0.0), 1.0 / sim.sample_time)
        _, hold = scorer.mse(e_final)
        return model, _rms(hold), sigma_sim, notes

    def _run(self, sim: Recording | None, real: Recording, model: ChainModel | None,
             nominal_source: str) -> DiagnosisResult:
        t_start = time.perf_counter()
        single_thread_blas()
        warnings: list[str] = []
        sigma_sim = 0.0
        if model is None:
            if sim is None:
                raise DiagnosisError("need a sim recording or a model")
            if sim.n_inputs != real.n_inputs:
                msg = f"sim has {sim.n_inputs} inputs, real has {real.n_inputs}"
                raise DiagnosisError(msg)
            try:
                nominal, nominal_rmse, sigma_sim, blocks = self._nominal_from_sim(sim)
            except IdentificationError as exc:
                msg = f"cannot identify a nominal model from the sim recording: {exc}"
                raise DiagnosisError(msg) from None
            nominal_source = "identified from the sim recording: linear order " \
                f"{nominal.linear.a.size - 1}" + (f" + {', '.join(blocks)}" if blocks else "")
            if nominal_rmse > 1.5 * max(sigma_sim, 1e-300) and sigma_sim > 0:
                warnings.append(f"the nominal model reproduces the sim recording only to "
                                f"{nominal_rmse * 1e9:.2f} nm RMS against its noise "
                                f"{sigma_sim * 1e9:.2f} nm: later conclusions inherit this")
        else:
            nominal = model
            nominal_rmse = float("nan")
            if model.n_inputs != real.n_inputs:
                msg = f"model has {model.n_inputs} inputs, real recording has {real.n_inputs}"
                raise DiagnosisError(msg)
            if sim is not None:
                e_sim = sim.y - nominal.resampled(sim.sample_time).simulate(sim.u)
                sigma_sim = hf_noise_rms(np.where(sim.valid, e_sim, 0.0), 1.0 / sim.sample_time)
                nominal_rmse = float(np.sqrt(np.mean(e_sim[sim.valid] ** 2)))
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
        sigma_real = hf_noise_rms(np.where(real.valid, e0, 0.0), 1.0 / real.sample_time)
        model_err2 = max(nominal_rmse**2 - sigma_sim**2, 0.0) if np.isfinite(nominal_rmse) else 0.0
        floor = float(np.sqrt(sigma_real**2 + model_err2))
        floor = max(floor, 1e-9 * max(float(np.std(real.y)), 1e-300))
        scorer.scale = floor
        y_model = real.y - e0
        ev = _evidence(nominal, real, e0, floor, y_model)
        x_act = nominal.actuator(real.u)[:, 0]
        locations = locate(e0, x_act, real.valid, real.sample_time, floor, start=burn)
        library = self.library if self.library is not None else make_library(ev)
        steps = select_effects(nominal, scorer, ev, library, floor, self.settings, self._tick)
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
            sig = dict(zip(f.candidate.param_names, map(float, f.sigma)))
            units = dict(zip(f.candidate.param_names, f.candidate.units))
            if "amplifier_gain" in params:
                units["amplifier_gain"] = "V/V"
            if "stiffness" in params:
                units["stiffness"] = "N/m"
            for k in params:
                units.setdefault(k, "1/V" if k.startswith("gamma") else "1")
            effects.append(Effect(
                f.candidate.name, conf, params, sig, units, _evidence_text(st, ev, floor),
                FitSummary(_rms(st.fit_mse_before), _rms(f.fit_mse), _rms(st.hold_mse_before),
                           _rms(f.hold_mse))))
        patched = steps[-1].fit.model if steps else nominal
        e1 = steps[-1].fit.error if steps else e0
        fit1, hold1 = scorer.mse(e1)
        summary = FitSummary(_rms(fit0), _rms(fit1), _rms(hold0), _rms(hold1))
        arrays = {"t": real.t, "u": real.u, "y": real.y, "valid": real.valid,
                  "y_nominal": real.y - e0, "y_patched": real.y - e1, "e_before": e0,
                  "e_after": e1, "x": x_act}
        if not effects:
            locations = [loc for loc in locations if loc.excess > 0.0][:0] if hold0 < 1.5 * floor**2 \
                else locations
        return DiagnosisResult(
            mismatch=bool(effects), noise_floor=floor, effects=tuple(effects),
            locations=tuple(locations), nominal=nominal, patched=patched, summary=summary,
            nominal_source=nominal_source or "given model", nominal_fit_rmse=nominal_rmse,
            warnings=tuple(warnings), arrays=arrays, sample_time=real.sample_time,
            split_time=float(split * real.sample_time),
            elapsed_s=time.perf_counter() - t_start,
        )


def diagnose(sim: Recording | None, real: Recording, model: ChainModel | None = None,
             progress: Progress | None = None, **kwargs: object) -> DiagnosisResult:
    """Diagnose ``real`` against the nominal model from ``sim`` (or ``model``)."""
    return Diagnoser(progress=progress, **kwargs).fit(sim, real, model).result_  # type: ignore[arg-type]
