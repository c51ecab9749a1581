"""Controllers designed with a computational latency (free-running plant, hardware).

The free-running plant applies the command of sample k from sample k + 1 on.  Each controller on
each preset is run lock-step and free-running in the same test (same plant, seed, reference); the
free-running RMSE must stay within 2x of the lock-step one and the loop must not diverge.  The
laws designed for lock-step diverge there (the measurement of the node graph this reproduces).
"""

from __future__ import annotations

import numpy as np
import pytest

from piezo_ros.bench.graph import CASES, FreerunCase, not_diverged, run_case
from piezo_ros.control import (
    load_controller_config,
    make_controller,
    make_reference,
    rmse,
)
from piezo_ros.control._base import ControllerKind
from piezo_ros.control.closed_loop import run_closed_loop
from piezo_ros.control.delay import (
    DelayCompensated,
    LinearLoop,
    latency_taps,
    plain_predictor_suits,
)
from piezo_ros.control.design import latency_filter
from piezo_ros.physics import Plant, load_preset

from conftest import CONFIG

PAIRS = [(c, k) for c in CASES for k in c.controllers]


def _id(pair: tuple[FreerunCase, str]) -> str:
    return f"{pair[0].name}-{pair[1]}"


@pytest.mark.parametrize("pair", PAIRS, ids=[_id(p) for p in PAIRS])
def test_free_running_within_twice_lockstep(pair):
    case, kind = pair
    lock = run_case(case, kind, 0)
    free = run_case(case, kind, 1)
    assert not_diverged(free, lock), (free, lock)
    assert free["rmse_m"] <= 2.0 * lock["rmse_m"], (free["rmse_m"], lock["rmse_m"])


@pytest.mark.parametrize("kind", ["dsmc", "iodsmc", "dsmpc", "mpdtsmc"])
def test_lockstep_designs_diverge_with_one_sample_of_latency(kind):
    """The failure the design removes: ch4_stage, 1 Hz 8 um sine, latency 1, designed for 0."""
    model, gains = load_controller_config(CONFIG / "controller_ch4.yaml")
    ref = make_reference("sine", amplitude=8e-6, frequency=1.0, offset=8e-6)
    ctrl = make_controller(kind, model, gains[kind])
    res = run_closed_loop(Plant(load_preset("ch4_stage"), seed=1), ctrl, ref, 1.0, latency_steps=1)
    e = res.error[500:]
    assert rmse(e) > 20e-6  # lock-step: 0.005-0.017 um
    assert np.mean(res.saturated[500:]) > 0.5  # the amplifier limits, most of the time
    span = float(np.ptp(res.reference))
    diverged = {
        "max_error_m": float(np.max(np.abs(e))),
        "span_m": span,
        "saturated_fraction": float(np.mean(res.saturated[500:])),
    }
    assert not not_diverged(diverged, {"max_error_m": 0.05e-6})
    designed = make_controller(kind, model.replace(latency_steps=1), gains[kind])
    res2 = run_closed_loop(
        Plant(load_preset("ch4_stage"), seed=1), designed, ref, 1.0, latency_steps=1
    )
    assert rmse(res2.error[500:]) < 0.1e-6 and not res2.saturated[500:].any()


def test_zero_latency_is_bit_for_bit_lockstep():
    """latency_steps = 0 (model and loop) gives exactly the arrays of a hand-written loop."""
    model, gains = load_controller_config(CONFIG / "controller_ch4.yaml")
    ref = make_reference("book_sine", range_m=2e-5, frequency=2.0)
    desc = load_preset("ch4_stage")
    res = run_closed_loop(
        Plant(desc, seed=3),
        make_controller("iodsmc", model.replace(latency_steps=0), gains["iodsmc"]),
        ref,
        0.2,
        latency_steps=0,
    )
    plant, ctrl = Plant(desc, seed=3), make_controller("iodsmc", model, gains["iodsmc"])
    t = np.arange(res.t.size + 1) * desc.sample_time
    r = ref(t)
    ctrl.reset(plant.peek().position, 0.0)
    u = []
    for k in range(res.t.size):
        out = ctrl.update(r[k], plant.peek().position, r[k + 1])
        plant.step(out.u)
        u.append(out.u)
    assert np.array_equal(res.u, np.asarray(u))
    assert np.array_equal(res.u_applied, res.u)


