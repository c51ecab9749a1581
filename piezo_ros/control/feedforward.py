"""Hysteresis feed-forward of Xu & Tan (2016) ch. 2-3, alone or beside any feedback law.

Four feed-forward models compute u_ff from the reference only (Fig. 1.8a, parallel structure
u = u_ff + u_fb):

* :class:`BoucWenFF` - inverse Bouc-Wen (2.1)-(2.2) / (3.4): w_d = (y_d'' + a1 y_d' + a0 y_d) /
  (a0 D), then v solves v - h(v) = w_d with h the exact n = 1 update along the step (so the
  forward model applied to the output gives w_d back to rounding).
* :class:`ModifiedPIFF` - analytic inverse MPI (2.11)-(2.18), run sample by sample.
* :class:`LSSVMInverseFF` - inverse LSSVM (Fig. 2.16b): u = f(y_d, y_d') trained on the
  (50 Hz zero-phase filtered) position and its velocity; optionally (``lssvm_play``, not the
  book's) with play-operator states of y_d as further inputs.
* :class:`LSSVMHysteresisFF` - ch. 3 without an inverse: (3.7)
  u_k = (y_d'' + 2 xi wn y_d' + wn^2 y_d - h_k) / d with the LSSVM model of h (3.8)-(3.15).

Reference derivatives are central differences over (r_{k-1}, r_k, r_{k+1}) (the preview
r_next of ``update``).  Each model has ``reset()``, ``peek(r, r_next) -> u_ff`` (no state
change) and ``commit()``, the split that the NaN hold of :class:`ControllerBase` needs.

No-jump rule: :class:`FeedforwardFeedback` hands the difference between the last applied command
and the first u_ff to the feedback law's incremental state (u_fb = u_last - u_ff), so a switch
continues from the last command; :class:`FeedforwardOnly` carries that difference as an offset
that decays with ``blend_time``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import yaml
from scipy import optimize

from piezo_ros.control._base import ControllerBase, ControllerKind, check_positive
from piezo_ros.control.lssvm import LSSVM
from piezo_ros.errors import ConfigError
from piezo_ros.physics.hysteresis import (
    BoucWen,
    ModifiedPI,
    bouc_wen_update,
    dead_zone_superposition,
)

__all__ = [
    "BoucWenFF",
    "FFParams",
    "Feedforward",
    "FeedforwardFeedback",
    "FeedforwardOnly",
    "LSSVMHysteresisFF",
    "LSSVMInverseFF",
    "ModifiedPIFF",
    "make_feedforward",
]


class Feedforward(Protocol):
    """What the controllers need of a feed-forward model."""

    def reset(self) -> None:
        """Back to the model's rest state (reference history cleared)."""
        ...

    def peek(self, r: float, r_next: float) -> float:
        """u_ff for this sample [V] without advancing the state."""
        ...

    def commit(self) -> None:
        """Advance the state to the sample of the last :meth:`peek`."""
        ...


class _RefDerivatives:
    """The reference at the middle of the hold interval of u_k, and its derivatives.

    u_k is held over [t_k, t_k + T) (ZOH), so on average it acts half a sample late; every
    feed-forward therefore targets t_k + T/2: y_d = (r_k + r_{k+1})/2, y_d' = (r_{k+1} - r_k)/T,
    y_d'' = (r_{k+1} - 2 r_k + r_{k-1})/T^2.  The identification pairs u_k with the measured
    position at the same instant (:func:`piezo_ros.ident.hysteresis.midpoints`).
    """

    def __init__(self, dt: float) -> None:
        self.dt = float(dt)
        self.r_prev: float | None = None
        self._pending = 0.0

    def reset(self) -> None:
        self.r_prev = None

    def derivatives(self, r: float, r_next: float) -> tuple[float, float, float]:
        """(y_d, y_d', y_d'') at t_k + T/2."""
        self._pending = r
        dr = (r_next - r) / self.dt
        if self.r_prev is None:  # first sample: no second difference yet
            return 0.5 * (r + r_next), dr, 0.0
        return 0.5 * (r + r_next), dr, (r_next - 2.0 * r + self.r_prev) / (self.dt * self.dt)

    def commit(self) -> None:
        self.r_prev = self._pending


def _bracket_solve(g: Any, lo: float, hi: float) -> float:
    """Root of an increasing g on [lo, hi] (the ends if g does not change sign)."""
    glo, ghi = g(lo), g(hi)
    if glo >= 0.0:
        return lo
    if ghi <= 0.0:
        return hi
    return float(optimize.brentq(g, lo, hi, xtol=1e-13, rtol=4 * np.finfo(float).eps))


