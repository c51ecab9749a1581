"""Plants with several input channels: per channel an amplifier, dead zone and hysteresis,
all feeding one discrete-time MISO linear part and one sensor.

Why a second description beside ``PlantDescription``: a multi-actuator stage (the three-piezo
steering mirror) has amplitude-dependent physics per actuator, so every channel needs its own
blocks; and its linear part comes identified at the data's rate with a high order (~30), where
a continuous polynomial is numerically meaningless, so it is kept as the discrete transfer
functions B_j(q^-1)/A(q^-1) it was identified as (exact at ``sample_time``).

YAML (``load_plant`` returns this description when the file has ``inputs``)::

    name: mirror
    sample_time: 1.5625e-4
    inputs:                      # one entry per command channel
      - amplifier: {v_min: -10.0, v_max: 10.0, gain: 1.0}
        dead_zone: null
        hysteresis: {type: bouc_wen, alpha: 0.1, beta: 2.0, gamma: 0.5}
      - ...
    linear: {num: [[0.0, b11, b12, ...], ...], den: [1.0, a1, a2, ...]}   # powers of q^-1
    sensor: {gain: 1.0, offset: 0.0, noise_std: 0.0, drift_rate: 0.0, quantisation: 0.0}
    output_feedback: null        # optional stiffness loop (``physics.output_loop``)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal

from piezo_ros.errors import ConfigError
from piezo_ros.physics.blocks import Amplifier, DeadZone, Sensor
from piezo_ros.physics.hysteresis import (
    BoucWen,
    Hysteresis,
    bouc_wen_h,
    hysteresis_from_mapping,
    hysteresis_to_mapping,
)
from piezo_ros.physics.output_loop import OutputLoop, output_loop_from_mapping
from piezo_ros.physics.plant import SimResult
from piezo_ros.validation import (
    check_keys,
    config_error,
    get_float,
    get_mapping,
    rebuild,
    require,
)

__all__ = [
    "InputChannel",
    "MultiInputPlant",
    "MultiInputPlantDescription",
    "is_multi_input",
    "multi_input_from_mapping",
    "multi_input_to_mapping",
]

_CODE = "<python>"
_KEYS = ("name", "source", "sample_time", "inputs", "linear", "sensor", "output_feedback")
_CHANNEL_KEYS = ("amplifier", "dead_zone", "hysteresis")


@dataclass(frozen=True, kw_only=True)
class InputChannel:
    """One command channel up to the linear part: clamp, x gain, dead zone, hysteresis."""

    amplifier: Amplifier
    dead_zone: DeadZone | None = None
    hysteresis: Hysteresis | None = None

    def actuator(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actuator signal w for commands u from rest (all voltages zero before), and the
        samples the amplifier clamped."""
        amp = self.amplifier
        ua = np.clip(u, amp.v_min, amp.v_max)
        v = amp.gain * ua
        if self.dead_zone is not None:
            v = np.asarray(self.dead_zone.apply(v), dtype=float)
        h = self.hysteresis
        if h is None:
            w = v
        elif isinstance(h, BoucWen):  # w = v - h, as Plant.hysteresis_output
            w = v - bouc_wen_h(v, 0.0, 0.0, h.alpha, h.beta, h.gamma)
        else:
            w = np.asarray(h.apply(v), dtype=float)
        return w, ua != u


