"""The candidate library: one plant block per vocabulary effect, added to the nominal model.

Each candidate knows its parameters (names, SI units, bounds), where to start the fit from the
located evidence, and how to put its block into a :class:`ChainModel`.  Like a PySINDy feature
library the candidates are plain objects in a tuple that tests parametrise over.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Protocol, runtime_checkable

import numpy as np

from piezo_ros.diagnose.contact import ContactDynamics
from piezo_ros.diagnose.model import ChainModel, DiscreteLinear

__all__ = [
    "CANDIDATES",
    "VOCABULARY",
    "Candidate",
    "Evidence",
    "candidate_by_name",
    "format_quantity",
    "make_library",
]

VOCABULARY = (
    "hysteresis", "creep", "resonance", "time_delay", "sensor_drift", "saturation",
    "dead_zone", "gain_mismatch", "contact_stiffness",
)  # fmt: skip


@dataclass(frozen=True, eq=False)
class Evidence:
    """What the locate step measured, used for bounds and starts (SI units)."""

    sample_time: float
    duration: float
    x_min: float
    x_max: float
    y_min: float
    y_max: float
    n_inputs: int
    peaks_hz: tuple[float, ...] = ()
    lag_s: float = 0.0
    stiffness: float = 1.0e6
    # levels reached by a share QUANTILES of the samples, from the low and the high end:
    # clipping and contact only act on the extremes, so their starts sit on these levels
    x_low: tuple[float, ...] = ()
    x_high: tuple[float, ...] = ()
    y_high: tuple[float, ...] = ()
    abs_x: tuple[float, ...] = ()
    unit: str = "m"  # of the output: "m" (position) or "N" (force)
    # force output: the actuator voltage where the force leaves zero and the static slope of
    # the force above it [N/V] (nan: not measured); starts of the switched contact block
    x_onset: float = float("nan")
    force_slope: float = float("nan")
    # extremes of the actuator voltage on the training span (nan: not measured)
    x_fit_min: float = float("nan")
    x_fit_max: float = float("nan")

    @property
    def x_span(self) -> float:
        return max(self.x_max - self.x_min, 1e-12)

    @property
    def y_span(self) -> float:
        return max(self.y_max - self.y_min, 1e-15)


@runtime_checkable
class Candidate(Protocol):
    """A vocabulary effect as a parametrised plant block."""

    name: str
    param_names: tuple[str, ...]
    units: tuple[str, ...]
    stage: str  # "input": the actuator side; "linear": the linear part; "output": after it
    nominal_block: bool  # may the nominal identification add it (linear effects are absorbed
    # by the linear order there: creep, an extra mode, a delay)

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]: ...

    def initial_guess(self, ev: Evidence) -> np.ndarray: ...

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel: ...

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]: ...

    def param_units(self, ev: Evidence) -> dict[str, str]:
        """SI unit of every reported parameter ("Y" in ``units`` is the output's unit)."""
        ...

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        """What in the data points to this effect, with the fitted values (report units)."""
        ...


QUANTILES = (0.002, 0.005, 0.01, 0.02, 0.04, 0.07, 0.12, 0.2, 0.3, 0.45)


def format_quantity(value: float, unit: str) -> str:
    """A value in report units: m -> nm / um, N -> mN (and their rates); others as SI."""
    scaled = {
        "m": ((1e-6, 1e9, "nm"), (np.inf, 1e6, "um")),
        "N": ((np.inf, 1e3, "mN"),),
        "m/s": ((1e-6, 1e9, "nm/s"), (np.inf, 1e6, "um/s")),
        "N/s": ((np.inf, 1e3, "mN/s"),),
    }
    for limit, factor, name in scaled.get(unit, ()):
        if abs(value) < limit:
            return f"{value * factor:.3g} {name}"
    return f"{value:.4g} {unit}".strip()


class _Described:
    """Units of the parameters from ``units`` ("Y" = the output unit) plus derived ones."""

    nominal_block = False
    command_free = False  # an effect that does not depend on the command (a sensor's drift)
    # a slow after-motion: under a command of one mean level it is a settling curve in time,
    # which a command-free drift also makes (creep)
    after_motion = False
    acts_on_linear = False  # changes only the linear part's coefficients
    nominal_only = False  # a block of the nominal family, not a sim/real difference

    param_names: tuple[str, ...]
    units: tuple[str, ...]
    derived_units: Mapping[str, str] = MappingProxyType({})

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]:
        """The fitted parameters by name (candidates with derived values override this)."""
        return dict(zip(self.param_names, map(float, theta), strict=True))

    def param_units(self, ev: Evidence) -> dict[str, str]:
        pairs = zip(self.param_names, self.units, strict=True)
        out = {k: u.replace("Y", ev.unit) for k, u in pairs}
        out.update({k: u.replace("Y", ev.unit) for k, u in self.derived_units.items()})
        return out


