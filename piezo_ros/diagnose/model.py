"""The diagnosis model: the plant family as a fast, vectorised block chain.

Why a chain of our own next to ``physics.Plant``: fitting calls the free-run simulation hundreds
of times per candidate, so every block here is a whole-record numpy operation (``lfilter``, a
log-depth scan for the play operators) and the chain is a frozen value that candidates copy with
one block changed.  ``piezo_ros.diagnose.patch`` converts it to a ``PlantDescription``.

Signal path (command u [V] -> measured position y [m]), the block order of the physics core::

    u -> delay -> amplifier gain, limits (saturation) -> dead zone -> hysteresis
      -> linear dynamics (MISO, ZOH) [-> output feedback loop] -> creep -> extra mode (resonance)
      -> contact -> sensor (gain, drift, offset)

Sample k of y depends on u_0..u_{k-1} (strictly proper ZOH model), as in ``Plant.simulate``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike
from scipy import linalg, signal

from piezo_ros.diagnose.contact import ContactDynamics
from piezo_ros.errors import ModelError
from piezo_ros.memo import BoundedMemo
from piezo_ros.physics.hysteresis import BoucWenRuns
from piezo_ros.physics.output_loop import (
    lfilter_from_rest,
    lfilter_sum_from_rest,
    play_operators,
)

if TYPE_CHECKING:
    from piezo_ros.diagnose.feedback import OutputFeedback

__all__ = [
    "ChainModel",
    "DiscreteLinear",
    "bouc_wen",
    "dead_zone",
    "delay_split",
    "fractional_delay",
    "lagrange_delay",
    "lagrange_taps",
    "play_operators",
]


def bouc_wen(x: np.ndarray, alpha: float, beta: float, gamma: float) -> np.ndarray:
    """Rate-independent Bouc-Wen loop h (n = 1) driven by x, in the units of x, from rest at x[0].

    dh = alpha dx - beta |dx| h - gamma dx |h|   (2.2), solved exactly along each held step
    (``piezo_ros.physics.bouc_wen_h``), so a patch simulated by ``physics.Plant`` matches.
    Returns h; the block output is x - h (the book's d*u - h with d folded into the gain).
    """
    from piezo_ros.physics import bouc_wen_h

    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return np.zeros(0)
    return np.asarray(bouc_wen_h(x, float(x[0]), 0.0, float(alpha), float(beta), float(gamma)))


# Bouc-Wen loops computed lately, by (input digest, parameters): a fit's finite-difference
# Jacobian changes one input's parameters per column, so the other inputs' loops (a Python
# loop over the command's monotone runs, ~100x an lfilter) are looked up, not recomputed.
_BW_CACHE: BoundedMemo[np.ndarray] = BoundedMemo(24, lru=True)
# the runs behind the latest loops (~8x the size of h; one per input of a three-input fit):
# the exact Jacobian at the theta a residual was just computed at takes them without the loop
_BW_RUNS: BoundedMemo[BoucWenRuns] = BoundedMemo(4)


def _bw_key(xc: np.ndarray, alpha: float, beta: float, gamma: float) -> tuple[Any, ...]:
    digest = hashlib.blake2b(xc.tobytes(), digest_size=20).digest()
    return (xc.size, digest, float(alpha), float(beta), float(gamma))


def _bw_runs(xc: np.ndarray, key: tuple[Any, ...]) -> tuple[BoucWenRuns, np.ndarray]:
    """The loop's runs from rest at x[0] (as ``bouc_wen``) and h, both remembered."""
    runs = BoucWenRuns.of(xc, float(xc[0]), 0.0, *key[2:])
    h = runs.h()  # bit for bit ``bouc_wen``
    h.setflags(write=False)
    _BW_CACHE.put(key, h)
    _BW_RUNS.put(key, runs)
    return runs, h


def _bouc_wen_cached(x: np.ndarray, alpha: float, beta: float, gamma: float) -> np.ndarray:
    """``bouc_wen`` through a small LRU memo keyed by the input's bytes (read-only result)."""
    xc = np.ascontiguousarray(x, dtype=float)
    if xc.size == 0:
        return np.zeros(0)
    key = _bw_key(xc, alpha, beta, gamma)
    hit = _BW_CACHE.get(key)
    if hit is not None:
        return hit
    return _bw_runs(xc, key)[1]


def bouc_wen_sensitivities(
    x: np.ndarray, alpha: float, beta: float, gamma: float
) -> tuple[np.ndarray, np.ndarray]:
    """``bouc_wen`` (h) and its exact d h / d (alpha, beta, gamma), (N, 3), from the cached
    runs when the loop was just computed at these parameters (``BoucWenRuns.sensitivities``)."""
    xc = np.ascontiguousarray(x, dtype=float)
    if xc.size == 0:
        return np.zeros(0), np.zeros((0, 3))
    key = _bw_key(xc, alpha, beta, gamma)
    runs = _BW_RUNS.get(key)
    h = _BW_CACHE.get(key)
    if runs is None or h is None:
        runs, h = _bw_runs(xc, key)
    return h, runs.sensitivities()


def dead_zone(x: np.ndarray, half_width: float) -> np.ndarray:
    """Symmetric dead zone: zero for |x| <= w, x - w*sign(x) outside."""
    return np.sign(x) * np.maximum(np.abs(x) - half_width, 0.0)


def fractional_delay(x: np.ndarray, delay_samples: float) -> np.ndarray:
    """x delayed by a non-negative, possibly fractional number of samples (linear interpolation).

    Samples before the record start hold x[0] (the plant rested at the first command).
    """
    if delay_samples <= 0.0:
        return x
    n = math.floor(delay_samples)
    frac = delay_samples - n
    pad = np.concatenate([np.full((n + 1, *x.shape[1:]), x[0]), x])
    shifted = pad[1 : 1 + x.shape[0]]
    before = pad[: x.shape[0]]
    return (1.0 - frac) * shifted + frac * before


def delay_split(delay_samples: float) -> tuple[float, float]:
    """(input part, output part) of a delay [samples]: whole samples on the command, and the
    fraction (plus one sample when there is one to take) interpolated on the output.

    Why: a delayed zero-order-hold command is a staircase shifted between two samples, which no
    interpolation of the command samples reproduces; the response to it is the undelayed
    response shifted in time (delay commutes with a time-invariant chain), and that response is
    smooth, so a cubic interpolation of the output samples is 4-10x closer than a linear one of
    the command."""
    if delay_samples <= 0.0:
        return 0.0, 0.0
    whole = math.floor(delay_samples + 1e-9)
    frac = max(delay_samples - whole, 0.0)
    if frac <= 1e-9:
        return float(whole), 0.0
    if whole >= 1:  # the interpolation centred on its middle taps: delay 1 + frac
        return float(whole - 1), 1.0 + frac
    return 0.0, frac


def lagrange_taps(delay_samples: float) -> np.ndarray:
    """The 4 taps of a cubic Lagrange interpolator delaying by 0 <= d < 2 samples:
    y(k - d) ~ sum_j taps[j] y[k - j]."""
    return np.array(
        [np.prod([(delay_samples - m) / (k - m) for m in range(4) if m != k]) for k in range(4)]
    )


def lagrange_delay(y: np.ndarray, delay_samples: float) -> np.ndarray:
    """y (N,) delayed by 0 <= d < 2 samples by cubic Lagrange interpolation of its samples;
    samples before the record start hold y[0]."""
    if delay_samples <= 0.0:
        return y
    taps = lagrange_taps(delay_samples)
    pad = np.concatenate([np.full(3, y[0]), y])
    return sum(taps[k] * pad[3 - k : 3 - k + y.size] for k in range(4))


@dataclass(frozen=True, eq=False)
class DiscreteLinear:
    """MISO discrete transfer functions with a common denominator: A(q) y = sum_j B_j(q) u_j.

    ``b`` has shape (n_inputs, nb+1) in powers of q^-1 with b[:, 0] == 0 (no feed-through);
    ``a`` = [1, a_1, ..., a_na].  ``sample_time`` [s].
    """

    b: np.ndarray
    a: np.ndarray
    sample_time: float

    def __post_init__(self) -> None:
        b = np.atleast_2d(np.asarray(self.b, dtype=float))
        a = np.asarray(self.a, dtype=float).ravel()
        if a.size < 1 or a[0] == 0.0 or not np.all(np.isfinite(a)) or not np.all(np.isfinite(b)):
            msg = f"linear model: a = {a!r}, b = {b!r}, must be finite with a[0] != 0"
            raise ModelError(msg)
        if not self.sample_time > 0.0:
            msg = f"linear model: sample_time = {self.sample_time!r}, must be > 0"
            raise ModelError(msg)
        object.__setattr__(self, "b", b / a[0])
        object.__setattr__(self, "a", a / a[0])

    @property
    def n_inputs(self) -> int:
        return int(self.b.shape[0])

    def dc_gains(self) -> np.ndarray:
        """Static gain per input [m/V] (inf for an integrator)."""
        den = float(np.sum(self.a))
        return np.sum(self.b, axis=1) / den if den != 0.0 else np.full(self.n_inputs, np.inf)

    def is_stable(self) -> bool:
        return bool(np.all(np.abs(np.roots(self.a)) < 1.0)) if self.a.size > 1 else True

    def simulate(self, u: np.ndarray) -> np.ndarray:
        """Output for input u (N, n_inputs), started in steady state for u[0] (the inputs
        through one recursion: ``lfilter_sum_from_rest``)."""
        return lfilter_sum_from_rest(self.b, self.a, u)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Observable canonical form (A, B, C) of the common-denominator MISO model."""
        na = self.a.size - 1
        nb = self.b.shape[1] - 1
        n = max(na, nb)
        a = np.concatenate([self.a[1:], np.zeros(n - na)])
        bm = np.zeros((n, self.n_inputs))
        bm[: min(nb, n), :] = self.b[:, 1 : n + 1].T
        am = np.zeros((n, n))
        am[:, 0] = -a
        am[: n - 1, 1:] = np.eye(n - 1)
        cm = np.zeros((1, n))
        cm[0, 0] = 1.0
        return am, bm, cm

    def to_continuous(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Inverse ZOH: continuous (A, B, C) with the same samples (matrix logarithm)."""
        ad, bd, c = self.state_space()
        n = ad.shape[0]
        ac = linalg.logm(ad) / self.sample_time
        if np.iscomplexobj(ac):
            if np.max(np.abs(ac.imag)) > 1e-6 * max(1.0, float(np.max(np.abs(ac.real)))):
                msg = "linear model has a pole on the negative real axis: no continuous equivalent"
                raise ModelError(msg)
            ac = ac.real
        m = ad - np.eye(n)
        bc = np.linalg.solve(m, ac @ bd) if np.linalg.cond(m) < 1e12 else bd / self.sample_time
        return ac, bc, c

    @classmethod
    def from_continuous(
        cls, a: np.ndarray, b: np.ndarray, c: np.ndarray, sample_time: float
    ) -> DiscreteLinear:
        """ZOH discretisation of a continuous MISO state-space model (D = 0)."""
        n_in = b.shape[1]
        ad, bd, cd, _, _ = signal.cont2discrete(
            (a, b, c, np.zeros((1, n_in))), sample_time, method="zoh"
        )
        nums = []
        den = None
        for j in range(n_in):
            num, den = signal.ss2tf(ad, bd, cd, np.zeros((1, n_in)), input=j)
            nums.append(np.real(num[0]))
        assert den is not None
        width = max(len(x) for x in nums)
        bmat = np.array([np.pad(x, (width - len(x), 0)) for x in nums])
        return cls(bmat, np.real(den), sample_time)

    @classmethod
    def from_tf(cls, num: ArrayLike, den: ArrayLike, sample_time: float) -> DiscreteLinear:
        """SISO continuous transfer function (num, den in s) -> ZOH discrete."""
        a, b, c, _ = signal.tf2ss(num, den)
        return cls.from_continuous(a, b, c, sample_time)

    def resampled(self, sample_time: float) -> DiscreteLinear:
        """The same continuous plant discretised at another sample time."""
        if math.isclose(sample_time, self.sample_time, rel_tol=1e-9):
            return self
        a, b, c = self.to_continuous()
        return DiscreteLinear.from_continuous(a, b, c, sample_time)


def _tustin_mode(freq_hz: float, zeta: float, sample_time: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit-DC-gain second-order mode w^2/(s^2 + 2 zeta w s + w^2), first-order-hold discrete.

    Why FOH: the mode filters the (smooth) output of the ZOH linear part, so a linear
    interpolation of its input is the closer assumption; it keeps the feed-through a series
    mode needs and matches the physics core's ZOH of the folded transfer function far better
    than Tustin (measured: 17 % -> a few % of the mode's effect).
    """
    w = 2.0 * math.pi * min(freq_hz, 0.49 / sample_time)
    num, den, _ = signal.cont2discrete(
        ([w * w], [1.0, 2.0 * zeta * w, w * w]), sample_time, method="foh"
    )
    b = np.ravel(np.asarray(num, dtype=float))
    a = np.ravel(np.asarray(den, dtype=float))
    b = np.pad(b, (3 - b.size, 0)) if b.size < 3 else b[-3:]
    return b / a[0], a / a[0]


@dataclass(frozen=True, eq=False)
class ChainModel:
    """The nominal or patched plant as a block chain (SI units; see the module docstring).

    ``amp_gain`` [V/V] multiplies the delayed command, ``input_gains`` [1] (one per input, None:
    all 1) each input channel's on top (per-actuator gain); ``limits`` [V] clip the amplifier
    output;
    ``dead_zone`` [V] half-width; ``pi_radii`` [V] / ``pi_weights`` [1] (n_inputs, m) add
    sum_i w_i (play_{r_i}(x) - x) (a Prandtl-Ishlinskii model whose r=0 weight is 1 - sum w);
    ``bouc_wen`` (alpha [1], beta [1/V], gamma [1/V]) per input, flattened, subtracts a
    Bouc-Wen loop (2.2); ``creep`` (k [1], tau [s]) adds
    k * lowpass_tau(y); ``mode`` (f [Hz], zeta [1], c [1]) maps y -> y + c (H(q) - 1) y;
    ``contact`` (position [m], ratio [1]) compresses y above position by ratio;
    ``sensor_gain`` [1], ``drift`` [m/s], ``offset`` [m] act on the measurement;
    ``drift_exp`` (amplitude [m], tau [s]) adds amplitude (1 - exp(-t / tau)), a settling drift;
    ``contact_dynamics`` (force output) replaces the linear part by the switched contact block.
    ``feedback`` (``diagnose.feedback.OutputFeedback``) closes a hysteretic stiffness loop
    around the linear part's output, y = G x + D/A w(y), before the output-side blocks.
    """

    linear: DiscreteLinear
    delay: float = 0.0
    amp_gain: float = 1.0
    input_gains: tuple[float, ...] | None = None
    limits: tuple[float, float] | None = None
    dead_zone: float = 0.0
    pi_radii: tuple[float, ...] = ()
    pi_weights: np.ndarray = field(default_factory=lambda: np.zeros((1, 0)))
    bouc_wen: tuple[float, ...] | None = None
    creep: tuple[float, float] | None = None
    mode: tuple[float, float, float] | None = None
    contact: tuple[float, float] | None = None
    sensor_gain: float = 1.0
    drift: float = 0.0
    offset: float = 0.0
    stiffness: float = 1.0e6
    drift_exp: tuple[float, float] | None = None
    contact_dynamics: ContactDynamics | None = None
    feedback: OutputFeedback | None = None

    @property
    def sample_time(self) -> float:
        return self.linear.sample_time

    @property
    def n_inputs(self) -> int:
        return self.linear.n_inputs

    def channel_gains(self) -> np.ndarray:
        """Per-input gain on top of ``amp_gain`` (ones when ``input_gains`` is None)."""
        if self.input_gains is None:
            return np.ones(self.n_inputs)
        g = np.asarray(self.input_gains, dtype=float)
        if g.size != self.n_inputs:
            msg = f"input_gains has {g.size} entries for {self.n_inputs} inputs"
            raise ModelError(msg)
        return g

    def replace(self, **changes: Any) -> ChainModel:
        """A copy with some blocks changed (dataclasses.replace)."""
        return dataclasses.replace(self, **changes)

    def resampled(self, sample_time: float) -> ChainModel:
        cd = self.contact_dynamics
        return self.replace(
            linear=self.linear.resampled(sample_time),
            contact_dynamics=cd.resampled(sample_time) if cd is not None else None,
        )

    def respond(self, x: np.ndarray) -> np.ndarray:
        """The dynamics on the actuator signal x (N, n_inputs): the linear part (with its
        feedback loop, if any), or the switched contact dynamics when the output is a contact
        force."""
        if self.contact_dynamics is not None:
            return self._delay_output(self.contact_dynamics.simulate(x[:, 0]))
        y = self.linear.simulate(x)
        if self.feedback is not None:  # a loop around the linear part (feedback hysteresis)
            y = self.feedback.close(y, x)
        return self._delay_output(y)

    def _delay_output(self, y: np.ndarray) -> np.ndarray:
        """The delay's output part (see ``delay_split``) on the response."""
        if self.delay <= 0.0:
            return y
        return lagrange_delay(y, delay_split(self.delay / self.sample_time)[1])

    def _gained(self, u: np.ndarray) -> np.ndarray:
        """The delayed command times the amplifier and channel gains (N, n_inputs) [V]."""
        x = np.asarray(u, dtype=float).reshape(u.shape[0], -1)
        if self.delay > 0.0:
            x = fractional_delay(x, delay_split(self.delay / self.sample_time)[0])
        x = self.amp_gain * x
        if self.input_gains is not None:
            x = x * self.channel_gains()[None, :]
        return x

    def actuator(self, u: np.ndarray) -> np.ndarray:
        """The input side up to the linear dynamics: (N, n_inputs) -> (N, n_inputs) [V]."""
        x = self._gained(u)
        if self.limits is not None:
            x = np.clip(x, self.limits[0], self.limits[1])
        if self.dead_zone > 0.0:
            x = dead_zone(x, self.dead_zone)
        if self.bouc_wen is not None:
            bw = np.asarray(self.bouc_wen, dtype=float).reshape(-1, 3)
            x = np.column_stack(
                [
                    x[:, j] - _bouc_wen_cached(x[:, j], *bw[j % bw.shape[0]])
                    if np.any(bw[j % bw.shape[0]])
                    else x[:, j]  # an all-zero row: no loop on this channel
                    for j in range(x.shape[1])
                ]
            )
        if len(self.pi_radii) and np.any(self.pi_weights):
            radii = np.asarray(self.pi_radii)
            cols = []
            for j in range(x.shape[1]):
                p = play_operators(x[:, j], radii)
                cols.append(x[:, j] + self.pi_weights[j] @ (p - x[:, j][None, :]))
            x = np.column_stack(cols)
        return x

    def bouc_wen_tangents(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Exact derivatives of the actuator signal x (N, n_in) for the Bouc-Wen loops:
        (d x_j / d (alpha_j, beta_j, gamma_j) as (N, n_in, 3), d x / d amp_gain as (N, n_in));
        None when another block makes x nonlinear in the gain (limits, dead zone, plays) or
        a loop has alpha = 0 (from rest h is then 0, and alpha's column not its derivative).

        The gain column: from rest, h(g c; alpha, beta, gamma) = g h(c; alpha, g beta,
        g gamma) (substitute x = g c, h = g k in (2.2)), so d h / d g = (h + beta dh/dbeta
        + gamma dh/dgamma) / g, and x = g c gives d x / d g = (x - that) / g.
        """
        if self.bouc_wen is None or self.amp_gain == 0.0:
            return None
        if self.limits is not None or self.dead_zone > 0.0:
            return None
        if len(self.pi_radii) and np.any(self.pi_weights):
            return None
        bw = np.asarray(self.bouc_wen, dtype=float).reshape(-1, 3)
        x = self._gained(u)
        d_bw = np.zeros((*x.shape, 3))
        d_gain = x / self.amp_gain
        for j in range(x.shape[1]):
            al, be, ga = bw[j % bw.shape[0]]
            if not np.any(bw[j % bw.shape[0]]):
                continue
            if al == 0.0:
                return None
            h, dh = bouc_wen_sensitivities(x[:, j], al, be, ga)
            d_bw[:, j] = -dh
            d_gain[:, j] = (x[:, j] - h - be * dh[:, 1] - ga * dh[:, 2]) / self.amp_gain
        return d_bw, d_gain

    def output_tangent(self, dx: np.ndarray, j: int, t: np.ndarray) -> np.ndarray | None:
        """The measured output's change for a change dx (N,) of input j's actuator signal:
        exact when every block after the actuator is linear (the linear part, the output
        delay, creep, a mode, the sensor gain; additive drift and offset drop out); None
        when one is not (a feedback loop, contact)."""
        if self.feedback is not None or self.contact is not None:
            return None
        if self.contact_dynamics is not None:
            return None
        dy = self._delay_output(lfilter_from_rest(self.linear.b[j], self.linear.a, dx))
        return self.replace(drift=0.0, offset=0.0, drift_exp=None).output_side(dy, t)

    # the fields ``output_side`` reads: the blocks after the response (``respond``)
    OUTPUT_SIDE: ClassVar[tuple[str, ...]] = (
        "creep",
        "mode",
        "contact",
        "sensor_gain",
        "drift",
        "offset",
        "drift_exp",
    )

    def without_output_side(self) -> ChainModel:
        """The model with every ``OUTPUT_SIDE`` block at its default (absent): what the
        response before them depends on."""
        return self.replace(
            **{f.name: f.default for f in dataclasses.fields(self) if f.name in self.OUTPUT_SIDE}
        )

    def output_side(self, y: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The blocks after the linear dynamics (``OUTPUT_SIDE``), applied to its output y [m]."""
        if self.creep is not None and self.creep[0] != 0.0:
            k, tau = self.creep
            alpha = math.exp(-self.sample_time / tau)
            y = y + k * lfilter_from_rest(np.array([1.0 - alpha]), np.array([1.0, -alpha]), y)
        if self.mode is not None and self.mode[2] != 0.0:
            f, zeta, c = self.mode
            b, a = _tustin_mode(f, zeta, self.sample_time)
            y = y + c * (lfilter_from_rest(b, a, y) - y)
        if self.contact is not None:
            pos, ratio = self.contact
            y = np.where(y > pos, pos + (y - pos) * ratio, y)
        y = self.sensor_gain * y + self.drift * t + self.offset
        if self.drift_exp is not None:
            amp, tau = self.drift_exp
            y = y + amp * -np.expm1(-t / max(tau, 1e-12))
        return y

    def simulate(self, u: np.ndarray) -> np.ndarray:
        """Noise-free measured position [m] for commands u (N,) or (N, n_inputs) [V]."""
        u2 = np.asarray(u, dtype=float).reshape(np.shape(u)[0], -1)
        if u2.shape[1] != self.n_inputs:
            msg = f"model has {self.n_inputs} inputs, command has {u2.shape[1]} columns"
            raise ModelError(msg)
        y = self.respond(self.actuator(u2))
        t = np.arange(u2.shape[0]) * self.sample_time
        return self.output_side(y, t)

    def settle_samples(self, fraction: float = 1e-3) -> int:
        """Samples until the linear (and creep) impulse response decays below ``fraction``."""
        r = np.max(np.abs(np.roots(self.linear.a))) if self.linear.a.size > 1 else 0.0
        n = 0 if r <= 0.0 else math.ceil(math.log(fraction) / math.log(min(r, 1 - 1e-9)))
        return max(n, 1)