def test_latency_loop_applies_each_command_latency_samples_later():
    model, _ = load_controller_config(CONFIG / "controller_ch4.yaml")
    ctrl = make_controller("pid", model.replace(latency_steps=2), None)
    res = run_closed_loop(
        Plant(load_preset("ch4_stage"), seed=1),
        ctrl,
        lambda t: np.full_like(np.asarray(t, float), 5e-6),
        0.05,
        u0=1.5,
        latency_steps=2,
    )
    assert res.u_applied[:2].tolist() == [1.5, 1.5]
    assert np.array_equal(res.u_applied[2:], res.u[:-2])


@pytest.mark.parametrize(
    "lead,order,n",
    [(0, 1, None), (1, 1, None), (1, 2, None), (2, 2, None), (3, 1, None), (1, 1, 8), (2, 1, 12)],
)
def test_latency_filter_properties(lead, order, n):
    taps = np.asarray(latency_filter(lead, order, n))
    i = np.arange(taps.size)
    assert taps.sum() == pytest.approx(1.0, abs=1e-12)  # F(1) = 1
    for j in range(order):  # zero of order at -1
        assert np.sum(taps * i**j * (-1.0) ** i) == pytest.approx(0.0, abs=1e-12)
    ramp = np.arange(50.0)
    filtered = np.convolve(ramp, taps)[taps.size : 50]
    shift = lead if lead else -0.5 * order  # lead 0 (shortest): (1 + q)^n / 2^n
    assert np.allclose(filtered, ramp[taps.size : 50] + shift)  # leads a ramp by `lead`


@pytest.mark.parametrize("lead,n,modes", [(1, 7, (2.4,)), (1, 12, (2.4,)), (2, 11, (0.8, 2.8))])
def test_latency_filter_predicts_a_mode_across_the_lead(lead, n, modes):
    """A sampled sinusoid at each mode plus a ramp and an offset comes out ``lead`` samples
    ahead, exactly (the signal is built directly, not through the filter's constraints)."""
    taps = np.asarray(latency_filter(lead, 1, n, modes))
    assert taps.sum() == pytest.approx(1.0, abs=1e-12)
    assert np.sum(taps * (-1.0) ** np.arange(n)) == pytest.approx(0.0, abs=1e-12)
    k = np.arange(80.0)
    x = 3.0 + 0.2 * k + sum(np.cos(w * k + 0.3 * j) for j, w in enumerate(modes))
    filtered = np.convolve(x, taps)[n - 1 : 80 - lead]  # output at k = n-1 ... 79-lead
    assert np.allclose(filtered, x[n - 1 + lead : 80], atol=1e-9)
    plain = np.convolve(x, latency_filter(lead, 1, n))[n - 1 : 80 - lead]
    assert not np.allclose(plain, x[n - 1 + lead : 80], atol=1e-3)  # without the mode: off


def _model(name: str):
    return load_controller_config(CONFIG / name)[0]


def test_ringing_modes_are_the_lightly_damped_aliased_poles():
    """ch3_bimorph: the 405 Hz mode with zeta 3.6e-4 at 250 Hz, from its continuous model
    (pole radius exp(-zeta w_n T) > 0.99, angle w_d T folded into [0, pi]); the ch4, ch6, ch7
    and gripper modes decay by more than 1 % per sample and are not listed."""
    from piezo_ros.control.delay import ringing_modes

    m = _model("controller_ch3_bimorph.yaml")
    _num, den = m.second_order()
    wn2, two_zeta_wn = den[2] / den[0], den[1] / den[0]
    wd = np.sqrt(wn2 - two_zeta_wn**2 / 4.0)
    assert np.exp(-two_zeta_wn / 2.0 * m.sample_time) > 0.99
    folded = abs((wd * m.sample_time + np.pi) % (2.0 * np.pi) - np.pi)
    assert folded / (2 * np.pi * m.sample_time) == pytest.approx(95.0, abs=0.5)  # Hz
    assert ringing_modes(m.alpha) == pytest.approx((folded,), abs=1e-9)
    for name in ("controller_ch4.yaml", "controller_ch6.yaml", "controller_ch7.yaml"):
        assert ringing_modes(_model(name).alpha) == ()
    assert ringing_modes((1.8, -0.995)) != ()  # radius sqrt(0.995) > 0.99, complex
    assert ringing_modes((1.8, -0.97)) == ()  # radius 0.985


