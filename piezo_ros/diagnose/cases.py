"""The case generator: sim/real pairs whose real plant has one or two concealed extra effects.

Why its own stepper: closed-loop cases need the plant one sample at a time under a controller,
and the stepper doubles as a second implementation of the chain (a test checks it against
``ChainModel.simulate``).  Cases are randomised per seed: plant, excitation, effect parameters,
effect size (1-10x the sensor noise RMS), sample rates, start times, latencies and drops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from piezo_ros.diagnose.align import Recording, TimeSeries, align
from piezo_ros.diagnose.candidates import VOCABULARY
from piezo_ros.diagnose.model import (
    ChainModel,
    DiscreteLinear,
    _tustin_mode,
    delay_split,
    lagrange_taps,
)
from piezo_ros.physics import bouc_wen_update

__all__ = ["CASE_KINDS", "Case", "ChainStepper", "case_kinds", "make_case"]

CASE_KINDS = ("none", "open", "closed", "masked", "pair")


def case_kinds(n: int) -> list[tuple[int, str]]:
    """A balanced list of (seed, kind) for ``n`` cases: every effect open, closed, masked,
    pairs, none."""
    kinds: list[str] = []
    for eff in VOCABULARY:
        kinds.append(f"open:{eff}")
    for eff in VOCABULARY:
        kinds.append(f"closed:{eff}")
    kinds += ["none", "none:closed", "none:masked"]
    for eff in (
        "creep",
        "resonance",
        "time_delay",
        "sensor_drift",
        "dead_zone",
        "gain_mismatch",
        "saturation",
    ):
        kinds.append(f"masked:{eff}")
    pairs = [
        ("creep", "time_delay"),
        ("resonance", "sensor_drift"),
        ("hysteresis", "time_delay"),
        ("dead_zone", "creep"),
        ("gain_mismatch", "resonance"),
        ("saturation", "sensor_drift"),
    ]
    kinds += [f"pair:{a}+{b}" for a, b in pairs]
    kinds += ["none", "none:closed", "none"]
    out: list[tuple[int, str]] = []
    i = 0
    while len(out) < n:
        out.append((1000 + i, kinds[i % len(kinds)]))
        i += 1
    return out


class ChainStepper:
    """Sample-by-sample version of ``ChainModel.simulate`` (single input), for closed loops."""

    def __init__(self, m: ChainModel) -> None:
        if m.n_inputs != 1:
            raise ValueError("the stepper drives single-input chains")
        self.m = m
        self.b = m.linear.b[0]
        self.a = m.linear.a
        n = max(self.a.size, self.b.size) - 1
        self.b = np.pad(self.b, (0, n + 1 - self.b.size))
        self.a = np.pad(self.a, (0, n + 1 - self.a.size))
        self.z = np.zeros(n)
        self.hist: list[float] = []
        self.h = 0.0
        self.x_prev: float | None = None
        self.play = np.zeros(len(m.pi_radii))
        self.creep_state: float | None = None
        self.mode_ba = _tustin_mode(*m.mode[:2], m.sample_time) if m.mode is not None else None
        self.mode_z: np.ndarray | None = None
        self.k = 0
        self.y_lin: list[float] = []

    def output(self) -> float:
        """Measured position of the current sample (depends on earlier commands only)."""
        m = self.m
        y = float(self.z[0]) if self.z.size else 0.0
        d_out = delay_split(m.delay / m.sample_time)[1] if m.delay > 0 else 0.0
        if d_out > 0.0:  # the delay's output part: interpolation of the linear outputs
            del self.y_lin[self.k :]
            self.y_lin.append(y)
            past = [self.y_lin[max(self.k - j, 0)] for j in range(4)]
            y = float(lagrange_taps(d_out) @ np.array(past))
        if m.creep is not None and m.creep[0] != 0.0:
            alpha = math.exp(-m.sample_time / m.creep[1])
            self.creep_state = (
                y if self.creep_state is None else alpha * self.creep_state + (1 - alpha) * y
            )
            y = y + m.creep[0] * self.creep_state
        if self.mode_ba is not None and m.mode is not None and m.mode[2] != 0.0:
            b, a = self.mode_ba
            if self.mode_z is None:
                from scipy import signal

                self.mode_z = signal.lfilter_zi(b, a) * y
            out = b[0] * y + self.mode_z[0]
            self.mode_z[0] = b[1] * y - a[1] * out + self.mode_z[1]
            self.mode_z[1] = b[2] * y - a[2] * out
            y = y + m.mode[2] * (out - y)
        if m.contact is not None and y > m.contact[0]:
            y = m.contact[0] + (y - m.contact[0]) * m.contact[1]
        return m.sensor_gain * y + m.drift * self.k * m.sample_time + m.offset

    def apply(self, u: float) -> None:
        """Let command ``u`` act over the current sample and advance."""
        m = self.m
        self.hist.append(u)
        d = delay_split(m.delay / m.sample_time)[0] if m.delay > 0 else 0.0
        if d > 0:
            n = math.floor(d)
            fr = d - n

            def at(i: int) -> float:
                return self.hist[i] if i >= 0 else self.hist[0]

            kk = len(self.hist) - 1
            x = (1 - fr) * at(kk - n) + fr * at(kk - n - 1)
        else:
            x = u
        x = m.amp_gain * x
        if m.limits is not None:
            x = min(max(x, m.limits[0]), m.limits[1])
        if m.dead_zone > 0:
            x = math.copysign(max(abs(x) - m.dead_zone, 0.0), x)
        if m.bouc_wen is not None:
            al, be, ga = m.bouc_wen[:3]
            dx = 0.0 if self.x_prev is None else x - self.x_prev
            self.x_prev = x
            self.h = bouc_wen_update(self.h, dx, al, be, ga)
            x = x - self.h
        if len(m.pi_radii):
            r = np.asarray(m.pi_radii)
            self.play = np.clip(self.play, x - r, x + r)
            x = x + float(m.pi_weights[0] @ (self.play - x))
        n = self.z.size
        if n:
            y = self.z[0]
            for i in range(n - 1):
                self.z[i] = self.b[i + 1] * x + self.z[i + 1] - self.a[i + 1] * y
            self.z[n - 1] = self.b[n] * x - self.a[n] * y
        self.k += 1


@dataclass
class Case:
    """One generated pair: raw series (as a bag holds them), truth, and the sim plant."""

    seed: int
    kind: str
    truth: tuple[str, ...]
    truth_params: dict[str, dict[str, float]]
    noise_rms: float
    sim_model: ChainModel
    real_model: ChainModel
    sim_series: dict[str, TimeSeries] = field(repr=False)
    real_series: dict[str, TimeSeries] = field(repr=False)
    closed_loop: bool = False
    target_ratio: dict[str, float] = field(default_factory=dict)

    def recordings(self) -> tuple[Recording, Recording]:
        """Both runs aligned as the CLI would align them."""
        return (
            align([self.sim_series["command"]], self.sim_series["position"], "sim"),
            align([self.real_series["command"]], self.real_series["position"], "real"),
        )


def _excitation(rng: np.random.Generator, n: int, T: float, amp: float) -> np.ndarray:
    """Steps + a slow triangle/sine + band-limited noise, bipolar, starting at 0 [V]."""
    t = np.arange(n) * T
    dur = n * T
    f1 = rng.uniform(2.0, 5.0) / dur * 4
    base = 0.55 * np.sin(2 * np.pi * f1 * t + rng.uniform(0, 2 * np.pi))
    tri = 0.25 * (2 / np.pi) * np.arcsin(np.sin(2 * np.pi * rng.uniform(1.5, 3) * f1 * t))
    steps = np.zeros(n)
    n_steps = rng.integers(4, 8)
    edges = np.sort(rng.choice(np.arange(n // 20, n - n // 20), n_steps, replace=False))
    level = 0.0
    for e in edges:
        level = rng.uniform(-0.3, 0.3)
        steps[e:] = level
    w = rng.normal(size=n)
    from scipy import signal

    bb, aa = signal.butter(2, min(0.4, 80 * T * 2), btype="low")
    w = signal.lfilter(bb, aa, w)
    w = 0.12 * w / max(np.std(w), 1e-12)
    s = base + tri + steps + w
    ramp = np.clip(t / (0.05 * dur), 0, 1)
    s = s * ramp
    # the fit span (first 55 %) reaches the same extremes as the held-out span
    k = int(0.55 * n)
    s = np.clip(s, np.min(s[:k]), np.max(s[:k]))
    return amp * s / max(np.max(np.abs(s)), 1e-12)


def _plant(rng: np.random.Generator, T: float) -> dict[str, float]:
    return {
        "f0": float(rng.uniform(150.0, 400.0)),
        "zeta": float(rng.uniform(0.15, 0.5)),
        "gain": float(rng.uniform(0.15e-6, 0.3e-6)),
        "amp": 10.0,
    }


def _chain(p: dict[str, float], T: float) -> ChainModel:
    w = 2 * math.pi * p["f0"]
    lin = DiscreteLinear.from_tf([p["gain"] * w * w], [1.0, 2 * p["zeta"] * w, w * w], T)
    return ChainModel(lin, amp_gain=p["amp"], stiffness=2.0e6)


def _with_effect(
    m: ChainModel,
    eff: str,
    s: float,
    draw: dict[str, float],
    span_x: float,
    y_lo: float,
    y_hi: float,
    dur: float,
) -> ChainModel:
    T = m.sample_time
    if eff == "gain_mismatch":
        return m.replace(amp_gain=m.amp_gain * (1 + draw["sign"] * 0.3 * s))
    if eff == "hysteresis":
        A = span_x / 2
        return m.replace(bouc_wen=(0.5 * s, 1.2 / A, 0.4 / A))
    if eff == "creep":
        return m.replace(creep=(0.4 * s, draw["tau"] * dur))
    if eff == "resonance":
        return m.replace(mode=(draw["fr"] / T, draw["zr"], 1.5 * s))
    if eff == "time_delay":
        return m.replace(delay=m.delay + 25 * s * T)
    if eff == "sensor_drift":
        return m.replace(drift=m.drift + draw["sign"] * s * 0.5 * (y_hi - y_lo) / dur)
    if eff == "saturation":
        x_lo, x_hi = draw["x_lo"], draw["x_hi"]
        hi = x_hi - 0.4 * s * (x_hi - x_lo)
        lo = x_lo + 0.4 * s * (x_hi - x_lo) if draw["both"] > 0.5 else x_lo - span_x
        return m.replace(limits=(lo, hi))
    if eff == "dead_zone":
        return m.replace(dead_zone=m.dead_zone + 0.15 * s * span_x / 2)
    if eff == "contact_stiffness":
        pos = draw["y_hi"] - 0.6 * s * (draw["y_hi"] - 0.5 * (y_lo + y_hi))
        return m.replace(contact=(pos, draw["ratio"]))
    raise KeyError(eff)


def _strength(
    base: ChainModel,
    eff: str,
    draw: dict[str, float],
    u: np.ndarray,
    target: float,
    span_x: float,
    y_lo: float,
    y_hi: float,
    dur: float,
    others: ChainModel,
) -> float:
    """Bisect the effect strength s in (0, 1] so the open-loop error RMS hits ``target``."""
    y0 = others.simulate(u)

    n_tr, n_ho = int(0.55 * u.size), int(0.62 * u.size)

    def err(s: float) -> float:
        # the smaller of the fit-span and held-out-span RMS: an effect that only acts where
        # the fit never looks (or only where it does) cannot be fitted and scored by any method
        m = _with_effect(others, eff, s, draw, span_x, y_lo, y_hi, dur)
        d = (m.simulate(u) - y0) ** 2
        return float(np.sqrt(min(np.mean(d[:n_tr]), np.mean(d[n_ho:]))))

    lo, hi = 0.0, 1.0
    if err(hi) < target:
        return hi
    for _ in range(22):
        mid = 0.5 * (lo + hi)
        if err(mid) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _run(
    model: ChainModel,
    u_or_r: np.ndarray,
    closed: bool,
    kc: tuple[float, float],
    noise: np.ndarray,
    u_max: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Open loop: replay u.  Closed loop: PI on the measurement; returns (u, y_measured)."""
    n = u_or_r.size
    if not closed:
        return u_or_r.copy(), model.simulate(u_or_r) + noise
    st = ChainStepper(model)
    kp, ki = kc
    u = np.zeros(n)
    y = np.zeros(n)
    uk, e_prev = 0.0, 0.0
    T = model.sample_time
    for k in range(n):
        y[k] = st.output() + noise[k]
        e = u_or_r[k] - y[k]
        uk = min(max(uk + kp * (e - e_prev) + ki * T * e, -u_max), u_max)
        e_prev = e
        u[k] = uk
        st.apply(uk)
    return u, y