class BoucWenFF:
    """Inverse Bouc-Wen feed-forward (2.1)-(2.2), (3.4) in the volts form of physics.BoucWen.

    Forward model: y'' + a1 y' + a0 y = a0 D (v - h), h' = alpha v' - beta |v'| h - gamma v' |h|
    (h in volts, h_book = D h).  ``a1 = a0 = 0`` means a static gain (y = D (v - h)).
    """

    def __init__(
        self, hysteresis: BoucWen, gain: float, dt: float, a1: float = 0.0, a0: float = 0.0
    ) -> None:
        self.hyst = hysteresis
        self.gain = check_positive("feedforward gain", gain)
        self.a1 = float(a1)
        self.a0 = float(a0)
        self._d = _RefDerivatives(dt)
        self._span = 2.0 * hysteresis.bound()
        self.reset()

    def reset(self) -> None:
        self._d.reset()
        self._h = 0.0
        self._v = 0.0
        self._pend = (0.0, 0.0)

    def input_for(self, w: float) -> float:
        """The v with v - h(v) = w from the current state (no state change)."""
        hy, h0, v0 = self.hyst, self._h, self._v

        def g(v: float) -> float:
            return v - bouc_wen_update(h0, v - v0, hy.alpha, hy.beta, hy.gamma) - w

        width = self._span + abs(h0) + 1e-9 * (1.0 + abs(w))
        return _bracket_solve(g, w - width, w + width)

    def peek(self, r: float, r_next: float) -> float:
        rm, dr, ddr = self._d.derivatives(r, r_next)
        w = rm / self.gain
        if self.a0 > 0.0:
            w = (ddr + self.a1 * dr + self.a0 * rm) / (self.a0 * self.gain)  # (3.4)
        v = self.input_for(w)
        hy = self.hyst
        self._pend = (v, bouc_wen_update(self._h, v - self._v, hy.alpha, hy.beta, hy.gamma))
        return v

    def commit(self) -> None:
        self._v, self._h = self._pend
        self._d.commit()


class ModifiedPIFF:
    """Inverse modified PI (2.11): u = PI*[ S*[y_d] ] with (2.12)-(2.18); static (no dynamics).

    ``model`` maps volts to metres (as identified by ident.hysteresis.fit_mpi).
    """

    def __init__(self, model: ModifiedPI) -> None:
        inv = model.inverse()
        self.model = model
        self._r = np.asarray(inv.pi.thresholds, dtype=float)
        self._w = np.asarray(inv.pi.weights, dtype=float)
        self._y0 = np.asarray(inv.pi.states0(), dtype=float)
        self._dz_t = inv.dz_thresholds
        self._dz_w = inv.dz_weights
        self.reset()

    def reset(self) -> None:
        self._plays = self._y0.copy()
        self._pend = self._plays

    def peek(self, r: float, r_next: float) -> float:
        rm = 0.5 * (r + r_next)  # the middle of the hold interval (see _RefDerivatives)
        z = float(dead_zone_superposition(rm, self._dz_t, self._dz_w))  # (2.16)-(2.18)
        plays = np.maximum(z - self._r, np.minimum(z + self._r, self._plays))  # (2.4)
        self._pend = plays
        return float(plays @ self._w)  # (2.11)

    def commit(self) -> None:
        self._plays = self._pend