def test_latency_taps_policy():
    ch4, ch3 = _model("controller_ch4.yaml"), _model("controller_ch3_bimorph.yaml")
    assert latency_taps(ControllerKind.DSMC, 0, ch3.alpha) is None
    assert latency_taps(ControllerKind.PID, 1, ch3.alpha) is None
    taps = latency_taps(ControllerKind.IODSMC, 1, ch4.alpha)
    assert taps == latency_taps(ControllerKind.MPDTSMC, 1) == latency_filter(1, 1, 8)
    # the minimum-norm 8-tap filter: less noise gain than the shortest one with the same lead
    budget = sum(v * v for v in taps)
    assert budget < sum(v * v for v in latency_filter(1, 1))
    # ch3: the ringing mode is predicted, with the shortest length inside the 8-tap noise gain
    (w,) = modes = (2.386390930963,)
    f3 = np.asarray(latency_taps(ControllerKind.IODSMC, 1, ch3.alpha))
    assert f3.size == 12
    response = np.sum(f3 * np.exp(-1j * w * np.arange(f3.size)))
    assert response == pytest.approx(np.exp(1j * w), abs=1e-6)
    assert np.sum(f3**2) <= budget * (1 + 1e-9)
    assert sum(v * v for v in latency_filter(1, 1, 11, modes)) > budget


def test_pid_is_compensated_for_the_delay_only():
    """The PID's design ignores the latency: ch4 (no delay) gets the bare law, ch7 (one sample of
    pipeline delay) the plain predictor for that sample, with and without a latency."""
    ch4, ch7 = _model("controller_ch4.yaml"), _model("controller_ch7.yaml")
    assert not isinstance(make_controller("pid", ch4.replace(latency_steps=1)), DelayCompensated)
    for lat in (0, 1, 2):
        ctrl = make_controller("pid", ch7.replace(latency_steps=lat))
        assert isinstance(ctrl, DelayCompensated)
        assert (ctrl.delay, ctrl.taps) == (1, None)
    dsmc = make_controller("dsmc", ch7.replace(latency_steps=1))
    assert isinstance(dsmc, DelayCompensated) and dsmc.delay == 2


def test_filtered_predictor_tracks_an_exact_delayed_plant_exactly():
    """Exact ARX plant with 1 sample of latency, a constant output disturbance: the filtered
    predictor (F(1) = 1) tracks a ramp to machine precision, like the plain one."""
    from piezo_ros.control.design import latency_filter

    model, _gains = load_controller_config(CONFIG / "controller_ch4.yaml")
    alpha, b = model.alpha, np.asarray(model.arx_b)
    ctrl = make_controller("iodsmc", model.replace(latency_steps=1), {"ks": 0.0})
    assert isinstance(ctrl, DelayCompensated) and ctrl.taps == latency_filter(1, 1, 8)
    n = 600
    r = np.arange(n + 1) * 1e-8
    ys = [0.0, 0.0]
    us = [0.0] * 4
    ctrl.reset(0.0, 0.0)
    errs = []
    for k in range(n):
        out = ctrl.update(r[k], ys[0], r[k + 1])
        us.insert(0, out.u)
        # latency 1: u_{k-1} acts over [t_k, t_k+1)
        ys.insert(0, alpha[0] * ys[0] + alpha[1] * ys[1] + b[0] * us[1] + b[1] * us[2] + 3e-8)
        errs.append(ys[1] - r[k])
    assert np.max(np.abs(errs[-100:])) < 1e-14


