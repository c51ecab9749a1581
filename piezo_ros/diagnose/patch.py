"""Bridge between the diagnosis chain and the physics core's plant descriptions.

``plant_to_chain`` reads a ``--model`` plant; ``chain_to_plant`` writes ``--patch``, a plant the
plant node loads.  The chain's series mode is folded into the dynamics' num/den, creep is mapped
to the physics creep term (gain per actuator volt), a delay is rounded to whole samples.

A chain with several inputs becomes a ``MultiInputPlantDescription``: per input channel its
amplifier gain (``amp_gain`` x ``input_gains[j]``), limits, dead zone and Bouc-Wen loop, and the
discrete linear part with the chain's creep and series mode multiplied in (exact: the chain
simulates both as discrete filters at the same rate).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import signal

from piezo_ros.diagnose.model import ChainModel, DiscreteLinear
from piezo_ros.errors import DiagnosisError

__all__ = [
    "chain_to_mapping",
    "chain_to_multi_input_mapping",
    "chain_to_plant",
    "plant_to_chain",
]

_WIDE = 1.0e3  # amplifier input limits [V] written when the chain has none


def plant_to_chain(desc: Any) -> ChainModel:
    """A ``PlantDescription`` as a diagnosis chain (Bouc-Wen hysteresis only; first creep term)."""
    from piezo_ros.physics import BoucWen
    from piezo_ros.physics.multi_input import MultiInputPlantDescription

    if isinstance(desc, MultiInputPlantDescription):
        return _multi_input_to_chain(desc)

    T = float(desc.sample_time)
    parts = desc.dynamics.tfs()
    num = np.zeros(1)
    den = np.ones(1)
    for n_i, d_i in parts:
        num = np.polyadd(np.polymul(num, d_i), np.polymul(n_i, den))
        den = np.polymul(den, d_i)
    lin = DiscreteLinear.from_tf(num, den, T)
    amp = desc.amplifier
    g = float(amp.gain)
    kw: dict[str, Any] = {"amp_gain": g, "limits": (g * amp.v_min, g * amp.v_max)}
    if desc.dead_zone is not None:
        dz = desc.dead_zone
        if not np.isclose(dz.lower, -dz.upper):
            msg = (
                f"plant {desc.name!r}: dead_zone [{dz.lower}, {dz.upper}] is not symmetric; "
                "the diagnosis models a symmetric band"
            )
            raise DiagnosisError(msg)
        kw["dead_zone"] = float(dz.upper)
    if desc.hysteresis is not None:
        h = desc.hysteresis
        if not isinstance(h, BoucWen):
            msg = (
                f"plant {desc.name!r}: hysteresis {type(h).__name__} is not supported by the "
                "diagnosis (Bouc-Wen only)"
            )
            raise DiagnosisError(msg)
        kw["bouc_wen"] = (float(h.alpha), float(h.beta), float(h.gamma))
    if desc.creep is not None:
        dc = float(desc.dynamics.dc_gain())
        kw["creep"] = (float(desc.creep.gains[0]) / dc, float(desc.creep.time_constants[0]))
    if desc.delay is not None:
        kw["delay"] = float(desc.delay.time)
    if desc.contact is not None:
        c = desc.contact
        kw["contact"] = (
            float(c.object_position),
            float(c.tip_stiffness / (c.tip_stiffness + c.stiffness)),
        )
        kw["stiffness"] = float(c.tip_stiffness)
    s = desc.sensor
    return ChainModel(
        lin, sensor_gain=float(s.gain), drift=float(s.drift_rate), offset=float(s.offset), **kw
    )


def _continuous_tf(chain: ChainModel) -> tuple[np.ndarray, np.ndarray]:
    if chain.n_inputs != 1:
        msg = f"a plant description has one input; the diagnosed model has {chain.n_inputs}"
        raise DiagnosisError(msg)
    a, b, c = chain.linear.to_continuous()
    num, den = signal.ss2tf(a, b, c, np.zeros((1, 1)))
    num = np.trim_zeros(np.real(num[0]), "f")
    den = np.real(den)
    small = np.abs(num) < 1e-12 * np.max(np.abs(num))
    num = np.trim_zeros(np.where(small, 0.0, num), "f")
    if chain.mode is not None and chain.mode[2] != 0.0:
        f, zeta, cc = chain.mode
        w = 2 * np.pi * f
        q = np.array([1.0, 2 * zeta * w, w * w])
        num = np.polymul(num, (1 - cc) * q + cc * np.array([0.0, 0.0, w * w]))
        den = np.polymul(den, q)
    whole = int(np.floor(chain.delay / chain.sample_time + 1e-9))
    rest = chain.delay - whole * chain.sample_time
    if rest > 1e-6 * chain.sample_time:
        # the physics delay is whole samples; the remainder becomes a first-order lag (Pade-0)
        den = np.polymul(den, [rest, 1.0])
    scale = den[0]
    return num / scale, den / scale


def chain_to_mapping(
    chain: ChainModel,
    name: str = "diagnosed",
    noise_std: float = 0.0,
    effects: Sequence[str] = (),
    base: Any | None = None,
) -> dict[str, Any]:
    """The YAML-ready plant mapping of the chain (physics ``plant_from_mapping`` format)."""
    if chain.n_inputs > 1 or chain.input_gains is not None:
        return chain_to_multi_input_mapping(
            chain, name=name, noise_std=noise_std, effects=effects, base=base
        )
    T = chain.sample_time
    if base is not None:
        from piezo_ros.physics import plant_to_mapping

        out = plant_to_mapping(base)
        if not np.isclose(base.sample_time, T):
            chain = chain.resampled(float(base.sample_time))
            T = chain.sample_time
    else:
        out = {"name": name, "sample_time": T, "force_sensor": None}
    num, den = _continuous_tf(chain)
    g = chain.amp_gain
    lims = chain.limits
    amp = {
        "gain": g,
        "v_min": lims[0] / g if lims else -_WIDE,
        "v_max": lims[1] / g if lims else _WIDE,
    }
    if g < 0 or (lims and amp["v_min"] > amp["v_max"]):
        msg = f"diagnosed amplifier gain {g!r} cannot be written as a plant"
        raise DiagnosisError(msg)
    dc = float(num[-1] / den[-1])
    bw = chain.bouc_wen
    hyst = (
        {"type": "bouc_wen", "alpha": float(bw[0]), "beta": float(bw[1]), "gamma": float(bw[2])}
        if bw is not None
        else None
    )
    out.update(
        {
            "name": name,
            "source": (out.get("source") or "")
            + f" | patched by piezo-diagnose: {', '.join(effects) or 'no change'}",
            "amplifier": amp,
            "dead_zone": (
                {"lower": -chain.dead_zone, "upper": chain.dead_zone}
                if chain.dead_zone > 0
                else None
            ),
            "hysteresis": hyst,
            "dynamics": {"num": [float(x) for x in num], "den": [float(x) for x in den]},
            "creep": (
                {"gains": [float(chain.creep[0] * dc)], "time_constants": [float(chain.creep[1])]}
                if chain.creep is not None and chain.creep[0] != 0.0
                else None
            ),
            "delay": (
                {"time": float(np.floor(chain.delay / T + 1e-9) * T)}
                if chain.delay >= T * (1 - 1e-9)
                else None
            ),
            "contact": (
                {
                    "object_position": chain.contact[0],
                    "stiffness": chain.stiffness * (1.0 / chain.contact[1] - 1.0),
                    "tip_stiffness": chain.stiffness,
                    "damping": 0.0,
                }
                if chain.contact is not None
                else None
            ),
        }
    )
    sensor = dict(out.get("sensor") or {"quantisation": 0.0})
    sensor.update({"gain": chain.sensor_gain, "offset": chain.offset, "drift_rate": chain.drift})
    sensor.setdefault("noise_std", noise_std)
    if base is None:
        sensor["noise_std"] = noise_std
    out["sensor"] = sensor
    out["sample_time"] = T
    return out


def chain_to_plant(
    chain: ChainModel,
    base: Any | None = None,
    effects: Sequence[str] = (),
    name: str = "diagnosed",
    noise_std: float = 0.0,
) -> Any:
    """The chain as a validated physics plant description (multi-input for several inputs)."""
    from piezo_ros.errors import ConfigError
    from piezo_ros.physics import plant_from_mapping
    from piezo_ros.physics.multi_input import is_multi_input, multi_input_from_mapping

    mapping = chain_to_mapping(chain, name=name, noise_std=noise_std, effects=effects, base=base)
    try:
        if is_multi_input(mapping):
            return multi_input_from_mapping(mapping, source="<piezo-diagnose patch>")
        return plant_from_mapping(mapping, source="<piezo-diagnose patch>")
    except ConfigError as exc:
        msg = f"the diagnosed model cannot be written as a plant: {exc}"
        raise DiagnosisError(msg) from None


def _output_filters(chain: ChainModel) -> tuple[np.ndarray, np.ndarray]:
    """The chain's creep and series mode as one discrete filter F = num / den on y."""
    from piezo_ros.diagnose.model import _tustin_mode

    num: np.ndarray = np.ones(1)
    den: np.ndarray = np.ones(1)
    if chain.creep is not None and chain.creep[0] != 0.0:
        k, tau = chain.creep
        al = float(np.exp(-chain.sample_time / tau))
        # y + k (1-al)/(1 - al q^-1) y; arrays in powers of q^-1, so convolve (polymul would
        # drop the leading zero of a strictly proper numerator)
        num = np.convolve(num, [1.0 + k * (1.0 - al), -al])
        den = np.convolve(den, [1.0, -al])
    if chain.mode is not None and chain.mode[2] != 0.0:
        f, zeta, c = chain.mode
        bm, am = _tustin_mode(f, zeta, chain.sample_time)
        num = np.convolve(num, (1.0 - c) * am + c * bm)  # y + c (H - 1) y
        den = np.convolve(den, am)
    return num, den