def _arr(*rows: object) -> np.ndarray:
    return np.atleast_2d(np.array(rows, dtype=float))


def _creep_bank(
    base: ChainModel,
    taus: np.ndarray,
    unit_term: Callable[[float], ChainModel],
    run: Callable[[ChainModel], np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """The base model's output ``run(base)`` and columns of what one first-order creep term
    of unit gain and time constant tau adds to it (the chain is linear in the creep gains, so
    any sum of terms is a linear combination of these columns)."""
    with np.errstate(all="ignore"):
        y0 = run(base)
        cols = [run(unit_term(float(tau))) - y0 for tau in taus]
    return y0, np.column_stack(cols)


def _projected_gains(
    bank: np.ndarray, e: np.ndarray, sets: Sequence[tuple[int, ...]], keep: int
) -> list[tuple[tuple[int, ...], np.ndarray]]:
    """Variable projection: for each set of bank columns (time constants) the gains solved by
    linear least squares on the error; the ``keep`` sets with the smallest residual."""
    scored = []
    for cols in sets:
        a = bank[:, cols]
        if not np.all(np.isfinite(a)):
            continue
        k, *_ = np.linalg.lstsq(a, e, rcond=None)
        scored.append((float(np.sum((e - a @ k) ** 2)), cols, k))
    scored.sort(key=lambda r: r[0])
    return [(cols, k) for _, cols, k in scored[:keep]]


class GainMismatch(_Described):
    """Amplifier/actuator gain error: x -> g x (symmetric in the branches)."""

    name = "gain_mismatch"
    param_names: tuple[str, ...] = ("gain_ratio",)
    units: tuple[str, ...] = ("1",)
    stage = "input"
    derived_units: Mapping[str, str] = MappingProxyType({"amplifier_gain": "V/V"})

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        return np.array([0.2]), np.array([5.0])

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        return _arr([1.0])

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        return model.replace(amp_gain=model.amp_gain * float(theta[0]))

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        return (
            f"error proportional to the model output (gain x{p['gain_ratio']:.4f}), "
            "same on both branches"
        )

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]:
        return {"gain_ratio": float(theta[0]), "amplifier_gain": model.amp_gain * float(theta[0])}


class Hysteresis(_Described):
    """Rate-independent Bouc-Wen loop per input and a gain: x -> g x - h(g x)   (2.1)-(2.2), n=1."""

    name = "hysteresis"
    stage = "input"
    nominal_block = True

    def __init__(self, n_inputs: int = 1, span: float = 1.0) -> None:
        self.n_inputs = n_inputs
        self.span = span
        names = ["gain_ratio"]
        units = ["1"]
        for j in range(n_inputs):
            sfx = f"_{j}" if n_inputs > 1 else ""
            names += [f"alpha{sfx}", f"beta{sfx}", f"gamma_ratio{sfx}"]
            units += ["1", "1/V", "1"]
        self.param_names = tuple(names)
        self.units = tuple(units)
        self.derived_units = {
            f"gamma_{j}" if n_inputs > 1 else "gamma": "1/V" for j in range(n_inputs)
        }

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        a = ev.x_span / 2
        lo = [0.2] + [0.0, 1e-3 / a, -0.95] * self.n_inputs
        hi = [5.0] + [1.5, 30.0 / a, 0.95] * self.n_inputs
        return np.array(lo), np.array(hi)

    @property
    def nfev_per_param(self) -> int:
        """Evaluations per parameter of a refinement: fewer for several inputs (each input
        adds three parameters and every evaluation is a simulation of all of them)."""
        return 60 if self.n_inputs == 1 else 15

    @property
    def refinements(self) -> int | None:
        """Starts refined by least squares (None: the fit's default): the best one only for
        several inputs (its refinement is ten parameters over every input's loop; on the
        mirror pair the two best starts end at the same optimum to 2e-9 of the cost)."""
        return 1 if self.n_inputs > 1 else None

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        a = ev.x_span / 2
        rows = []
        # several inputs: the grid's corners only (each start is a full MIMO simulation)
        mimo = self.n_inputs > 1
        for al in (0.05, 0.5) if mimo else (0.05, 0.2, 0.5):
            for be in (0.6, 3.5) if mimo else (0.6, 1.5, 3.5):
                for ga in (-0.3, 0.5):
                    # the linear part already holds the loop's mean slope: start compensated
                    rows.append([1.0 / (1.0 - 0.5 * al)] + [al, be / a, ga] * self.n_inputs)
        return np.array(rows)

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        bw = np.asarray(theta[1:], dtype=float).reshape(-1, 3).copy()
        bw[:, 2] = bw[:, 2] * bw[:, 1]  # gamma = ratio * beta keeps beta > |gamma| (bounded loop)
        return model.replace(
            amp_gain=model.amp_gain * float(theta[0]), bouc_wen=tuple(bw.ravel().tolist())
        )

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        return "rising and falling branches split at equal command (a gain error would not)"

    def jacobian(
        self, base: ChainModel, theta: np.ndarray, u: np.ndarray, t: np.ndarray
    ) -> np.ndarray | None:
        """d y / d theta (N, p) of ``apply(base, theta).simulate(u)``, exact: the loops'
        sensitivities (``ChainModel.bouc_wen_tangents``) through the linear rest of the
        chain, one filter per input and column instead of a simulation per column; None
        when the chain is not linear after the actuator or not in the loop's gain."""
        m = self.apply(base, theta)
        tangents = m.bouc_wen_tangents(u)
        if tangents is None:
            return None
        d_bw, d_gain = tangents
        rows = np.asarray(theta[1:], dtype=float).reshape(-1, 3)
        out = np.zeros((u.shape[0], theta.size))
        for j in range(d_bw.shape[1]):
            k = j % rows.shape[0]
            beta, ratio = rows[k, 1], rows[k, 2]
            # theta: gain ratio (times amp_gain), alpha, beta, gamma / beta of the row
            cols = (
                (0, d_gain[:, j] * base.amp_gain),
                (1 + 3 * k, d_bw[:, j, 0]),
                (2 + 3 * k, d_bw[:, j, 1] + ratio * d_bw[:, j, 2]),
                (3 + 3 * k, beta * d_bw[:, j, 2]),
            )
            for col, dx in cols:
                dy = m.output_tangent(dx, j, t)
                if dy is None:
                    return None
                out[:, col] += dy
        return out

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]:
        out = dict(zip(self.param_names, map(float, theta), strict=False))
        bw = np.asarray(theta[1:], dtype=float).reshape(-1, 3)
        for j in range(bw.shape[0]):
            sfx = f"_{j}" if bw.shape[0] > 1 else ""
            out[f"gamma{sfx}"] = float(bw[j, 2] * bw[j, 1])
        return out


