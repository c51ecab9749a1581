"""A controller designed from a plant description, with the compensation its blocks call for.

Why: ``piezo-diagnose --patch`` writes the plant the stage really is (the nominal plant plus
the effects it found); a controller re-designed on that plant should track the real stage
better than one designed on the nominal model.  The design is the same for any plant, so the
nominal and the patched plant are treated alike (the comparison in ``bench.redesign`` is fair):

* controller model: amplifier x dynamics x sensor gain (``physics.linear_model``; the sensor
  gain is part of what the loop sees), the amplifier's command limits, the delay in samples
  (the Smith predictor of ``control.delay`` then runs the law on the delay-free output);
* laws with a parallel feed-forward (PID, FF; Fig. 1.8a): the dynamic inverse of the model
  (3.4) through the inverse Bouc-Wen (2.1)-(2.2) when the plant has one (else h = 0), and the
  creep prediction of ``control.creep`` when the plant has creep;
* model-based laws (the sliding-mode families) get the model (their ARX / state model and
  the delay) but no feed-forward: they already invert the model one step ahead and treat
  hysteresis as a lumped disturbance (ch. 4-7); a parallel inverse fights that estimate
  (measured: 20-200 % larger tracking error on ch4_stage with Bouc-Wen).

Dead zone, saturation, contact and sensor drift are not compensated here (the feedback law
handles what is left).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from piezo_ros.control._base import ControllerBase, ControllerKind
from piezo_ros.control.factory import make_controller
from piezo_ros.control.model import ControllerModel
from piezo_ros.errors import ConfigError

__all__ = [
    "FEEDFORWARD_KINDS",
    "PlantSplit",
    "controller_model_for",
    "design_controller",
    "design_parameters",
    "feedforward_spec",
    "split_plant",
]

# laws that take the inverse-model feed-forward in parallel (Fig. 1.8a)
FEEDFORWARD_KINDS = frozenset({ControllerKind.PID, ControllerKind.FF})
# a real pole slower than this share of the first mode's frequency is creep
SLOW_RATIO = 0.05


def _single_input(desc: Any) -> None:
    if not hasattr(desc, "dynamics"):
        msg = (
            f"plant {getattr(desc, 'name', '?')!r} has several inputs; the controllers drive "
            "one command"
        )
        raise ConfigError(msg)


@dataclass(frozen=True)
class PlantSplit:
    """A plant's linear part (command volts -> measured metres) split for the design.

    ``num``/``den``: the fast part (modes, fast lags) without the creep terms; ``second_order``:
    its dominant mode with the fast part's DC gain (the model the ch. 4-5 laws and (3.4) need);
    ``creep_gains`` [m per command volt] / ``creep_time_constants`` [s]: the slow real poles.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    second_order: tuple[tuple[float, ...], tuple[float, ...]]
    creep_gains: tuple[float, ...]
    creep_time_constants: tuple[float, ...]


def split_plant(desc: Any, slow_ratio: float = SLOW_RATIO) -> PlantSplit:
    """Split ``desc``'s linear model (creep and sensor gain included) into fast part and creep.

    Why: a diagnosed plant may carry creep as the physics creep block or folded into its
    transfer function (slow real poles); either way the feed-forward must predict it and the
    feedback gains must not be set by it.  Partial fractions G(s) = sum r_i / (s - p_i): a real
    pole slower than ``slow_ratio`` x the first mode's frequency is a creep term
    k_i / (tau_i s + 1) with tau_i = -1 / p_i, k_i = -r_i / p_i.
    """
    from piezo_ros.physics import linear_model

    _single_input(desc)
    num, den = linear_model(desc, include_creep=True)
    num = np.trim_zeros(np.asarray(num, dtype=float) * float(desc.sensor.gain), "f")
    den = np.asarray(den, dtype=float)
    num, den = num / den[0], den / den[0]
    poles = np.roots(den)
    if np.any(poles.real >= 0.0):
        msg = f"plant {desc.name!r}: the linear model has a pole at Re(s) >= 0 (not stable)"
        raise ConfigError(msg)
    dc = float(np.polyval(num, 0.0) / np.polyval(den, 0.0))
    cplx = poles[np.abs(poles.imag) > 1e-9 * np.abs(poles)]
    upper = cplx[cplx.imag > 0]
    if upper.size:
        first = upper[np.argmin(np.abs(upper))]
        pair = np.array([first, np.conj(first)])
    else:
        pair = poles[np.argsort(np.abs(poles))[:2]]
    if pair.size < 2:
        msg = f"plant {desc.name!r}: a first-order model has no second-order reduction"
        raise ConfigError(msg)
    limit = slow_ratio * float(np.min(np.abs(pair)))
    slow = [p for p in poles if abs(p.imag) <= 1e-9 * abs(p) and abs(p) < limit]
    if not upper.size:
        slow = []
    dden = np.polyder(den)
    gains = []
    taus = []
    for p in slow:
        r = float(np.real(np.polyval(num, p) / np.polyval(dden, p)))
        gains.append(-r / float(np.real(p)))
        taus.append(-1.0 / float(np.real(p)))
    num_f, den_f = num, den
    for k, tau in zip(gains, taus, strict=True):
        # den = (tau s + 1) d_q: G - k / (tau s + 1) = ((num - k d_q) / (tau s + 1)) / d_q,
        # the division exact up to rounding (the residue is removed)
        d_q, _ = np.polydiv(den_f, [tau, 1.0])
        q, _ = np.polydiv(np.polysub(num_f, k * d_q), [tau, 1.0])
        num_f, den_f = q[max(q.size - (d_q.size - 1), 0) :], d_q  # strictly proper
    num_f = _trim_leading(num_f, float(np.min(np.abs(pair))))
    dc_fast = dc - sum(gains)
    den2 = np.real(np.poly(pair))
    return PlantSplit(
        tuple(float(v) for v in num_f / den_f[0]),
        tuple(float(v) for v in den_f / den_f[0]),
        ((float(dc_fast * den2[-1]),), tuple(float(v) for v in den2)),
        tuple(gains),
        tuple(taus),
    )