def _series(
    u: np.ndarray, y: np.ndarray, T: float, rng: np.random.Generator, messy: bool
) -> dict[str, TimeSeries]:
    n = y.size
    t0 = float(rng.uniform(5.0, 50.0)) if messy else 0.0
    stamps = t0 + np.arange(n) * T
    clock = float(rng.uniform(-3.0, 3.0)) if messy else 0.0
    lat_y = (rng.uniform(0.05, 0.3, n) * T) if messy else np.zeros(n)
    lat_u = lat_y + (rng.uniform(0.05, 0.3, n) * T if messy else 0.0)
    keep_y = np.ones(n, bool)
    keep_u = np.ones(n, bool)
    if messy:
        keep_y[rng.random(n) < 0.005] = False
        keep_u[rng.random(n) < 0.002] = False
        keep_u[0] = True
    ty_log = stamps + clock + lat_y
    tu_log = stamps + clock + lat_u
    return {
        "position": TimeSeries(stamps[keep_y], y[keep_y], ty_log[keep_y], "position"),
        "command": TimeSeries(tu_log[keep_u], u[keep_u], tu_log[keep_u], "command"),
    }


def make_case(
    seed: int,
    kind: str = "open:creep",
    n: int = 12_000,
    sample_time: float = 2e-4,
    messy: bool = True,
    noise_rms: float = 5e-9,
) -> Case:
    """One sim/real pair.  ``kind``: ``none[:closed|:masked]``, ``open:E``, ``closed:E``,
    ``masked:E`` (both plants have Bouc-Wen hysteresis), ``pair:E1+E2`` (E from VOCABULARY)."""
    rng = np.random.default_rng(seed)
    head, _, rest = kind.partition(":")
    closed = head == "closed" or rest == "closed" or (head == "pair" and rng.random() < 0.3)
    masked = head == "masked" or rest == "masked"
    effects: tuple[str, ...] = ()
    if head in ("open", "closed", "masked"):
        effects = (rest,)
    elif head == "pair":
        effects = tuple(rest.split("+"))
    elif head != "none":
        raise KeyError(kind)
    for e in effects:
        if e not in VOCABULARY:
            raise KeyError(e)
    T_sim = sample_time
    ratio = float(rng.choice([1.0, 0.8, 1.25])) if messy else 1.0
    T_real = T_sim * ratio
    p = _plant(rng, T_sim)
    u_amp = 5.0
    sim_m = _chain(p, T_sim)
    if masked:
        A = u_amp * p["amp"]
        sim_m = sim_m.replace(bouc_wen=(0.25, 1.2 / A, 0.4 / A))
    dur = n * T_sim
    n_real = round(dur / T_real)
    g_dc = p["gain"] * p["amp"]
    kc = (0.05 / g_dc, 2 * math.pi * 25.0 / g_dc)
    sig = _excitation(rng, n, T_sim, u_amp)
    t_sim = np.arange(n) * T_sim
    t_real = np.arange(n_real) * T_real
    sig_real = np.interp(t_real, t_sim, sig)
    if closed:
        drive_sim, drive_real = sig * g_dc, sig_real * g_dc
    else:
        drive_sim, drive_real = sig, sig_real
    noise_sim = rng.normal(0, noise_rms, n)
    noise_real = rng.normal(0, noise_rms, n_real)
    u_sim, y_sim = _run(sim_m, drive_sim, closed, kc, noise_sim, 2 * u_amp)
    # effect sizes are set in open loop on the real-rate version of the sim command
    real_m = sim_m.resampled(T_real)
    u_probe = np.interp(t_real, t_sim, u_sim)
    x_probe = real_m.actuator(u_probe[:, None])[:, 0]
    span_x = float(np.ptp(x_probe))
    y_probe = real_m.simulate(u_probe)
    y_lo, y_hi = float(np.min(y_probe)), float(np.max(y_probe))
    truth_params: dict[str, dict[str, float]] = {}
    targets: dict[str, float] = {}
    n_tr = int(0.55 * n_real)
    pair_base = float(np.exp(rng.uniform(np.log(2.0), np.log(8.0))))
    for eff in effects:
        draw = {
            "sign": float(rng.choice([-1.0, 1.0])),
            "tau": float(rng.uniform(0.08, 0.3)),
            "fr": float(rng.uniform(0.1, 0.2)),
            "zr": float(rng.uniform(0.01, 0.05)),
            "both": float(rng.random()),
            "ratio": float(rng.uniform(0.3, 0.7)),
            "x_lo": float(np.min(x_probe[:n_tr])),
            "x_hi": float(np.max(x_probe[:n_tr])),
            "y_hi": float(np.max(y_probe[:n_tr])),
        }
        if len(effects) > 1:
            target = pair_base * float(rng.uniform(0.7, 1.4))
        else:
            target = float(np.exp(rng.uniform(np.log(1.0), np.log(10.0))))
        targets[eff] = target
        s = _strength(
            real_m, eff, draw, u_probe, target * noise_rms, span_x, y_lo, y_hi, dur, real_m
        )
        real_m = _with_effect(real_m, eff, s, draw, span_x, y_lo, y_hi, dur)
        truth_params[eff] = {"strength": s, **draw}
    u_real, y_real = _run(real_m, drive_real, closed, kc, noise_real, 2 * u_amp)
    return Case(
        seed,
        kind,
        effects,
        truth_params,
        noise_rms,
        sim_m,
        real_m,
        _series(u_sim, y_sim, T_sim, rng, messy),
        _series(u_real, y_real, T_real, rng, messy),
        closed,
        targets,
    )
