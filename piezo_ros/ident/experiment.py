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

from piezo_ros.control.model import ControllerModel
from piezo_ros.errors import IdentificationError
from piezo_ros.ident.trust import suggest_multisine

__all__ = [
    "DEFAULT_NAMESPACE",
    "Experiment",
    "StageSelectors",
    "design_experiment",
    "stage_selectors",
]

DEFAULT_NAMESPACE = "stage"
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
