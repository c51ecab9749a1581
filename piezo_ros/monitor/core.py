"""The model-health monitor: a shadow of the nominal plant judged over sliding windows.

Why a shadow and not a fit per window: the nominal plant (the physics core, noise-free) is
stepped with the commands the stage received, sample by sample, so the free-run error
e_k = y_k - y_model_k costs one plant step per sample and holds every unmodelled effect.
A window's error RMS is compared with a noise floor measured from the data
(``piezo_ros.diagnose.noise``: period differences, quiet bands, output differences; never the
model's misfit), with separate on and off thresholds (hysteresis) so a level does not chatter
at a threshold.  When a window leaves OK, the diagnosis candidates are fitted on the data since
the onset (:func:`run_fit`, meant for a worker) and name the effect with its parameters.

Everything is a function of the samples: the same samples give the same windows, levels and
fit requests, whether they come from a live graph or a bag.  No rclpy here.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from piezo_ros.diagnose.noise import estimate_noise
from piezo_ros.errors import ConfigError
from piezo_ros.physics import Plant, PlantDescription

__all__ = [
    "ERROR",
    "LEVEL_NAMES",
    "OK",
    "WARN",
    "FitRequest",
    "FitResult",
    "ModelMonitor",
    "MonitorSettings",
    "WindowResult",
    "run_fit",
]

OK, WARN, ERROR = 0, 1, 2  # the diagnostic_msgs/DiagnosticStatus levels
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}


@dataclass(frozen=True)
class MonitorSettings:
    """Window, thresholds and fit schedule (times in s, thresholds as error RMS / floor).

    A level is entered when ``confirm`` windows in a row exceed its ``*_on`` ratio and left
    when ``confirm`` windows in a row fall below its ``*_off`` ratio (off < on: hysteresis).
    """

    window: float = 0.2
    hop: float = 0.05
    warn_on: float = 2.0
    warn_off: float = 1.5
    error_on: float = 30.0
    error_off: float = 20.0
    confirm: int = 2
    warmup: float = 0.1  # no window is judged before this much data (start transient)
    floor_windows: int = 200  # the floor is the median of the last this many OK windows' noise
    fit_min: float = 0.4  # data after the onset before the first fit
    fit_every: float = 0.5  # refit period while not OK
    fit_window: float = 2.0  # most data after the onset a fit uses
    fit_history: float = 0.7  # data before the onset the fit simulates through (not scored):
    # the model state at the onset (a Bouc-Wen loop forgets its start only after a reversal)

    def __post_init__(self) -> None:
        positive = ("window", "hop", "warn_on", "error_on", "fit_min", "fit_every", "fit_window")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"monitor {name} = {value!r}, must be a finite number > 0")
        for name in ("warmup", "fit_history"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"monitor {name} = {value!r}, must be a finite number >= 0")
        if not 1.0 <= self.warn_off <= self.warn_on:
            raise ConfigError(
                f"monitor warn_off = {self.warn_off!r}, must be within [1, warn_on = "
                f"{self.warn_on!r}] (hysteresis: leave WARN below the ratio that entered it)"
            )
        if not self.warn_on < self.error_off <= self.error_on:
            raise ConfigError(
                f"monitor error_off = {self.error_off!r}, must be within (warn_on, error_on = "
                f"{self.error_on!r}]"
            )
        if self.confirm < 1 or self.floor_windows < 1:
            raise ConfigError("monitor confirm and floor_windows must be >= 1")
        if self.fit_min > self.fit_window:
            raise ConfigError(
                f"monitor fit_min = {self.fit_min!r}, must be <= fit_window = {self.fit_window!r}"
            )


@dataclass(frozen=True)
class WindowResult:
    """One judged window (samples [end - n, end) of the run; ``t_end`` [s] from the first)."""

    index: int
    end_sample: int
    t_end: float
    error_rms: float
    noise: float  # this window's own noise estimate [output unit]
    noise_floor: float  # the floor it was judged against
    noise_method: str
    level: int

    @property
    def ratio(self) -> float:
        return self.error_rms / self.noise_floor if self.noise_floor > 0 else math.inf


@dataclass(frozen=True, eq=False)
class FitRequest:
    """Data for one candidate fit: samples [start, end) of the run, the first ``history``
    only simulated through (the model state at the onset), not scored."""

    id: int
    start_sample: int
    end_sample: int
    onset_sample: int
    sample_time: float
    u: np.ndarray
    y: np.ndarray
    e: np.ndarray  # the shadow's error on the same samples (where the effect shows)
    history: int
    window_index: int


@dataclass(frozen=True)
class FitResult:
    """What the candidates made of a request: the effect ('none' if nothing significant)."""

    id: int
    end_sample: int
    t_end: float
    effect: str
    params: Mapping[str, float] = field(default_factory=dict)
    units: Mapping[str, str] = field(default_factory=dict)
    confidence: float = 0.0
    error_before: float = math.nan  # held-out RMS of the nominal model in the fit data
    error_after: float = math.nan  # ... and with the effect
    fit_noise: float = math.nan
    cpu_s: float = 0.0  # thread CPU time of the fit (not part of the answer)

    def key(self) -> tuple[Any, ...]:
        """The deterministic part (everything but the timing), for comparisons."""
        return (
            self.id,
            self.end_sample,
            self.effect,
            tuple(sorted(self.params.items())),
            self.confidence,
        )


def _shadow_description(desc: PlantDescription) -> PlantDescription:
    """The plant without sensor noise and quantisation: the model's expected measurement."""
    sensor = dataclasses.replace(desc.sensor, noise_std=0.0, quantisation=0.0)
    force = (
        None
        if desc.force_sensor is None
        else dataclasses.replace(desc.force_sensor, noise_std=0.0, quantisation=0.0)
    )
    return dataclasses.replace(desc, sensor=sensor, force_sensor=force)