def chain_to_multi_input_mapping(
    chain: ChainModel,
    name: str = "diagnosed",
    noise_std: float = 0.0,
    effects: Sequence[str] = (),
    base: Any | None = None,
) -> dict[str, Any]:
    """The chain as a ``MultiInputPlantDescription`` mapping (``physics.load_plant`` reads it).

    Raises
    ------
    DiagnosisError
        Blocks the multi-input plant cannot hold: a delay, contact, Prandtl-Ishlinskii
        weights, a negative channel gain.
    """
    if chain.delay > 0.0 or chain.contact is not None or np.any(chain.pi_weights):
        parts = [
            n
            for n, on in (
                ("delay", chain.delay > 0.0),
                ("contact", chain.contact),
                ("Prandtl-Ishlinskii", np.any(chain.pi_weights)),
            )
            if on
        ]
        msg = f"a multi-input plant cannot hold the diagnosed {', '.join(parts)}"
        raise DiagnosisError(msg)
    fnum, fden = _output_filters(chain)
    if chain.feedback is not None and (fnum.size > 1 or fden.size > 1):
        msg = (
            "a multi-input plant cannot hold creep or a series mode after the diagnosed "
            "feedback loop (its output filters act before the loop)"
        )
        raise DiagnosisError(msg)
    gains = chain.amp_gain * chain.channel_gains()
    if np.any(gains <= 0.0):
        msg = f"diagnosed channel gains {gains.tolist()} cannot be written as a plant"
        raise DiagnosisError(msg)
    bw = (
        np.asarray(chain.bouc_wen, dtype=float).reshape(-1, 3)
        if chain.bouc_wen is not None
        else None
    )
    inputs = []
    for j, g in enumerate(gains.tolist()):
        lo, hi = chain.limits if chain.limits is not None else (-_WIDE * g, _WIDE * g)
        ch: dict[str, Any] = {
            "amplifier": {"v_min": lo / g, "v_max": hi / g, "gain": g},
            "dead_zone": (
                {"lower": -chain.dead_zone, "upper": chain.dead_zone}
                if chain.dead_zone > 0
                else None
            ),
            "hysteresis": None,
        }
        if bw is not None and np.any(bw[j % bw.shape[0]]):
            a, b, c = bw[j % bw.shape[0]]
            ch["hysteresis"] = {
                "type": "bouc_wen",
                "alpha": float(a),
                "beta": float(b),
                "gamma": float(c),
            }
        inputs.append(ch)
    lin = chain.linear
    den = np.convolve(lin.a, fden)
    num = [np.convolve(lin.b[j], fnum) for j in range(chain.n_inputs)]
    width = max(len(r) for r in num)
    num = [np.pad(r, (0, width - len(r))) for r in num]
    sensor = {
        "gain": chain.sensor_gain,
        "offset": chain.offset,
        "drift_rate": chain.drift,
        "noise_std": noise_std,
        "quantisation": 0.0,
    }
    src = getattr(base, "source", "") or ""
    if base is not None and hasattr(base, "sensor"):
        sensor["quantisation"] = float(base.sensor.quantisation)
    return {
        "name": name,
        "source": src + f" | patched by piezo-diagnose: {', '.join(effects) or 'no change'}",
        "sample_time": float(chain.sample_time),
        "inputs": inputs,
        "linear": {"num": [[float(x) for x in r] for r in num], "den": [float(x) for x in den]},
        "sensor": sensor,
        "output_feedback": None
        if chain.feedback is None
        else chain.feedback.to_plant_loop().to_mapping(),
    }