class LSSVMInverseFF:
    """Inverse LSSVM (Fig. 2.16b): u_ff = f(y_d, y_d') with f trained on (y, y') -> u.

    ``velocity_interval`` [s] is the T of the backward difference (2.41) the model was trained
    with (the spacing of its training samples, 0.02 s in the book): y_d' = (y_d(t) -
    y_d(t - T_v)) / T_v on the mid-interval reference, so the model sees the same quantity it
    learned.  None: the one-sample derivative (r_{k+1} - r_k) / T.

    ``play_thresholds`` [m] (not the book's: type ``lssvm_play``): the inputs also hold
    y_d - P_r[y_d] for each threshold r, P_r the play (2.4) run on y_d from 0.  A memoryless
    f(y_d, y_d') can only blend the branches at a reversal; for 2r after it y_d - P_r[y_d] is
    the distance from the turning point (then +-r), the memory a PI operator keeps.

    ``acceleration`` (not the book's): y_d'' = (y_d(t) - 2 y_d(t - T_v) + y_d(t - 2 T_v)) /
    T_v^2 joins the inputs after the velocity (as ``fit_lssvm_inverse(acceleration=True)``
    trains it): the curvature tells the map how far the path is past its last turning point.
    """

    def __init__(
        self,
        model: LSSVM,
        dt: float,
        velocity_interval: float | None = None,
        play_thresholds: Sequence[float] = (),
        acceleration: bool = False,
    ) -> None:
        self._r = np.asarray([float(v) for v in play_thresholds], dtype=float)
        self._acc = bool(acceleration)
        n_in = 2 + int(self._acc) + self._r.size
        if model.dim != n_in:
            msg = (
                f"inverse LSSVM needs {n_in} inputs (position, velocity"
                f"{', acceleration' if self._acc else ''}"
                f"{', a play state per threshold' if self._r.size else ''}), got {model.dim}"
            )
            raise ConfigError(msg)
        if np.any(self._r <= 0.0) or not np.all(np.isfinite(self._r)):
            msg = f"play_thresholds {list(play_thresholds)!r} must be finite and > 0"
            raise ConfigError(msg)
        self.model = model
        self._d = _RefDerivatives(dt)
        self._lag = 0
        if velocity_interval is not None:
            check_positive("velocity_interval", velocity_interval)
            self._lag = max(1, round(velocity_interval / dt))
        elif self._acc:
            self._lag = 1  # the one-sample differences, as the velocity without an interval
        self._span = self._lag * float(dt)
        self.reset()

    def reset(self) -> None:
        self._d.reset()
        self._past: deque[float] = deque(maxlen=(2 if self._acc else 1) * self._lag)
        self._plays = np.zeros(self._r.size)
        self._pend = (0.0, self._plays)

    def _back(self, n_lags: int, rm: float) -> float:
        """The mid-interval reference ``n_lags`` T_v ago (from rest: the oldest known)."""
        past = self._past
        if not past:
            return rm
        return past[max(0, len(past) - n_lags * self._lag)]

    def peek(self, r: float, r_next: float) -> float:
        rm, dr, ddr = self._d.derivatives(r, r_next)
        if self._lag:  # (2.41) over T_v; from rest the history is the first sample
            y1 = self._back(1, rm)
            dr = (rm - y1) / self._span
            ddr = (dr - (y1 - self._back(2, rm)) / self._span) / self._span
        head = (rm, dr, ddr) if self._acc else (rm, dr)
        if not self._r.size:
            self._pend = (rm, self._plays)
            return self.model.predict_one(head)
        plays = np.maximum(rm - self._r, np.minimum(rm + self._r, self._plays))  # (2.4)
        self._pend = (rm, plays)
        return self.model.predict_one((*head, *(rm - plays)))

    def commit(self) -> None:
        self._d.commit()
        rm, self._plays = self._pend
        if self._lag:
            self._past.append(rm)


