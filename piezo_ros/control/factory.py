"""Build controllers by kind from a ControllerModel and a parameter mapping; switch bumplessly."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from piezo_ros.control._base import Controller, ControllerBase, ControllerKind, params_from_mapping
from piezo_ros.control.adsmgic import ADSMGIC, ADSMGICParams
from piezo_ros.control.delay import compensate
from piezo_ros.control.feedforward import (
    FeedforwardFeedback,
    FeedforwardOnly,
    FFParams,
    make_feedforward,
)
from piezo_ros.control.iodsmc import (
    DSMCParams,
    DSMPCParams,
    InputOutputSMC,
    IODSMCParams,
    euler_arx,
)
from piezo_ros.control.model import ControllerModel, zoh_arx
from piezo_ros.control.mracpe import MRACPE, MRACPEParams
from piezo_ros.control.observer_smc import (
    MPDTSMCParams,
    MPOIDSMCParams,
    OutputIntegralSMC,
    StateSMC,
)
from piezo_ros.control.pid import IncrementalPID, PIDParams

__all__ = ["PARAMS_CLASSES", "default_params", "make_controller", "switch_controller"]

# Ch. 11 force loop, Table 11.2: K_P = 0.0010, K_I = 0.0030, K_D = 0.0006 V/mN -> V/N.
FORCE_PID_BOOK = {"kp": 1.0, "ki": 3.0, "kd": 0.6}

PARAMS_CLASSES: dict[ControllerKind, type] = {
    ControllerKind.PID: PIDParams,
    ControllerKind.FORCE_PID: PIDParams,
    ControllerKind.DSMC: DSMCParams,
    ControllerKind.IODSMC: IODSMCParams,
    ControllerKind.DSMPC: DSMPCParams,
    ControllerKind.MPOIDSMC: MPOIDSMCParams,
    ControllerKind.MPDTSMC: MPDTSMCParams,
    ControllerKind.FF: FFParams,
    ControllerKind.MRACPE: MRACPEParams,
    ControllerKind.ADSMGIC: ADSMGICParams,
}


def _arx_for(model: ControllerModel, which: str) -> tuple[np.ndarray, np.ndarray]:
    if which == "arx":
        return model.alpha, np.asarray(model.arx_b, dtype=float)
    num, den = model.second_order()
    if which == "zoh":
        a, b = zoh_arx(num, den, model.sample_time)
        return -np.asarray(a), np.asarray(b)
    return euler_arx(num, den, model.sample_time)


def default_params(kind: ControllerKind | str, model: ControllerModel) -> dict[str, Any]:
    """Gains used when none are given.

    PID: a pure incremental integrator u_k = u_{k-1} + K_I e_k with loop gain K_I K_dc =
    min(0.2, 0.5 sigma T) (sigma the smallest modal decay rate), which keeps the lightly damped
    resonance's loop gain below 1/2.  FORCE_PID: the book's Table 11.2 gains.  ADSMGIC: the
    arm dynamics (gain, natural frequency, damping) of the model's G(s).  Others: the
    parameter class defaults (book values where the book gives them).
    """
    kind = ControllerKind.parse(kind)
    if kind is ControllerKind.FORCE_PID:
        return dict(FORCE_PID_BOOK)
    if kind is ControllerKind.ADSMGIC:
        # the arm's voltage -> position dynamics (10.43) are the controller model's
        _num, den = model.second_order()
        wn2 = float(den[2]) / float(den[0])
        wn = float(np.sqrt(wn2))
        return {
            "gain": model.dc_gain,
            "natural_frequency": wn / (2.0 * np.pi),
            "damping_ratio": float(den[1]) / float(den[0]) / (2.0 * wn),
        }
    if kind is ControllerKind.PID:
        poles = np.roots(np.asarray(model.den, dtype=float))
        sigma = float(np.min(np.abs(poles.real))) if poles.size else 1.0 / model.sample_time
        kappa = min(0.2, 0.5 * sigma * model.sample_time)
        return {"kp": 0.0, "ki": kappa / model.dc_gain, "kd": 0.0}
    return {}


def make_controller(
    kind: ControllerKind | str,
    model: ControllerModel,
    params: Mapping[str, Any] | Any | None = None,
) -> ControllerBase:
    """A controller of ``kind`` on ``model``; ``params`` is a mapping or the params dataclass.

    FORCE_PID uses force gains [V/N]; its ``model`` supplies only the command limits.
    A ``feedforward`` entry (a mapping for :func:`make_feedforward` or a feed-forward object)
    adds a hysteresis feed-forward in parallel to any law (u = u_ff + u_fb); algorithm ``ff``
    runs the feed-forward alone (without a ``feedforward`` entry: the inverse of the nominal
    linear model).
    """
    kind = ControllerKind.parse(kind)
    cls = PARAMS_CLASSES[kind]
    ff_spec: Any = None
    if isinstance(params, Mapping) and "feedforward" in params:
        params = dict(params)
        ff_spec = params.pop("feedforward")
    if kind is ControllerKind.FF and ff_spec is None:
        # no hysteresis model: the inverse of the nominal linear model (3.4) with h = 0
        ff_spec = {
            "type": "bouc_wen",
            "alpha": 0.0,
            "beta": 1.0,
            "gamma": 0.0,
            "gain": model.dc_gain,
            "dynamic": True,
        }
    if isinstance(params, cls):
        p: Any = params
    else:
        if kind in (ControllerKind.PID, ControllerKind.FORCE_PID, ControllerKind.ADSMGIC):
            params = {**default_params(kind, model), **dict(params or {})}
        p = params_from_mapping(cls, params, source=f"{kind.value} parameters")
    inner: ControllerBase
    if kind is ControllerKind.FF:
        inner = FeedforwardOnly(
            make_feedforward(ff_spec, model), p, model.sample_time, model.u_min, model.u_max
        )
    else:
        inner = _build(kind, model, p)
        if ff_spec is not None:
            inner = FeedforwardFeedback(inner, make_feedforward(ff_spec, model))
    if kind is ControllerKind.FORCE_PID:
        return inner
    # outermost: delay_steps + latency_steps (Smith / filtered predictor); a feed-forward inside
    # it also gets the set-points that many samples ahead
    return compensate(inner, model)


def _build(kind: ControllerKind, model: ControllerModel, p: Any) -> ControllerBase:
    lo, hi = model.u_min, model.u_max
    if kind in (ControllerKind.PID, ControllerKind.FORCE_PID):
        return IncrementalPID(p, lo, hi, kind=kind)
    if kind is ControllerKind.ADSMGIC:
        return ADSMGIC(p, model.sample_time, lo, hi)
    if kind is ControllerKind.MRACPE:
        num, den = model.second_order()
        lead = float(den[0])
        return MRACPE(p, den[1] / lead, den[2] / lead, num[-1] / lead, model.sample_time, lo, hi)
    if kind is ControllerKind.DSMC:
        alpha, b = _arx_for(model, p.model)
        return InputOutputSMC(
            kind,
            alpha,
            b,
            sliding="pi",
            gains=(p.lambda_p, p.lambda_i),
            ks=p.ks,
            eps=p.eps,
            reaching=p.reaching,
            u_min=lo,
            u_max=hi,
        )
    if kind is ControllerKind.IODSMC:
        alpha, b = _arx_for(model, p.model)
        return InputOutputSMC(
            kind,
            alpha,
            b,
            sliding="pid",
            gains=(p.kp, p.ki, p.kd),
            ks=p.ks,
            eps=p.eps,
            reaching=p.reaching,
            u_min=lo,
            u_max=hi,
        )
    if kind is ControllerKind.DSMPC:
        alpha, b = _arx_for(model, p.model)
        return InputOutputSMC(
            kind,
            alpha,
            b,
            sliding="pid",
            gains=(p.kp, p.ki, p.kd),
            ks=p.ks,
            eps=p.eps,
            reaching="delta_s_zero",
            u_min=lo,
            u_max=hi,
            horizon=p.horizon,
            weight=p.weight,
        )
    if kind is ControllerKind.MPOIDSMC:
        second = len(model.den) == 3 and len(model.num) == 1
        use_arx = p.model == "arx" or (p.model == "auto" and not second)
        if use_arx:
            # (5.9)-(5.16), (5.37) on the exact input-output state: PI surface, Delta s = 0,
            # predictive first move with beta = Omega b_1 (= Omega C B).
            return InputOutputSMC(
                kind,
                model.alpha,
                model.arx_b,
                sliding="pi",
                gains=(p.g, p.k_i),
                ks=0.0,
                eps=1.0,
                reaching="delta_s_zero",
                u_min=lo,
                u_max=hi,
                horizon=p.horizon if p.predictive else 0,
                weight=p.weight,
            )
    a, b, c = model.second_order_state_space()
    if kind is ControllerKind.MPDTSMC:
        return StateSMC(p, a, b, c, model.sample_time, lo, hi)
    return OutputIntegralSMC(p, a, b, c, model.sample_time, lo, hi)


def switch_controller(
    old: Controller | None, new: ControllerBase, y: float, u_last: float | None = None
) -> ControllerBase:
    """Hand over to ``new`` at measurement ``y``: it starts from the last applied command.

    Every law is incremental in the applied command, so seeding the new controller's histories
    with (y, u_last) gives no jump in the command (only the one-step correction of the error).
    """
    u0 = u_last if u_last is not None else (old.u_last if old is not None else 0.0)
    new.reset(y, u0)
    return new
