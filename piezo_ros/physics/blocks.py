"""The plant's block parameters: frozen dataclasses validated once, read from YAML mappings.

Each field declares its unit and meaning once (``dataclasses.field`` metadata), so the YAML
reader, the writer and the node's parameter descriptors share one schema. Signal chain and
units: docs/physics.md.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from piezo_ros.errors import ConfigError
from piezo_ros.validation import (
    MISSING,
    as_tuples,
    check_keys,
    checked,
    config_error,
    get_float,
    get_float_tuple,
    get_mapping,
    rebuild,
    require,
)

__all__ = [
    "Amplifier",
    "Contact",
    "Creep",
    "DeadZone",
    "Delay",
    "LinearDynamics",
    "Mode",
    "Sensor",
    "block_from_mapping",
    "block_to_mapping",
    "field_units",
]

_T = TypeVar("_T")
_CODE = "<python>"  # the source named by errors raised from code, not from a file


def _f(unit: str, doc: str, default: Any = dataclasses.MISSING, kind: str = "float") -> Any:
    """A dataclass field carrying its unit, description and YAML kind."""
    meta = {"unit": unit, "doc": doc, "kind": kind}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def block_from_mapping(cls: type[_T], data: Any, source: str, prefix: str) -> _T:
    """Generic reader: floats and float lists per field metadata, unknown keys rejected."""
    mapping = get_mapping(data, source, prefix)
    flds = dataclasses.fields(cls)  # type: ignore[arg-type]  # cls is a dataclass (a TypeVar cannot say so)
    check_keys(mapping, [f.name for f in flds], source, prefix)
    kwargs: dict[str, Any] = {}
    for f in flds:
        default = MISSING if f.default is dataclasses.MISSING else f.default
        kind = f.metadata.get("kind", "float")
        if kind == "float":
            kwargs[f.name] = get_float(mapping, f.name, source, prefix, default)
        elif kind == "floats":
            kwargs[f.name] = get_float_tuple(mapping, f.name, source, prefix, default)
        else:  # pragma: no cover - schema error in this module
            raise TypeError(kind)
    try:
        return cls(**kwargs)
    except ConfigError as err:
        raise rebuild(err, source, prefix) from None


def block_to_mapping(block: Any) -> dict[str, Any]:
    """YAML-ready mapping of a block (tuples become lists, numpy scalars floats)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(block):
        value = getattr(block, f.name)
        if isinstance(value, tuple):
            out[f.name] = [float(v) for v in value]
        else:
            out[f.name] = float(value)
    return out


class _Block:
    """Mixin: ``from_mapping`` / ``to_mapping`` through the field metadata."""

    __slots__ = ()
    _prefix = ""

    @classmethod
    def from_mapping(
        cls: type[_T], data: Any, source: str = _CODE, prefix: str | None = None
    ) -> _T:
        """Read the block from a YAML mapping; errors name ``source`` and the dotted key."""
        return block_from_mapping(cls, data, source, cls._prefix if prefix is None else prefix)  # type: ignore[attr-defined]  # the concrete block class sets _prefix

    def to_mapping(self) -> dict[str, Any]:
        """The inverse of :meth:`from_mapping`."""
        return block_to_mapping(self)


@dataclass(frozen=True, slots=True)
class Amplifier(_Block):
    """Voltage amplifier: the command is clamped to [v_min, v_max] (D/A limits), then x gain.

    Xu & Tan (2016) ch. 4: gain 10, command limited to -2..10 V (-20..100 V at the PSA).
    """

    v_min: float = _f("V", "lowest command accepted at the amplifier input")
    v_max: float = _f("V", "highest command accepted at the amplifier input")
    gain: float = _f("V/V", "amplifier voltage gain (actuator volts per command volt)", 1.0)
    _prefix = "amplifier"

    @checked("amplifier")
    def __post_init__(self) -> None:
        require(self.gain > 0, _CODE, "gain", self.gain, "must be > 0")
        require(
            self.v_max > self.v_min, _CODE, "v_max", self.v_max, f"must be > v_min = {self.v_min!r}"
        )

    def clamp(self, u: float) -> float:
        """The command the amplifier actually applies (at its input) [V]."""
        return min(max(u, self.v_min), self.v_max)


@dataclass(frozen=True, slots=True)
class DeadZone(_Block):
    """Dead zone on the actuator voltage: 0 inside [lower, upper], shifted linear outside."""

    lower: float = _f("V", "lower edge of the dead band (actuator volts)")
    upper: float = _f("V", "upper edge of the dead band (actuator volts)")
    _prefix = "dead_zone"

    @checked("dead_zone")
    def __post_init__(self) -> None:
        require(
            self.upper >= self.lower,
            _CODE,
            "upper",
            self.upper,
            f"must be >= lower = {self.lower!r}",
        )

    def apply(self, v: Any) -> Any:
        """v - upper above the band, v - lower below it, 0 inside (scalar or array)."""
        arr = np.asarray(v, dtype=float)
        out = np.where(
            arr > self.upper, arr - self.upper, np.where(arr < self.lower, arr - self.lower, 0.0)
        )
        return float(out) if np.ndim(out) == 0 else out


