"""The controller's view of the plant: sample time, continuous model, ARX model, command limits.

One frozen record that every controller reads its nominal model from.  It comes from a plant
description (``from_plant``), from a transfer function (``from_transfer_function``, e.g. the
book's (4.76) or (6.30)), or from identification (piezo-ident writes it as YAML).

Conventions (SI): command volts at the amplifier input -> position metres.  The ARX model is
``y_k + a_1 y_{k-1} + ... + a_n y_{k-n} = b_1 u_{k-1} + ... + b_m u_{k-m}`` (the denominator
convention of (7.12); the controllers use alpha = -a internally, see the ch. 7 sign warning).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy import signal

from piezo_ros._typing import Float1D, Float2D
from piezo_ros.errors import ConfigError, ModelError

__all__ = [
    "ControllerModel",
    "load_controller_config",
    "load_controller_model",
    "model_from_mapping",
    "model_to_mapping",
    "save_controller_model",
    "zoh_arx",
    "zoh_state_space",
]


def _floats(name: str, values: Any, source: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        msg = f"{source}: {name} = {values!r}, must be a list of numbers"
        raise ConfigError(msg) from None
    if not all(math.isfinite(v) for v in out):
        msg = f"{source}: {name} = {values!r}, must be finite"
        raise ConfigError(msg)
    return out


def zoh_state_space(
    num: Sequence[float], den: Sequence[float], dt: float
) -> tuple[Float2D, Float1D, Float1D]:
    """ZOH discretisation (4.7)-(4.8) in the position/velocity coordinates X = [x, x', ...].

    Returns (A, B, C) with B and C 1-D.  For a second-order ``b0/(s^2 + a1 s + a0)`` the state is
    [x, x'] as in (4.2)-(4.4), so the book's printed (4.77) is reproduced exactly.
    """
    den_a = np.asarray(den, dtype=float)
    num_a = np.trim_zeros(np.asarray(num, dtype=float), "f")
    n = den_a.size - 1
    if n < 1 or den_a[0] == 0.0:
        msg = f"continuous model den = {list(den)!r} must have order >= 1 and a non-zero lead"
        raise ModelError(msg)
    num_a = num_a / den_a[0]
    den_a = den_a / den_a[0]
    if num_a.size > n:
        msg = "continuous model must be strictly proper"
        raise ModelError(msg)
    # Companion form in phase variables z = [v, v', ..., v^(n-1)], y = sum c_i v^(i).
    ac = np.zeros((n, n))
    ac[:-1, 1:] = np.eye(n - 1)
    ac[-1, :] = -den_a[1:][::-1]
    bc = np.zeros(n)
    bc[-1] = 1.0
    c_ph = np.zeros(n)
    c_ph[: num_a.size] = num_a[::-1]
    if num_a.size == 1:
        # y = b0 v: scale to physical coordinates X = b0 * z = [x, x', ...].
        scale = num_a[0]
        ac_x, bc_x, c_x = ac, bc * scale, np.eye(n)[0]
    else:
        ac_x, bc_x, c_x = ac, bc, c_ph
    sysd = signal.cont2discrete(
        (ac_x, bc_x[:, None], c_x[None, :], np.zeros((1, 1))), dt, method="zoh"
    )
    a_d = np.asarray(sysd[0], dtype=float)
    b_d = np.asarray(sysd[1], dtype=float).ravel()
    c_d = np.asarray(sysd[2], dtype=float).ravel()
    return a_d, b_d, c_d


def zoh_arx(
    num: Sequence[float], den: Sequence[float], dt: float
) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """ZOH discretisation as an ARX model (a, b): G(z) = (b1 z^-1 + ...)/(1 + a1 z^-1 + ...)."""
    numd, dend, _ = signal.cont2discrete(
        (np.asarray(num, float), np.asarray(den, float)), dt, method="zoh"
    )
    numd = np.atleast_1d(np.squeeze(np.asarray(numd, dtype=float)))
    dend = np.asarray(dend, dtype=float).ravel()
    numd = numd / dend[0]
    dend = dend / dend[0]
    n = dend.size - 1
    # numd has n+1 coefficients of z^n ... z^0; a strictly proper continuous model gives numd[0]=0.
    numd = np.concatenate([np.zeros(n + 1 - numd.size), numd])
    if abs(numd[0]) > 1e-12 * max(1.0, float(np.max(np.abs(numd)))):
        msg = "zoh_arx: the continuous model must be strictly proper"
        raise ModelError(msg)
    b = tuple(float(v) for v in numd[1:])
    a = tuple(float(v) for v in dend[1:])
    return a, b


@dataclass(frozen=True, slots=True)
class ControllerModel:
    """Nominal model for the controllers (SI: V -> m, seconds).

    Parameters
    ----------
    sample_time : float > 0 [s]
    num, den : continuous transfer function command [V] -> position [m] (den monic or not).
    arx_a, arx_b : discrete ARX (a_1..a_n), (b_1..b_m), one-sample input delay (7.12).
    u_min, u_max : command limits [V] (book ch. 4/5: -2 .. 10 V at the D/A).
    name, source : labels (preset name, file or citation).
    delay_steps : int >= 0, input delay in samples beyond the ZOH sample (u_k acts on
      y_{k+1+d}); the controllers then run on a Smith-predicted output (docs/control.md).
    latency_steps : int >= 0, computational latency of the loop in samples: the command computed
      from sample k is applied from sample k + latency_steps on (a free-running plant or a DAQ
      that writes at its next tick: 1).  A known input delay like ``delay_steps``, compensated
      with a filtered predictor (control/delay.py); 0 = lock-step, today's laws unchanged.
    """

    sample_time: float
    num: tuple[float, ...]
    den: tuple[float, ...]
    arx_a: tuple[float, ...]
    arx_b: tuple[float, ...]
    u_min: float = -10.0
    u_max: float = 10.0
    name: str = "model"
    source: str = ""
    delay_steps: int = 0
    latency_steps: int = 0

    def __post_init__(self) -> None:
        src = self.source or "ControllerModel"
        for key in ("delay_steps", "latency_steps"):
            value = getattr(self, key)
            try:
                steps = int(value)
            except (TypeError, ValueError):
                steps = -1
            if steps != value or steps < 0:
                msg = f"{src}: {key} = {value!r}, must be an integer >= 0"
                raise ConfigError(msg)
            object.__setattr__(self, key, steps)
        if not (math.isfinite(self.sample_time) and self.sample_time > 0.0):
            msg = f"{src}: sample_time = {self.sample_time!r}, must be > 0 [s]"
            raise ConfigError(msg)
        object.__setattr__(self, "num", _floats("continuous.num", self.num, src))
        object.__setattr__(self, "den", _floats("continuous.den", self.den, src))
        object.__setattr__(self, "arx_a", _floats("arx.a", self.arx_a, src))
        object.__setattr__(self, "arx_b", _floats("arx.b", self.arx_b, src))
        if len(self.den) < 2 or self.den[0] == 0.0:
            msg = f"{src}: continuous.den = {list(self.den)!r}, must have order >= 1"
            raise ConfigError(msg)
        if len(self.num) >= len(self.den):
            msg = f"{src}: continuous.num = {list(self.num)!r}, model must be strictly proper"
            raise ConfigError(msg)
        if not self.arx_b or self.arx_b[0] == 0.0:
            msg = (
                f"{src}: arx.b = {list(self.arx_b)!r}, b_1 must be non-zero (the laws divide by it)"
            )
            raise ConfigError(msg)
        if not (
            math.isfinite(self.u_min) and math.isfinite(self.u_max) and self.u_min < self.u_max
        ):
            msg = f"{src}: limits = [{self.u_min!r}, {self.u_max!r}], need u_min < u_max"
            raise ConfigError(msg)

    # -- constructors -------------------------------------------------------------------
    @classmethod
    def from_transfer_function(
        cls,
        num: Sequence[float],
        den: Sequence[float],
        sample_time: float,
        *,
        u_min: float = -10.0,
        u_max: float = 10.0,
        name: str = "model",
        source: str = "",
        arx: tuple[Sequence[float], Sequence[float]] | None = None,
        delay_steps: int = 0,
        latency_steps: int = 0,
    ) -> ControllerModel:
        """From a continuous G(s) [m/V]; the ARX part is its exact ZOH unless given."""
        a, b = zoh_arx(num, den, sample_time) if arx is None else (tuple(arx[0]), tuple(arx[1]))
        return cls(
            sample_time=float(sample_time),
            num=tuple(num),
            den=tuple(den),
            arx_a=tuple(a),
            arx_b=tuple(b),
            u_min=float(u_min),
            u_max=float(u_max),
            name=name,
            source=source,
            delay_steps=delay_steps,
            latency_steps=latency_steps,
        )

    @classmethod
    def from_plant(cls, desc: Any, sample_time: float | None = None) -> ControllerModel:
        """From a physics PlantDescription via ``linear_model(desc)`` and the amplifier limits.

        Limits are the command range that keeps the amplifier out of saturation, when the
        description has one; else +-10 V.
        """
        from piezo_ros.physics import linear_model  # local: physics is a sibling core

        num, den = linear_model(desc)
        dt = float(desc.sample_time if sample_time is None else sample_time)
        u_min, u_max = _command_limits(desc)
        delay = getattr(desc, "delay", None)
        steps = round(float(getattr(delay, "time", 0.0) or 0.0) / dt) if delay else 0
        num_t = tuple(float(v) for v in np.atleast_1d(num))
        den_t = tuple(float(v) for v in np.atleast_1d(den))
        return cls.from_transfer_function(
            num_t,
            den_t,
            dt,
            u_min=u_min,
            u_max=u_max,
            name=str(getattr(desc, "name", "plant")),
            source=f"from_plant({getattr(desc, 'name', '?')})",
            delay_steps=steps,
        )

    # -- derived quantities -------------------------------------------------------------
    @property
    def dc_gain(self) -> float:
        """Static gain [m/V] of the continuous model."""
        return self.num[-1] / self.den[-1]

    @property
    def arx_dc_gain(self) -> float:
        """Static gain [m/V] of the ARX model."""
        return sum(self.arx_b) / (1.0 + sum(self.arx_a))

    @property
    def alpha(self) -> Float1D:
        """AR coefficients in the "+" convention of (7.13)/(11.1): alpha_i = -a_i."""
        return -np.asarray(self.arx_a, dtype=float)

    def state_space(self) -> tuple[Float2D, Float1D, Float1D]:
        """(A, B, C) of the continuous model, ZOH at sample_time, state [x, x', ...] (4.5)-(4.8)."""
        return zoh_state_space(self.num, self.den, self.sample_time)

    def arx_zeros(self) -> Float1D:
        """Zeros of b_1 z^{m-1} + ... + b_m; |z| >= 1 means non-minimum phase (ch. 7)."""
        if len(self.arx_b) < 2:
            return np.zeros(0)
        return np.asarray(np.roots(np.asarray(self.arx_b, dtype=float)))

    def second_order(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Dominant second-order G(s) = K w^2/(s^2 + 2 z w s + w^2) with the full DC gain.

        The ch. 4/5 laws need a two-state model; a higher-order model is reduced to its
        slowest pole pair (modal truncation, DC gain kept).
        """
        if len(self.den) == 3 and len(self.num) == 1:
            return self.num, self.den
        poles = np.roots(np.asarray(self.den, dtype=float))
        order = np.argsort(np.abs(poles))
        pair = poles[order[:2]]
        if len(pair) < 2:
            msg = f"{self.name}: a first-order model has no second-order reduction"
            raise ModelError(msg)
        den2 = np.real(np.poly(pair))
        num2 = self.dc_gain * den2[-1]
        return (float(num2),), tuple(float(v) for v in den2)

    def second_order_state_space(self) -> tuple[Float2D, Float1D, Float1D]:
        """(A, B, C) of :meth:`second_order`, ZOH, state [x, x']."""
        num, den = self.second_order()
        return zoh_state_space(num, den, self.sample_time)

    def replace(self, **changes: Any) -> ControllerModel:
        """A copy with some fields changed (validated again)."""
        data = {f: getattr(self, f) for f in self.__slots__}
        data.update(changes)
        return ControllerModel(**data)


def _command_limits(desc: Any) -> tuple[float, float]:
    """Command range at the amplifier input (physics Amplifier.v_min/v_max), else +-10 V."""
    amp = getattr(desc, "amplifier", None)
    for lo_name, hi_name in (("v_min", "v_max"), ("u_min", "u_max")):
        lo = getattr(amp, lo_name, None)
        hi = getattr(amp, hi_name, None)
        if lo is not None and hi is not None and float(lo) < float(hi):
            return float(lo), float(hi)
    return -10.0, 10.0


# -- YAML ---------------------------------------------------------------------------------

_MODEL_KEYS = {
    "name",
    "sample_time",
    "continuous",
    "arx",
    "limits",
    "source",
    "delay_steps",
    "latency_steps",
}


def model_from_mapping(data: Mapping[str, Any], source: str = "<mapping>") -> ControllerModel:
    """Build a ControllerModel from its YAML mapping (keys: see model_to_mapping)."""
    if not isinstance(data, Mapping):
        msg = f"{source}: controller model must be a mapping"
        raise ConfigError(msg)
    unknown = sorted(set(data) - _MODEL_KEYS)
    if unknown:
        msg = (
            f"{source}: unknown key(s) {', '.join(unknown)}; "
            f"allowed: {', '.join(sorted(_MODEL_KEYS))}"
        )
        raise ConfigError(msg)
    for key in ("sample_time", "continuous"):
        if key not in data:
            msg = f"{source}: missing key {key!r}"
            raise ConfigError(msg)
    cont = data["continuous"]
    if not isinstance(cont, Mapping) or "num" not in cont or "den" not in cont:
        msg = f"{source}: continuous must be a mapping with num and den"
        raise ConfigError(msg)
    limits = data.get("limits", {}) or {}
    if not isinstance(limits, Mapping) or set(limits) - {"u_min", "u_max"}:
        msg = f"{source}: limits = {limits!r}, must be a mapping with u_min, u_max [V]"
        raise ConfigError(msg)
    try:
        dt = float(data["sample_time"])
    except (TypeError, ValueError):
        msg = f"{source}: sample_time = {data['sample_time']!r}, must be a number [s]"
        raise ConfigError(msg) from None
    if not (math.isfinite(dt) and dt > 0.0):
        msg = f"{source}: sample_time = {data['sample_time']!r}, must be > 0 [s]"
        raise ConfigError(msg)
    num = _floats("continuous.num", cont["num"], source)
    den = _floats("continuous.den", cont["den"], source)
    arx = data.get("arx")
    arx_ab: tuple[Sequence[float], Sequence[float]] | None = None
    if arx is not None:
        if not isinstance(arx, Mapping) or set(arx) != {"a", "b"}:
            msg = f"{source}: arx = {arx!r}, must be a mapping with a and b"
            raise ConfigError(msg)
        arx_ab = (_floats("arx.a", arx["a"], source), _floats("arx.b", arx["b"], source))
    try:
        return ControllerModel.from_transfer_function(
            num,
            den,
            dt,
            u_min=float(limits.get("u_min", -10.0)),
            u_max=float(limits.get("u_max", 10.0)),
            name=str(data.get("name", "model")),
            source=str(data.get("source", source)),
            arx=arx_ab,
            delay_steps=data.get("delay_steps", 0),
            latency_steps=data.get("latency_steps", 0),
        )
    except ConfigError:
        raise
    except (ModelError, TypeError, ValueError) as exc:
        msg = f"{source}: {exc}"
        raise ConfigError(msg) from None


def model_to_mapping(model: ControllerModel) -> dict[str, Any]:
    """YAML-ready mapping; model_from_mapping(model_to_mapping(m)) == m."""
    return {
        "name": model.name,
        "sample_time": model.sample_time,
        "continuous": {"num": list(model.num), "den": list(model.den)},
        "arx": {"a": list(model.arx_a), "b": list(model.arx_b)},
        "limits": {"u_min": model.u_min, "u_max": model.u_max},
        "delay_steps": model.delay_steps,
        **({"latency_steps": model.latency_steps} if model.latency_steps else {}),
        "source": model.source,
    }


def _read_yaml(path: str | Path) -> Any:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise
    except OSError as exc:
        msg = f"{p}: cannot read ({exc.strerror})"
        raise ConfigError(msg) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        msg = f"{p}: invalid YAML ({exc})"
        raise ConfigError(msg) from None


def load_controller_model(path: str | Path) -> ControllerModel:
    """Read a controller-model YAML (top-level ``model:`` section or the bare mapping)."""
    data = _read_yaml(path)
    if isinstance(data, Mapping) and "model" in data:
        data = data["model"]
    return model_from_mapping(data, source=str(path))


def load_controller_config(path: str | Path) -> tuple[ControllerModel, dict[str, dict[str, Any]]]:
    """Read config/controller_*.yaml: the model and the per-algorithm gain mappings."""
    data = _read_yaml(path)
    if not isinstance(data, Mapping) or "model" not in data:
        msg = f"{path}: must be a mapping with a 'model' section"
        raise ConfigError(msg)
    unknown = sorted(set(data) - {"model", "controllers", "experiment", "variants"})
    if unknown:
        msg = (
            f"{path}: unknown key(s) {', '.join(unknown)}; "
            "allowed: controllers, experiment, model, variants"
        )
        raise ConfigError(msg)
    model = model_from_mapping(data["model"], source=f"{path}: model")
    gains = data.get("controllers", {}) or {}
    if not isinstance(gains, Mapping):
        msg = f"{path}: controllers must be a mapping algorithm -> parameters"
        raise ConfigError(msg)
    return model, {str(k): dict(v or {}) for k, v in gains.items()}


def save_controller_model(
    model: ControllerModel,
    path: str | Path,
    controllers: Mapping[str, Mapping[str, Any]] | None = None,
) -> None:
    """Write the model (and optionally gains) as YAML readable by load_controller_config."""
    doc: dict[str, Any] = {"model": model_to_mapping(model)}
    if controllers:
        doc["controllers"] = {k: dict(v) for k, v in controllers.items()}
    Path(path).write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
