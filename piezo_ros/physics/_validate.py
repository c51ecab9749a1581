"""Mapping readers shared by the block dataclasses: one error format for every rule.

Every error reads ``<source>: <dotted.key> = <value>, <rule>`` (``source`` is usually the
YAML file); the raised :class:`ConfigError` also carries ``source``, ``key``, ``value`` and
``rule`` attributes so that :func:`load_plant` can add the YAML line number afterwards.
"""
from __future__ import annotations

import functools
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from piezo_ros.errors import ConfigError

__all__ = [
    "MISSING",
    "as_tuples",
    "check_keys",
    "checked",
    "config_error",
    "get_float",
    "get_float_tuple",
    "get_mapping",
    "rebuild",
    "require",
]


def config_error(source: str, key: str, value: Any, rule: str) -> ConfigError:
    """Build the one-line ConfigError every block raises (``value`` shown with repr)."""
    if value is _MISSING:
        msg = f"{source}: {key}: {rule}"
    else:
        msg = f"{source}: {key} = {value!r}, {rule}"
    err = ConfigError(msg)
    err.source = source  # type: ignore[attr-defined]
    err.key = key  # type: ignore[attr-defined]
    err.value = value  # type: ignore[attr-defined]
    err.rule = rule  # type: ignore[attr-defined]
    return err


class _Missing:
    def __repr__(self) -> str:
        return "<missing>"


_MISSING: Any = _Missing()


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def get_mapping(data: Any, source: str, prefix: str) -> Mapping[str, Any]:
    """``data`` as a mapping, or a ConfigError naming ``prefix``."""
    if not isinstance(data, Mapping):
        raise config_error(source, prefix or "<root>", data, "must be a mapping")
    return data


def check_keys(data: Mapping[str, Any], allowed: Iterable[str], source: str, prefix: str) -> None:
    """Reject keys that are not fields of the block (typos must not pass silently)."""
    allowed_set = set(allowed)
    for key in data:
        if key not in allowed_set:
            rule = f"unknown key (allowed: {', '.join(sorted(allowed_set))})"
            raise config_error(source, _join(prefix, str(key)), _MISSING, rule)


_FLOAT_RE = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


def _as_float(value: Any, source: str, key: str) -> float:
    # PyYAML (YAML 1.1) reads 1e4 or 1.0e4 (no exponent sign) as a string: accept those
    if isinstance(value, str) and _FLOAT_RE.fullmatch(value.strip()):
        value = float(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise config_error(source, key, value, "must be a number")
    out = float(value)
    if not math.isfinite(out):
        raise config_error(source, key, value, "must be finite")
    return out


def get_float(
    data: Mapping[str, Any], key: str, source: str, prefix: str, default: Any = _MISSING
) -> float:
    """A finite float field; ``default`` when absent (required when no default)."""
    full = _join(prefix, key)
    if key not in data:
        if default is _MISSING:
            raise config_error(source, full, _MISSING, "missing required key")
        return float(default)
    return _as_float(data[key], source, full)


def get_float_tuple(
    data: Mapping[str, Any], key: str, source: str, prefix: str, default: Any = _MISSING
) -> tuple[float, ...]:
    """A list of finite floats (as a tuple); ``default`` when absent."""
    full = _join(prefix, key)
    if key not in data:
        if default is _MISSING:
            raise config_error(source, full, _MISSING, "missing required key")
        return tuple(float(v) for v in default)
    value = data[key]
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence):
        raise config_error(source, full, value, "must be a list of numbers")
    return tuple(_as_float(v, source, f"{full}[{i}]") for i, v in enumerate(value))


def require(ok: bool, source: str, key: str, value: Any, rule: str) -> None:
    """Raise the standard ConfigError unless ``ok``."""
    if not ok:
        raise config_error(source, key, value, rule)


def checked(prefix: str) -> Callable[[Callable[[Any], None]], Callable[[Any], None]]:
    """Decorate ``__post_init__``: its errors show ``<python>: <prefix>.<key>``.

    The relative key is kept (``rel_key``) so that ``from_mapping`` can re-issue the error
    with the real file and the key's position in it (:func:`rebuild`).
    """
    def deco(fn: Callable[[Any], None]) -> Callable[[Any], None]:
        @functools.wraps(fn)
        def wrapper(self: Any) -> None:
            try:
                fn(self)
            except ConfigError as err:
                key = getattr(err, "key", None)
                if key is None:
                    raise
                new = config_error(getattr(err, "source", "<python>"), _join(prefix, key),
                                   getattr(err, "value", _MISSING), getattr(err, "rule", str(err)))
                new.rel_key = key  # type: ignore[attr-defined]
                raise new from None
        return wrapper
    return deco


def rebuild(err: ConfigError, source: str, prefix: str) -> ConfigError:
    """Re-issue a ``__post_init__`` error with the real file and the dotted key prefix."""
    key = getattr(err, "rel_key", None) or getattr(err, "key", None)
    if key is None:
        return err
    return config_error(source, _join(prefix, key), getattr(err, "value", _MISSING),
                        getattr(err, "rule", str(err)))


MISSING = _MISSING


def as_tuples(obj: Any, *names: str, floats: bool = True) -> None:
    """Coerce sequence fields of a frozen dataclass to tuples (lists, numpy arrays accepted).

    Keeps instances hashable and ``==`` well defined whatever the caller passed.
    """
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, tuple) or (floats and not all(type(v) is float for v in value)):
            try:
                items = tuple(float(v) for v in value) if floats else tuple(value)
            except (TypeError, ValueError):
                raise config_error("<python>", name, value, "must be a list of numbers") from None
            object.__setattr__(obj, name, items)