@dataclass(frozen=True, slots=True)
class Delay(_Block):
    """Pure input (transport) delay; must be a whole number of samples."""

    time: float = _f("s", "input delay, a multiple of the sample time", 0.0)
    _prefix = "delay"

    @checked("delay")
    def __post_init__(self) -> None:
        require(self.time >= 0, _CODE, "time", self.time, "must be >= 0")

    def samples(self, sample_time: float) -> int:
        """The delay in whole samples (validated by PlantDescription)."""
        return round(self.time / sample_time)


@dataclass(frozen=True, slots=True)
class Creep(_Block):
    """Creep as a sum of slow first-order lags on the hysteresis output.

    x_creep(s) = sum_i gains[i] / (time_constants[i] s + 1) * w(s); after a unit step of w,
    x_creep(t) = sum_i gains[i] (1 - exp(-t / time_constants[i])) (a few terms spread over
    decades reproduce the logarithmic creep law x0 (1 + g log10(t / t0)) over that span).
    """

    gains: tuple[float, ...] = _f(
        "m/V", "creep gain of each term (per actuator volt)", kind="floats"
    )
    time_constants: tuple[float, ...] = _f("s", "time constant of each term", kind="floats")
    _prefix = "creep"

    @checked("creep")
    def __post_init__(self) -> None:
        as_tuples(self, "gains", "time_constants")
        require(len(self.gains) >= 1, _CODE, "gains", list(self.gains), "must have >= 1 term")
        require(
            len(self.time_constants) == len(self.gains),
            _CODE,
            "time_constants",
            list(self.time_constants),
            f"must have as many terms as gains ({len(self.gains)})",
        )
        for i, tau in enumerate(self.time_constants):
            require(tau > 0, _CODE, f"time_constants[{i}]", tau, "must be > 0")

    def step_response(self, t: Any) -> Any:
        """Closed form: creep displacement per volt of a unit step applied at t = 0 [m/V]."""
        t_arr = np.asarray(t, dtype=float)
        out = np.zeros_like(t_arr)
        for g, tau in zip(self.gains, self.time_constants, strict=False):
            out = out + g * (1.0 - np.exp(-t_arr / tau))
        return out


@dataclass(frozen=True, slots=True)
class Sensor(_Block):
    """Measurement y = q * round((gain * x + offset + drift_rate * t + noise) / q).

    q = quantisation (0: none); noise is white Gaussian with std ``noise_std``. Units follow
    the channel: metres for position, newtons for force.
    """

    gain: float = _f("-", "sensor gain (measured per true unit)", 1.0)
    offset: float = _f("m or N", "constant offset (the noise mean)", 0.0)
    noise_std: float = _f("m or N", "standard deviation of white Gaussian noise", 0.0)
    drift_rate: float = _f("m/s or N/s", "linear drift of the reading with time", 0.0)
    quantisation: float = _f("m or N", "quantisation step (0: none)", 0.0)
    _prefix = "sensor"

    @checked("sensor")
    def __post_init__(self) -> None:
        require(self.gain != 0, _CODE, "gain", self.gain, "must be != 0")
        require(self.noise_std >= 0, _CODE, "noise_std", self.noise_std, "must be >= 0")
        require(self.quantisation >= 0, _CODE, "quantisation", self.quantisation, "must be >= 0")

    def measure(self, x: Any, t: Any, noise: Any) -> Any:
        """Reading for true value ``x`` at time ``t`` given standard-normal draws ``noise``."""
        y = self.gain * x + self.offset + self.drift_rate * t + self.noise_std * noise
        if self.quantisation > 0:
            y = self.quantisation * np.rint(y / self.quantisation)
        return y


@dataclass(frozen=True, slots=True)
class Contact(_Block):
    """Tip against an object (gripper): elastic + damped, force only while touching.

    With penetration p = x - object_position > 0: F = stiffness p + damping dx/dt (F >= 0),
    else F = 0. F acts back on the tip through the dynamics as an input -F / tip_stiffness
    (quasi-statically x = G(0) w - F / tip_stiffness).
    """

    object_position: float = _f("m", "tip position at which contact begins")
    stiffness: float = _f("N/m", "contact (object + force-flexure) stiffness")
    tip_stiffness: float = _f("N/m", "stiffness of the tip the force acts back on")
    damping: float = _f("N s/m", "contact damping", 0.0)
    _prefix = "contact"

    @checked("contact")
    def __post_init__(self) -> None:
        require(self.stiffness > 0, _CODE, "stiffness", self.stiffness, "must be > 0")
        require(self.damping >= 0, _CODE, "damping", self.damping, "must be >= 0")
        require(self.tip_stiffness > 0, _CODE, "tip_stiffness", self.tip_stiffness, "must be > 0")