def test_latency_steps_round_trips_and_validates():
    from piezo_ros.control import model_from_mapping, model_to_mapping
    from piezo_ros.errors import ConfigError

    model, _ = load_controller_config(CONFIG / "controller_ch4.yaml")
    assert "latency_steps" not in model_to_mapping(model)  # files stay as they were
    m = model.replace(latency_steps=2)
    assert model_from_mapping(model_to_mapping(m)) == m
    for bad in (-1, 1.5, "x"):
        with pytest.raises(ConfigError, match="latency_steps"):
            model.replace(latency_steps=bad)


def _law(kind: str, name: str, latency: int = 1, **gains):
    """The law of a config without command limits (and without its pipeline delay)."""
    model, config = load_controller_config(CONFIG / name)
    wide = model.replace(u_min=-1e9, u_max=1e9, delay_steps=0, latency_steps=latency)
    ctrl = make_controller(kind, wide, {**config.get(kind, {}), **gains})
    return ctrl, wide


@pytest.mark.parametrize(
    "kind,name,gains",
    [
        ("dsmc", "controller_ch3_bimorph.yaml", {}),
        ("dsmc", "controller_ch7.yaml", {"ks": 0.0}),  # PI surface, s_{k+1} = 0
        ("iodsmc", "controller_ch3_bimorph.yaml", {"ks": 0.0}),  # PID surface, Delta s = 0
        ("iodsmc", "controller_ch4.yaml", {"ks": 0.0}),  # PID surface, s_{k+1} = 0
        ("dsmpc", "controller_ch6.yaml", {}),  # predictive first move
        ("mpoidsmc", "controller_ch6.yaml", {}),
    ],
)
def test_linear_polynomials_hold_on_the_law_sample_by_sample(kind, name, gains):
    """P_u(q) u + P_y(q) y = 0 along the law's own commands for a random measurement (r = 0,
    no limits, no switching term): the linear form the latency rule analyses is the code's."""
    ctrl, _ = _law(kind, name, 0, **gains)
    p_u, p_y = ctrl.linear_polynomials()
    rng = np.random.default_rng(5)
    y = 1e-7 * rng.standard_normal(400)
    ctrl.reset(0.0, 0.0)
    u = np.array([ctrl.update(0.0, float(v), 0.0).u for v in y])
    res = np.convolve(p_u, u)[: y.size] + np.convolve(p_y, y)[: y.size]
    scale = np.abs(np.convolve(np.abs(p_u), np.abs(u))[: y.size]).max()
    assert np.max(np.abs(res[p_u.size + 2 :])) < 1e-9 * scale


def _linear_loop(ctrl, model, gain: float, latency: int, n: int, dist=None, command=False):
    """The controller on gain x its ARX model with the latency: the errors y_k (or commands)."""
    al, b = list(model.alpha), list(model.arx_b)
    ys = [0.0] * len(al)
    applied = [0.0] * (len(b) + latency)
    rng = np.random.default_rng(3)
    ctrl.reset(0.0, 0.0)
    out = np.empty(n)
    for k in range(n):
        p = 0.0 if dist is None else dist[k]
        y = ys[0] + p
        u = ctrl.update(0.0, y, 0.0).u + (1e-6 * rng.standard_normal() if k < 20 else 0.0)
        applied.insert(0, u)
        applied.pop()
        ub = applied[latency : latency + len(b)]
        ys.insert(0, sum(map(float.__mul__, al, ys)) + gain * sum(map(float.__mul__, b, ub)))
        ys.pop()
        out[k] = u if command else y
        if abs(y) > 1.0:  # growing: stop well before the (wide) command limits
            return out[: k + 1]
    return out


