"""Independent sim/real pairs for piezo-diagnose: the real side from ``physics.Plant``.

Why a second generator: ``diagnose.make_case`` draws its real plants from the same ``ChainModel``
blocks the candidates fit, so a benchmark on it can flatter the tool.  Here the real plant is
the package's simulator (``physics.Plant``) or code of this module, in forms the candidates do
not parametrise: Prandtl-Ishlinskii operators and Bouc-Wen loops of exponent 2, creep as many
first-order terms spread over decades (log law) or two time constants acting on the actuator
voltage, an extra continuous-time mode in the modal sum (ZOH by the physics core), delays of a
fraction of a sample (the plant run at a finer rate), asymmetric dead zones, amplifier clipping,
exponential sensor drift, coloured sensor noise with quantisation, closed loops under the
package's PID / DSMC / IODSMC, and a gripper whose output is the contact force.

The sim side is the nominal plant (effect absent) in the same experiment: the same command in
open loop, the same reference and controller in closed loop, its own noise realisation.

Seeds: the TUNING part (``part="tuning"``) may be looked at while developing the method; the
SEALED part (``part="sealed"``) is drawn from a disjoint seed range and is only ever run whole,
by the benchmark, and reported separately.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy import signal

from piezo_ros.diagnose.align import Recording
from piezo_ros.physics import (
    Amplifier,
    BoucWen,
    Contact,
    Creep,
    DeadZone,
    Delay,
    LinearDynamics,
    Mode,
    Plant,
    PlantDescription,
    PrandtlIshlinskii,
    Sensor,
)

__all__ = ["FAMILIES", "IndependentCase", "case_list", "make_independent_case"]

# family -> the vocabulary names it counts as (a pair lists both)
FAMILIES: dict[str, tuple[str, ...]] = {
    "hysteresis_pi": ("hysteresis",),
    "hysteresis_bw": ("hysteresis",),
    "hysteresis_bw2": ("hysteresis",),
    "creep_log": ("creep",),
    "creep_two_tau": ("creep",),
    "resonance_mode": ("resonance",),
    "delay_fractional": ("time_delay",),
    "drift_linear": ("sensor_drift",),
    "drift_exponential": ("sensor_drift",),
    "saturation_clip": ("saturation",),
    "dead_zone_asym": ("dead_zone",),
    "gain_error": ("gain_mismatch",),
    "gripper_contact": ("contact_stiffness",),
    "gripper_force_drift": ("sensor_drift",),
    "pair_hysteresis_creep": ("hysteresis", "creep"),
    "pair_resonance_drift": ("resonance", "sensor_drift"),
    "none": (),
    "none_closed": (),
    "gripper_none": (),
}

# first seed of each part; "sealed_seen_1200k" (1 200 000+), "sealed_seen_1100k"
# (1 100 000+), "sealed_seen_1000k" (1 000 000+), "sealed_seen" (900 000+) and
# "sealed_seen_old" (800 000+) were each run whole once by earlier versions of the method and
# are kept beside the fresh "sealed" range only as second, no longer blind, looks
_PART_OFFSETS = {
    "tuning": 0,
    "sealed": 1_300_000,
    "sealed_seen_1200k": 1_200_000,
    "sealed_seen_1100k": 1_100_000,
    "sealed_seen_1000k": 1_000_000,
    "sealed_seen": 900_000,
    "sealed_seen_old": 800_000,
}
_CONTROLLERS = ("pid", "dsmc", "iodsmc")


@dataclass
class IndependentCase:
    """One pair: aligned recordings, the truth, and how the case was built."""

    seed: int
    part: str
    family: str
    truth: tuple[str, ...]
    sim: Recording
    real: Recording
    noise_rms: float
    unit: str
    controller: str
    target_ratio: float
    effect_rms: float
    info: dict[str, float | str] = field(default_factory=dict)


def case_list(n: int, part: str) -> list[tuple[int, str]]:
    """``n`` (seed, family) rows cycling through all families; seeds disjoint per part."""
    if part not in _PART_OFFSETS:
        raise ValueError(f"part must be one of {', '.join(_PART_OFFSETS)}, got {part!r}")
    fams = list(FAMILIES)
    base = _PART_OFFSETS[part]
    return [(base + i, fams[i % len(fams)]) for i in range(n)]


# ---------------------------------------------------------------------------------- sensor
@dataclass
class _Sensor:
    """White + first-order coloured noise, optional drift, quantisation (own code)."""

    white: float
    coloured: float
    pole: float
    quant: float
    drift: Callable[[np.ndarray], np.ndarray] | None = None

    def noise(self, rng: np.random.Generator, n: int) -> np.ndarray:
        w = rng.standard_normal(n) * self.white
        c = (
            signal.lfilter([math.sqrt(1 - self.pole**2)], [1.0, -self.pole], rng.standard_normal(n))
            * self.coloured
        )
        return w + c

    def measure(self, x: np.ndarray, t: np.ndarray, noise: np.ndarray) -> np.ndarray:
        y = x + noise + (self.drift(t) if self.drift is not None else 0.0)
        return self.quant * np.rint(y / self.quant) if self.quant > 0 else y

    @property
    def rms(self) -> float:
        return math.sqrt(self.white**2 + self.coloured**2 + self.quant**2 / 12.0)


# --------------------------------------------------------------------- own input-side code
class _BoucWen2:
    """Bouc-Wen loop with exponent n = 2 on the command: dh = alpha dv - beta |dv| |h| h -
    gamma dv h^2, explicit Euler in ``sub`` sub-steps per sample (independent of the physics
    core's exact n = 1 solution); the output is v - h."""

    def __init__(self, alpha: float, beta: float, gamma: float, sub: int = 8) -> None:
        self.alpha, self.beta, self.gamma, self.sub = alpha, beta, gamma, sub
        self.reset()

    def reset(self) -> None:
        self.h = 0.0
        self.prev: float | None = None

    def step(self, v: float) -> float:
        dv = 0.0 if self.prev is None else (v - self.prev) / self.sub
        h = self.h
        for _ in range(self.sub):
            h += self.alpha * dv - self.beta * abs(dv) * abs(h) * h - self.gamma * dv * h * h
        self.h, self.prev = h, v
        return v - h

    def __call__(self, u: np.ndarray) -> np.ndarray:
        self.reset()
        out = np.array([self.step(float(v)) for v in u])
        self.reset()
        return out


# ------------------------------------------------------------------------------- plants
@dataclass
class _Spec:
    """Everything a run needs: the physics description, sub-rate, own blocks, output."""

    desc: PlantDescription
    sub: int = 1
    pre: _BoucWen2 | None = None  # own input-side block on the commands
    output: str = "position"


def _stage(rng: np.random.Generator, T: float, sub: int) -> PlantDescription:
    f0 = float(rng.uniform(120.0, max(150.0, min(1200.0, 0.15 / T))))
    zeta = float(rng.choice([rng.uniform(0.02, 0.08), rng.uniform(0.1, 0.4)]))
    dc = float(rng.uniform(0.3e-6, 0.8e-6))  # m per actuator volt
    modes = (Mode(dc, f0, zeta),)
    return PlantDescription(
        name="independent_stage",
        sample_time=T / sub,
        amplifier=Amplifier(v_min=-50.0, v_max=50.0, gain=10.0),
        dynamics=LinearDynamics(modes=modes),
        sensor=Sensor(),
    )


def _gripper(rng: np.random.Generator, T: float) -> PlantDescription:
    f0 = float(rng.uniform(200.0, 320.0))
    dc = float(rng.uniform(1.3e-6, 1.9e-6))
    return PlantDescription(
        name="independent_gripper",
        sample_time=T,
        amplifier=Amplifier(v_min=-2.0, v_max=10.0, gain=10.0),
        dynamics=LinearDynamics(modes=(Mode(dc, f0, float(rng.uniform(0.25, 0.4))),)),
        sensor=Sensor(),
        force_sensor=Sensor(),
        contact=Contact(
            object_position=float(rng.uniform(40e-6, 70e-6)),
            stiffness=float(rng.uniform(5e3, 2e4)),
            tip_stiffness=float(rng.uniform(0.7e3, 1.5e3)),
            damping=float(rng.uniform(0.1, 0.5)),
        ),
    )


def _contact_substeps(desc: PlantDescription, T: float) -> int:
    """Plant steps per sample so the stiffest contact mode sits far below the internal Nyquist."""
    ct = desc.contact
    assert ct is not None
    f0 = max(m.natural_frequency for m in desc.dynamics.modes)
    f_contact = f0 * math.sqrt(1.0 + 1.7 * ct.stiffness / ct.tip_stiffness)
    return max(1, math.ceil(32.0 * f_contact * T))


def _simulate(spec: _Spec, u: np.ndarray) -> np.ndarray:
    """Noise-free open-loop output (true position [m] or contact force [N]) per command."""
    v = spec.pre(u) if spec.pre is not None else u
    res = Plant(spec.desc).simulate(np.repeat(v, spec.sub))
    out = res.force_true if spec.output == "force" else res.position_true
    return np.asarray(out[:: spec.sub], dtype=float)


def _closed_loop(
    spec: _Spec, sensor: _Sensor, ctrl: Any, r: np.ndarray, noise: np.ndarray, T: float
) -> tuple[np.ndarray, np.ndarray]:
    """The controller on the plant sample by sample (position loop); returns (u, y)."""
    plant = Plant(spec.desc)
    n = r.size
    u = np.empty(n)
    x = np.empty(n)
    ctrl.reset(plant.peek().position_true, 0.0)
    if spec.pre is not None:
        spec.pre.reset()
    t = np.arange(n) * T
    for k in range(n):
        x[k] = plant.peek().position_true
        y_k = float(sensor.measure(x[k : k + 1], t[k : k + 1], noise[k : k + 1])[0])
        u[k] = ctrl.update(r[k], y_k, r[min(k + 1, n - 1)]).u
        v = spec.pre.step(u[k]) if spec.pre is not None else u[k]
        for _ in range(spec.sub):
            plant.step(v)
    return u, sensor.measure(x, t, noise)


# ------------------------------------------------------------------------------ excitation
def _excitation(
    rng: np.random.Generator, n: int, T: float, lo: float, hi: float, periodic: bool
) -> np.ndarray:
    """Multisine / triangle / steps / band-limited noise between lo and hi [V]."""
    t = np.arange(n) * T
    dur = n * T
    n_per = n // int(rng.choice([2, 3, 4])) if periodic else n
    tp = t[:n_per]
    dp = n_per * T
    kind = rng.choice(["multisine", "triangle_steps", "noise_steps"])
    if kind == "multisine":
        k = np.unique(rng.integers(1, max(3, int(0.2 * dp / T / 50)), 12))
        x = sum(
            np.sin(2 * np.pi * kk / dp * tp + rng.uniform(0, 2 * np.pi)) / math.sqrt(kk) for kk in k
        )
    elif kind == "triangle_steps":
        f = rng.uniform(2, 6) / dp
        x = (2 / np.pi) * np.arcsin(np.sin(2 * np.pi * f * tp))
        edges = np.sort(rng.choice(np.arange(1, n_per - 1), int(rng.integers(3, 7)), replace=False))
        for e in edges:
            x[e:] += rng.uniform(-0.3, 0.3)
    else:
        w = rng.standard_normal(n_per)
        bb, aa = signal.butter(2, min(0.4, rng.uniform(30, 150) * 2 * T))
        x = signal.lfilter(bb, aa, w)
        x = x / max(np.std(x), 1e-12) * 0.4 + 0.6 * np.sin(2 * np.pi * rng.uniform(1, 3) / dp * tp)
    x = np.asarray(x, dtype=float)
    x = (x - x.min()) / max(np.ptp(x), 1e-12)
    if periodic:
        x = np.tile(x, n // n_per + 1)[:n]
    # from rest: the record starts at 0 V (the plant at rest) and fades in over 5 %
    fade = 0.5 - 0.5 * np.cos(np.pi * np.clip(t / (0.05 * dur), 0.0, 1.0))
    return fade * (lo + (hi - lo) * x)


# ----------------------------------------------------------------------------- effects
def _with_effect(
    spec: _Spec, family: str, s: float, d: dict[str, Any], T: float, dur: float
) -> tuple[_Spec, Callable[[np.ndarray], np.ndarray] | None]:
    """The real plant with effect strength ``s`` in [0, 1]; also a sensor drift if any."""
    desc = spec.desc
    if family == "hysteresis_pi":
        span = d["span_v"]
        radii = tuple(float(x) for x in np.r_[0.0, np.sort(d["pi_r"]) * span])
        p = d["pi_w"] * s
        w = (1.0 - float(np.sum(p)) * d["pi_keep"], *map(float, p))
        return replace(spec, desc=replace(desc, hysteresis=PrandtlIshlinskii(radii, w))), None
    if family == "hysteresis_bw":
        span = d["span_v"]
        beta = d["bw_beta"] / span
        return replace(
            spec, desc=replace(desc, hysteresis=BoucWen(1.2 * s, beta, d["bw_gamma_ratio"] * beta))
        ), None
    if family == "hysteresis_bw2":
        # the loop's shape fixed, its size ~ s: with h = alpha w the loop is
        # dw = dv - alpha beta |dv| |w| w - alpha gamma dv w^2, so alpha beta stays constant
        # (beta fixed instead, a small alpha leaves w linear in v, a pure gain change)
        span = d["span_c"]
        beta = 8.0 / span**2 / max(s, 1e-9)
        return replace(spec, pre=_BoucWen2(1.0 * s, beta, 0.3 * beta)), None
    if family == "creep_log":
        dc = desc.dynamics.dc_gain()
        taus = tuple(float(x) for x in np.geomspace(5 * T, 3 * dur, 7))
        return replace(spec, desc=replace(desc, creep=Creep((0.06 * s * dc,) * 7, taus))), None
    if family == "creep_two_tau":
        dc = desc.dynamics.dc_gain()
        taus = (d["tau1"] * dur, d["tau2"] * dur)
        return replace(
            spec,
            desc=replace(
                desc, creep=Creep((0.3 * s * dc * d["c1"], 0.3 * s * dc * (1 - d["c1"])), taus)
            ),
        ), None
    if family == "resonance_mode":
        m0 = desc.dynamics.modes[0]
        g = 0.5 * s * m0.dc_gain
        extra = Mode(g, d["f_extra"], d["z_extra"])
        main = replace(m0, dc_gain=m0.dc_gain - g)
        return replace(spec, desc=replace(desc, dynamics=LinearDynamics(modes=(main, extra)))), None
    if family == "delay_fractional":
        k = max(1, round(s * 6 * spec.sub))
        return replace(spec, desc=replace(desc, delay=Delay(k * desc.sample_time))), None
    if family in ("drift_linear", "gripper_force_drift"):
        rate = d["sign"] * s * d["drift_scale"] / dur
        return spec, lambda t: rate * t
    if family == "drift_exponential":
        amp, tau = d["sign"] * s * d["drift_scale"], d["drift_tau"] * dur
        return spec, lambda t: amp * (1.0 - np.exp(-t / tau))
    if family == "saturation_clip":
        lo, hi = d["u_lo"], d["u_hi"]
        top = hi - 0.45 * s * (hi - lo)
        bot = lo + 0.45 * s * (hi - lo) * d["both"] - (0 if d["both"] else 5.0)
        return replace(
            spec, desc=replace(desc, amplifier=replace(desc.amplifier, v_min=bot, v_max=top))
        ), None
    if family == "dead_zone_asym":
        half = 0.25 * s * d["span_v"]
        return replace(spec, desc=replace(desc, dead_zone=DeadZone(-half * d["asym"], half))), None
    if family == "gain_error":
        ampl = desc.amplifier
        return replace(
            spec,
            desc=replace(desc, amplifier=replace(ampl, gain=ampl.gain * (1 + d["sign"] * 0.3 * s))),
        ), None
    if family == "gripper_contact":
        ct = desc.contact
        assert ct is not None
        return replace(
            spec,
            desc=replace(
                desc, contact=replace(ct, stiffness=ct.stiffness * (1 + d["sign"] * 0.7 * s))
            ),
        ), None
    raise KeyError(family)


def _draws(rng: np.random.Generator, T: float, f0: float) -> dict[str, Any]:
    return {
        "sign": float(rng.choice([-1.0, 1.0])),
        "pi_keep": float(rng.uniform(0.8, 1.0)),
        "bw_beta": float(rng.uniform(2.0, 6.0)),
        "bw_gamma_ratio": float(rng.uniform(-0.6, 0.8)),
        "tau1": float(rng.uniform(0.01, 0.08)),
        "tau2": float(rng.uniform(0.3, 2.0)),
        "c1": float(rng.uniform(0.2, 0.8)),
        "f_extra": float(rng.uniform(min(1.6 * f0, 0.3 / T), min(4.0 * f0, 0.4 / T))),
        "z_extra": float(rng.uniform(0.005, 0.04)),
        "drift_tau": float(rng.uniform(0.2, 1.5)),
        "both": float(rng.random() < 0.4),
        "asym": float(rng.uniform(0.3, 1.0)),
    }


# ------------------------------------------------------------------------------- cases
def _rms_split(d: np.ndarray) -> float:
    """The smaller of the fit-span and held-out-span RMS (an effect must show in both)."""
    n = d.size
    a, b = d[int(0.05 * n) : int(0.55 * n)], d[int(0.62 * n) :]
    return float(np.sqrt(min(np.mean(a**2), np.mean(b**2))))


def _strength(err: Callable[[float], float], target: float) -> float:
    lo, hi = 0.0, 1.0
    if err(hi) < target:
        return hi
    for _ in range(16):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if err(mid) < target else (lo, mid)
    return 0.5 * (lo + hi)


def _controller(kind: str, desc: PlantDescription, T: float) -> Any:
    from piezo_ros.control import factory
    from piezo_ros.control.model import ControllerModel

    nominal = replace(desc, sample_time=T, delay=None)
    model = ControllerModel.from_plant(nominal)
    model = model.replace(u_min=-8.0, u_max=8.0)
    if kind == "pid":
        return factory.make_controller("pid", model)
    if kind == "dsmc":
        return factory.make_controller("dsmc", model, {"lambda_p": 1.0, "lambda_i": 0.05})
    return factory.make_controller("iodsmc", model)


def make_independent_case(seed: int, family: str, part: str = "tuning") -> IndependentCase:
    """One sim/real pair of ``family`` (see FAMILIES); deterministic per seed."""
    rng = np.random.default_rng([seed, 11])
    truth = FAMILIES[family]
    gripper = family.startswith("gripper")
    T = float(rng.choice([1 / 2000, 1 / 4000, 1 / 5000, 1 / 8000])) if not gripper else 1 / 2000
    dur = float(np.exp(rng.uniform(np.log(1.0), np.log(20.0))))
    # CPU budget: at most 12 000 samples, records beyond 5 s at 1 kHz (up to 20 000)
    T = 1e-3 if dur > 5.0 else max(T, dur / 12_000)
    n = round(dur / T)
    dur = n * T
    sub = 8 if "delay" in family else 1
    if gripper:
        desc = _gripper(rng, T)
        # the physics core picks the contact regime at the start of each step, so a contact
        # mode above the internal Nyquist rate alternates regimes and diverges, and the tip's
        # bounces need fine steps; run the plant at 32 steps per period of its stiffest contact
        # mode (the effect may raise the stiffness 1.7x): within 0.2x the force noise of 96
        sub = _contact_substeps(desc, T)
        desc = replace(desc, sample_time=T / sub)
        spec = _Spec(desc, sub=sub, output="force")
        noise_rms = float(rng.uniform(0.3e-3, 0.8e-3))
        unit = "N"
        u_lo, u_hi = 0.0, 8.0
    else:
        desc = _stage(rng, T, sub)
        spec = _Spec(desc, sub=sub)
        noise_rms = float(np.exp(rng.uniform(np.log(1e-9), np.log(10e-9))))
        unit = "m"
        mid = float(rng.uniform(-1.0, 3.0))
        amp = float(rng.uniform(2.5, 5.0))
        u_lo, u_hi = mid - amp, mid + amp
    col = float(rng.uniform(0.0, 0.6)) if rng.random() < 0.5 else 0.0
    quant = float(rng.uniform(0.3, 1.5)) * noise_rms if rng.random() < 0.4 else 0.0
    white = noise_rms * math.sqrt(max(1 - col**2 - quant**2 / 12 / noise_rms**2, 0.05))
    sensor = _Sensor(white, col * noise_rms, float(rng.uniform(0.5, 0.95)), quant)
    noise_rms = sensor.rms
    closed = family == "none_closed" or (not gripper and family != "none" and rng.random() < 0.4)
    ctrl_kind = str(rng.choice(_CONTROLLERS)) if closed else "open"
    periodic = bool(rng.random() < 0.4)
    f0 = desc.dynamics.modes[0].natural_frequency
    d = _draws(rng, T, f0)
    cmd = _excitation(rng, n, T, u_lo, u_hi, periodic)
    t = np.arange(n) * T
    ctrl_T = T
    if closed:
        ref = (
            _excitation(rng, n, T, u_lo, u_hi, periodic)
            * desc.amplifier.gain
            * desc.dynamics.dc_gain()
        )
        u_sim, y_sim = _closed_loop(
            spec, sensor, _controller(ctrl_kind, desc, ctrl_T), ref, sensor.noise(rng, n), T
        )
    else:
        u_sim = cmd
        y_sim = sensor.measure(_simulate(spec, cmd), t, sensor.noise(rng, n))
    # effect strength: open loop on the sim command, noise-free difference hits the target
    x_nom = _simulate(spec, u_sim)
    act = desc.amplifier.gain * u_sim
    d["span_v"] = float(np.ptp(act))
    d["span_c"] = float(np.ptp(u_sim))
    u_fit = u_sim[: int(0.55 * n)]
    d["u_lo"], d["u_hi"] = float(np.min(u_fit)), float(np.max(u_fit))
    d["drift_scale"] = 0.5 * float(np.ptp(x_nom))
    d["pi_r"] = np.sort(rng.uniform(0.02, 0.4, 4))
    d["pi_w"] = rng.dirichlet(np.ones(4)) * 0.5
    effects = [f for f in ("hysteresis_bw", "creep_two_tau") if family == "pair_hysteresis_creep"]
    effects += [f for f in ("resonance_mode", "drift_linear") if family == "pair_resonance_drift"]
    if not effects and truth:
        effects = [family]
    target = float(np.exp(rng.uniform(np.log(1.5), np.log(40.0)))) if truth else 0.0
    real_spec, drifts = spec, []
    effect_rms = 0.0
    for eff in effects:
        tgt = target * float(rng.uniform(0.7, 1.3)) if len(effects) > 1 else target
        base_spec = real_spec
        base_x = _simulate(base_spec, u_sim) if base_spec is not spec else x_nom

        def err(
            s: float, eff: str = eff, base_spec: _Spec = base_spec, base_x: np.ndarray = base_x
        ) -> float:
            sp, dr = _with_effect(base_spec, eff, s, d, T, dur)
            x = _simulate(sp, u_sim) if sp is not base_spec else base_x
            if dr is not None:
                x = x + dr(t)
            return _rms_split(x - base_x)

        s = _strength(err, tgt * noise_rms)
        real_spec, dr = _with_effect(real_spec, eff, s, d, T, dur)
        if dr is not None:
            drifts.append(dr)
        effect_rms = math.hypot(effect_rms, err(s))

    def total_drift(tt: np.ndarray) -> np.ndarray:
        return np.sum([f(tt) for f in drifts], axis=0)

    real_sensor = replace(sensor, drift=total_drift if drifts else None)
    if closed:
        u_real, y_real = _closed_loop(
            real_spec,
            real_sensor,
            _controller(ctrl_kind, desc, ctrl_T),
            ref,
            sensor.noise(rng, n),
            T,
        )
    else:
        u_real = cmd
        y_real = real_sensor.measure(_simulate(real_spec, cmd), t, sensor.noise(rng, n))
    ok = np.ones(n, bool)
    sim = Recording(t, u_sim[:, None], y_sim, ok, T, name="sim")
    real = Recording(t, u_real[:, None], y_real, ok.copy(), T, name="real")
    info: dict[str, float | str] = {
        "duration_s": dur,
        "sample_rate_hz": 1 / T,
        "periodic": float(periodic),
        "coloured": col,
        "quantisation": quant,
    }
    if real_spec.desc.contact is not None and desc.contact is not None:
        info["stiffness_ratio"] = real_spec.desc.contact.stiffness / desc.contact.stiffness
    return IndependentCase(
        seed,
        part,
        family,
        truth,
        sim,
        real,
        noise_rms,
        unit,
        ctrl_kind,
        target,
        effect_rms / noise_rms if noise_rms else 0.0,
        info,
    )
