"""The one validation layer: mapping readers, rules and YAML files with line numbers.

Plant blocks, grasp parameters, controller parameters and bringup files all check their input
here, so every error is a :class:`~piezo_ros.errors.ConfigError` with the same fields
(``source``, ``key``, ``value``, ``rule``, ``line``) and the same one-line text
``<source>:<line>: <key> = <value>, <rule>``.  A rule broken inside a dataclass's
``__post_init__`` names a key relative to the block; the reader that built the block then
re-locates it (:func:`relocate`) to the file and the dotted key, and :func:`load_yaml_file`'s
line table adds the line (:func:`with_line`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from enum import Enum
from pathlib import Path
from typing import Any, TypeVar

import yaml

from piezo_ros.errors import UNSET, ConfigError

__all__ = [
    "MISSING",
    "as_tuples",
    "check_keys",
    "checked",
    "config_error",
    "dataclass_from_mapping",
    "display_path",
    "get_float",
    "get_float_tuple",
    "get_mapping",
    "in_range",
    "join_key",
    "load_yaml_file",
    "positive",
    "rebuild",
    "relocate",
    "require",
    "require_finite",
    "with_line",
]

T = TypeVar("T")
MISSING: Any = UNSET  # the value of an error about a missing key (none to show)
CODE = "<python>"  # the source of an error raised by code, before a reader re-locates it


def config_error(source: str | None, key: str, value: Any, rule: str) -> ConfigError:
    """The ConfigError of one broken rule (``value`` MISSING: the key is absent)."""
    return ConfigError(source=source, key=key, value=value, rule=rule)


def require(ok: bool, source: str | None, key: str, value: Any, rule: str) -> None:
    """Raise the rule's ConfigError unless ``ok``."""
    if not ok:
        raise config_error(source, key, value, rule)


def join_key(prefix: str, key: str) -> str:
    """Dotted key of ``key`` inside the block ``prefix`` (list items keep their ``[i]``)."""
    if not prefix:
        return key
    if not key:
        return prefix
    return f"{prefix}{key}" if key.startswith("[") else f"{prefix}.{key}"


def relocate(err: ConfigError, source: str | None = None, prefix: str = "") -> ConfigError:
    """The same rule reported from ``source`` with the key inside ``prefix``.

    Free-text errors pass unchanged (they carry no key to move).
    """
    if not err.structured:
        return err
    return err.replace(
        source=source if source is not None else err.source, key=join_key(prefix, err.key or "")
    )


# ---------------------------------------------------------------- rules on one value
def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def require_finite(source: str | None, key: str, value: Any) -> None:
    """A real finite number (bools are not numbers)."""
    require(_is_number(value) and math.isfinite(value), source, key, value, "must be finite")


def positive(source: str | None, key: str, value: Any) -> None:
    """A finite number > 0."""
    require_finite(source, key, value)
    require(value > 0, source, key, value, "must be > 0")


def in_range(source: str | None, key: str, value: Any, lo: float, hi: float) -> None:
    """A finite number in [lo, hi]."""
    require_finite(source, key, value)
    require(lo <= value <= hi, source, key, value, f"must be in [{lo}, {hi}]")


# ---------------------------------------------------------------- mapping readers
def get_mapping(data: Any, source: str | None, prefix: str) -> Mapping[str, Any]:
    """``data`` as a mapping, or a ConfigError naming ``prefix``."""
    if not isinstance(data, Mapping):
        raise config_error(source, prefix or "<root>", data, "must be a mapping")
    return data


def check_keys(
    data: Mapping[Any, Any], allowed: Iterable[str], source: str | None, prefix: str
) -> None:
    """Reject keys that are not fields of the block (typos must not pass silently).

    The error's key is the first unknown one (so a file's error points at its line); the rule
    lists them all.
    """
    allowed_set = set(allowed)
    unknown = [str(k) for k in data if k not in allowed_set]
    if unknown:
        rule = f"unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed_set))}"
        raise ConfigError(source=source, key=join_key(prefix, unknown[0]), rule=rule)


_FLOAT_RE = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")


def _as_float(value: Any, source: str | None, key: str) -> float:
    # PyYAML (YAML 1.1) reads 1e4 or 1.0e4 (no exponent sign) as a string: accept those
    if isinstance(value, str) and _FLOAT_RE.fullmatch(value.strip()):
        value = float(value)
    require(_is_number(value), source, key, value, "must be a number")
    out = float(value)
    require(math.isfinite(out), source, key, value, "must be finite")
    return out


def get_float(
    data: Mapping[str, Any], key: str, source: str | None, prefix: str, default: Any = MISSING
) -> float:
    """A finite float field; ``default`` when absent (required when no default)."""
    full = join_key(prefix, key)
    if key not in data:
        require(default is not MISSING, source, full, MISSING, "missing required key")
        return float(default)
    return _as_float(data[key], source, full)


def get_float_tuple(
    data: Mapping[str, Any], key: str, source: str | None, prefix: str, default: Any = MISSING
) -> tuple[float, ...]:
    """A list of finite floats (as a tuple); ``default`` when absent."""
    full = join_key(prefix, key)
    if key not in data:
        require(default is not MISSING, source, full, MISSING, "missing required key")
        return tuple(float(v) for v in default)
    value = data[key]
    require(
        not isinstance(value, (str, bytes)) and isinstance(value, Sequence),
        source,
        full,
        value,
        "must be a list of numbers",
    )
    return tuple(_as_float(v, source, f"{full}[{i}]") for i, v in enumerate(value))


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
                raise config_error(CODE, name, value, "must be a list of numbers") from None
            object.__setattr__(obj, name, items)