@dataclass(frozen=True, slots=True)
class HysteresisRegressor:
    """Orders of the ch. 3 regressor (3.9): u_{k-1..k-m}, h_{k-1..k-l} (model I, causal).

    With the current u_k or the position in the regressor, (3.7) solved for u_k is an identity
    (h is an exact linear function of y_k..y_{k-2} and u_k), so the feed-forward uses the
    voltage and hysteresis lags only; see docs/control.md.
    """

    m: int = 2
    l: int = 2

    def vector(self, u_hist: Sequence[float], h_hist: Sequence[float]) -> list[float]:
        """x_k from the newest-first histories u_{k-1}, u_{k-2}, ... and h_{k-1}, ..."""
        return [*u_hist[: self.m], *h_hist[: self.l]]

    def matrix(self, u: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(X, targets h_k) for k = max(m, l) .. N-1 from a recording."""
        k0 = max(self.m, self.l)
        cols = [u[k0 - i : u.size - i] for i in range(1, self.m + 1)]
        cols += [h[k0 - i : h.size - i] for i in range(1, self.l + 1)]
        return np.column_stack(cols), h[k0:]


class LSSVMHysteresisFF:
    """Ch. 3 feed-forward without an inverse model (3.7), h from the LSSVM (3.8)-(3.15).

    (3.5): y'' + 2 xi wn y' + wn^2 y = d u + h, with wn^2 = a0, 2 xi wn = a1, d = b0 of G(s).
    The model's own u_ff and h-hat histories feed the regressor (a pure feed-forward).
    """

    def __init__(
        self,
        model: LSSVM,
        regressor: HysteresisRegressor,
        a1: float,
        a0: float,
        b0: float,
        dt: float,
        u0: float = 0.0,
    ) -> None:
        if model.dim != regressor.m + regressor.l:
            msg = f"LSSVM has {model.dim} inputs, regressor needs {regressor.m + regressor.l}"
            raise ConfigError(msg)
        self.model = model
        self.reg = regressor
        self.a1, self.a0, self.b0 = float(a1), float(a0), check_positive("b0", b0)
        self.u0 = float(u0)
        self._d = _RefDerivatives(dt)
        self.reset()

    def reset(self) -> None:
        self._d.reset()
        self._u = [self.u0] * self.reg.m
        self._h = [-self.b0 * self.u0] * self.reg.l
        self._pend = (self.u0, 0.0)

    def peek(self, r: float, r_next: float) -> float:
        rm, dr, ddr = self._d.derivatives(r, r_next)
        h = self.model.predict_one(self.reg.vector(self._u, self._h))  # (3.15)
        u = (ddr + self.a1 * dr + self.a0 * rm - h) / self.b0  # (3.7)
        self._pend = (u, h)
        return u

    def commit(self) -> None:
        u, h = self._pend
        self._u = [u, *self._u[:-1]] if self._u else []
        self._h = [h, *self._h[:-1]] if self._h else []
        self._d.commit()


# --------------------------------------------------------------------------- controllers


@dataclass(frozen=True, slots=True)
class FFParams:
    """Feed-forward alone: ``blend_time`` [s] over which a switch-in offset decays (no jump)."""

    blend_time: float = 0.05

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "blend_time", check_positive("blend_time", self.blend_time, allow_zero=True)
        )


class FeedforwardOnly(ControllerBase):
    """u = u_ff + o_k, o decaying from u_last - u_ff at a switch (Fig. 1.8 without C)."""

    kind = ControllerKind.FF

    def __init__(
        self, ff: Feedforward, params: FFParams, dt: float, u_min: float, u_max: float
    ) -> None:
        super().__init__(u_min, u_max)
        self.ff = ff
        self.params = params
        self._decay = math.exp(-dt / params.blend_time) if params.blend_time > 0 else 0.0
        self._offset: float | None = None
        self._pend = 0.0

    def _reseed(self, y: float, u_last: float) -> None:
        self.ff.reset()
        self._offset = None

    def _compute(
        self, r: float, y: float, r_next: float
    ) -> tuple[float, float, float, float, float]:
        uff = self.ff.peek(r, r_next)
        off = self._u_last - uff if self._offset is None else self._offset * self._decay
        self._pend = off
        return uff + off, 0.0, uff, off, 0.0

    def _commit(self, u: float) -> None:
        self.ff.commit()
        self._offset = self._pend


class FeedforwardFeedback(ControllerBase):
    """Parallel FF + FB (Fig. 1.8a, 2.16): u = u_ff + u_fb, u_fb from any incremental law.

    The feedback law keeps its own applied part u_fb = u - u_ff as its u_{k-1}, and shares the
    saturation direction of the total command (anti-windup stays correct).
    """

    def __init__(self, feedback: ControllerBase, ff: Feedforward) -> None:
        super().__init__(feedback.u_min, feedback.u_max)
        span = feedback.u_max - feedback.u_min
        # the inner law must never clip on its own: the total command is limited here
        feedback.u_min -= 2.0 * span
        feedback.u_max += 2.0 * span
        self.fb = feedback
        self.ff = ff
        self.kind = feedback.kind
        self._first = True
        self._uff = 0.0

    def _reseed(self, y: float, u_last: float) -> None:
        self.ff.reset()
        self.fb.reset(y, 0.0)
        self._first = True

    def _compute(
        self, r: float, y: float, r_next: float
    ) -> tuple[float, float, float, float, float]:
        uff = self.ff.peek(r, r_next)
        if self._first:  # no-jump rule: the feedback part takes over the difference
            self.fb._u_last = self._u_last - uff
        u_fb, s, _, sw, d = self.fb._compute(r, y, r_next)
        self._uff = uff
        return uff + u_fb, s, uff, sw, d

    def _commit(self, u: float) -> None:
        self.ff.commit()
        self.fb._sat_dir = self._sat_dir
        u_fb = u - self._uff
        self.fb._commit(u_fb)
        self.fb._u_last = u_fb
        self._first = False


# --------------------------------------------------------------------------- factory


def _second_order(model: Any) -> tuple[float, float, float]:
    """(a1, a0, b0) of the controller model's continuous G(s) = b0 / (s^2 + a1 s + a0)."""
    num, den = model.second_order()
    lead = float(den[0])
    return float(den[1]) / lead, float(den[2]) / lead, float(num[-1]) / lead


def _read_yaml(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        msg = f"feedforward.file {path}: {exc.strerror}"
        raise ConfigError(msg) from None


def _load_lssvm(spec: Mapping[str, Any], base: Path | None) -> LSSVM:
    if "file" in spec:
        path = Path(str(spec["file"]))
        if not path.is_absolute() and base is not None:
            path = base / path
        data = _read_yaml(path)
        return LSSVM.from_mapping(data.get("lssvm", data))
    return LSSVM.from_mapping(spec["lssvm"])


def make_feedforward(spec: Any, model: Any, base: Path | None = None) -> Feedforward:
    """A feed-forward from a model object or a mapping ``{type: ..., ...}``.

    Types: ``bouc_wen`` (alpha, beta, gamma, gain [m/V], optional dynamic: true with the
    model's G(s) or its own ``a1`` [1/s], ``a0`` [1/s^2]),
    ``modified_pi`` (thresholds, weights, dz_thresholds, dz_weights, volts -> metres),
    ``lssvm_inverse``, ``lssvm_play`` and ``lssvm_h`` (``lssvm:`` inline or ``file:``;
    ``lssvm_inverse`` also ``velocity_interval`` [s], ``lssvm_play`` that and
    ``play_thresholds`` [m], ``lssvm_h`` also ``m``, ``l``).  ``{file: path}`` alone reads
    the whole mapping from a YAML written by ``piezo-ident hysteresis``.  ``model`` is the
    ControllerModel.  An optional ``creep`` entry (gains, time_constants) adds the creep
    prediction of ``control.creep``.
    """
    if hasattr(spec, "peek") and hasattr(spec, "commit"):
        return spec
    if isinstance(spec, Mapping) and "creep" in spec:
        # the fast part's inverse, with the predicted creep taken off its target (creep.py)
        from piezo_ros.control.creep import creep_feedforward

        inner = make_feedforward({k: v for k, v in spec.items() if k != "creep"}, model, base)
        return creep_feedforward(spec, inner, float(model.sample_time))
    if isinstance(spec, Mapping) and "type" not in spec and "file" in spec:
        # a YAML written by piezo-ident hysteresis: the whole mapping is in the file
        path = Path(str(spec["file"]))
        if not path.is_absolute() and base is not None:
            path = base / path
        return make_feedforward(_read_yaml(path), model, path.parent)
    if not isinstance(spec, Mapping) or "type" not in spec:
        msg = f"feedforward = {spec!r}: must be a mapping with a 'type' key"
        raise ConfigError(msg)
    kind = str(spec["type"])
    dt = float(model.sample_time)
    try:
        if kind == "bouc_wen":
            bw = BoucWen(float(spec["alpha"]), float(spec["beta"]), float(spec["gamma"]))
            a1 = a0 = 0.0
            if spec.get("dynamic", False):  # identified (a1, a0) if given, else the model's
                a1, a0, _ = _second_order(model)
                a1, a0 = float(spec.get("a1", a1)), float(spec.get("a0", a0))
            return BoucWenFF(bw, float(spec["gain"]), dt, a1, a0)
        if kind == "modified_pi":
            mpi = ModifiedPI(
                **{
                    k: tuple(spec[k])
                    for k in ("thresholds", "weights", "dz_thresholds", "dz_weights")
                }
            )
            return ModifiedPIFF(mpi)
        if kind in ("lssvm_inverse", "lssvm_play"):
            vi = spec.get("velocity_interval")
            plays = [float(v) for v in spec["play_thresholds"]] if kind == "lssvm_play" else []
            if kind == "lssvm_play" and not plays:
                msg = "feedforward lssvm_play: play_thresholds must list at least one [m]"
                raise ConfigError(msg)
            return LSSVMInverseFF(
                _load_lssvm(spec, base),
                dt,
                None if vi is None else float(vi),
                plays,
                bool(spec.get("acceleration", False)),
            )
        if kind == "lssvm_h":
            a1, a0, b0 = _second_order(model)
            reg = HysteresisRegressor(int(spec.get("m", 2)), int(spec.get("l", 2)))
            return LSSVMHysteresisFF(_load_lssvm(spec, base), reg, a1, a0, b0, dt)
    except KeyError as exc:
        msg = f"feedforward {kind}: missing key {exc}"
        raise ConfigError(msg) from None
    msg = (
        f"feedforward.type = {kind!r}; expected one of: bouc_wen, modified_pi, "
        "lssvm_inverse, lssvm_play, lssvm_h"
    )
    raise ConfigError(msg)