@dataclass(frozen=True, slots=True)
class Mode(_Block):
    """One vibration mode dc_gain * wn^2 / (s^2 + 2 zeta wn s + wn^2), wn = 2 pi f."""

    dc_gain: float = _f("m/V", "static gain of the mode (per actuator volt)")
    natural_frequency: float = _f("Hz", "undamped natural frequency")
    damping_ratio: float = _f("-", "damping ratio zeta")
    _prefix = "mode"

    @checked("mode")
    def __post_init__(self) -> None:
        require(
            self.natural_frequency > 0,
            _CODE,
            "natural_frequency",
            self.natural_frequency,
            "must be > 0",
        )
        require(self.damping_ratio > 0, _CODE, "damping_ratio", self.damping_ratio, "must be > 0")

    def tf(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Continuous transfer function (num, den) in SI."""
        wn = 2.0 * math.pi * self.natural_frequency
        return (self.dc_gain * wn * wn,), (1.0, 2.0 * self.damping_ratio * wn, wn * wn)


def _strip(coeffs: tuple[float, ...]) -> tuple[float, ...]:
    i = 0
    while i < len(coeffs) - 1 and coeffs[i] == 0.0:
        i += 1
    return coeffs[i:]


@dataclass(frozen=True, slots=True)
class LinearDynamics:
    """Linear dynamics, actuator volts (after hysteresis) -> metres: modes or num/den.

    Either a sum of modes (``modes``) or one strictly proper, stable transfer function
    (``num``, ``den``, descending powers of s, SI units).
    """

    modes: tuple[Mode, ...] = ()
    num: tuple[float, ...] = ()
    den: tuple[float, ...] = ()

    @checked("dynamics")
    def __post_init__(self) -> None:
        as_tuples(self, "num", "den")
        as_tuples(self, "modes", floats=False)
        if self.modes:
            require(
                not self.num and not self.den,
                _CODE,
                "num",
                list(self.num),
                "give either modes or num/den, not both",
            )
            return
        require(
            len(self.den) >= 2,
            _CODE,
            "den",
            list(self.den),
            "must have >= 2 coefficients (or give modes)",
        )
        require(len(self.num) >= 1, _CODE, "num", list(self.num), "must have >= 1 coefficient")
        den = _strip(self.den)
        num = _strip(self.num)
        require(den[0] != 0.0, _CODE, "den", list(self.den), "must not be all zero")
        require(
            len(num) < len(den),
            _CODE,
            "num",
            list(self.num),
            "must be of lower order than den (strictly proper: y_k depends on u_0..u_{k-1})",
        )
        poles = np.roots(den)
        require(
            bool(np.all(poles.real < 0)),
            _CODE,
            "den",
            list(self.den),
            f"must be stable (poles {np.round(poles, 6).tolist()} need negative real parts)",
        )

    _prefix = "dynamics"

    def tfs(self) -> list[tuple[tuple[float, ...], tuple[float, ...]]]:
        """The additive parts as continuous transfer functions (one per mode, or the TF)."""
        if self.modes:
            return [m.tf() for m in self.modes]
        return [(_strip(self.num), _strip(self.den))]

    def relative_degree(self) -> int:
        """Smallest pole-zero excess over the parts (2 for modes)."""
        return min(len(d) - len(n) for n, d in self.tfs())

    def dc_gain(self) -> float:
        """Static gain [m/V] per actuator volt."""
        return float(sum(n[-1] / d[-1] for n, d in self.tfs()))

    @classmethod
    def from_mapping(
        cls, data: Any, source: str = _CODE, prefix: str | None = None
    ) -> LinearDynamics:
        """Read ``{modes: [...]}`` or ``{num: [...], den: [...]}``."""
        prefix = cls._prefix if prefix is None else prefix
        mapping = get_mapping(data, source, prefix)
        check_keys(mapping, ("modes", "num", "den"), source, prefix)
        modes: list[Mode] = []
        if "modes" in mapping:
            raw = mapping["modes"]
            if not isinstance(raw, list) or not raw:
                raise config_error(source, f"{prefix}.modes", raw, "must be a non-empty list")
            modes = [
                Mode.from_mapping(m, source, f"{prefix}.modes[{i}]") for i, m in enumerate(raw)
            ]
        num = get_float_tuple(mapping, "num", source, prefix, ())
        den = get_float_tuple(mapping, "den", source, prefix, ())
        try:
            return cls(modes=tuple(modes), num=num, den=den)
        except ConfigError as err:
            raise rebuild(err, source, prefix) from None

    def to_mapping(self) -> dict[str, Any]:
        """The inverse of :meth:`from_mapping`."""
        if self.modes:
            return {"modes": [m.to_mapping() for m in self.modes]}
        return {"num": [float(v) for v in self.num], "den": [float(v) for v in self.den]}


def field_units(cls: type) -> Mapping[str, str]:
    """Unit of each field (for parameter descriptors and docs)."""
    return {f.name: f.metadata.get("unit", "") for f in dataclasses.fields(cls)}