class _Ring:
    """The last ``capacity`` samples of a few float channels (amortised O(1) append)."""

    def __init__(self, capacity: int, channels: int) -> None:
        self.capacity = capacity
        self._buf = np.zeros((2 * capacity, channels))
        self._n = 0  # valid rows in _buf
        self.total = 0  # samples ever appended

    def append(self, row: tuple[float, ...]) -> None:
        if self._n == self._buf.shape[0]:
            self._buf[: self.capacity] = self._buf[self._n - self.capacity : self._n]
            self._n = self.capacity
        self._buf[self._n] = row
        self._n += 1
        self.total += 1

    def last(self, n: int) -> np.ndarray:
        """The last min(n, held) rows (a view)."""
        n = min(n, self._n, self.capacity)
        return self._buf[self._n - n : self._n]


class ModelMonitor:
    """Shadow model + sliding-window judge for one stage (feed samples in order).

    ``add(u, y)``: u = the command applied from this sample on [V], y = the measurement at
    this sample, taken before u acts (the plant's timing); returns the window judged at this
    sample, if any.  ``take_fit_request()`` hands out the newest pending fit (the caller runs
    :func:`run_fit`, in a worker live, inline on replay) and ``apply_fit`` records its result.
    """

    def __init__(
        self,
        desc: PlantDescription,
        settings: MonitorSettings | None = None,
        unit: str = "m",
    ) -> None:
        self.desc = desc
        self.settings = settings or MonitorSettings()
        self.unit = unit
        s = self.settings
        T = desc.sample_time
        self.sample_time = T
        self._shadow = Plant(_shadow_description(desc))
        self.n_window = max(round(s.window / T), 64)
        self.n_hop = max(round(s.hop / T), 1)
        self.n_warmup = round(s.warmup / T)
        self.n_fit_min = round(s.fit_min / T)
        self.n_fit_every = max(round(s.fit_every / T), 1)
        self.n_fit_window = round(s.fit_window / T)
        self.n_history = round(s.fit_history / T)
        cap = max(self.n_window, self.n_fit_window + self.n_history + self.n_window)
        self._ring = _Ring(cap, 3)  # u, y, y_model
        self.level = OK
        self._streak = 0  # windows in a row beyond the current level's exit/entry threshold
        self._noise_hist: list[float] = []
        self.floor = math.nan
        self.onset_sample = -1  # first sample of the window that left OK
        self.windows: list[WindowResult] = []
        self.fits: list[FitResult] = []
        self.latest_window: WindowResult | None = None
        self.latest_fit: FitResult | None = None
        self._next_fit_at = -1
        self._requested = False  # a fit was requested since the onset
        self._owed = False  # the episode ended (level OK) before its first fit
        self.last_fit: FitResult | None = None  # the newest fit, whatever the level
        self._pending: FitRequest | None = None
        self._fit_id = 0

    # ------------------------------------------------------------------ samples
    @property
    def n_samples(self) -> int:
        return self._ring.total

    def add(self, u: float, y: float) -> WindowResult | None:
        """One sample pair; the window result when a window ends here."""
        u = float(u)
        ym = self._shadow.step(u).position if math.isfinite(u) else math.nan
        self._ring.append((u, float(y), ym))
        k = self._ring.total
        if k < self.n_warmup + self.n_window or (k - self.n_warmup - self.n_window) % self.n_hop:
            return None
        res = self._judge(k)
        self._schedule(k, res)
        return res

    def feed(self, u: np.ndarray, y: np.ndarray) -> list[WindowResult]:
        """Many sample pairs in order (the bench and the replay); the windows judged."""
        out = []
        for uk, yk in zip(
            np.asarray(u, float).tolist(), np.asarray(y, float).tolist(), strict=True
        ):
            r = self.add(uk, yk)
            if r is not None:
                out.append(r)
        return out

    # ------------------------------------------------------------------ judging
    def _judge(self, k: int) -> WindowResult:
        s = self.settings
        w = self._ring.last(self.n_window)
        u, y, ym = w[:, 0], w[:, 1], w[:, 2]
        e = y - ym
        finite = bool(np.all(np.isfinite(e)))
        if finite:
            rms = float(np.sqrt(np.mean(e**2)))
            est = estimate_noise(y, e, u[:, None], np.ones(y.size, bool), self.sample_time)
            noise, method = float(est.rms), est.method
        else:
            rms, noise, method = math.inf, math.nan, "none"
        if not self._noise_hist and math.isfinite(noise):
            self.floor = noise
        floor = self.floor if math.isfinite(self.floor) and self.floor > 0 else noise
        ratio = rms / floor if floor and math.isfinite(floor) and floor > 0 else math.inf
        start = k - self.n_window
        self._step_level(ratio, finite, start)
        if self.level == OK and math.isfinite(noise):
            # the floor follows the noise only while the model fits: an effect never raises it
            self._noise_hist.append(noise)
            if len(self._noise_hist) > s.floor_windows:
                del self._noise_hist[0]
            self.floor = float(np.median(self._noise_hist))
        res = WindowResult(
            len(self.windows), k, k * self.sample_time, rms, noise, floor, method, self.level
        )
        self.windows.append(res)
        self.latest_window = res
        return res

    def _step_level(self, ratio: float, finite: bool, start: int) -> None:
        s = self.settings
        if not finite:
            if self.level == OK:
                self.onset_sample = start
            self.level, self._streak = ERROR, 0
            return
        if self.level == OK:
            target = ERROR if ratio > s.error_on else WARN if ratio > s.warn_on else OK
            if target == OK:
                self._streak = 0
                return
            self._streak += 1
            if self._streak >= s.confirm:
                self.level, self._streak = target, 0
                self.onset_sample = self._onset(start + self.n_window)
                self._next_fit_at = self.onset_sample + self.n_fit_min
                self._requested = self._owed = False
        elif self.level == WARN:
            down, up = ratio < s.warn_off, ratio > s.error_on
            self._streak = self._streak + 1 if (down or up) else 0
            if self._streak >= s.confirm:
                self.level, self._streak = (OK if down else ERROR), 0
        else:
            self._streak = self._streak + 1 if ratio < s.error_off else 0
            if self._streak >= s.confirm:
                self.level, self._streak = WARN, 0
        if self.level == OK:
            self.latest_fit = None
            # an episode that ended before its first fit still gets that fit (at onset +
            # fit_min): an effect acting only in a region of the command (clipping, a contact)
            # leaves the error at the noise between its episodes
            self._owed = self.onset_sample >= 0 and not self._requested
            if not self._owed:
                self.onset_sample, self._next_fit_at = -1, -1

    def _onset(self, k: int) -> int:
        """The sample where the error left the floor: the change point of its power.

        CUSUM of e^2 - c over the windows that led to the level change and one before them,
        c between the floor's power and the entry threshold's: before the change the sum
        falls, after it it rises, so its minimum is the onset (a window start would hand the
        fit up to a window of samples without the effect).
        """
        s = self.settings
        n = min(self._ring.total, 2 * self.n_window + s.confirm * self.n_hop)
        rows = self._ring.last(n)
        e2 = (rows[:, 1] - rows[:, 2]) ** 2
        c = (0.5 * (1.0 + s.warn_off) * self.floor) ** 2
        cusum = np.cumsum(e2 - c)
        return k - n + int(np.argmin(np.concatenate([[0.0], cusum])))

    # ------------------------------------------------------------------ fits
    def _schedule(self, k: int, res: WindowResult) -> None:
        if (self.level == OK and not self._owed) or self.onset_sample < 0:
            return
        if k < self._next_fit_at:
            return
        start = max(self.onset_sample, k - self.n_fit_window)
        first = max(start - self.n_history, k - self._ring.capacity, 0)
        rows = self._ring.last(k - first)
        self._fit_id += 1
        self._pending = FitRequest(
            id=self._fit_id,
            start_sample=first,
            end_sample=k,
            onset_sample=start,
            sample_time=self.sample_time,
            u=rows[:, 0].copy(),
            y=rows[:, 1].copy(),
            e=rows[:, 1] - rows[:, 2],
            history=start - first,
            window_index=res.index,
        )
        self._next_fit_at = k + self.n_fit_every
        self._requested = True
        if self.level == OK:  # the owed fit of an episode that has ended
            self._owed, self.onset_sample, self._next_fit_at = False, -1, -1

    def take_fit_request(self) -> FitRequest | None:
        """The newest fit not yet handed out (an older one not taken in time is dropped)."""
        req, self._pending = self._pending, None
        return req

    def apply_fit(self, result: FitResult) -> None:
        """Record a finished fit; it names the effect while the level stays above OK."""
        self.fits.append(result)
        if self.last_fit is None or result.id > self.last_fit.id:
            self.last_fit = result
        if self.level != OK and (self.latest_fit is None or result.id > self.latest_fit.id):
            self.latest_fit = result

    # ------------------------------------------------------------------ report
    def status(self) -> tuple[int, str, dict[str, object]]:
        """(level, message, key-values) for /diagnostics, SI units."""
        w = self.latest_window
        if w is None:
            return OK, "warming up", {"samples": self.n_samples}
        values: dict[str, object] = {
            "window": w.index,
            "window_end_s": f"{w.t_end:.6f}",
            "error_rms": f"{w.error_rms:.6g}",
            "noise_floor": f"{w.noise_floor:.6g}",
            "ratio": f"{w.ratio:.4g}",
            "unit": self.unit,
            "samples": self.n_samples,
        }
        effect = "none"
        f = self.latest_fit
        if f is not None:
            effect = f.effect
            values["fit_id"] = f.id
            values["fit_end_s"] = f"{f.t_end:.6f}"
            values["confidence"] = f"{f.confidence:.4g}"
            for name, value in f.params.items():
                unit = f.units.get(name, "")
                values[f"param.{name}"] = f"{value:.6g}" + (f" {unit}" if unit else "")
        values["effect"] = effect
        if self.last_fit is not None:
            values["last_effect"] = self.last_fit.effect
            values["last_fit_id"] = self.last_fit.id
        ratio = f"error {w.ratio:.2f}x the noise floor"
        if self.level == OK:
            message = f"model fits ({ratio})"
        else:
            message = f"model mismatch ({ratio})" + (
                f": {effect}" if f is not None else ": naming the effect"
            )
        return self.level, message, values


