"""piezo_ros.diagnose: sim-vs-real mismatch discovery and the case generator (no rclpy).

Replay the real run's command through the nominal model, locate where the free-run simulation
error leaves the noise floor, name the missing physics from a fixed vocabulary by fitting each
candidate block and scoring it on held-out data, and hand back a corrected plant.
"""

from __future__ import annotations

from piezo_ros.diagnose.align import Recording, TimeSeries, align, resample
from piezo_ros.diagnose.candidates import CANDIDATES, VOCABULARY, Candidate, Evidence, make_library
from piezo_ros.diagnose.cases import Case, case_kinds, make_case
from piezo_ros.diagnose.locate import Location, locate
from piezo_ros.diagnose.model import ChainModel, DiscreteLinear
from piezo_ros.diagnose.pipeline import Diagnoser, diagnose
from piezo_ros.diagnose.result import DiagnosisResult, Effect, FitSummary
from piezo_ros.diagnose.select import SelectionSettings

__all__ = [
    "CANDIDATES",
    "VOCABULARY",
    "Candidate",
    "Case",
    "ChainModel",
    "Diagnoser",
    "DiagnosisResult",
    "DiscreteLinear",
    "Effect",
    "Evidence",
    "FitSummary",
    "Location",
    "Recording",
    "SelectionSettings",
    "TimeSeries",
    "align",
    "case_kinds",
    "diagnose",
    "locate",
    "make_case",
    "make_library",
    "resample",
]
