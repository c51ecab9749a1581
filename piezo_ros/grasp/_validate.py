"""Validation helpers shared by the grasp parameter dataclasses (errors name source, key, value, rule)."""
from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from enum import Enum
from typing import Any, TypeVar

from piezo_ros.errors import ConfigError

__all__ = ["check", "finite", "from_mapping", "in_range", "positive"]

T = TypeVar("T")


def check(ok: bool, source: str, key: str, value: object, rule: str) -> None:
    """Raise ConfigError ``"<source>: <key> = <value>, <rule>"`` unless ``ok``."""
    if not ok:
        message = f"{source}: {key} = {value!r}, {rule}"
        raise ConfigError(message)


def finite(source: str, key: str, value: float) -> None:
    check(isinstance(value, (int, float)) and math.isfinite(value), source, key, value, "must be finite")


def positive(source: str, key: str, value: float) -> None:
    finite(source, key, value)
    check(value > 0, source, key, value, "must be > 0")


def in_range(source: str, key: str, value: float, lo: float, hi: float) -> None:
    finite(source, key, value)
    check(lo <= value <= hi, source, key, value, f"must be in [{lo}, {hi}]")


def from_mapping(cls: type[T], data: Mapping[str, Any], source: str, prefix: str = "") -> T:
    """Build the frozen dataclass ``cls`` from a mapping, rejecting unknown keys and coercing Enums."""
    if not isinstance(data, Mapping):
        message = f"{source}: {prefix or '<root>'} = {data!r}, must be a mapping"
        raise ConfigError(message)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if key not in fields or key == "source":
            message = f"{source}: {prefix}{key} = {value!r}, unknown key (known: {', '.join(sorted(fields))})"
            raise ConfigError(message)
        default = fields[key].default
        if isinstance(default, Enum):
            try:
                value = type(default)(value)
            except ValueError:
                allowed = ", ".join(m.value for m in type(default))
                message = f"{source}: {prefix}{key} = {value!r}, must be one of {allowed}"
                raise ConfigError(message) from None
        elif isinstance(default, bool):
            check(isinstance(value, bool), source, prefix + key, value, "must be true or false")
        elif isinstance(default, int):
            check(isinstance(value, int) and not isinstance(value, bool), source, prefix + key, value,
                  "must be an integer")
        elif isinstance(default, float):
            check(isinstance(value, (int, float)) and not isinstance(value, bool), source, prefix + key,
                  value, "must be a number")
            value = float(value)
        elif isinstance(default, tuple):
            check(isinstance(value, (list, tuple)), source, prefix + key, value, "must be a list of numbers")
            value = tuple(float(v) for v in value)
        kwargs[key] = value
    if "source" in fields:
        kwargs["source"] = source
    return cls(**kwargs)