class Creep(_Described):
    """Slow after-motion following the input history: y -> y + k lowpass_tau(y)."""

    name = "creep"
    param_names: tuple[str, ...] = ("gain", "time_constant")
    units: tuple[str, ...] = ("1", "s")
    stage = "output"
    after_motion = True

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        return np.array([-0.5, 5 * ev.sample_time]), np.array([1.0, 2.0 * ev.duration])

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        taus = np.geomspace(20 * ev.sample_time, 0.5 * ev.duration, 5)
        return np.array([[k, t] for t in taus for k in (0.05,)])

    def data_starts(
        self, base: ChainModel, u: np.ndarray, y: np.ndarray, idx: np.ndarray, ev: Evidence
    ) -> np.ndarray:
        """The gain solved linearly for each time constant of a grid over the bounds: the
        error is linear in the gain, so the grid finds the time scale the fixed starts miss."""
        lo, hi = self.bounds(ev)
        taus = np.geomspace(lo[1], hi[1], 14)
        # an output block: the dynamics' response is computed once (a switched contact's
        # simulation is sample by sample)
        resp = base.respond(base.actuator(u))
        t = np.arange(u.shape[0]) * base.sample_time
        y0, bank = _creep_bank(
            base,
            taus,
            lambda tau: self.apply(base, np.array([1.0, tau])),
            lambda m: m.output_side(resp, t),
        )
        e = (y - y0)[idx]
        best = _projected_gains(bank[idx], e, [(i,) for i in range(taus.size)], keep=3)
        return np.array([[k[0], taus[c[0]]] for c, k in best]).reshape(-1, 2)

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        return model.replace(creep=(float(theta[0]), float(theta[1])))

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        return f"error follows the input history, time constant {p['time_constant']:.3g} s"

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]:
        return {"gain": float(theta[0]), "time_constant": float(theta[1])}