@pytest.mark.parametrize(
    "kind,name,taps_plain,gain",
    [
        ("iodsmc", "controller_ch4.yaml", True, 0.65),  # plain: unstable below 0.73
        ("iodsmc", "controller_ch4.yaml", True, 0.85),
        ("iodsmc", "controller_ch4.yaml", False, 0.65),  # filtered: stable down to 0.14
        ("dsmc", "controller_ch3_bimorph.yaml", True, 0.4),  # plain: unstable below 0.49
        ("dsmc", "controller_ch3_bimorph.yaml", True, 0.7),
    ],
)
def test_closed_loop_poles_match_the_loop_with_latency(kind, name, taps_plain, gain):
    """The largest closed-loop pole of LinearLoop.characteristic is the decay (or growth) rate
    per sample of the law in the loop with one sample of latency on gain x the model."""
    ctrl, model = _law(kind, name, 1, ks=0.0)
    assert isinstance(ctrl, DelayCompensated)
    if taps_plain:
        ctrl.taps = None
    elif ctrl.taps is None:
        ctrl.taps = latency_taps(ctrl.kind, 1, model.alpha)
    p_u, p_y = ctrl.inner.linear_polynomials()
    loop = LinearLoop(tuple(p_u), tuple(p_y), tuple(model.alpha), tuple(model.arx_b), 1, ctrl.taps)
    delta = loop.characteristic(gain)
    c = np.trim_zeros(delta, "b")
    radius = float(np.max(np.abs(np.roots(c))))
    # the command: the law's inverse of the sampling zero is a pole the output does not show
    e = np.abs(_linear_loop(ctrl, model, gain, 1, 3000, command=True))
    n = e.size
    w = n // 10
    a, b = e[n // 2 : n // 2 + w].max(), e[n - w :].max()
    measured = (b / a) ** (1.0 / (n - n // 2 - w))
    assert measured == pytest.approx(radius, abs=2e-3)


def test_ramp_error_is_the_steady_error_of_an_output_ramp():
    """ch3_bimorph DSMC on its exact model, output ramp disturbance of slope s per sample: the
    steady error is ramp_error * s lock-step and with one sample of latency (plain predictor)."""
    for latency in (0, 1):
        ctrl, model = _law("dsmc", "controller_ch3_bimorph.yaml", latency)
        if latency:
            ctrl.taps = None
        inner = ctrl.inner if latency else ctrl
        p_u, p_y = inner.linear_polynomials()
        slope = 1e-9
        n = 6000
        e = _linear_loop(ctrl, model, 1.0, latency, n, dist=slope * np.arange(n, dtype=float))
        loop = LinearLoop(tuple(p_u), tuple(p_y), tuple(model.alpha), tuple(model.arx_b), latency)
        expected = loop.ramp_error()
        assert np.mean(e[-500:]) / slope == pytest.approx(expected, rel=1e-3)


def test_plain_predictor_rule():
    """Slow, gain-robust laws keep the plain predictor: ch3_bimorph DSMC (Delta s = 0 with
    lambda_i / lambda_p = 0.1: one sample adds 2.6 % to its ramp error, the plain loop stable
    down to 0.49 of the model's gain); the others keep the filter (ch3 IODSMC +21 %, ch4 DSMC
    +24 %, the deadbeat laws and ch7's +100 %, a double integrator infinitely), as do the
    state-space laws and a lock-step model."""
    ch3 = load_controller_config(CONFIG / "controller_ch3_bimorph.yaml")[0].replace(latency_steps=1)
    dsmc = make_controller("dsmc", ch3)
    assert isinstance(dsmc, DelayCompensated) and dsmc.taps is None
    assert plain_predictor_suits(dsmc.inner, ch3)
    assert not plain_predictor_suits(dsmc.inner, ch3.replace(latency_steps=0))
    for kind, name in (
        ("iodsmc", "controller_ch3_bimorph.yaml"),
        ("mpoidsmc", "controller_ch3_bimorph.yaml"),
        ("dsmc", "controller_ch4.yaml"),
        ("iodsmc", "controller_ch4.yaml"),
        ("mpoidsmc", "controller_ch4.yaml"),
        ("mpdtsmc", "controller_ch4.yaml"),
        ("dsmc", "controller_ch6.yaml"),
        ("dsmc", "controller_ch7.yaml"),
        ("mpoidsmc", "controller_ch7.yaml"),
        ("dsmc", "controller_ch11.yaml"),
    ):
        model, gains = load_controller_config(CONFIG / name)
        ctrl = make_controller(kind, model.replace(latency_steps=1), gains.get(kind))
        assert isinstance(ctrl, DelayCompensated) and ctrl.taps is not None, (kind, name)
