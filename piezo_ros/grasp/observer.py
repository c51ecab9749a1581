"""Gripping-force observer: force sensor fused with a model-based estimate, with sensor fault
detection.

The model-based estimate is the observer of Xu & Tan (2016), eq. (10.42):

    F(t) = (d_p/s_p) [u(t) - u(t-T)] - (1/s_p) G^-1 [x(t) - x1(t)]

where x is the measured tip position (under voltage *and* force), x1 the position a free-motion
model predicts for the same voltage, G the unity-DC voltage->position dynamics and 1/s_p the tip
stiffness.  Hysteresis and drift that the linear model misses appear as a slowly varying bias of
x - x1; like the lumped-disturbance estimate of ch. 9/11 ((9.7), (11.5)) this bias is learned while
out of contact (the true force is zero there) and frozen in contact.

The sensor reading and the model estimate are combined as a variance-weighted mean; a sensor that is
absent, NaN, stuck, drifting against the model, or producing outliers is flagged and left out, so
the estimate falls back to the model instead of passing a bad reading on.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from piezo_ros.grasp._types import SensorFault
from piezo_ros.validation import dataclass_from_mapping as from_mapping
from piezo_ros.validation import in_range, positive
from piezo_ros.validation import require as check

if TYPE_CHECKING:
    from collections.abc import Iterable, Mapping

__all__ = [
    "ForceEstimate",
    "ForceObserver",
    "ForceObserverParams",
    "dominant_mode",
    "fuse",
    "small_median",
]


def fuse(sensor: float, sensor_var: float, model: float, model_var: float) -> tuple[float, float]:
    """Variance-weighted mean of two independent estimates -> (estimate, variance).

    The minimum-variance linear combination: weights 1/var, variance 1/(1/var_s + 1/var_m).
    """
    w_s = 1.0 / sensor_var
    w_m = 1.0 / model_var
    var = 1.0 / (w_s + w_m)
    return var * (w_s * sensor + w_m * model), var


def small_median(values: Iterable[float]) -> float:
    """``float(np.median(values))`` of a short window (NaN if any value is NaN).

    The observer takes two medians of at most 8 values per sample: np.median's array set-up
    cost 40 us a call, sorting a list costs well under 1 us.  Even length: the mean of the two
    middle values as np.mean forms it, (a + b) / 2, so the value is np.median's bit for bit;
    only a zero median's sign may differ (which of equal values np.partition picks), and the
    outlier test uses the median inside ``abs(reading - prediction)``, where it cannot matter.
    """
    s = sorted(values)
    n = len(s)
    if n == 0:
        return math.nan
    if any(v != v for v in s):  # NaN: np.median propagates it
        return math.nan
    h = n // 2
    if n % 2:
        return float(s[h])
    return float((s[h - 1] + s[h]) / 2)


@dataclass(frozen=True, slots=True)
class ForceObserverParams:
    """Parameters of :class:`ForceObserver` (SI units).

    model_num, model_den : discrete free-motion model x1 = B(z^-1)/A(z^-1) u [m/V], model_den[0] =
    1.
    tip_stiffness : 1/s_p of (10.42) [N/m].
    natural_frequency, damping_ratio : unity-DC G of (10.42) [rad/s], [-]; 0 = quasi-static G^-1 =
    1.
    piezo_force_gain : d_p/s_p of (10.42) [N/V] (the printed u(t) - u(t-T) term; 0 disables it).
    sensor_std, model_std : 1-sigma errors of the sensor reading and of the model estimate [N].
    contact_force, release_force : contact is detected above / released below these [N] over
      ``contact_samples`` consecutive samples.
    bias_time_constant, bias_lookback : the lumped model bias is learnt out of contact with this
    time
      constant [s]; the estimate uses the bias of ``bias_lookback`` [s] ago (and rolls back to it on
      contact), so a force that begins to rise is not learnt away.
    The fault detectors: stuck (``stuck_samples`` readings within ``stuck_tolerance``), outliers (a
    reading more than ``outlier_sigma`` sensor sigmas from both its model-based and its sensor-based
    prediction is rejected; ``outlier_count`` rejections within ``fault_window`` samples flag the
    sensor, ``outlier_clear_samples`` consecutive accepted readings clear it), drifting (the
    low-passed
    sensor-model residual beyond ``drift_limit`` out of contact or
    ``drift_limit_contact`` in contact), nan.  A fault stays flagged ``fault_hold_samples`` samples
    after its last evidence.
    """

    sample_time: float = 5e-4
    model_num: tuple[float, ...] = (0.0, 13.8e-6)
    model_den: tuple[float, ...] = (1.0, 0.0)
    tip_stiffness: float = 1.0e3
    natural_frequency: float = 0.0
    damping_ratio: float = 0.0
    piezo_force_gain: float = 0.0
    sensor_present: bool = True
    sensor_std: float = 0.5e-3
    model_std: float = 3.0e-3
    contact_force: float = 3.5e-3
    release_force: float = 1.5e-3
    contact_samples: int = 3
    bias_time_constant: float = 0.2
    bias_lookback: float = 0.1
    stuck_samples: int = 40
    stuck_tolerance: float = 1e-12
    outlier_sigma: float = 8.0
    outlier_count: int = 5
    outlier_clear_samples: int = 20
    fault_window: int = 400
    drift_time_constant: float = 0.2
    drift_limit: float = 1.5e-3
    drift_limit_contact: float = 6.0e-3
    fault_hold_samples: int = 400
    source: str = "<ForceObserverParams>"

    def __post_init__(self) -> None:
        src = self.source
        positive(src, "sample_time", self.sample_time)
        check(
            len(self.model_den) >= 1 and self.model_den[0] == 1.0,
            src,
            "model_den",
            self.model_den,
            "must start with 1.0",
        )
        check(len(self.model_num) >= 1, src, "model_num", self.model_num, "must not be empty")
        check(
            all(math.isfinite(v) for v in (*self.model_num, *self.model_den)),
            src,
            "model_num/model_den",
            (self.model_num, self.model_den),
            "must be finite",
        )
        positive(src, "tip_stiffness", self.tip_stiffness)
        in_range(src, "natural_frequency", self.natural_frequency, 0.0, 1e7)
        in_range(src, "damping_ratio", self.damping_ratio, 0.0, 10.0)
        in_range(src, "piezo_force_gain", self.piezo_force_gain, -1e3, 1e3)
        positive(src, "sensor_std", self.sensor_std)
        positive(src, "model_std", self.model_std)
        positive(src, "contact_force", self.contact_force)
        in_range(src, "release_force", self.release_force, 0.0, self.contact_force)
        for key in (
            "contact_samples",
            "stuck_samples",
            "outlier_count",
            "outlier_clear_samples",
            "fault_window",
            "fault_hold_samples",
        ):
            value = getattr(self, key)
            check(isinstance(value, int) and value >= 1, src, key, value, "must be an integer >= 1")
        positive(src, "bias_time_constant", self.bias_time_constant)
        in_range(src, "bias_lookback", self.bias_lookback, 0.0, 10.0)
        in_range(src, "stuck_tolerance", self.stuck_tolerance, 0.0, 1.0)
        positive(src, "outlier_sigma", self.outlier_sigma)
        check(
            self.outlier_count <= self.fault_window,
            src,
            "outlier_count",
            self.outlier_count,
            f"must be <= fault_window ({self.fault_window})",
        )
        positive(src, "drift_time_constant", self.drift_time_constant)
        positive(src, "drift_limit", self.drift_limit)
        positive(src, "drift_limit_contact", self.drift_limit_contact)

    @classmethod
    def from_mapping(
        cls, data: Mapping[str, Any], source: str = "<mapping>"
    ) -> ForceObserverParams:
        """Build from a YAML mapping, rejecting unknown keys (errors name the file and key)."""
        return from_mapping(cls, data, source)

    @classmethod
    def from_continuous(
        cls, num: npt.ArrayLike, den: npt.ArrayLike, sample_time: float, **kwargs: Any
    ) -> ForceObserverParams:
        """Free-motion model from a continuous transfer function [m/V], ZOH-discretised at
        sample_time.

        ``natural_frequency``/``damping_ratio`` of G are taken from the slowest complex pole pair
        when
        not given (they are only used when the G^-1 derivative terms are wanted).
        """
        from scipy.signal import cont2discrete

        numd, dend, _ = cont2discrete(
            (np.atleast_1d(np.asarray(num, float)), np.asarray(den, float)),
            sample_time,
            method="zoh",
        )
        numd = np.atleast_1d(np.squeeze(numd)) / dend[0]
        dend = np.asarray(dend, float) / dend[0]
        numd = (
            np.concatenate([np.zeros(len(dend) - len(numd)), numd])
            if len(numd) < len(dend)
            else numd
        )
        return cls(
            sample_time=sample_time,
            model_num=tuple(float(v) for v in numd),
            model_den=tuple(float(v) for v in dend),
            **kwargs,
        )

    @classmethod
    def from_plant(
        cls, desc: Any, *, inverse_dynamics: bool = True, **kwargs: Any
    ) -> ForceObserverParams:
        """Free-motion model, tip stiffness and sensor noise from a physics ``PlantDescription``.

        ``inverse_dynamics`` takes G of (10.42) from the slowest pole pair of the plant's linear
        part, so
        the estimate follows fast contact transients (bounces) that the quasi-static form misses.
        """
        from piezo_ros.physics import linear_model

        num, den = linear_model(desc)
        kw: dict[str, Any] = {}
        if inverse_dynamics:
            kw["natural_frequency"], kw["damping_ratio"] = dominant_mode(den)
        sensor = getattr(desc, "force_sensor", None)
        if sensor is not None and getattr(sensor, "noise_std", 0.0) > 0:
            kw["sensor_std"] = float(sensor.noise_std)
        if sensor is None:
            kw["sensor_present"] = False
        stiffness = _tip_stiffness(desc)
        if stiffness is not None:
            kw["tip_stiffness"] = stiffness
        kw.update(kwargs)
        return cls.from_continuous(num, den, float(desc.sample_time), **kw)


def dominant_mode(den: npt.ArrayLike) -> tuple[float, float]:
    """(natural frequency [rad/s], damping ratio) of the slowest complex pole pair of a continuous
    denominator; (0, 0) = quasi-static G^-1 = 1 when all poles are real."""
    poles = np.roots(np.asarray(den, float))
    pairs = [p for p in poles if p.imag > 0]
    if not pairs:
        return 0.0, 0.0
    p = min(pairs, key=abs)
    wn = float(abs(p))
    return wn, float(-p.real / wn)


def _tip_stiffness(desc: Any) -> float | None:
    """The tip stiffness a plant description carries, if any (1/s_p of (10.42))."""
    for owner in (getattr(desc, "contact", None), getattr(desc, "dynamics", None), desc):
        for name in ("tip_stiffness", "arm_stiffness", "tip_stiffness_n_per_m"):
            value = getattr(owner, name, None)
            if isinstance(value, (int, float)) and value > 0:
                return float(value)
    return None


@dataclass(frozen=True, slots=True)
class ForceEstimate:
    """One observer output (fields as in piezo_msgs/ForceEstimate)."""

    force: float  # fused estimate [N]
    variance: float  # [N^2]
    model_force: float  # model-based estimate (10.42), bias-corrected [N]
    sensor_force: float  # raw sensor reading [N] (NaN when absent)
    contact: bool
    sensor_ok: bool  # the reading was trusted and fused this sample
    sensor_fault: SensorFault
    rejected: bool  # this reading was rejected as an outlier


class ForceObserver:
    """Per-sample force observer; ``update`` once per sample with position, last command and sensor.

    >>> obs = ForceObserver(ForceObserverParams(model_num=(0.0, 1e-5), model_den=(1.0, 0.0)))
    >>> est = obs.update(position=0.0, command=0.0, sensor_force=0.0)
    >>> est.contact, est.sensor_fault.value
    (False, '')
    """

    def __init__(self, params: ForceObserverParams) -> None:
        self.params = params
        self._set_model(params)
        self.reset()

    def _set_model(self, params: ForceObserverParams) -> None:
        """The free-motion model's coefficients, as arrays and as tuples of Python floats for
        the per-sample recursion (numpy scalars there made every later step of ``update`` a
        numpy scalar operation too: 4.9 -> 4.0 us per update, the same values bit for bit)."""
        self._b = np.asarray(params.model_num, float)
        self._a = np.asarray(params.model_den, float)
        self._b_terms = tuple(float(x) for x in self._b)
        self._a_terms = tuple(float(x) for x in self._a)

    # -- state
    # ---------------------------------------------------------------------------------------
    def reset(self, command: float = 0.0, position: float | None = None) -> None:
        """Start from rest at ``command`` (free model at its steady state) and forget all
        history."""
        p = self.params
        n = max(len(self._b), len(self._a))
        dc = float(self._b.sum() / self._a.sum()) if abs(self._a.sum()) > 1e-300 else 0.0
        self._u = deque([command] * n, maxlen=n)  # u[0] = u_{k-1}, u[1] = u_{k-2}, ...
        self._x1 = deque([dc * command] * n, maxlen=n)  # x1[0] = x1_{k-1}, ...
        self._y = deque([0.0, 0.0], maxlen=2)  # (x1 - x) history for G^-1
        self._bias: float | None = None
        self._last_raw: float | None = None
        # bias values of the last bias_lookback seconds: on contact the bias rolls back to the
        # value it had
        # before the force began to rise (it would otherwise have learnt part of the rising force)
        self._bias_hist: deque[float] = deque(maxlen=max(1, round(p.bias_lookback / p.sample_time)))
        self._alpha_bias = min(1.0, p.sample_time / p.bias_time_constant)
        self._alpha_drift = min(1.0, p.sample_time / p.drift_time_constant)
        self._contact = False
        self._contact_count = 0
        self._release_count = 0
        self._last_reading: float | None = None
        self._stuck_count = 0
        self._anchor: float | None = None  # last accepted reading (outlier predictor)
        self._anchor_model = 0.0  # the model estimate at that sample
        self._diffs: deque[float] = deque(maxlen=8)  # recent changes of the sensor-model residual
        self._sdiffs: deque[float] = deque(maxlen=8)  # recent changes of the reading
        self._consecutive_rejects = 0
        self._accepted_run = 0
        self._reject_times: deque[int] = deque()
        self._residual = 0.0
        self._residual_init = False
        self._fault = SensorFault.NONE if p.sensor_present else SensorFault.ABSENT
        self._fault_until = -1
        self._k = 0
        self._first_position = position

    def set_params(self, params: ForceObserverParams) -> None:
        """Swap in new thresholds keeping the state (a changed model or sensor presence resets)."""
        old = self.params
        self.params = params
        self._alpha_bias = min(1.0, params.sample_time / params.bias_time_constant)
        self._alpha_drift = min(1.0, params.sample_time / params.drift_time_constant)
        n_hist = max(1, round(params.bias_lookback / params.sample_time))
        if n_hist != self._bias_hist.maxlen:
            self._bias_hist = deque(self._bias_hist, maxlen=n_hist)
        if (old.model_num, old.model_den, old.sample_time, old.sensor_present) != (
            params.model_num,
            params.model_den,
            params.sample_time,
            params.sensor_present,
        ):
            self._set_model(params)
            self.reset(command=self._u[0])

    @property
    def contact(self) -> bool:
        return self._contact

    @property
    def sensor_fault(self) -> SensorFault:
        return self._fault

    # -- one sample
    # ------------------------------------------------------------------------------------
    def free_position(self, command: float) -> float:
        """x1_k of the free-motion model after ``command`` (u_{k-1}) acted; advances the model."""
        self._u.appendleft(float(command))
        b, a = self._b_terms, self._a_terms
        acc = 0.0
        # x1_k = sum_{i>=1} b_i u_{k-i} - sum_{i>=1} a_i x1_{k-i}; b_0 u_k is not yet known
        # (strictly proper ZOH).
        for i in range(1, len(b)):
            acc += b[i] * self._u[i - 1]
        for i in range(1, len(a)):
            acc -= a[i] * self._x1[i - 1]
        self._x1.appendleft(acc)
        return acc

    def update(
        self, position: float, command: float, sensor_force: float | None = None
    ) -> ForceEstimate:
        """Advance one sample.

        position : measured tip position x_k [m]; command : the command u_{k-1} that acted over the
        last
        sample interval [V]; sensor_force : force-sensor reading [N]; None = no sensor reading at
        all
        (fault ``absent``), NaN = a non-finite reading (fault ``nan``).
        """
        p = self.params
        k = self._k
        self._k += 1
        u_prev = self._u[0]
        x1 = self.free_position(command)
        if not math.isfinite(position):
            position = self._first_position if self._first_position is not None else x1
        y = x1 - position
        raw = p.tip_stiffness * y  # (10.42), quasi-static part
        if p.natural_frequency > 0:  # (10.42): G^-1 by backward differences
            w, T = p.natural_frequency, p.sample_time
            dy = (y - self._y[0]) / T
            ddy = (y - 2 * self._y[0] + self._y[1]) / (T * T)
            raw += p.tip_stiffness * (2 * p.damping_ratio / w * dy + ddy / (w * w))
        raw += p.piezo_force_gain * (command - u_prev)  # (10.42): (d_p/s_p)[u(t) - u(t-T)]
        self._y.appendleft(y)
        self._last_raw = raw
        if self._bias is None:
            self._bias = raw
        if not self._contact:  # learn the lumped bias out of contact
            self._bias_hist.append(self._bias)
            self._bias += self._alpha_bias * (raw - self._bias)
            # the estimate uses the bias of bias_lookback ago, so a force that starts to rise is not
            # learnt away before contact is declared (and the drift check does not mistake it for
            # drift)
            model = raw - self._bias_hist[0]
        else:
            model = raw - self._bias

        reading = float("nan") if sensor_force is None else float(sensor_force)
        if (
            sensor_force is None and p.sensor_present
        ):  # no reading for this sample: model only, and the
            accepted, rejected = False, False  # detectors' state (a flagged fault) is kept
            fault = SensorFault.ABSENT
        else:
            accepted, rejected = self._screen(k, reading, model)
            fault = self._fault
        if accepted:
            force, var = fuse(reading, p.sensor_std**2, model, p.model_std**2)
        else:
            force, var = model, p.model_std**2
        self._update_contact(force)
        return ForceEstimate(
            force=force,
            variance=var,
            model_force=model,
            sensor_force=reading,
            contact=self._contact,
            sensor_ok=accepted,
            sensor_fault=fault,
            rejected=rejected,
        )

    # -- fault detection
    # ---------------------------------------------------------------------------------
    def _raise(self, k: int, fault: SensorFault) -> None:
        self._fault = fault
        self._fault_until = k + self.params.fault_hold_samples

    def _screen(self, k: int, reading: float, model: float) -> tuple[bool, bool]:
        """Run the detectors on one reading -> (fuse it?, rejected as outlier?)."""
        p = self.params
        if not p.sensor_present:
            return False, False
        if not math.isfinite(reading):
            self._raise(k, SensorFault.NOT_FINITE)
            self._last_reading = None
            self._stuck_count = 0
            return False, False
        # stuck: the reading repeats (a live strain gauge always shows its noise)
        if (
            self._last_reading is not None
            and abs(reading - self._last_reading) <= p.stuck_tolerance
        ):
            self._stuck_count += 1
        else:
            self._stuck_count = 0
        self._last_reading = reading
        if self._stuck_count >= p.stuck_samples:
            self._raise(k, SensorFault.STUCK)
            return False, False
        # outliers: a spike is far from both of two predictions of the reading: (a) the last
        # accepted reading
        # plus the model's change since then (follows fast contact transients through the measured
        # position)
        # and (b) the last accepted reading plus its median recent change (follows the sensor when
        # the model
        # is wrong, e.g. during a fast free-motion transient).  A real transient satisfies one of
        # them.
        rejected = False
        if self._anchor is not None:
            slope = small_median(self._diffs) if self._diffs else 0.0
            by_model = self._anchor + (model - self._anchor_model) + slope
            by_sensor = self._anchor + (small_median(self._sdiffs) if self._sdiffs else 0.0)
            limit = p.outlier_sigma * p.sensor_std
            rejected = abs(reading - by_model) > limit and abs(reading - by_sensor) > limit
        while self._reject_times and self._reject_times[0] <= k - p.fault_window:
            self._reject_times.popleft()
        if rejected:
            self._reject_times.append(k)
            self._consecutive_rejects += 1
            if len(self._reject_times) >= p.outlier_count:
                self._raise(k, SensorFault.OUTLIERS)
            if self._consecutive_rejects >= 3:  # a real level change: re-anchor
                self._anchor, self._anchor_model, self._consecutive_rejects = reading, model, 0
                self._diffs.clear()
                self._sdiffs.clear()
            self._accepted_run = 0
        else:
            self._accepted_run += 1
            # an outlier flag clears once the readings are consistent again (a burst of rejections
            # during
            # a fast contact transient must not leave the estimate on the model for
            # fault_hold_samples)
            if (
                self._fault is SensorFault.OUTLIERS
                and self._accepted_run >= p.outlier_clear_samples
            ):
                self._fault_until = k
            if self._anchor is not None:
                self._diffs.append((reading - model) - (self._anchor - self._anchor_model))
                self._sdiffs.append(reading - self._anchor)
            self._anchor, self._anchor_model = reading, model
            self._consecutive_rejects = 0
            # drifting: the sensor walks away from the model (which reads zero out of contact)
            if not self._residual_init:  # out of contact the expected residual is 0: start there
                self._residual, self._residual_init = 0.0, True
            self._residual += self._alpha_drift * ((reading - model) - self._residual)
            limit = p.drift_limit_contact if self._contact else p.drift_limit
            if abs(self._residual) > limit:
                self._raise(k, SensorFault.DRIFTING)
            elif self._fault is SensorFault.DRIFTING and abs(self._residual) > 0.5 * limit:
                self._fault_until = max(self._fault_until, k + 1)
        if self._fault is not SensorFault.NONE and k >= self._fault_until:
            self._fault = SensorFault.NONE
        return (not rejected) and self._fault is SensorFault.NONE, rejected

    def _update_contact(self, force: float) -> None:
        p = self.params
        if not self._contact:
            self._contact_count = self._contact_count + 1 if force >= p.contact_force else 0
            if self._contact_count >= p.contact_samples:
                self._contact, self._release_count = True, 0
                if self._bias_hist:
                    self._bias = self._bias_hist[0]
                    self._bias_hist.clear()
        else:
            self._release_count = self._release_count + 1 if force < p.release_force else 0
            if self._release_count >= p.contact_samples:
                self._contact, self._contact_count = False, 0
                # released: the model's hysteresis error changed while in contact, so it restarts
                # from the
                # current (small) fused estimate, and the drift residual restarts with it
                if self._last_raw is not None:
                    self._bias = self._last_raw - force
                self._bias_hist.clear()
                self._residual_init = False
