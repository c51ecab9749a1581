"""What the command lines share: argparse types and strict JSON output.

The types give one wording for every "not a number" / range error; each raises
``argparse.ArgumentTypeError``, which argparse turns into its one-line usage error (exit 2),
never a traceback.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

__all__ = [
    "finite_float",
    "non_negative_float",
    "non_negative_int",
    "positive_float",
    "strict_json",
]


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        msg = f"{text!r} is not a number"
        raise argparse.ArgumentTypeError(msg) from None


def finite_float(text: str) -> float:
    """argparse type: a finite float."""
    value = _number(text)
    if not math.isfinite(value):
        msg = f"{text!r} must be finite"
        raise argparse.ArgumentTypeError(msg)
    return value


def positive_float(text: str) -> float:
    """argparse type: a finite float > 0."""
    value = _number(text)
    if not (math.isfinite(value) and value > 0):
        msg = f"{text!r} must be a finite number > 0"
        raise argparse.ArgumentTypeError(msg)
    return value


def non_negative_float(text: str) -> float:
    """argparse type: a finite float >= 0."""
    value = _number(text)
    if not (math.isfinite(value) and value >= 0):
        msg = f"{text!r} must be a finite number >= 0"
        raise argparse.ArgumentTypeError(msg)
    return value


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        msg = f"{text!r} is not an integer"
        raise argparse.ArgumentTypeError(msg) from None
    if value < 0:
        msg = f"{text!r} must be >= 0"
        raise argparse.ArgumentTypeError(msg)
    return value


def strict_json(obj: Any) -> Any:
    """NaN/inf -> None in nested dicts, lists and tuples, so ``json.dumps`` writes strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    return obj