def _multi_input_to_chain(desc: Any) -> ChainModel:
    """A ``MultiInputPlantDescription`` as a chain (Bouc-Wen only; one set of limits)."""
    from piezo_ros.physics import BoucWen

    chans = desc.inputs
    gains = np.array([c.amplifier.gain for c in chans])
    lims = {
        (c.amplifier.v_min * c.amplifier.gain, c.amplifier.v_max * c.amplifier.gain) for c in chans
    }
    dzs = {None if c.dead_zone is None else (c.dead_zone.lower, c.dead_zone.upper) for c in chans}
    if len(lims) > 1 or len(dzs) > 1:
        msg = (
            f"plant {desc.name!r}: the diagnosis models one set of amplifier limits and one "
            "dead zone for all channels"
        )
        raise DiagnosisError(msg)
    dz = dzs.pop()
    if dz is not None and not np.isclose(dz[0], -dz[1]):
        msg = f"plant {desc.name!r}: dead zone {dz} is not symmetric"
        raise DiagnosisError(msg)
    hyst = [c.hysteresis for c in chans]
    if any(h is not None and not isinstance(h, BoucWen) for h in hyst):
        msg = f"plant {desc.name!r}: only Bouc-Wen hysteresis is supported by the diagnosis"
        raise DiagnosisError(msg)
    bw: tuple[float, ...] | None = None
    if any(h is not None for h in hyst):
        bw = tuple(x for h in hyst for x in ((h.alpha, h.beta, h.gamma) if h else (0.0, 0.0, 0.0)))
    width = max(len(r) for r in desc.num)
    b = np.array([np.pad(np.asarray(r, dtype=float), (0, width - len(r))) for r in desc.num])
    s = desc.sensor
    loop = getattr(desc, "output_feedback", None)
    if loop is not None:
        from piezo_ros.diagnose.feedback import OutputFeedback

        loop = OutputFeedback.from_plant_loop(loop)
    return ChainModel(
        DiscreteLinear(b, np.asarray(desc.den, dtype=float), desc.sample_time),
        feedback=loop,
        input_gains=tuple(gains.tolist()),
        limits=lims.pop(),
        dead_zone=0.0 if dz is None else float(dz[1]),
        bouc_wen=bw,
        sensor_gain=float(s.gain),
        drift=float(s.drift_rate),
        offset=float(s.offset),
    )
