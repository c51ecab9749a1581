"""The simulated plant: ``step(u)`` for closed loop, vectorised ``simulate(u)`` for open loop.

Timing: sample k is measured at t_k = k T from the state *before* command u_k acts, then
u_k is held over [t_k, t_k + T) (ZOH). ``step`` and ``simulate`` give the same samples for
the same seed: noise is drawn in the same order (one row of [position, force] per sample).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import signal

from piezo_ros._typing import Float1D
from piezo_ros.physics.blocks import DeadZone
from piezo_ros.physics.description import PlantDescription
from piezo_ros.physics.hysteresis import (
    BoucWen,
    ModifiedPI,
    PrandtlIshlinskii,
    bouc_wen_h,
    bouc_wen_update,
)
from piezo_ros.physics.linear import combined, discretise_parts, zoh
from piezo_ros.physics.preisach import Preisach

__all__ = ["Plant", "PlantOutput", "SimResult"]

_NOISE_BLOCK = 4096  # rows of noise drawn at a time by step(); same stream as one big draw


@dataclass(frozen=True, slots=True)
class PlantOutput:
    """One sample: measured at ``t`` before the command of this step acted.

    ``force`` is NaN when the plant has no force sensor. ``u_applied`` is the command after
    the amplifier clamp, ``saturated`` whether the clamp was active.
    """

    position: float
    force: float
    position_true: float
    force_true: float
    velocity: float
    u_applied: float
    saturated: bool
    t: float = 0.0


@dataclass(frozen=True)
class SimResult:
    """Open-loop run: arrays of one sample per command (axis 0 is time)."""

    t: Float1D
    u: Float1D
    u_applied: Float1D
    position: Float1D
    force: Float1D
    position_true: Float1D
    force_true: Float1D
    saturated: np.ndarray
    velocity: Float1D

    def summary(self) -> str:
        """One line for reports (micrometres and millinewtons)."""
        span = float(np.ptp(self.position_true)) * 1e6 if self.t.size else 0.0
        fmax = float(np.max(self.force_true)) * 1e3 if self.t.size else 0.0
        return (
            f"{self.t.size} samples, true position range {span:.3f} um, "
            f"max force {fmax:.3f} mN, {int(np.sum(self.saturated))} saturated"
        )


class _Linear:
    """Linear part (+ contact) as plain-float state-space; shared by step and simulate loops.

    In contact the force is affine in state and held input, F = f_x x + f_w w + f_0 (f_w != 0
    only for a relative-degree-1 tip with contact damping), so each regime is one LTI system
    discretised exactly; the regime of an interval is chosen at its start.
    """

    def __init__(self, desc: PlantDescription) -> None:
        self.blocks = discretise_parts(desc)
        a, b, c, mask = combined(self.blocks)
        t = desc.sample_time
        ad, bd = zoh(a, b, t)
        self.n = a.shape[0]
        self.ad = ad.tolist()
        self.bd = bd[:, 0].tolist()
        self.c = c[0].tolist()
        self.cv = (c @ a)[0].tolist()
        self.cb = float((c @ b)[0, 0])
        self.cbf = 0.0
        self.contact = desc.contact
        if desc.contact is not None:
            ct = desc.contact
            c_dyn = c * mask
            b_f = -(b * mask[:, None]) / (ct.tip_stiffness * desc.dynamics.dc_gain())
            kappa = 1.0 / (1.0 - ct.damping * float((c_dyn @ b_f)[0, 0]))
            f_x = kappa * (ct.stiffness * c + ct.damping * (c_dyn @ a))  # (1, n)
            self.f_x = f_x[0].tolist()
            self.f_w = kappa * ct.damping * float((c_dyn @ b)[0, 0])
            self.f_0 = -kappa * ct.stiffness * ct.object_position
            self.cbf = float((c @ b_f)[0, 0])
            a_c = a + b_f @ f_x
            b2 = np.hstack([b + b_f * self.f_w, b_f * self.f_0])
            adc, bdc = zoh(a_c, b2, t)
            self.adc = adc.tolist()
            self.bdc_w = bdc[:, 0].tolist()
            self.bdc_e = bdc[:, 1].tolist()

        self._compile()

    def _compile(self) -> None:
        """Straight-line float code for this plant's matrices (3-4x faster than generic loops).

        The coefficients are inlined with repr (exact); step and simulate call the same code.
        """
        xs = [f"x{i}" for i in range(self.n)]
        head = ", ".join(xs) + ","

        def comb(coefs: list[float]) -> str:
            terms = [f"{c!r} * {x}" for c, x in zip(coefs, xs, strict=False) if c != 0.0]
            return " + ".join(terms) if terms else "0.0"

        src = [
            f"def pos(x):\n    {head} = x\n    return {comb(self.c)}",
            f"def vel(x):\n    {head} = x\n    return {comb(self.cv)}",
            "def free(x, w):\n    "
            + f"{head} = x\n    return ("
            + ", ".join(
                f"{comb(row)} + {b!r} * w" for row, b in zip(self.ad, self.bd, strict=False)
            )
            + ",)",
        ]
        if self.contact is not None:
            src.append(f"def fx(x):\n    {head} = x\n    return {comb(self.f_x)}")
            src.append(
                "def cont(x, w):\n    "
                + f"{head} = x\n    return ("
                + ", ".join(
                    f"{comb(row)} + {bw!r} * w + {be!r}"
                    for row, bw, be in zip(self.adc, self.bdc_w, self.bdc_e, strict=False)
                )
                + ",)"
            )
        scope: dict[str, Any] = {}
        exec("\n".join(src), scope)  # code built above from floats only
        self._pos = scope["pos"]
        self._vel = scope["vel"]
        self._free = scope["free"]
        # None without a contact model; called only with one
        self._fx: Any = scope.get("fx")
        self._cont: Any = scope.get("cont")

    _COMPILED = ("_pos", "_vel", "_free", "_fx", "_cont")

    def __getstate__(self) -> dict[str, object]:
        """Pickle / deepcopy without the generated functions (rebuilt on load)."""
        return {k: v for k, v in self.__dict__.items() if k not in self._COMPILED}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._compile()

    def _force(self, x: Sequence[float], w: float) -> tuple[float, float, bool]:
        """(position, contact force, in contact) for state x under held input w."""
        pos = self._pos(x)
        ct = self.contact
        if ct is None or pos <= ct.object_position:
            return pos, 0.0, False
        f = self._fx(x) + self.f_w * w + self.f_0
        return (pos, f, True) if f > 0.0 else (pos, 0.0, False)

    def measure(self, x: Sequence[float], w_prev: float) -> tuple[float, float, float, bool]:
        """(position, velocity, contact force, in contact) at a sample (left limit: w_prev)."""
        pos, f, touching = self._force(x, w_prev)
        vel = self._vel(x) + self.cb * w_prev
        if touching:
            vel += self.cbf * f  # non-zero only for a relative-degree-1 tip
        return pos, vel, f, touching

    def advance(self, x: Sequence[float], w: float) -> tuple[float, ...]:
        """x_{k+1} from x_k under the held input w (exact ZOH of the active regime)."""
        if self.contact is not None and self._force(x, w)[2]:
            return self._cont(x, w)
        return self._free(x, w)


class Plant:
    """A plant built from a :class:`PlantDescription` (ZOH matrices computed once).

    Parameters
    ----------
    desc : PlantDescription
        The plant.
    seed : int
        Seed of the sensor-noise generator (``numpy.random.default_rng``).
    """

    def __init__(self, desc: PlantDescription, seed: int = 0) -> None:
        self._desc = desc
        self._lin = _Linear(desc)
        self._n_noise = 2 if desc.force_sensor is not None else 1
        self._n_delay = desc.delay_samples
        self._seed = seed
        self.reset(seed)

    # ------------------------------------------------------------------ state
    @property
    def desc(self) -> PlantDescription:
        """The plant description (frozen)."""
        return self._desc

    @property
    def sample_time(self) -> float:
        """Sample time T [s]."""
        return self._desc.sample_time

    @property
    def k(self) -> int:
        """Index of the next sample."""
        return self._k

    @property
    def t(self) -> float:
        """Time of the next sample [s]."""
        return self._k * self._desc.sample_time

    @property
    def seed(self) -> int:
        """Current noise seed."""
        return self._seed

    def reset(self, seed: int | None = None) -> None:
        """Back to rest at t = 0 (all voltages zero before t = 0); optionally a new seed."""
        if seed is not None:
            self._seed = seed
        self._rng = np.random.default_rng(self._seed)
        self._noise = np.empty((0, self._n_noise))
        self._noise_i = 0
        self._k = 0
        self._x: Sequence[float] = [0.0] * self._lin.n
        self._w_prev = 0.0
        self._v_eff_prev = 0.0
        self._queue: deque[float] = deque([0.0] * self._n_delay)
        self._h = 0.0
        hyst = self._desc.hysteresis
        self._plays = hyst.states0() if isinstance(hyst, (PrandtlIshlinskii, ModifiedPI)) else []
        self._relays = hyst.memory() if isinstance(hyst, Preisach) else None
        self._cache: tuple[float, float, float, float, float, bool] | None = None
        self._u_last = math.nan

    def _next_noise(self) -> np.ndarray:
        if self._noise_i >= self._noise.shape[0]:
            self._noise = self._rng.standard_normal((_NOISE_BLOCK, self._n_noise))
            self._noise_i = 0
        row = self._noise[self._noise_i]
        self._noise_i += 1
        return row

    def _measure(self) -> tuple[float, float, float, float, float, bool]:
        if self._cache is None:
            desc = self._desc
            pos, vel, force, touching = self._lin.measure(self._x, self._w_prev)
            noise = self._next_noise()
            t = self.t
            y = float(desc.sensor.measure(pos, t, noise[0]))
            fy = (
                float(desc.force_sensor.measure(force, t, noise[1]))
                if desc.force_sensor is not None
                else math.nan
            )
            self._cache = (y, fy, pos, force, vel, touching)
        return self._cache

    def peek(self) -> PlantOutput:
        """The sample at :attr:`t` (what the next ``step`` returns), without advancing.

        ``u_applied`` is the last applied command (NaN before the first step).
        """
        y, fy, pos, force, vel, _ = self._measure()
        return PlantOutput(y, fy, pos, force, vel, self._u_last, False, self.t)

    def _hysteresis(self, ve: float) -> float:
        hyst = self._desc.hysteresis
        if hyst is None:
            return ve
        if isinstance(hyst, BoucWen):
            self._h = bouc_wen_update(
                self._h, ve - self._v_eff_prev, hyst.alpha, hyst.beta, hyst.gamma
            )
            return ve - self._h
        relays = self._relays
        if relays is not None:
            return relays.update(ve)
        assert not isinstance(hyst, Preisach)  # its relay state is made in reset()
        plays = self._plays
        for i, r in enumerate(hyst.thresholds):
            y = plays[i]
            lo = ve - r
            if y < lo:
                y = lo
            else:
                hi = ve + r
                if y > hi:
                    y = hi
            plays[i] = y
        out = float(np.dot(np.asarray(plays), np.asarray(hyst.weights)))
        if isinstance(hyst, ModifiedPI):
            out = float(hyst.dead_zone(out))
        return out

    def step(self, u: float) -> PlantOutput:
        """Return sample k (measured before ``u`` acts), then apply ``u`` over one period.

        Raises ValueError for a non-finite command (nodes reject those before calling).
        """
        u = float(u)
        if not math.isfinite(u):
            msg = f"command must be finite, got {u!r}"
            raise ValueError(msg)
        desc = self._desc
        y, fy, pos, force, vel, _ = self._measure()
        t = self.t
        ua = desc.amplifier.clamp(u)
        v = desc.amplifier.gain * ua
        if self._n_delay:
            self._queue.append(v)
            v = self._queue.popleft()
        ve = v if desc.dead_zone is None else float(desc.dead_zone.apply(v))
        w = self._hysteresis(ve)
        self._v_eff_prev = ve
        self._x = self._lin.advance(self._x, w)
        self._w_prev = w
        self._u_last = ua
        self._k += 1
        self._cache = None
        return PlantOutput(y, fy, pos, force, vel, ua, ua != u, t)

    # ------------------------------------------------------------------ open loop
    def hysteresis_output(self, v_eff: Float1D) -> Float1D:
        """w for a sequence of (delayed, dead-zoned) actuator voltages, from rest."""
        hyst = self._desc.hysteresis
        if hyst is None:
            return np.array(v_eff, dtype=float)
        if isinstance(hyst, BoucWen):
            return v_eff - bouc_wen_h(v_eff, 0.0, 0.0, hyst.alpha, hyst.beta, hyst.gamma)
        return hyst.apply(v_eff)

    def simulate(self, u: Float1D, seed: int | None = None) -> SimResult:
        """Open-loop run from rest for commands ``u`` (pure: the step state is untouched).

        ``seed`` defaults to the plant's seed, so ``simulate(u)`` equals a ``step`` loop
        after ``reset()``.
        """
        desc = self._desc
        u = np.asarray(u, dtype=float)
        if u.ndim != 1:
            msg = f"u must be 1-D (axis 0 is time), got shape {u.shape}"
            raise ValueError(msg)
        if not np.all(np.isfinite(u)):
            bad = int(np.flatnonzero(~np.isfinite(u))[0])
            msg = f"u must be finite, u[{bad}] = {float(u[bad])!r}"
            raise ValueError(msg)
        n = u.size
        amp = desc.amplifier
        ua = np.clip(u, amp.v_min, amp.v_max)
        sat = ua != u
        v = amp.gain * ua
        if self._n_delay:
            v = np.concatenate((np.zeros(min(self._n_delay, n)), v[: max(n - self._n_delay, 0)]))
        ve = v if desc.dead_zone is None else _dead_zone(desc.dead_zone, v)
        w = self.hysteresis_output(ve)
        w_prev = np.concatenate(([0.0], w[:-1])) if n else w
        if desc.contact is None:
            pos = np.zeros(n)
            vel = np.zeros(n)
            for blk in self._lin.blocks:
                pos += signal.lfilter(blk.num, blk.den, w)
                vel += signal.lfilter(blk.vnum, blk.vden, w) + blk.cb * w_prev
            force = np.zeros(n)
        else:
            pos, vel, force = self._contact_loop(w)
        rng = np.random.default_rng(self._seed if seed is None else seed)
        noise = rng.standard_normal((n, self._n_noise))
        t = np.arange(n, dtype=np.float64) * desc.sample_time
        y = np.asarray(desc.sensor.measure(pos, t, noise[:, 0]), dtype=float)
        fy = (
            np.asarray(desc.force_sensor.measure(force, t, noise[:, 1]), dtype=float)
            if desc.force_sensor is not None
            else np.full(n, math.nan)
        )
        return SimResult(
            t=t,
            u=u,
            u_applied=ua,
            position=y,
            force=fy,
            position_true=pos,
            force_true=force,
            saturated=sat,
            velocity=vel,
        )

    def _contact_loop(self, w: Float1D) -> tuple[Float1D, Float1D, Float1D]:
        lin = self._lin
        n = w.size
        pos = [0.0] * n
        vel = [0.0] * n
        force = [0.0] * n
        x: Sequence[float] = [0.0] * lin.n
        w_prev = 0.0
        for k, wk in enumerate(w.tolist()):
            p, v, f, _ = lin.measure(x, w_prev)
            pos[k], vel[k], force[k] = p, v, f
            x = lin.advance(x, wk)
            w_prev = wk
        return np.asarray(pos), np.asarray(vel), np.asarray(force)


def _dead_zone(dz: DeadZone, v: Float1D) -> Float1D:
    return np.asarray(dz.apply(v), dtype=float)
