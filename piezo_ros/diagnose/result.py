"""The diagnosis result: effects, locations, errors before/after, and the JSON of issue 6."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from piezo_ros.diagnose.locate import Location
from piezo_ros.diagnose.model import ChainModel

__all__ = ["DiagnosisResult", "Effect", "FitSummary"]


@dataclass(frozen=True)
class FitSummary:
    """Simulation-error RMSE [m] before and after an effect on the fit and held-out spans."""

    rmse_before: float
    rmse_after: float
    holdout_rmse_before: float
    holdout_rmse_after: float

    def to_json(self) -> dict[str, float]:
        return {"rmse_before": self.rmse_before, "rmse_after": self.rmse_after,
                "holdout_rmse_before": self.holdout_rmse_before,
                "holdout_rmse_after": self.holdout_rmse_after}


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
        return {"name": self.name, "confidence": self.confidence,
                "parameters": {k: _num(v) for k, v in self.parameters.items()},
                "uncertainties": {k: _num(v) for k, v in self.uncertainties.items()},
                "units": dict(self.units), "evidence": self.evidence, "fit": self.fit.to_json()}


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
            "nominal": {"source": self.nominal_source, "sim_holdout_rmse": self.nominal_fit_rmse},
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
        if not self.mismatch:
            return (f"no mismatch: held-out error {self.summary.holdout_rmse_before * 1e9:.1f} nm "
                    f"against a noise floor of {self.noise_floor * 1e9:.1f} nm")
        names = ", ".join(self.names)
        return (f"mismatch: {names}; held-out error {self.summary.holdout_rmse_before * 1e9:.1f} nm"
                f" -> {self.summary.holdout_rmse_after * 1e9:.1f} nm (noise floor "
                f"{self.noise_floor * 1e9:.1f} nm)")