class CreepTwoTerm(_Described):
    """Creep as two first-order terms (a fast and a slow one), y -> y + sum_i k_i lowpass_i(y).

    Why beside the one-term form: creep follows a log law over decades (book ch. 2-3); one
    time constant fits one decade, two fit the span of a record.  Put into the linear part
    (the filters multiply it), so the chain stays one linear block.
    """

    name = "creep"
    param_names: tuple[str, ...] = (
        "gain_fast",
        "time_constant_fast",
        "gain_slow",
        "time_constant_slow",
    )
    units: tuple[str, ...] = ("1", "s", "1", "s")
    stage = "linear"
    after_motion = True
    acts_on_linear = True  # no effect on a model whose dynamics are the switched contact
    derived_units: Mapping[str, str] = MappingProxyType({"gain": "1", "time_constant": "s"})

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        T, d = ev.sample_time, ev.duration
        return (
            np.array([-0.5, 3 * T, -0.5, 0.02 * d]),
            np.array([1.0, max(0.1 * d, 4 * T), 1.0, 3.0 * d]),
        )

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        T, d = ev.sample_time, ev.duration
        fast = (max(20 * T, 0.003 * d), 0.02 * d)
        slow = (0.15 * d, 0.8 * d)
        return np.array([[0.03, tf, 0.03, ts] for tf in fast for ts in slow])

    def data_starts(
        self, base: ChainModel, u: np.ndarray, y: np.ndarray, idx: np.ndarray, ev: Evidence
    ) -> np.ndarray:
        """Both gains solved linearly for every pair (fast, slow) of a grid of time constants
        over the bounds (variable projection): a creep spread over decades has no one pair of
        time scales a few fixed starts lie near, and a local fit from a far start stops worse
        than the one-term creep it contains."""
        lo, hi = self.bounds(ev)
        taus = np.geomspace(lo[1], hi[3], 16)
        y0, bank = _creep_bank(
            base,
            taus,
            lambda tau: self.apply(base, np.array([1.0, tau, 0.0, tau])),
            lambda m: m.simulate(u),
        )
        e = (y - y0)[idx]
        fast = [i for i, t in enumerate(taus) if t <= hi[1]]
        slow = [i for i, t in enumerate(taus) if t >= lo[3]]
        sets = [(i, j) for i in fast for j in slow if taus[j] > taus[i]]
        best = _projected_gains(bank[idx], e, sets, keep=3)
        return np.array([[k[0], taus[c[0]], k[1], taus[c[1]]] for c, k in best]).reshape(-1, 4)

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        lin = model.linear
        k1, t1, k2, t2 = (float(x) for x in theta)
        a1 = float(np.exp(-lin.sample_time / max(t1, 1e-12)))
        a2 = float(np.exp(-lin.sample_time / max(t2, 1e-12)))
        den = np.convolve([1.0, -a1], [1.0, -a2])
        num = (
            den
            + k1 * (1 - a1) * np.array([1.0, -a2, 0.0])
            + k2 * (1 - a2) * np.array([1.0, -a1, 0.0])
        )
        b = np.array([np.convolve(lin.b[j], num) for j in range(lin.n_inputs)])
        return model.replace(linear=DiscreteLinear(b, np.convolve(lin.a, den), lin.sample_time))

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        return (
            f"error follows the input history over two time scales, "
            f"{p['time_constant_fast']:.3g} s (gain {p['gain_fast']:.3g}) and "
            f"{p['time_constant_slow']:.3g} s (gain {p['gain_slow']:.3g})"
        )

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]:
        out = dict(zip(self.param_names, map(float, theta), strict=True))
        # the one-term summary: total gain, time constant of the dominant term
        out["gain"] = out["gain_fast"] + out["gain_slow"]
        fast = abs(out["gain_fast"]) >= abs(out["gain_slow"])
        out["time_constant"] = out["time_constant_fast" if fast else "time_constant_slow"]
        return out


