"""The identification experiment for a stage under its own controller (pure: no rclpy).

Why: a recording of a lab's slow tracking task cannot identify the stage (closed loop, no
content near the resonance; :mod:`piezo_ros.ident.trust`).  The experiment that can: the
controller tracks a multisine reference (:func:`~piezo_ros.ident.trust.suggest_multisine`,
the design the refusals print) from a prior model's resonance, the command, the output and
the reference are recorded, and the reference is the instrument.  This module holds the
design and where the three signals are in a stage graph's bag (one place: the graph's message
layout changes here only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from piezo_ros._typing import Float1D
from piezo_ros.control.model import ControllerModel, zoh_arx
from piezo_ros.errors import IdentificationError
from piezo_ros.ident.arx import simulate_arx
from piezo_ros.ident.hysteresis import BoucWenFit, fit_bouc_wen
from piezo_ros.ident.second_order import SecondOrderFit
from piezo_ros.ident.trust import suggest_multisine

__all__ = [
    "DEFAULT_NAMESPACE",
    "Experiment",
    "LinearPart",
    "StageSelectors",
    "design_experiment",
    "linear_part",
    "stage_selectors",
]

DEFAULT_NAMESPACE = "stage"
# the Bouc-Wen fit must leave at most this share of the linear model's output error (RMS) to
# count as hysteresis: 0.7 = half its error variance explained.  On ch4_stage (alpha 0.34)
# it leaves 3.5 nm of 60 nm (the sensor noise); on a linear stage both leave the noise
HYSTERESIS_GAIN = 0.7
# a Bouc-Wen fit that leaves more than this share of the response's RMS unexplained does not
# hold (ch4_stage's: 0.2 %; a modified-PI loop with dead zones and creep: 10 %); then the
# linear part lies somewhere between the BLA's gain and the fit's D, and no gain is claimed
BOUC_WEN_HOLDS = 0.02
# share of the stage's linear range (K x command range) the multisine's span takes: the
# reference's peaks (about 2x its RMS of span / 4) stay inside the range with margin
SPAN_SHARE = 0.4


@dataclass(frozen=True, slots=True)
class StageSelectors:
    """Bag selectors of the command [V], the measured position [m] and the reference [m]."""

    command: str
    position: str
    reference: str

    @property
    def topics(self) -> tuple[str, ...]:
        """The topics the three selectors read (what a recorder must record)."""
        return tuple(s.split(".", 1)[0] for s in (self.command, self.position, self.reference))


def stage_selectors(namespace: str = DEFAULT_NAMESPACE) -> StageSelectors:
    """Where command, position and reference are in a bag of the stage graph in ``namespace``
    (CONTRACTS.md: Command.data, JointState.position[0] of joint_states and of reference)."""
    ns = "/" + namespace.strip("/")
    return StageSelectors(
        command=f"{ns}/command.data",
        position=f"{ns}/joint_states.position[0]",
        reference=f"{ns}/reference.position[0]",
    )


@dataclass(frozen=True, slots=True)
class Experiment:
    """A multisine reference for the reference node and the prior it was designed on."""

    kind: str
    amplitudes: tuple[float, ...]  # [m]
    frequencies: tuple[float, ...]  # [Hz]
    prior_gain: float  # [m/V]
    prior_fn_hz: float
    span: float  # [m]
    offset: float  # [m]

    @property
    def params(self) -> dict[str, object]:
        """The reference node's ``params`` mapping (multisine generator, SI)."""
        return {
            "amplitudes": list(self.amplitudes),
            "frequencies": list(self.frequencies),
            "offset": self.offset,
        }


def design_experiment(
    prior: ControllerModel,
    *,
    span: float | None = None,
    offset: float | None = None,
    resonance_hz: float | None = None,
) -> Experiment:
    """The multisine reference for a stage whose prior model is ``prior``.

    Lines to 2 fn plus eight around fn of the prior (or ``resonance_hz``), as the refusals
    suggest.  Default span: ``SPAN_SHARE`` of the stage's linear range K (u_max - u_min);
    default offset: the middle of that range (the reference swings about mid-stroke).
    """
    k = float(prior.dc_gain)
    _, den = prior.second_order()
    fn = (
        float(resonance_hz)
        if resonance_hz is not None
        else math.sqrt(den[2] / den[0]) / (2.0 * math.pi)
    )
    if not (fn > 0.0 and math.isfinite(fn)):
        msg = f"experiment: resonance {fn!r} Hz must be > 0"
        raise IdentificationError(msg)
    u_lo, u_hi = float(prior.u_min), float(prior.u_max)
    stroke = abs(k) * (u_hi - u_lo)
    sp = SPAN_SHARE * stroke if span is None else float(span)
    off = 0.5 * k * (u_lo + u_hi) if offset is None else float(offset)
    if not sp > 0.0:
        msg = f"experiment: span {sp!r} m must be > 0"
        raise IdentificationError(msg)
    ms = suggest_multisine(2.0 * fn, sp, off, prior.sample_time, fn)
    params = cast("dict[str, Any]", ms["params"])
    return Experiment(
        kind=str(ms["kind"]),
        amplitudes=tuple(float(a) for a in params["amplitudes"]),
        frequencies=tuple(float(f) for f in params["frequencies"]),
        prior_gain=k,
        prior_fn_hz=fn,
        span=sp,
        offset=float(params["offset"]),
    )


