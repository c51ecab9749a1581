"""The diagnosis result: effects, locations, errors before/after, and the JSON of issue 6."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from piezo_ros.diagnose.candidates import format_quantity
from piezo_ros.diagnose.locate import Location
from piezo_ros.diagnose.model import ChainModel
from piezo_ros.diagnose.noise import NoiseEstimate

__all__ = ["DiagnosisResult", "Effect", "FitSummary"]


@dataclass(frozen=True)
class FitSummary:
    """Simulation-error RMSE [output unit: m or N] before and after an effect, on the fit and
    held-out spans."""

    rmse_before: float
    rmse_after: float
    holdout_rmse_before: float
    holdout_rmse_after: float

    def to_json(self) -> dict[str, float]:
        return {
            "rmse_before": self.rmse_before,
            "rmse_after": self.rmse_after,
            "holdout_rmse_before": self.holdout_rmse_before,
            "holdout_rmse_after": self.holdout_rmse_after,
        }


@dataclass(frozen=True)
class Effect:
    """A named effect with SI parameters, 1-sigma uncertainties, confidence in [0, 1]."""

    name: str
    confidence: float
    parameters: dict[str, float]
    uncertainties: dict[str, float]
    units: dict[str, str]
    evidence: str
    fit: FitSummary

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "confidence": self.confidence,
            "parameters": {k: _num(v) for k, v in self.parameters.items()},
            "uncertainties": {k: _num(v) for k, v in self.uncertainties.items()},
            "units": dict(self.units),
            "evidence": self.evidence,
            "fit": self.fit.to_json(),
        }


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


@dataclass(frozen=True, eq=False)
class DiagnosisResult:
    """What ``diagnose`` found; arrays are kept for the report's plots."""

    mismatch: bool
    noise_floor: float
    effects: tuple[Effect, ...]
    locations: tuple[Location, ...]
    nominal: ChainModel
    patched: ChainModel
    summary: FitSummary
    nominal_source: str
    nominal_fit_rmse: float
    warnings: tuple[str, ...] = ()
    arrays: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    sample_time: float = 0.0
    split_time: float = 0.0
    elapsed_s: float = 0.0
    unit: str = "m"
    noise: NoiseEstimate | None = None
    sim_noise: NoiseEstimate | None = None
    nominal_misfit: float = float("nan")

    @property
    def names(self) -> list[str]:
        return [e.name for e in self.effects]

    def to_json(self) -> dict[str, Any]:
        """The issue-6 JSON (``mismatch``, ``noise_floor``, ``effects``, ``locations``) + extras."""
        return {
            "mismatch": self.mismatch,
            "noise_floor": self.noise_floor,
            "effects": [e.to_json() for e in self.effects],
            "locations": [loc.to_json() for loc in self.locations],
            "summary": self.summary.to_json(),
            "unit": self.unit,
            "noise": self.noise.to_json() if self.noise is not None else None,
            "nominal": {
                "source": self.nominal_source,
                "sim_holdout_rmse": _num(self.nominal_fit_rmse),
                "sim_noise_rms": self.sim_noise.rms if self.sim_noise else None,
                "sim_misfit_rms": _num(self.nominal_misfit),
                "sim_misfit_over_noise": _num(self.nominal_misfit / self.sim_noise.rms)
                if self.sim_noise
                else None,
            },
            "sample_time": self.sample_time,
            "split_time": self.split_time,
            "warnings": list(self.warnings),
            "elapsed_s": self.elapsed_s,
        }

    def to_patch(self, base: object | None = None) -> object:
        """The corrected plant as a physics ``PlantDescription`` (see diagnose.patch)."""
        from piezo_ros.diagnose.patch import chain_to_plant

        return chain_to_plant(self.patched, base=base, effects=self.names)

    def summary_text(self) -> str:
        u = self.unit
        before = format_quantity(self.summary.holdout_rmse_before, u)
        floor = format_quantity(self.noise_floor, u)
        if not self.mismatch:
            return f"no mismatch: held-out error {before} against a noise floor of {floor}"
        names = ", ".join(self.names)
        after = format_quantity(self.summary.holdout_rmse_after, u)
        return f"mismatch: {names}; held-out error {before} -> {after} (noise floor {floor})"