@dataclass(frozen=True, kw_only=True)
class MultiInputPlantDescription:
    """A plant with ``len(inputs)`` command channels and one measured output (SI units).

    ``num[j]`` / ``den``: B_j / A in powers of q^-1, strictly proper (num[j][0] = 0), from
    channel j's actuator signal [V] to the position [m]; stable ``den``.
    """

    name: str
    sample_time: float
    inputs: tuple[InputChannel, ...]
    num: tuple[tuple[float, ...], ...]
    den: tuple[float, ...]
    sensor: Sensor
    source: str = ""
    output_feedback: OutputLoop | None = None  # a stiffness loop around the linear part

    def __post_init__(self) -> None:
        require(
            isinstance(self.name, str) and bool(self.name),
            _CODE,
            "name",
            self.name,
            "must be a non-empty string",
        )
        require(
            math.isfinite(self.sample_time) and self.sample_time > 0,
            _CODE,
            "sample_time",
            self.sample_time,
            "must be > 0",
        )
        require(
            len(self.inputs) >= 1,
            _CODE,
            "inputs",
            len(self.inputs),
            "must list at least one channel",
        )
        require(
            len(self.num) == len(self.inputs),
            _CODE,
            "linear.num",
            len(self.num),
            f"must have one row per input ({len(self.inputs)})",
        )
        den = np.asarray(self.den, dtype=float)
        require(
            den.size >= 1 and den[0] != 0.0 and bool(np.all(np.isfinite(den))),
            _CODE,
            "linear.den",
            list(self.den),
            "must be finite with den[0] != 0",
        )
        for j, row in enumerate(self.num):
            r = np.asarray(row, dtype=float)
            require(
                r.size >= 1 and bool(np.all(np.isfinite(r))),
                _CODE,
                f"linear.num[{j}]",
                list(row),
                "must be finite numbers",
            )
            require(
                r[0] == 0.0,
                _CODE,
                f"linear.num[{j}][0]",
                float(r[0]),
                "must be 0 (strictly proper: the output lags the command by a sample)",
            )
        if den.size > 1:
            rad = float(np.max(np.abs(np.roots(den))))
            require(
                rad < 1.0,
                _CODE,
                "linear.den",
                f"pole radius {rad:.6g}",
                "must be stable (all poles inside the unit circle)",
            )

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)


def _float_list(value: Any, source: str, key: str) -> tuple[float, ...]:
    if not isinstance(value, (list, tuple)) or not value:
        raise config_error(source, key, value, "must be a non-empty list of numbers")
    try:
        return tuple(float(x) for x in value)
    except (TypeError, ValueError):
        raise config_error(source, key, value, "must be a list of numbers") from None


def multi_input_from_mapping(mapping: Any, source: str = "<mapping>") -> MultiInputPlantDescription:
    """Build the description from a YAML-like mapping (unknown keys rejected)."""
    data = get_mapping(mapping, source, "")
    check_keys(data, _KEYS, source, "")
    for key in ("inputs", "linear", "sensor"):
        if data.get(key) is None:
            raise config_error(source, key, data.get(key), "is required")
    raw = data["inputs"]
    if not isinstance(raw, list) or not raw:
        raise config_error(source, "inputs", raw, "must be a non-empty list of channels")
    channels = []
    for j, ch in enumerate(raw):
        pre = f"inputs[{j}]"
        cm = get_mapping(ch, source, pre)
        check_keys(cm, _CHANNEL_KEYS, source, pre)
        if cm.get("amplifier") is None:
            raise config_error(source, f"{pre}.amplifier", None, "is required (a mapping)")
        channels.append(
            InputChannel(
                amplifier=Amplifier.from_mapping(cm["amplifier"], source, f"{pre}.amplifier"),
                dead_zone=(
                    DeadZone.from_mapping(cm["dead_zone"], source, f"{pre}.dead_zone")
                    if cm.get("dead_zone") is not None
                    else None
                ),
                hysteresis=(
                    hysteresis_from_mapping(cm["hysteresis"], source, f"{pre}.hysteresis")
                    if cm.get("hysteresis") is not None
                    else None
                ),
            )
        )
    lin = get_mapping(data["linear"], source, "linear")
    check_keys(lin, ("num", "den"), source, "linear")
    rows = lin.get("num")
    if not isinstance(rows, list) or not rows:
        raise config_error(source, "linear.num", rows, "must be a list of rows (one per input)")
    num = tuple(_float_list(r, source, f"linear.num[{j}]") for j, r in enumerate(rows))
    den = _float_list(lin.get("den"), source, "linear.den")
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise config_error(source, "name", name, "must be a non-empty string")
    try:
        return MultiInputPlantDescription(
            name=name,
            source=str(data.get("source", "")),
            sample_time=get_float(data, "sample_time", source, ""),
            inputs=tuple(channels),
            num=num,
            den=den,
            sensor=Sensor.from_mapping(data["sensor"], source, "sensor"),
            output_feedback=None
            if data.get("output_feedback") is None
            else output_loop_from_mapping(data["output_feedback"], source, "output_feedback"),
        )
    except ConfigError as err:  # the description's own checks: add the file name
        raise rebuild(err, source, "") from None