def _split_fraction(request: FitRequest, fraction: float, burn: int) -> float:
    """The Diagnoser's fit fraction that puts ``fraction`` of the error energy after the onset
    into the fit span and the rest into the held-out span.

    Why energy, not time: an effect that acts only in a region of the command (clipping, a
    dead band, a contact) may leave a held-out span split in time without it, and a held-out
    gain of nothing names nothing.  For an effect that acts all the time the two agree.  The
    split stays within 30-80 % of the samples after the onset.
    """
    h, n = request.history, request.u.size
    energy = np.cumsum(request.e[h:] ** 2)
    post = n - h
    k = int(np.searchsorted(energy, fraction * energy[-1])) if energy.size and energy[-1] > 0 else 0
    k = min(max(k, round(0.3 * post)), round(0.8 * post))
    # Diagnoser: split = burn + round((n - burn) * fraction)
    return (h + k - burn) / max(n - burn, 1)


def run_fit(
    request: FitRequest,
    desc: PlantDescription,
    unit: str = "m",
    fraction: float = 0.6,
    max_nfev: int = 10,
) -> FitResult:
    """Fit the diagnosis candidates on a request's data: the effect that explains the error.

    The nominal chain is simulated over the whole request (its state at the onset follows the
    history) but only the samples after the onset are scored: those holding the first
    ``fraction`` of the error energy fit the candidates, the rest is held out.  One effect at
    most (a live answer, not the offline diagnosis' pair search) and ``max_nfev`` evaluations
    per parameter (the offline default is 60): the answer is due within seconds.
    Deterministic: a pure function of the request.
    """
    from piezo_ros.diagnose import Diagnoser, Recording, SelectionSettings
    from piezo_ros.diagnose.patch import plant_to_chain
    from piezo_ros.errors import PiezoError

    t_cpu = time.thread_time()
    n = request.u.size
    t = np.arange(n) * request.sample_time
    valid = np.arange(n) >= request.history
    rec = Recording(t, request.u[:, None], request.y, valid, request.sample_time, name="window")
    chain = plant_to_chain(desc)
    frac = _split_fraction(request, fraction, min(chain.settle_samples(), n // 10))
    t_end = request.end_sample * request.sample_time
    try:
        diag = Diagnoser(
            fraction=frac, settings=SelectionSettings(max_effects=1, max_nfev=max_nfev), unit=unit
        ).fit(None, rec, chain, nominal_source="monitor model")
    except PiezoError:
        return FitResult(
            request.id, request.end_sample, t_end, "none", cpu_s=time.thread_time() - t_cpu
        )
    res = diag.result_
    cpu = time.thread_time() - t_cpu
    if not res.effects:
        return FitResult(
            request.id,
            request.end_sample,
            t_end,
            "none",
            error_before=res.summary.holdout_rmse_before,
            error_after=res.summary.holdout_rmse_after,
            fit_noise=res.noise_floor,
            cpu_s=cpu,
        )
    eff = res.effects[0]
    return FitResult(
        request.id,
        request.end_sample,
        t_end,
        eff.name,
        {k: float(v) for k, v in eff.parameters.items()},
        dict(eff.units),
        float(eff.confidence),
        res.summary.holdout_rmse_before,
        res.summary.holdout_rmse_after,
        res.noise_floor,
        cpu,
    )