def _trim_leading(num: np.ndarray, w: float, rel: float = 1e-12) -> np.ndarray:
    """Drop leading coefficients that are rounding at frequency ``w`` [rad/s]."""
    num = np.asarray(num, dtype=float)
    while num.size > 1:
        size = np.abs(num) * w ** np.arange(num.size - 1, -1, -1)
        if size[0] > rel * float(np.max(size)):
            break
        num = num[1:]
    return num


def controller_model_for(desc: Any, sample_time: float | None = None) -> ControllerModel:
    """The controller model of a plant: dominant mode + ARX of the fast part (creep removed).

    The continuous part is the second-order reduction of :func:`split_plant` (what (3.4) and
    the ch. 4-5 laws use; its poles set the PID's default gain), the ARX part the exact ZOH of
    the whole fast part (the Smith predictor and the ARX laws see every mode).  Limits and
    delay as ``ControllerModel.from_plant``; the sensor gain is part of what the loop sees.
    """
    from piezo_ros.control.model import zoh_arx

    base = ControllerModel.from_plant(desc, sample_time)
    sp = split_plant(desc)
    num2, den2 = sp.second_order
    return ControllerModel.from_transfer_function(
        num2,
        den2,
        base.sample_time,
        u_min=base.u_min,
        u_max=base.u_max,
        name=base.name,
        source=f"piezo-ident redesign from plant {base.name}",
        arx=zoh_arx(sp.num, sp.den, base.sample_time),
        delay_steps=base.delay_steps,
    )


def feedforward_spec(desc: Any, model: ControllerModel) -> dict[str, Any]:
    """The ``feedforward`` mapping (``control.make_feedforward``) that inverts ``desc``.

    The physics Bouc-Wen acts on actuator volts (amplifier gain g x command); in command volts
    the same loop has alpha, g beta, g gamma.  Creep: the slow terms of :func:`split_plant`.
    """
    from piezo_ros.physics import BoucWen

    _single_input(desc)
    g = float(desc.amplifier.gain)
    h = desc.hysteresis
    if h is not None and not isinstance(h, BoucWen):
        msg = (
            f"plant {desc.name!r}: hysteresis {type(h).__name__} has no inverse here "
            "(Bouc-Wen only); fit one with piezo-ident hysteresis"
        )
        raise ConfigError(msg)
    spec: dict[str, Any] = {
        "type": "bouc_wen",
        "alpha": float(h.alpha) if h is not None else 0.0,
        "beta": float(h.beta) * g if h is not None else 1.0,
        "gamma": float(h.gamma) * g if h is not None else 0.0,
        "gain": float(model.dc_gain),
        "dynamic": True,
    }
    sp = split_plant(desc)
    if sp.creep_gains:
        spec["creep"] = {
            "gains": list(sp.creep_gains),
            "time_constants": list(sp.creep_time_constants),
        }
    return spec


def design_parameters(
    desc: Any,
    kind: ControllerKind | str = ControllerKind.PID,
    params: Mapping[str, Any] | None = None,
    model: ControllerModel | None = None,
) -> dict[str, Any]:
    """The parameter mapping of ``kind`` for ``desc``: ``params`` + the feed-forward it needs."""
    kind = ControllerKind.parse(kind)
    out = dict(params or {})
    if kind in FEEDFORWARD_KINDS and "feedforward" not in out:
        out["feedforward"] = feedforward_spec(desc, model or controller_model_for(desc))
    if kind is ControllerKind.PID:
        from piezo_ros.control.factory import default_params

        out = {**default_params(kind, model or controller_model_for(desc)), **out}
    return out


def design_controller(
    desc: Any,
    kind: ControllerKind | str = ControllerKind.PID,
    params: Mapping[str, Any] | None = None,
    latency_steps: int = 0,
) -> tuple[ControllerBase, ControllerModel, dict[str, Any]]:
    """(controller, its model, its parameters) designed on plant ``desc``."""
    model = controller_model_for(desc)
    if latency_steps:
        model = model.replace(latency_steps=int(latency_steps))
    p = design_parameters(desc, kind, params, model)
    return make_controller(kind, model, p), model, p
