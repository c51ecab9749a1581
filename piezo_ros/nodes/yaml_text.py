"""YAML text parameters (``gains.pid: "{kp: 0.1}"``): parsed to a mapping, errors as reasons."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import yaml

from piezo_ros.errors import ConfigError

__all__ = ["parse_yaml_mapping", "reason_from"]


def parse_yaml_mapping(text: str, example: str) -> dict[str, Any]:
    """YAML flow mapping parameter (``"{kp: 0.1}"``) -> dict; empty text -> {}.

    ``example`` is shown in the error when the text is valid YAML but not a mapping.
    """
    if not text.strip():
        return {}
    try:
        data = yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError) as exc:  # deep nesting: RecursionError
        problem = " ".join(str(getattr(exc, "problem", None) or exc or type(exc).__name__).split())
        msg = f"not valid YAML ({problem})"  # one line: it becomes a parameter reason
        raise ConfigError(msg) from None
    if not isinstance(data, Mapping):
        msg = f'must be a YAML mapping, e.g. "{example}"'
        raise ConfigError(msg)
    return {str(k): v for k, v in data.items()}


def reason_from(parse: Callable[[str], object]) -> Callable[[str], str | None]:
    """A ParamSpec ``check`` from a parser that raises ConfigError: its message, or None."""

    def check(text: str) -> str | None:
        try:
            parse(text)
        except ConfigError as exc:
            return str(exc)
        return None

    return check