def multi_input_to_mapping(desc: MultiInputPlantDescription) -> dict[str, Any]:
    """YAML-ready mapping; ``multi_input_from_mapping(multi_input_to_mapping(d)) == d``."""
    return {
        "name": desc.name,
        "source": desc.source,
        "sample_time": float(desc.sample_time),
        "inputs": [
            {
                "amplifier": ch.amplifier.to_mapping(),
                "dead_zone": None if ch.dead_zone is None else ch.dead_zone.to_mapping(),
                "hysteresis": None
                if ch.hysteresis is None
                else hysteresis_to_mapping(ch.hysteresis),
            }
            for ch in desc.inputs
        ],
        "linear": {"num": [list(r) for r in desc.num], "den": list(desc.den)},
        "sensor": desc.sensor.to_mapping(),
        "output_feedback": None
        if desc.output_feedback is None
        else desc.output_feedback.to_mapping(),
    }


class MultiInputPlant:
    """Open-loop simulator of a :class:`MultiInputPlantDescription` (from rest)."""

    def __init__(self, desc: MultiInputPlantDescription, seed: int = 0) -> None:
        self.desc = desc
        self.seed = seed

    @property
    def sample_time(self) -> float:
        return self.desc.sample_time

    def simulate(self, u: np.ndarray, seed: int | None = None) -> SimResult:
        """Run commands ``u`` (N, n_inputs) [V]; position [m] through the sensor."""
        d = self.desc
        u = np.asarray(u, dtype=float)
        if u.ndim != 2 or u.shape[1] != d.n_inputs:
            msg = f"u must have shape (N, {d.n_inputs}), got {u.shape}"
            raise ValueError(msg)
        if not np.all(np.isfinite(u)):
            msg = "u must be finite"
            raise ValueError(msg)
        n = u.shape[0]
        den = np.asarray(d.den, dtype=float)
        pos = np.zeros(n)
        applied = np.empty_like(u)
        sat = np.zeros(u.shape, dtype=bool)
        xs = np.empty_like(u)
        for j, ch in enumerate(d.inputs):
            w, sat[:, j] = ch.actuator(u[:, j])
            xs[:, j] = w
            applied[:, j] = np.clip(u[:, j], ch.amplifier.v_min, ch.amplifier.v_max)
            pos += signal.lfilter(np.asarray(d.num[j], dtype=float), den, w)
        if d.output_feedback is not None:
            pos = d.output_feedback.close(pos, xs)
        rng = np.random.default_rng(self.seed if seed is None else seed)
        t = np.arange(n, dtype=float) * d.sample_time
        y = np.asarray(d.sensor.measure(pos, t, rng.standard_normal(n)), dtype=float)
        nan = np.full(n, math.nan)
        return SimResult(
            t=t,
            u=u,
            u_applied=applied,
            position=y,
            force=nan,
            position_true=pos,
            force_true=nan,
            saturated=sat,
            velocity=nan,
        )


def is_multi_input(data: Any) -> bool:
    """Whether a plant mapping describes several input channels (has ``inputs``)."""
    return isinstance(data, Mapping) and "inputs" in data
