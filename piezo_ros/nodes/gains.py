"""Typed gain parameters ``gains.<algorithm>.<name>`` of controller_node, from the control cores.

One declared parameter per field of each algorithm's parameter dataclass
(:data:`piezo_ros.control.factory.PARAMS_CLASSES`): its type and default are the dataclass's,
so the cores stay the one source of defaults (a new field appears here unedited).  This module
adds what a dataclass cannot say: the unit, a short description and the range a
``FloatingPointRange`` / ``IntegerRange`` can carry (the cores' own checks still run at build).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any

from piezo_ros.control import ControllerKind
from piezo_ros.control.factory import FORCE_PID_BOOK, PARAMS_CLASSES
from piezo_ros.nodes.params import ParamSpec

__all__ = [
    "GAIN_PREFIX",
    "gain_name",
    "gain_specs",
    "gains_of",
    "kind_of_gain",
    "old_gain_keys_reason",
]

GAIN_PREFIX = "gains."

# (description, unit, lo, hi, choices) by field name; per-algorithm entries override.
_Info = tuple[str, str, float | None, float | None, tuple[str, ...]]
_POS = 0.0
_COMMON: dict[str, _Info] = {
    "kp": ("proportional gain", "V/m", None, None, ()),
    "ki": ("integral gain (per sample)", "V/m", None, None, ()),
    "kd": ("derivative gain (per sample)", "V/m", None, None, ()),
    "ks": ("switching gain", "m", _POS, None, ()),
    "eps": ("boundary layer of the sliding variable", "m", _POS, None, ()),
    "reaching": ("reaching law", "", None, None, ("delta_s_zero", "s_next_zero")),
    "model": ("discrete model of the law", "", None, None, ("zoh", "arx", "euler")),
    "horizon": ("prediction horizon", "samples", 1, 10_000, ()),
    "weight": ("weight of the predictive move", "SI", _POS, None, ()),
    "g": ("sliding-function gain", "", None, None, ()),
    "k_i": ("sliding-function integral gain", "", None, None, ()),
    "predictive": ("true: the model-predictive law, false: the plain one", "", None, None, ()),
    "observer_poles": ("observer poles (discrete, eig(A - L C))", "", -1.0, 1.0, ()),
    "delta": ("boundary layer", "SI", _POS, None, ()),
}
_BY_KIND: dict[str, dict[str, _Info]] = {
    "force_pid": {
        "kp": ("proportional gain", "V/N", None, None, ()),
        "ki": ("integral gain (per sample)", "V/N", None, None, ()),
        "kd": ("derivative gain (per sample)", "V/N", None, None, ()),
    },
    "dsmc": {
        "lambda_p": ("sliding-function weight of the error (6.18)", "", _POS, None, ()),
        "lambda_i": ("sliding-function weight of the error integral (6.18)", "", _POS, None, ()),
    },
    "iodsmc": {
        "kp": ("PID-surface gain K1..K3 (7.30)-(7.32)", "", None, None, ()),
        "ki": ("PID-surface gain (7.30)", "", None, None, ()),
        "kd": ("PID-surface gain (7.32)", "", None, None, ()),
    },
    "dsmpc": {
        "kp": ("PID-surface gain of the ch. 8 DSMC", "", None, None, ()),
        "ki": ("PID-surface gain of the ch. 8 DSMC", "", None, None, ()),
        "kd": ("PID-surface gain of the ch. 8 DSMC", "", None, None, ()),
        "weight": ("weight w of the predictive move (8.59)", "SI", _POS, None, ()),
    },
    "mpdtsmc": {
        "g": ("sliding-function row G (4.78)", "", None, None, ()),
        "k_i": ("integral row K_I (4.78)", "", None, None, ()),
        "ks": ("DTSMC switching gain (position, velocity)", "m, m/s", _POS, None, ()),
        "delta": ("DTSMC boundary layer (4.38)", "SI", _POS, None, ()),
        "weight": ("weight lambda of (4.60)", "SI", _POS, None, ()),
    },
    "mpoidsmc": {
        "g": ("output-integral sliding gain G (5.54)", "", None, None, ()),
        "k_i": ("output-integral gain K_I (5.54)", "", None, None, ()),
        "weight": ("weight w of (5.34)", "SI", _POS, None, ()),
        "ko": ("sliding-mode observer switching gain (5.43)", "m", _POS, None, ()),
        "delta_o": ("sliding-mode observer boundary layer (5.43)", "m", _POS, None, ()),
        "model": ("observer | arx | auto", "", None, None, ("auto", "observer", "arx")),
    },
    "ff": {"blend_time": ("decay time of a switch-in offset", "s", _POS, None, ())},
    "mracpe": {
        "ref_frequency": ("reference-model natural frequency", "Hz", _POS, None, ()),
        "ref_damping": ("reference-model damping ratio", "", _POS, None, ()),
        "eps": ("dead zone of the adaptive laws", "m", _POS, None, ()),
        "adapt_rate": ("adaptation rate", "1/s", _POS, None, ()),
        "gain_band": ("projection band of the adapted gains (fraction)", "", _POS, None, ()),
        "q_ratio": ("weight ratio of the perturbation estimate", "", _POS, None, ()),
        "leakage": ("leakage of the adaptive laws", "1/s", _POS, None, ()),
    },
    "adsmgic": {
        "stiffness": ("arm stiffness k (10.43)", "N/m", _POS, None, ()),
        "gain": (
            "arm voltage-to-position gain (from the model when not given)",
            "m/V",
            _POS,
            None,
            (),
        ),
        "natural_frequency": (
            "arm natural frequency (from the model when not given)",
            "Hz",
            _POS,
            None,
            (),
        ),
        "damping_ratio": ("arm damping ratio (from the model when not given)", "", _POS, None, ()),
        "imp_frequency": ("target-impedance natural frequency", "Hz", _POS, None, ()),
        "imp_damping": ("target-impedance damping ratio", "", _POS, None, ()),
        "kf_ratio": ("K_f / K of the generalised impedance", "m/N", _POS, None, ()),
        "k5": ("momentum weight K_5 of s_(k-1) in (10.21)", "", 0.0, 1.0, ()),
        "ks": ("switching gain (start value when adaptive)", "N", _POS, None, ()),
        "delta": ("boundary layer (10.32), in the units of s", "m/s^2", _POS, None, ()),
        "adaptive": ("adaptive switching gain (10.33)", "", None, None, ()),
        "gamma": ("adaptation rate of the switching gain (10.33)", "N", _POS, None, ()),
        "force_per_m": (
            "planned force per metre past contact (no force reference)",
            "N/m",
            _POS,
            None,
            (),
        ),
        "contact_m": ("contact position of the planned force", "m", None, None, ()),
        "delayed_force_increment": (
            "F_k - F_{k-1} of (10.25) by its one-step-delayed value (false: 0)",
            "",
            None,
            None,
            (),
        ),
    },
}
_PID_NOTE = " (0 = designed from the model at configure when no gain is given)"


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    msg = f"parameter field {f.name!r} has no default"
    raise TypeError(msg)


def gain_name(kind: str, field: str) -> str:
    """``gains.<kind>.<field>``."""
    return f"{GAIN_PREFIX}{kind}.{field}"


def _fields(kind: ControllerKind) -> list[dataclasses.Field[Any]]:
    return list(dataclasses.fields(PARAMS_CLASSES[kind]))


def gain_specs() -> tuple[ParamSpec, ...]:
    """One ParamSpec per gain of every algorithm; defaults from the cores' dataclasses
    (force_pid: the book's Table 11.2 gains, which are its core default)."""
    specs: list[ParamSpec] = []
    for kind in ControllerKind:
        extra = FORCE_PID_BOOK if kind is ControllerKind.FORCE_PID else {}
        for f in _fields(kind):
            default = extra.get(f.name, _default(f))
            desc, unit, lo, hi, choices = _BY_KIND.get(kind.value, {}).get(
                f.name, _COMMON.get(f.name, (f.name, "", None, None, ()))
            )
            if kind is ControllerKind.PID and f.name in ("kp", "ki", "kd"):
                desc += _PID_NOTE
            if isinstance(default, tuple):
                default = tuple(float(x) for x in default)
            elif (
                isinstance(default, int)
                and not isinstance(default, bool)
                and f.type
                in (
                    "float",
                    float,
                )
            ):
                default = float(default)
            specs.append(
                ParamSpec(
                    gain_name(kind.value, f.name),
                    default,
                    f"{kind.value}: {desc}",
                    unit,
                    lo=lo if not isinstance(default, (bool, str)) else None,
                    hi=hi if not isinstance(default, (bool, str)) else None,
                    choices=choices,
                )
            )
    return tuple(specs)


def kind_of_gain(name: str) -> str | None:
    """The algorithm of a ``gains.<kind>.<field>`` name (None for another name)."""
    if not name.startswith(GAIN_PREFIX):
        return None
    parts = name.split(".")
    return parts[1] if len(parts) == 3 else None


def gains_of(values: Mapping[str, Any], kind: str) -> dict[str, Any]:
    """The gain mapping of ``kind`` (field -> value) out of the node's parameter values."""
    prefix = f"{GAIN_PREFIX}{kind}."
    out: dict[str, Any] = {}
    for name, value in values.items():
        if name.startswith(prefix):
            out[name[len(prefix) :]] = list(value) if isinstance(value, tuple) else value
    return out


def old_gain_keys_reason(names: Iterable[str], declared: Iterable[str]) -> str | None:
    """A start-up parameter in the old string form or a misspelt gain: why, naming the new keys.

    ``gains`` / ``force_gains`` / ``gains.<algorithm>`` were YAML strings; each gain is now
    its own parameter.  A ``gains.<kind>.<x>`` that is not declared would be ignored silently.
    """
    known = set(declared)
    kinds = [k.value for k in ControllerKind]
    for name in sorted(names):
        if name in ("gains", "force_gains") or (
            name.startswith(GAIN_PREFIX) and name[len(GAIN_PREFIX) :] in kinds
        ):
            kind = name[len(GAIN_PREFIX) :] if name.startswith(GAIN_PREFIX) else None
            what = kind or ("the starting algorithm" if name == "gains" else "force_algorithm")
            example = kind or ("dsmc" if name == "gains" else "force_pid")
            keys = ", ".join(gain_name(example, f.name) for f in _fields(ControllerKind(example)))
            return (
                f"parameter {name!r} (a YAML string of gains) is gone: each gain of {what} is "
                f"its own parameter gains.<algorithm>.<name>, e.g. {keys}"
            )
        if name.startswith(GAIN_PREFIX) and name not in known:
            kind = kind_of_gain(name)
            if kind in kinds:
                fields = ", ".join(f.name for f in _fields(ControllerKind(kind)))
                return f"unknown parameter {name!r}: {GAIN_PREFIX}{kind} has {fields}"
            return f"unknown parameter {name!r}: algorithms are {', '.join(kinds)}"
    return None