class Resonance(_Described):
    """An unmodelled lightly damped mode in series: y -> y + c (H(q) - 1) y, H a unit-gain
    2nd order (a mode of the mount or sensor that the whole output passes through)."""

    name = "resonance"
    param_names: tuple[str, ...] = ("frequency", "damping_ratio", "participation")
    units: tuple[str, ...] = ("Hz", "1", "1")
    stage = "output"

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        return (
            np.array([2.0 / ev.duration, 0.002, 0.0]),
            np.array([0.45 / ev.sample_time, 0.3, 3.0]),
        )

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        peaks = ev.peaks_hz or (0.05 / ev.sample_time,)
        rows = [[f, z, 0.3] for f in peaks[:3] for z in (0.02, 0.1)]
        # and a grid over the band: an extra mode that takes gain from the first one makes the
        # error ring at the first mode, not at its own frequency, so no error peak marks it
        lo = max(20.0 / ev.duration, 0.005 / ev.sample_time)
        rows += [[f, 0.02, 0.3] for f in np.geomspace(lo, 0.4 / ev.sample_time, 8)]
        return np.array(rows)

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        return model.replace(mode=(float(theta[0]), float(theta[1]), float(theta[2])))

    def at_edge(self, theta: np.ndarray, ev: Evidence) -> bool:
        """A fit at the top of the band or of the damping range is no resonance: a mode there
        with the highest damping allowed only shapes the phase (a delay's lag does that)."""
        _, hi = self.bounds(ev)
        return bool(theta[0] >= 0.97 * hi[0] or theta[1] >= 0.97 * hi[1])

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        peaks = ", ".join(f"{x:.0f}" for x in ev.peaks_hz) or "none"
        return (
            f"error rings at {p['frequency']:.1f} Hz (damping {p['damping_ratio']:.3f}); "
            f"PSD peaks at {peaks} Hz"
        )


class ModalResonance(Resonance):
    """An unmodelled mode in the modal sum (how a structure's extra mode enters):
    G -> (1 - c) G + c G(0) H, H = w^2 / (s^2 + 2 zeta w s + w^2) ZOH at the sample time.

    Why beside the series form: an extra mode above the first one is driven by the actuator,
    not by the (already attenuated) output of the first mode, so y + c (H - 1) y cannot reach
    it; both keep the static gain.  The linear part grows by two poles.
    """

    stage = "linear"  # changes the linear part: every evaluation is a full simulation
    acts_on_linear = True

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        return (
            super().explain(p, ev) + f"; a mode beside the first one (share "
            f"{p['participation']:.3f} of the static gain)"
        )

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = super().bounds(ev)
        lo[2], hi[2] = -0.5, 0.95  # the first mode keeps a positive share of the gain
        return lo, hi

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        f, zeta, c = float(theta[0]), float(theta[1]), float(theta[2])
        lin = model.linear
        w = 2.0 * np.pi * min(f, 0.49 / lin.sample_time)
        mode = DiscreteLinear.from_tf(
            np.array([w * w]), np.array([1.0, 2.0 * zeta * w, w * w]), lin.sample_time
        )
        hb, ha = mode.b[0], mode.a
        dc = lin.dc_gains()
        dc = np.where(np.isfinite(dc), dc, 0.0)
        nums = [
            np.polyadd((1.0 - c) * np.convolve(lin.b[j], ha), c * dc[j] * np.convolve(hb, lin.a))
            for j in range(lin.n_inputs)
        ]
        width = max(len(x) for x in nums)
        b = np.array([np.pad(x, (width - len(x), 0)) for x in nums])
        return model.replace(linear=DiscreteLinear(b, np.convolve(lin.a, ha), lin.sample_time))


class TimeDelay(_Described):
    """A transport delay on the command [s] (shifts the input cross-correlation)."""

    name = "time_delay"
    param_names: tuple[str, ...] = ("delay",)
    units: tuple[str, ...] = ("s",)
    stage = "input"

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        return np.array([0.0]), np.array([60 * ev.sample_time])

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        grid = [ev.lag_s] + [k * ev.sample_time for k in (0.5, 1.5, 3, 6, 12, 25)]
        return np.array([[max(g, 0.0)] for g in grid])

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        return model.replace(delay=model.delay + max(float(theta[0]), 0.0))

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        return (
            f"real output lags the model by {p['delay'] * 1e3:.3f} ms "
            f"(cross-correlation peak {ev.lag_s * 1e3:.3f} ms)"
        )

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]:
        return {"delay": float(theta[0])}


