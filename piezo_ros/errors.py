"""The package's error hierarchy: one base, each subclass also the built-in it refines."""

from __future__ import annotations

from typing import Any

__all__ = [
    "BagError",
    "ConfigError",
    "ControlError",
    "DiagnosisError",
    "IdentificationError",
    "ModelError",
    "PiezoError",
]


class PiezoError(Exception):
    """Base of every error raised by piezo_ros."""


class _Unset:
    """Marks a field (or a missing key's value) that an error does not name."""

    def __repr__(self) -> str:
        return "<unset>"


UNSET: Any = _Unset()


class ConfigError(PiezoError, ValueError):
    """A plant description, parameter file or parameter value is invalid.

    Raised with free text (``ConfigError("...")``) or with the parts of one rule broken: where
    (``source``: a file or a description of the caller, ``line`` in it), which ``key`` (dotted),
    the offending ``value`` and the ``rule``.  Then the message is built from the parts --
    ``<source>:<line>: <key> = <value!r>, <rule>`` -- so code that re-locates an error (a block
    read inside a file, a key inside a mapping) changes a field and never parses text.
    """

    def __init__(
        self,
        message: str | None = None,
        *,
        source: str | None = None,
        key: str | None = None,
        value: Any = UNSET,
        rule: str | None = None,
        line: int | None = None,
    ) -> None:
        self.source = source
        self.key = key
        self.value = value
        self.rule = rule
        self.line = line
        self._text = message
        super().__init__(self.message)

    @property
    def message(self) -> str:
        """The one-line text: the free text, else built from the fields."""
        if self._text is not None:
            return self._text
        where = f"{self.source}:{self.line}" if self.line is not None else self.source
        if self.key and self.value is not UNSET:
            what = f"{self.key} = {self.value!r}, {self.rule}"
        elif self.key:
            what = f"{self.key}: {self.rule}"
        else:
            what = str(self.rule)
        return f"{where}: {what}" if where else what

    def __str__(self) -> str:
        return self.message

    def __reduce__(self) -> Any:
        # keyword-only fields: pickling (multiprocessing) must rebuild them, not args only
        return (
            _rebuild_config_error,
            (self._text, self.source, self.key, self.value, self.rule, self.line),
        )

    @property
    def structured(self) -> bool:
        """True when the error names a rule (and so can be re-located)."""
        return self._text is None and self.rule is not None

    def replace(self, **changes: Any) -> ConfigError:
        """A copy with some fields changed (``source``, ``key``, ``value``, ``rule``, ``line``)."""
        fields = {
            "source": self.source,
            "key": self.key,
            "value": self.value,
            "rule": self.rule,
            "line": self.line,
            **changes,
        }
        return ConfigError(self._text, **fields)


def _rebuild_config_error(
    text: str | None,
    source: str | None,
    key: str | None,
    value: Any,
    rule: str | None,
    line: int | None,
) -> ConfigError:
    return ConfigError(text, source=source, key=key, value=value, rule=rule, line=line)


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
