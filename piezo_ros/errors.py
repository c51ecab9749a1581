"""The package's error hierarchy: one base, each subclass also the built-in it refines."""
from __future__ import annotations

__all__ = [
    "BagError",
    "ConfigError",
    "ControlError",
    "DiagnosisError",
    "IdentificationError",
    "ModelError",
    "NotFittedError",
    "PiezoError",
]


class PiezoError(Exception):
    """Base of every error raised by piezo_ros."""


class ConfigError(PiezoError, ValueError):
    """A plant description, parameter file or parameter value is invalid."""


class ModelError(PiezoError, ValueError):
    """A model is structurally unusable (unstable, wrong order, inconsistent shapes)."""


class ControlError(PiezoError, ValueError):
    """A controller was configured or driven inconsistently."""


class BagError(PiezoError, OSError):
    """A bag cannot be read or written (missing, truncated, corrupt, unknown type)."""


class IdentificationError(PiezoError, ValueError):
    """Identification failed: too little excitation, too few samples, no convergence."""


class DiagnosisError(PiezoError, ValueError):
    """The diagnosis tool was given unusable input."""


class NotFittedError(PiezoError, RuntimeError):
    """A fitted quantity was asked for before ``fit()``."""