class SensorDrift(_Described):
    """Measurement drift following time only: y -> y + rate t + offset."""

    name = "sensor_drift"
    param_names: tuple[str, ...] = ("rate", "offset")
    units: tuple[str, ...] = ("Y/s", "Y")
    stage = "output"
    nominal_block = True
    command_free = True

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        r = 10 * ev.y_span / ev.duration
        return np.array([-r, -ev.y_span]), np.array([r, ev.y_span])

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        return _arr([0.0, 0.0])

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        return model.replace(
            drift=model.drift + float(theta[0]), offset=model.offset + float(theta[1])
        )

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        rate = format_quantity(p["rate"], f"{ev.unit}/s")
        return f"error trend {rate} independent of the command"

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]:
        return {"rate": float(theta[0]), "offset": float(theta[1])}


class SensorDriftSettling(_Described):
    """Measurement drift that settles, following time only: y -> y + a (1 - exp(-t / tau)).

    Why beside the linear form: a sensor warming up drifts towards a level; over a record of a
    few time constants that is no line, and the creep block (a low-pass of the output) is the
    only other block that makes such a curve, so without this form it is named creep.
    """

    name = "sensor_drift"
    param_names: tuple[str, ...] = ("amplitude", "time_constant")
    units: tuple[str, ...] = ("Y", "s")
    stage = "output"
    command_free = True
    derived_units: Mapping[str, str] = MappingProxyType({"rate": "Y/s"})

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        a = 2.0 * ev.y_span
        return np.array([-a, 0.01 * ev.duration]), np.array([a, 5.0 * ev.duration])

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        return np.array([[0.0, f * ev.duration] for f in (0.1, 0.3, 1.0)])

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        return model.replace(drift_exp=(float(theta[0]), float(theta[1])))

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        amp = format_quantity(p["amplitude"], ev.unit)
        return (
            f"error settles towards {amp} with time constant {p['time_constant']:.3g} s, "
            "independent of the command"
        )

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]:
        amp, tau = float(theta[0]), float(theta[1])
        return {"amplitude": amp, "time_constant": tau, "rate": amp / tau}


class Saturation(_Described):
    """Amplifier output limits [V]: the actuator clips (command-level dependent)."""

    name = "saturation"
    param_names: tuple[str, ...] = ("lower_limit", "upper_limit")
    units: tuple[str, ...] = ("V", "V")
    stage = "input"
    nominal_block = True

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        # a limit may sit far inside the recorded command's range: under feedback a clipped
        # amplifier lets the controller's integrator wind the command up well beyond it
        s = ev.x_span
        return (
            np.array([ev.x_min - 0.05 * s, ev.x_min + 0.1 * s]),
            np.array([ev.x_max - 0.1 * s, ev.x_max + 0.05 * s]),
        )

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        s = ev.x_span
        lo_free, hi_free = self._free(ev)
        # one side at a time (an inactive limit has no gradient), then both at equal shares
        # quantile levels, and levels just inside the training span's extremes (a clipped
        # excitation piles samples on its extremes, so the extreme quantiles are coarse there;
        # a small clip touches only the few highest samples)
        fr = (0.001, 0.004, 0.012, 0.025, 0.045)
        x_lo = ev.x_fit_min if np.isfinite(ev.x_fit_min) else ev.x_min
        x_hi = ev.x_fit_max if np.isfinite(ev.x_fit_max) else ev.x_max
        lows = sorted({*ev.x_low[:8], *(x_lo + f * s for f in fr)})
        highs = sorted({*ev.x_high[:8], *(x_hi - f * s for f in fr)}, reverse=True)
        m = min(len(lows), len(highs))
        lows, highs = lows[:m], highs[:m]
        rows = [[lo, hi_free] for lo in lows] + [[lo_free, hi] for hi in highs]
        rows += [
            [lo, hi] if hi > lo else [lo_free, hi_free] for lo, hi in zip(lows, highs, strict=True)
        ]
        return np.array(rows)

    @staticmethod
    def _free(ev: Evidence) -> tuple[float, float]:
        """Limits beyond every recorded command: inactive."""
        return ev.x_min - 0.04 * ev.x_span, ev.x_max + 0.04 * ev.x_span

    def simpler(self, theta: np.ndarray, ev: Evidence) -> np.ndarray:
        """The fit with one limit made inactive: a limit the training span barely touches is
        otherwise left wherever the optimiser stopped, and clips a held-out span that goes
        further."""
        lo_free, hi_free = self._free(ev)
        return np.array([[lo_free, theta[1]], [theta[0], hi_free]])

    def extra_starts(self, starts: np.ndarray, costs: np.ndarray) -> np.ndarray:
        """Both limits at once: the best lower-only start joined with the best upper-only one.

        The limits act on disjoint samples, so each is best located on its own.
        """
        k = len(starts) // 3
        if k == 0:
            return np.zeros((0, 2))
        lo = starts[int(np.argmin(costs[:k])), 0]
        hi = starts[k + int(np.argmin(costs[k : 2 * k])), 1]
        return np.array([[lo, hi]]) if hi > lo else np.zeros((0, 2))

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        lo, hi = float(theta[0]), float(theta[1])
        if model.limits is not None:
            lo, hi = max(lo, model.limits[0]), min(hi, model.limits[1])
        return model.replace(limits=(lo, max(hi, lo)))

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        return (
            f"output stops following the command outside [{p['lower_limit']:.3g}, "
            f"{p['upper_limit']:.3g}] V"
        )

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]:
        return {"lower_limit": float(theta[0]), "upper_limit": float(theta[1])}