def checked(prefix: str) -> Callable[[Callable[[Any], None]], Callable[[Any], None]]:
    """Decorate ``__post_init__``: its errors name ``<prefix>.<key>``.

    A reader that builds the block from a file re-issues the error with the file and the
    block's place in it (:func:`rebuild`), which replaces this prefix.
    """

    def deco(fn: Callable[[Any], None]) -> Callable[[Any], None]:
        @functools.wraps(fn)
        def wrapper(self: Any) -> None:
            try:
                fn(self)
            except ConfigError as err:
                if not err.structured:
                    raise
                raise _Located(err, prefix) from None

        return wrapper

    return deco


class _Located(ConfigError):
    """A ``__post_init__`` error that remembers its block-relative key (see :func:`checked`)."""

    def __init__(self, err: ConfigError, prefix: str) -> None:
        super().__init__(
            source=err.source,
            key=join_key(prefix, err.key or ""),
            value=err.value,
            rule=err.rule,
            line=err.line,
        )
        self.relative = err


def rebuild(err: ConfigError, source: str, prefix: str) -> ConfigError:
    """Re-issue a ``__post_init__`` error from ``source`` with the key inside ``prefix``."""
    inner = err.relative if isinstance(err, _Located) else err
    return relocate(inner, source, prefix)


def dataclass_from_mapping(
    cls: type[T], data: Any, source: str, prefix: str = "", *, coerce: bool = True
) -> T:
    """Build the frozen dataclass ``cls`` from a mapping, rejecting unknown keys.

    ``coerce``: convert each value to its field default's type (Enum by value, bool, int,
    float, tuple of floats) with a named error; otherwise the dataclass checks the values
    itself.  A ``source`` field, when the class has one, receives ``source``.
    """
    mapping = get_mapping(data, source, prefix)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]  # cls is a dataclass (a TypeVar cannot say so)
    check_keys(mapping, [n for n in fields if n != "source"], source, prefix)
    kwargs: dict[str, Any] = {}
    for key, value in mapping.items():
        kwargs[key] = (
            _coerce(fields[key].default, value, source, join_key(prefix, key)) if coerce else value
        )
    if "source" in fields:
        kwargs["source"] = source
    try:
        return cls(**kwargs)
    except ConfigError as err:
        if err.structured:
            raise rebuild(err, source, prefix) from None
        msg = f"{source}: {err}"
        raise ConfigError(msg) from None
    except (TypeError, ValueError) as err:
        msg = f"{source}: {err}"
        raise ConfigError(msg) from None


def _coerce(default: Any, value: Any, source: str, key: str) -> Any:
    if isinstance(default, Enum):
        try:
            return type(default)(value)
        except ValueError:
            allowed = ", ".join(str(m.value) for m in type(default))
            raise config_error(source, key, value, f"must be one of {allowed}") from None
    if isinstance(default, bool):
        require(isinstance(value, bool), source, key, value, "must be true or false")
    elif isinstance(default, int):
        require(
            isinstance(value, int) and not isinstance(value, bool),
            source,
            key,
            value,
            "must be an integer",
        )
    elif isinstance(default, float):
        require(_is_number(value), source, key, value, "must be a number")
        return float(value)
    elif isinstance(default, tuple):
        require(
            isinstance(value, (list, tuple)) and all(_is_number(v) for v in value),
            source,
            key,
            value,
            "must be a list of numbers",
        )
        return tuple(float(v) for v in value)
    return value


# ---------------------------------------------------------------- YAML files
def display_path(path: Path) -> str:
    """The path as errors show it: relative to the working directory when inside it."""
    if path.is_absolute():
        try:
            return str(path.relative_to(Path.cwd()))
        except ValueError:
            return str(path)
    return str(path)


def _key_lines(node: yaml.Node | None, prefix: str, out: dict[str, int]) -> None:
    """Dotted key -> 1-based line, from the composed YAML node tree (cheap: no re-parse)."""
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            key = join_key(prefix, str(key_node.value))
            out[key] = key_node.start_mark.line + 1
            _key_lines(value_node, key, out)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            key = f"{prefix}[{i}]"
            out[key] = item.start_mark.line + 1
            _key_lines(item, key, out)


def load_yaml_file(path: str | Path, what: str = "file") -> tuple[Any, dict[str, int], str]:
    """(data, dotted key -> line, source name) of a YAML file; ConfigError when unreadable."""
    p = Path(path)
    source = display_path(p)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        msg = f"{source}: no such {what}"
        raise ConfigError(msg) from None
    except UnicodeDecodeError as exc:
        msg = f"{source}: not UTF-8 text (byte {exc.start})"
        raise ConfigError(msg) from None
    try:
        data = yaml.safe_load(text)
        lines: dict[str, int] = {}
        _key_lines(yaml.compose(text, Loader=yaml.SafeLoader), "", lines)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f":{mark.line + 1}" if mark is not None else ""
        msg = f"{source}{where}: invalid YAML ({getattr(exc, 'problem', None) or exc})"
        raise ConfigError(msg) from None
    except RecursionError:
        msg = f"{source}: YAML nested too deeply to be a {what}"
        raise ConfigError(msg) from None
    return data, lines, source


def with_line(err: ConfigError, lines: Mapping[str, int]) -> ConfigError:
    """The error with the line of its key (a missing key: of its nearest parent)."""
    probe = err.key or ""
    if not err.structured or not probe:
        return err
    while probe and probe not in lines:
        probe = re.sub(r"(\.[^.\[\]]+|\[\d+\])$", "", probe) if re.search(r"[.\[]", probe) else ""
    return err.replace(line=lines[probe]) if probe else err