@dataclass(frozen=True, slots=True)
class LinearPart:
    """The linear part behind a stage's best linear approximation (BLA), from a record that
    starts at rest.

    Why: a piezo's hysteresis makes the gain the FRF sees (the BLA's) smaller than the linear
    part's: with Bouc-Wen alpha, (1 - alpha) K at the start of a branch.  The controllers'
    models (ch. 4-5, the nominal plant's first mode) use the linear part and treat hysteresis
    as a disturbance or invert it.  With the dynamics (a1, a0) of the FRF fit fixed, a
    Bouc-Wen output-error fit (2.1)-(2.3) on the whole record gives D, the linear part's gain.
    """

    gain: float  # [m/V] the linear part's DC gain (the BLA's when no hysteresis is found)
    bla_gain: float  # [m/V] the FRF fit's (best linear approximation)
    rmse_linear: float  # [m] output error of the linear model with its best gain
    bouc_wen: BoucWenFit
    hysteresis: bool  # the Bouc-Wen fit explains what the linear model cannot
    response_rms: float = math.inf  # [m] RMS of the response about its mean

    @property
    def determined(self) -> bool:
        """False when hysteresis is found but the Bouc-Wen form leaves more than
        ``BOUC_WEN_HOLDS`` of the response: the linear part's gain is then not known."""
        return not self.hysteresis or self.bouc_wen.rmse <= BOUC_WEN_HOLDS * self.response_rms

    def refusal(self) -> str:
        """Why no gain is claimed (for an undetermined linear part)."""
        share = 100 * self.bouc_wen.rmse / self.response_rms
        return (
            f"hysteresis not of the Bouc-Wen form: the Bouc-Wen fit leaves "
            f"{self.bouc_wen.rmse * 1e9:.3g} nm ({share:.1f} % of the response; the linear model "
            f"{self.rmse_linear * 1e9:.3g} nm), so the linear part's gain lies somewhere between "
            f"the FRF's {self.bla_gain * 1e6:.4g} um/V (best linear approximation at this "
            f"amplitude) and {self.bouc_wen.gain * 1e6:.4g} um/V; fit the hysteresis with "
            "piezo-ident hysteresis (e.g. --model modified_pi) on an open-loop recording"
        )

    def summary(self) -> str:
        """One line in lab units."""
        bw = self.bouc_wen
        h = bw.hysteresis
        fit = (
            f"Bouc-Wen alpha {h.alpha:.3g}, beta {h.beta:.3g} 1/V, gamma {h.gamma:.3g} 1/V "
            f"(command volts), output error {bw.rmse * 1e9:.3g} nm vs "
            f"{self.rmse_linear * 1e9:.3g} nm linear"
        )
        if not self.hysteresis:
            return f"linear part: no hysteresis found ({fit}); K = the FRF fit's"
        return (
            f"linear part: K = {self.gain * 1e6:.4g} um/V (the FRF's {self.bla_gain * 1e6:.4g} "
            f"um/V is the best linear approximation under hysteresis: {fit})"
        )

    def apply(self, so: SecondOrderFit) -> SecondOrderFit:
        """``so`` with the linear part's gain (same poles)."""
        scale = self.gain / so.gain
        return SecondOrderFit(
            gain=self.gain,
            natural_frequency_hz=so.natural_frequency_hz,
            damping=so.damping,
            num=tuple(float(v) * scale for v in so.num),
            den=so.den,
            band_hz=so.band_hz,
            fit_error=so.fit_error,
        )


def linear_part(
    u: Float1D, y: Float1D, dt: float, so: SecondOrderFit, delay: int = 0
) -> LinearPart:
    """The linear part's gain from (u, y) recorded from rest with the FRF fit ``so``'s poles.

    The linear model (``so``'s dynamics, least-squares gain) and a Bouc-Wen model with the same
    dynamics are both simulated from rest on the applied command (output error: unbiased under
    feedback, the command being the input the stage received); the Bouc-Wen D counts when it
    leaves at most ``HYSTERESIS_GAIN`` of the linear model's error.
    """
    ua = np.asarray(u, dtype=float)
    ya = np.asarray(y, dtype=float)
    if delay:
        ua, ya = ua[:-delay], ya[delay:]
    den = np.asarray(so.den, dtype=float) / float(so.den[0])
    a1, a0 = float(den[1]), float(den[2])
    unit = simulate_arx(*zoh_arx((a0,), (1.0, a1, a0), dt), ua)  # unit gain, same poles
    k_lin = float(unit @ ya) / float(unit @ unit)
    rmse_lin = float(np.sqrt(np.mean((k_lin * unit - ya) ** 2)))
    bw = fit_bouc_wen(ua, ya, dt, a1, a0)
    found = bw.hysteresis.alpha > 0.0 and bw.rmse <= HYSTERESIS_GAIN * rmse_lin
    return LinearPart(
        gain=bw.gain if found else so.gain,
        bla_gain=so.gain,
        rmse_linear=rmse_lin,
        bouc_wen=bw,
        hysteresis=found,
        response_rms=float(np.std(ya)),
    )