class DeadZone(_Described):
    """A band around zero actuator voltage that does not move the stage [V half-width]."""

    name = "dead_zone"
    param_names: tuple[str, ...] = ("half_width",)
    units: tuple[str, ...] = ("V",)
    stage = "input"
    nominal_block = True

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        return np.array([0.0]), np.array([0.4 * ev.x_span])

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        q = [v for v in ev.abs_x if 0.0 < v < 0.4 * ev.x_span]
        return np.array([[f * ev.x_span] for f in (0.005, 0.02, 0.05, 0.12)] + [[v] for v in q])

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        return model.replace(dead_zone=model.dead_zone + max(float(theta[0]), 0.0))

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        return f"no motion within +/-{p['half_width']:.3g} V of zero actuator voltage"

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]:
        return {"half_width": float(theta[0])}


class ContactStiffness(_Described):
    """An object met at ``position``: beyond it the motion is compressed by the contact spring."""

    name = "contact_stiffness"
    param_names: tuple[str, ...] = ("position", "compliance_ratio")
    units: tuple[str, ...] = ("Y", "1")
    stage = "output"
    nominal_block = True
    derived_units: Mapping[str, str] = MappingProxyType({"stiffness": "N/m"})

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        return np.array([ev.y_min, 0.15]), np.array([ev.y_max, self._max_ratio(ev)])

    @staticmethod
    def _max_ratio(ev: Evidence) -> float:
        # a position beyond the object can only be compressed (ratio < 1); a contact force
        # scales with the changed stiffness either way (a stiffer object: ratio > 1)
        return 3.0 if ev.unit == "N" else 0.97

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        levels = [ev.y_min + q * ev.y_span for q in (0.4, 0.6, 0.8, 0.92)] + list(ev.y_high[:8])
        ratios = (0.3, 0.55, 0.8) + ((1.05, 1.3) if self._max_ratio(ev) > 1.0 else ())
        if ev.unit == "N":  # the force starts at the lowest level: the contact's onset
            levels = [ev.y_min, *levels]
        return np.array([[p, r] for p in levels for r in ratios])

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        return model.replace(contact=(float(theta[0]), float(theta[1])))

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        level = format_quantity(p["position"], ev.unit)
        return f"output compressed above {level} (compliance ratio {p['compliance_ratio']:.3f})"

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]:
        ratio = float(theta[1])
        return {
            "position": float(theta[0]),
            "compliance_ratio": ratio,
            "stiffness": model.stiffness * (1.0 / ratio - 1.0),
        }


