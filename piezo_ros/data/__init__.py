"""Data shipped with the package: real measurements the tests, benchmarks and docs use.

``fsm/``: the CubeSpec fine steering mirror (KU Leuven), 100 mV and 200 mV multisine sets,
CC BY 4.0 (see ``fsm/LICENSE`` and ``fsm/README.md`` for the credit).
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["FSM_DIR", "FSM_LEVELS", "FsmSet", "load_fsm"]

FSM_DIR = Path(__file__).resolve().parent / "fsm"
FSM_LEVELS = ("100mV", "200mV")
_SPLITS = ("train", "test")


class FsmSet(NamedTuple):
    """One FSM set: arrays of shape (samples, channel, realisation, period); u [V], y [m]."""

    u: np.ndarray
    y: np.ndarray
    sample_rate_hz: float


def load_fsm(level: str = "100mV", split: str = "train") -> FsmSet:
    """Load one shipped FSM set (6400 Hz; 8192 samples a period, 2 periods a realisation)."""
    if level not in FSM_LEVELS:
        msg = f"FSM level {level!r}: the package ships {', '.join(FSM_LEVELS)}"
        raise ValueError(msg)
    if split not in _SPLITS:
        msg = f"FSM split {split!r}: one of {', '.join(_SPLITS)}"
        raise ValueError(msg)
    u = np.load(FSM_DIR / f"u_{level}_{split}.npy")
    y = np.load(FSM_DIR / f"y_{level}_{split}.npy")
    return FsmSet(u=u, y=y, sample_rate_hz=6400.0)