class SwitchedContact(_Described):
    """The nominal family's contact for a force output: the switched contact dynamics
    (``piezo_ros.diagnose.contact``) in place of the linear part, fitted from the force.

    Parametrised by what the force shows directly: the static slope above the onset, the
    actuator voltage of the onset, the stiffness ratio object / tip, the free tip mode and the
    contact's damping time; ``apply`` maps them to the block's (g, c0, rho, eps).
    """

    name = "switched_contact"  # a nominal block, not a vocabulary effect
    param_names: tuple[str, ...] = (
        "force_slope", "onset_voltage", "stiffness_ratio", "tip_frequency", "tip_damping",
        "damping_time",
    )  # fmt: skip
    units: tuple[str, ...] = ("Y/V", "V", "1", "Hz", "1", "s")
    stage = "linear"
    nominal_block = True
    nominal_only = True
    nfev_per_param = 8  # each evaluation is a switched (sample by sample) simulation

    def _slope(self, ev: Evidence) -> float:
        s = ev.force_slope
        return s if np.isfinite(s) and s > 0 else ev.y_span / ev.x_span

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        s, T = self._slope(ev), ev.sample_time
        return (
            np.array([0.2 * s, ev.x_min - 0.5 * ev.x_span, 0.0, 2.0 / ev.duration, 0.01, 0.0]),
            np.array([5.0 * s, ev.x_max, 300.0, 0.45 / T, 1.5, 2.0 * T]),
        )

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        s, T = self._slope(ev), ev.sample_time
        x_on = ev.x_onset if np.isfinite(ev.x_onset) else ev.x_min + 0.5 * ev.x_span
        return np.array(
            [[s, x_on, rho, f * 0.5 / T, 0.3, 0.02 * T] for rho in (2.0, 10.0, 40.0)
             for f in (0.1, 0.3, 0.6)]
        )  # fmt: skip

    @staticmethod
    def block(theta: np.ndarray, sample_time: float) -> ContactDynamics:
        s, x_on, rho, f0, zeta, eps = (float(x) for x in theta)
        g = s * (1.0 + rho)
        return ContactDynamics(f0, zeta, g, g * x_on, rho, eps, sample_time)

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        return model.replace(contact_dynamics=self.block(theta, model.sample_time))

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        return (
            f"force only beyond {p['onset_voltage']:.3g} V of actuator voltage, in contact "
            f"another linear system (object / tip stiffness {p['stiffness_ratio']:.3g})"
        )


class ContactStiffnessChange(_Described):
    """A changed object stiffness k -> r k in the nominal switched contact (force output).

    Why a candidate of its own: with the contact in the nominal model a stiffer or softer
    object is one parameter of it (the force's slope, onset and contact mode move together);
    on a model without the switched contact it changes nothing and is never selected.
    """

    name = "contact_stiffness"
    param_names: tuple[str, ...] = ("stiffness_ratio",)
    units: tuple[str, ...] = ("1",)
    stage = "linear"

    def bounds(self, ev: Evidence) -> tuple[np.ndarray, np.ndarray]:
        return np.array([0.1]), np.array([10.0])

    def initial_guess(self, ev: Evidence) -> np.ndarray:
        return np.array([[0.6], [0.9], [1.1], [1.6]])

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        cd = model.contact_dynamics
        if cd is None:
            return model
        return model.replace(contact_dynamics=cd.with_stiffness_ratio(float(theta[0])))

    def explain(self, p: dict[str, float], ev: Evidence) -> str:
        return (
            f"force slope, onset and contact mode change together: object stiffness "
            f"x{p['stiffness_ratio']:.3f}"
        )

    def report(self, model: ChainModel, theta: np.ndarray, ev: Evidence) -> dict[str, float]:
        return {"stiffness_ratio": float(theta[0])}


CANDIDATES: tuple[Candidate, ...] = (
    Hysteresis(), Creep(), CreepTwoTerm(), Resonance(), ModalResonance(), TimeDelay(),
    SensorDrift(), SensorDriftSettling(), Saturation(), DeadZone(), GainMismatch(),
    ContactStiffness(),
)  # fmt: skip
# only for a force output (a contact force): the switched contact and its stiffness change
FORCE_CANDIDATES: tuple[Candidate, ...] = (SwitchedContact(), ContactStiffnessChange())


def make_library(ev: Evidence) -> tuple[Candidate, ...]:
    """The library sized for one diagnosis (hysteresis radii follow the actuator span)."""
    extra = FORCE_CANDIDATES if ev.unit == "N" and ev.n_inputs == 1 else ()
    lib = tuple(
        Hysteresis(ev.n_inputs, ev.x_span) if c.name == "hysteresis" else c
        for c in (*CANDIDATES, *extra)
    )
    if ev.n_inputs > 1:  # hysteresis in feedback form (fitted on periodic records only)
        from piezo_ros.diagnose.feedback import FeedbackHysteresis

        lib += (FeedbackHysteresis(),)
    return lib


def candidate_by_name(name: str, ev: Evidence | None = None) -> Candidate:
    """The library entry for a vocabulary name (hysteresis sized by ``ev``)."""
    if name == "hysteresis":
        return Hysteresis(ev.n_inputs, ev.x_span) if ev is not None else Hysteresis()
    for cand in CANDIDATES:
        if cand.name == name:
            return cand
    msg = f"unknown effect {name!r}; vocabulary: {', '.join(VOCABULARY)}"
    raise KeyError(msg)
