"""piezo_ros.diagnose core: blocks against independent references, effects recovered on cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from piezo_ros.diagnose import ChainModel, DiscreteLinear, align, diagnose, make_case
from piezo_ros.diagnose.candidates import Hysteresis
from piezo_ros.diagnose.cases import ChainStepper
from piezo_ros.diagnose.model import play_operators
from piezo_ros.diagnose.select import _ResponseMemo


@pytest.mark.parametrize("n", [1, 5, 31, 1000, 3001])
def test_play_operator_scan_matches_the_sample_loop(rng: np.random.Generator, n: int) -> None:
    """The blocked scan equals y_k = clip(y_{k-1}, x_k - r, x_k + r) computed sample by
    sample, bit for bit (min / max do not round), also where the last block is partial."""
    x = np.cumsum(rng.normal(size=n))
    radii = np.array([0.0, 0.3, 1.0, 4.0])
    ref = np.zeros((radii.size, x.size))
    for i, r in enumerate(radii):
        yk = 0.0
        for k, xk in enumerate(x):
            yk = min(max(yk, xk - r), xk + r)
            ref[i, k] = yk
    np.testing.assert_array_equal(play_operators(x, radii), ref)


def _three_input_chain(rng: np.random.Generator, **blocks: object) -> tuple[ChainModel, np.ndarray]:
    b = np.array([[0, 0.2, 0.1], [0, -0.1, 0.3], [0, 0.05, 0.02]])
    base = ChainModel(DiscreteLinear(b, np.array([1, -1.2, 0.4]), 1e-4), **blocks)  # type: ignore[arg-type]
    u = np.cumsum(rng.normal(0, 0.05, (3000, 3)), axis=0)
    u[:, 2] = 2.0 * np.sin(np.arange(3000) / 40.0)
    return base, u


@pytest.mark.parametrize("n_sets", [3, 1])
def test_hysteresis_jacobian_equals_central_differences(
    rng: np.random.Generator, n_sets: int
) -> None:
    """The Bouc-Wen candidate's exact Jacobian (loop sensitivities through the linear rest of
    the chain, the gain column by the loop's scaling) against central differences of the
    simulation, with a delay, channel gains, creep, a mode and a sensor gain in the chain."""
    base, u = _three_input_chain(
        rng,
        creep=(0.1, 0.05),
        mode=(300.0, 0.1, 0.2),
        sensor_gain=1.3,
        drift=1e-3,
        offset=2.0,
        delay=2.5e-4,
        input_gains=(1.0, 0.8, 1.2),
        amp_gain=1.4,
    )
    cand = Hysteresis(n_sets, 2.0)
    theta = np.array([1.1, 0.3, 0.8, 0.4, 0.2, 1.5, -0.5, 0.5, 0.3, 0.1][: 1 + 3 * n_sets])
    jac = cand.jacobian(base, theta, u, np.arange(u.shape[0]) * 1e-4)
    assert jac is not None
    for k in range(theta.size):
        step = np.zeros(theta.size)
        step[k] = 1e-6 * max(1.0, abs(theta[k]))
        up = cand.apply(base, theta + step).simulate(u)
        down = cand.apply(base, theta - step).simulate(u)
        ref = (up - down) / (2 * step[k])
        np.testing.assert_allclose(jac[:, k], ref, rtol=0, atol=1e-6 * np.max(np.abs(ref)))


def test_hysteresis_jacobian_declines_a_chain_it_cannot_differentiate(
    rng: np.random.Generator,
) -> None:
    """Amplifier limits before the loop (not linear in the gain) or contact after it: None,
    so the fit falls back to difference quotients."""
    cand = Hysteresis(3, 2.0)
    theta = np.array([1.1, 0.3, 0.8, 0.4, 0.2, 1.5, -0.5, 0.5, 0.3, 0.1])
    for blocks in ({"limits": (-1.0, 1.0)}, {"contact": (0.1, 0.5)}):
        base, u = _three_input_chain(rng, **blocks)
        assert cand.jacobian(base, theta, u, np.arange(u.shape[0]) * 1e-4) is None


def test_response_memo_equals_the_simulation_and_skips_the_response(
    rng: np.random.Generator,
) -> None:
    """The joint refit's simulations: bit for bit ``simulate``; a change of an output-side
    block reuses the response, a change before the output side does not."""
    base, u = _three_input_chain(rng, bouc_wen=(0.3, 0.8, 0.2), creep=(0.1, 0.05))
    memo = _ResponseMemo(u)
    calls = []
    for m in (
        base,
        base.replace(creep=(0.2, 0.05), drift=1e-3),
        base.replace(bouc_wen=(0.3, 0.9, 0.2)),
    ):
        calls.append(len(memo.memo))
        np.testing.assert_array_equal(memo(m), m.simulate(u))
    assert calls == [0, 1, 1] and len(memo.memo) == 2


def test_output_side_fields_are_exactly_the_blocks_output_side_applies(
    rng: np.random.Generator,
) -> None:
    """``ChainModel.OUTPUT_SIDE`` (the response memo's key leaves them out) is read off the
    blocks, not restated: each listed block, set, changes ``output_side``; every other block,
    set, leaves it as it is; with all of them at their defaults it is the identity."""
    import dataclasses

    base, _ = _three_input_chain(rng)
    y = np.cumsum(rng.normal(0.0, 1e-7, 600))
    t = np.arange(y.size) * base.sample_time
    set_to = {
        "creep": (0.1, 0.01),
        "mode": (300.0, 0.1, 0.5),
        "contact": (float(np.median(y)), 0.5),
        "sensor_gain": 1.1,
        "drift": 1e-3,
        "offset": 1e-6,
        "drift_exp": (1e-6, 0.01),
        "delay": 1.5 * base.sample_time,
        "amp_gain": 1.3,
        "input_gains": (1.0, 0.9, 1.1),
        "limits": (-1.0, 1.0),
        "dead_zone": 0.01,
        "pi_radii": (0.1,),
        "pi_weights": np.full((3, 1), 0.2),
        "bouc_wen": (0.3, 0.8, 0.2),
        "stiffness": 2e6,
    }
    changes = {
        name: not np.array_equal(base.replace(**{name: v}).output_side(y, t), y)
        for name, v in set_to.items()
    }
    listed = set(ChainModel.OUTPUT_SIDE)
    assert listed <= set(set_to)
    assert {name for name, changed in changes.items() if changed} == listed
    fields = {f.name for f in dataclasses.fields(ChainModel)}
    assert listed <= fields
    full = base.replace(**{name: set_to[name] for name in listed})
    np.testing.assert_array_equal(full.without_output_side().output_side(y, t), y)


def test_miso_simulation_is_the_sum_of_each_inputs_own_filter(rng: np.random.Generator) -> None:
    """Several inputs share the denominator and run as one recursion: the same output as
    each input's B_j/A started in its own steady state (scipy's lfilter with lfilter_zi),
    to rounding, for a slow pole (0.9998) and for records not starting at zero."""
    from scipy.signal import lfilter, lfilter_zi

    a = np.poly([0.9998, 0.95 * np.exp(0.3j), 0.95 * np.exp(-0.3j), -0.5]).real
    b = np.column_stack([np.zeros(3), rng.normal(size=(3, 4))])
    lin = DiscreteLinear(b, a, 1e-4)
    u = 0.3 + np.cumsum(rng.normal(0, 0.05, (5000, 3)), axis=0)
    ref = sum(lfilter(b[j], a, u[:, j], zi=lfilter_zi(b[j], a) * u[0, j])[0] for j in range(3))
    y = lin.simulate(u)
    np.testing.assert_allclose(y, ref, rtol=0, atol=1e-10 * float(np.std(ref)))
    assert abs(y[0] - ref[0]) <= 1e-12 * abs(ref[0])  # the steady start itself
    # the shared helper (also the output loop's input part) with an unnormalised denominator
    from piezo_ros.physics.output_loop import lfilter_sum_from_rest

    y2 = lfilter_sum_from_rest(3.0 * b, 3.0 * a, u)
    np.testing.assert_allclose(y2, ref, rtol=0, atol=1e-10 * float(np.std(ref)))


def test_zoh_model_matches_scipy_and_resamples_exactly() -> None:
    """DiscreteLinear.from_tf equals scipy's cont2discrete step response; d2c -> c2d round-trips."""
    w, z, g, T = 2 * np.pi * 300, 0.2, 2e-6, 2e-4
    lin = DiscreteLinear.from_tf([g * w * w], [1, 2 * z * w, w * w], T)
    num, den, _ = signal.cont2discrete(([g * w * w], [1, 2 * z * w, w * w]), T, method="zoh")
    u = np.r_[0.0, np.ones(400)][:, None]
    ref = signal.lfilter(np.ravel(num), den, u[:, 0])
    np.testing.assert_allclose(lin.simulate(u), ref, atol=1e-15)
    np.testing.assert_allclose(lin.dc_gains(), [g], rtol=1e-9)
    back = lin.resampled(1.6e-4).resampled(T)
    np.testing.assert_allclose(back.b, lin.b, atol=1e-12)
    np.testing.assert_allclose(back.a, lin.a, atol=1e-10)


def test_stepper_matches_vectorised_chain(rng: np.random.Generator) -> None:
    """Second implementation: the closed-loop stepper reproduces ChainModel.simulate."""
    lin = DiscreteLinear.from_tf([1e-7 * 4e6], [1, 800, 4e6], 2e-4)
    m = ChainModel(
        lin,
        delay=3.4e-4,
        amp_gain=10.0,
        limits=(-30.0, 40.0),
        dead_zone=1.0,
        bouc_wen=(0.2, 0.03, 0.01),
        creep=(0.1, 0.05),
        mode=(700.0, 0.03, 0.8),
        contact=(2e-6, 0.5),
        sensor_gain=1.01,
        drift=1e-7,
        offset=2e-9,
    )
    u = np.r_[0.0, np.cumsum(rng.normal(0, 0.2, 1999))]
    st = ChainStepper(m)
    y = np.empty(u.size)
    for k, uk in enumerate(u):
        y[k] = st.output()
        st.apply(uk)
    np.testing.assert_allclose(y, m.simulate(u), atol=1e-13, rtol=1e-9)


def test_messy_recordings_are_aligned_to_the_true_rate() -> None:
    """Different start times and rates, drops and log-time offsets: the grid comes out right."""
    case = make_case(3, "open:sensor_drift", n=6000)
    sim, real = case.recordings()
    assert sim.sample_time == pytest.approx(case.sim_model.sample_time, rel=1e-9)
    assert real.sample_time == pytest.approx(case.real_model.sample_time, rel=1e-9)
    assert real.n_dropped == np.sum(~real.valid) and real.n_dropped > 0
    assert sim.t[0] == 0.0 and real.t[0] == 0.0


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_none_stays_none(seed: int) -> None:
    """Real plant equal to the sim plant: no mismatch, no invented effect."""
    res = diagnose(*make_case(seed, "none", n=8000).recordings())
    assert not res.mismatch and res.effects == ()
    assert res.summary.holdout_rmse_before < 1.5 * res.noise_floor


def test_align_rejects_a_too_short_record() -> None:
    """Unusable input raises DiagnosisError naming the series."""
    from piezo_ros.diagnose import TimeSeries
    from piezo_ros.errors import DiagnosisError

    t = np.arange(50) * 1e-3
    with pytest.raises(DiagnosisError, match="need >= 200"):
        align([TimeSeries(t, t)], TimeSeries(t, t, name="/y"), "real")


_A = 50.0  # actuator half-span [V] of the excitation below (5 V command x gain 10)
_PATCH_CASES = {  # block -> (chain change, allowed RMS(chain - physics) / RMS(effect))
    "hysteresis": ({"bouc_wen": (0.3, 1.2 / _A, 0.4 / _A)}, 1e-6),
    "saturation": ({"limits": (-30.0, 40.0)}, 1e-6),
    "dead_zone": ({"dead_zone": 2.0}, 1e-6),
    "gain_mismatch": ({"amp_gain": 11.0}, 1e-6),
    "sensor_drift": ({"drift": 1e-6, "offset": 1e-8}, 1e-6),
    "time_delay": ({"delay": 3 * 2e-4}, 1e-6),
    "fractional_delay": ({"delay": 2.4 * 2e-4}, 0.02),
    "creep": ({"creep": (0.1, 0.2)}, 0.02),
    "resonance": ({"mode": (800.0, 0.02, 0.5)}, 0.15),
    "contact_stiffness": ({"contact": (0.5e-6, 0.5)}, 0.1),
}


@pytest.mark.parametrize("block", sorted(_PATCH_CASES))
def test_patch_is_simulated_alike_by_the_physics_core(block: str) -> None:
    """chain_to_plant + physics.Plant.simulate reproduce the diagnosis chain (second
    implementation): exact for the static blocks, within a stated share for the approximated
    ones (fractional delay -> whole samples + lag, creep on w, FOH mode, quasi-static contact)."""
    import dataclasses

    from piezo_ros.diagnose.cases import _excitation
    from piezo_ros.diagnose.patch import chain_to_plant
    from piezo_ros.physics import Plant

    T = 2e-4
    w = 2 * np.pi * 300
    base = ChainModel(
        DiscreteLinear.from_tf([0.2e-6 * w * w], [1, 2 * 0.3 * w, w * w], T), amp_gain=10.0
    )
    u = _excitation(np.random.default_rng(0), 6000, T, 5.0)
    change, share = _PATCH_CASES[block]
    m = base.replace(**change)
    y_chain = m.simulate(u)
    desc = chain_to_plant(m)
    desc = dataclasses.replace(desc, sensor=dataclasses.replace(desc.sensor, noise_std=0.0))
    y_phys = Plant(desc).simulate(u).position
    effect = np.sqrt(np.mean((y_chain - base.simulate(u)) ** 2))
    assert effect > 1e-8
    assert np.sqrt(np.mean((y_chain - y_phys) ** 2)) <= share * effect


def test_modal_resonance_and_two_term_creep_match_their_filters(rng: np.random.Generator) -> None:
    """The linear-part candidates against scipy filters built independently: the modal mode is
    (1 - c) G x + c G(0) H x with H the ZOH of w^2/(s^2 + 2 zeta w s + w^2); the two-term creep
    is y + sum_i k_i lowpass_i(y) with lowpass_i = (1 - a_i) / (1 - a_i q^-1)."""
    from piezo_ros.diagnose.candidates import CreepTwoTerm, ModalResonance

    T = 2e-4
    w0 = 2 * np.pi * 300
    base = ChainModel(DiscreteLinear.from_tf([1e-7 * w0 * w0], [1, 2 * 0.2 * w0, w0 * w0], T))
    u = np.r_[0.0, np.cumsum(rng.normal(0, 0.1, 3999))][:, None]
    y0 = base.simulate(u)
    f, z, c = 900.0, 0.02, 0.3
    w = 2 * np.pi * f
    num, den, _ = signal.cont2discrete(([w * w], [1, 2 * z * w, w * w]), T, method="zoh")
    ref = (1 - c) * y0 + c * 1e-7 * signal.lfilter(np.ravel(num), den, u[:, 0])
    got = ModalResonance().apply(base, np.array([f, z, c])).simulate(u)
    np.testing.assert_allclose(got, ref, atol=1e-6 * np.max(np.abs(y0)))
    k1, t1, k2, t2 = 0.05, 0.002, 0.1, 0.2
    ref = y0.copy()
    for k, tau in ((k1, t1), (k2, t2)):
        a = np.exp(-T / tau)
        ref += k * signal.lfilter([1 - a], [1, -a], y0)
    got = CreepTwoTerm().apply(base, np.array([k1, t1, k2, t2])).simulate(u)
    np.testing.assert_allclose(got, ref, atol=1e-6 * np.max(np.abs(y0)))


def test_a_diverged_recording_is_refused_by_name() -> None:
    """An inf in the valid output (a diverged simulation) raises DiagnosisError naming the
    recording, not a linear-algebra error from deep inside the nominal fit."""
    import dataclasses

    from piezo_ros.errors import DiagnosisError

    sim, real = make_case(0, "none", n=8000).recordings()
    y = sim.y.copy()
    y[4000:] = np.inf
    broken = dataclasses.replace(sim, y=y, name="sim")
    with pytest.raises(DiagnosisError, match=r"sim: .*non-finite"):
        diagnose(broken, real)


def test_lagrange_delay_follows_a_shifted_sine() -> None:
    """The output-side interpolation against the closed form sin(w (k - d) T)."""
    from piezo_ros.diagnose.model import lagrange_delay

    k = np.arange(400)
    for d in (0.3, 1.0, 1.625):
        y = np.sin(0.2 * k)
        out = lagrange_delay(y, d)
        np.testing.assert_allclose(out[10:], np.sin(0.2 * (k[10:] - d)), atol=2e-4)


def test_fractional_delay_matches_the_physics_core_run_finer() -> None:
    """A delay of 19/8 samples: the chain (whole samples on the command, the fraction on the
    output) against physics.Plant run 8x finer with the delay in whole fine steps (second
    implementation), within 1 % of the delay's effect (linear interpolation of the command
    instead: 2.7 %)."""
    import dataclasses

    from piezo_ros.diagnose.cases import _excitation
    from piezo_ros.diagnose.patch import chain_to_plant
    from piezo_ros.physics import Delay, Plant

    T = 2.5e-4
    w = 2 * np.pi * 400
    base = ChainModel(
        DiscreteLinear.from_tf([0.2e-6 * w * w], [1, 2 * 0.05 * w, w * w], T), amp_gain=10.0
    )
    u = _excitation(np.random.default_rng(1), 4000, T, 5.0)
    desc = chain_to_plant(base)
    fine = dataclasses.replace(
        desc,
        sample_time=T / 8,
        delay=Delay(19 * T / 8),
        sensor=dataclasses.replace(desc.sensor, noise_std=0.0),
    )
    y_phys = Plant(fine).simulate(np.repeat(u, 8)).position[::8]
    y_chain = base.replace(delay=19 * T / 8).simulate(u)
    effect = np.sqrt(np.mean((y_chain - base.simulate(u)) ** 2))
    assert effect > 1e-8
    assert np.sqrt(np.mean((y_chain - y_phys) ** 2)) <= 0.01 * effect


def test_creep_starts_solve_the_gains_on_a_grid_of_time_constants(
    rng: np.random.Generator,
) -> None:
    """Two creep terms at time scales far from the fixed starts (0.6 ms and 0.9 s on a 2 s
    record), built with scipy filters: the best data start (gains solved linearly per pair of
    grid time constants) leaves < 3 % of the error, under a quarter of the best fixed start's."""
    from piezo_ros.diagnose.candidates import CreepTwoTerm, Evidence

    T = 2e-4
    w0 = 2 * np.pi * 300
    base = ChainModel(DiscreteLinear.from_tf([1e-7 * w0 * w0], [1, 2 * 0.2 * w0, w0 * w0], T))
    n = 10_000
    u = np.repeat(rng.uniform(-5, 5, n // 500), 500)[:, None]
    y0 = base.simulate(u)
    y = y0.copy()
    for k, tau in ((0.04, 6e-4), (0.08, 0.9)):
        a = np.exp(-T / tau)
        y += k * signal.lfilter([1 - a], [1, -a], y0)
    ev = Evidence(T, n * T, -5.0, 5.0, float(y.min()), float(y.max()), 1)
    cand = CreepTwoTerm()
    idx = np.arange(n)
    e0 = float(np.sum((y - y0) ** 2))

    def left(theta: np.ndarray) -> float:
        return float(np.sum((y - cand.apply(base, theta).simulate(u)) ** 2)) / e0

    got = left(cand.data_starts(base, u, y, idx, ev)[0])
    assert got < 0.03
    assert got < 0.25 * min(left(th) for th in cand.initial_guess(ev))


def test_a_drift_is_preferred_to_a_tied_creep_only() -> None:
    """A command-free drift goes first when a creep (a slow after-motion, which a command of one
    mean level makes a settling curve) explains no more on the held-out span; a tie with a
    static block (a dead zone's offset) keeps the better penalised score first."""
    from types import SimpleNamespace

    from piezo_ros.diagnose.candidates import Creep, DeadZone, SensorDriftSettling
    from piezo_ros.diagnose.select import SelectionSettings, _prefer_command_free

    def fit(cand: object, hold: float) -> SimpleNamespace:
        return SimpleNamespace(candidate=cand, hold_mse=hold)

    s = SelectionSettings()
    drift = fit(SensorDriftSettling(), 1.02)
    for first, moved in ((Creep(), True), (DeadZone(), False)):
        fits = [fit(first, 1.0), drift]
        out = _prefer_command_free(fits, 1.0, s)  # type: ignore[arg-type]
        assert (out[0] is drift) == moved
    far = [fit(Creep(), 0.5), drift]
    assert _prefer_command_free(far, 1.0, s)[0] is far[0]  # type: ignore[arg-type]


def test_cached_bouc_wen_loops_equal_the_uncached_chain(rng: np.random.Generator) -> None:
    """The actuator's Bouc-Wen cache (one input's parameters changed, the others looked up)
    gives the loop computed afresh, input by input, bit for bit."""
    from piezo_ros.diagnose import model as chain

    b = np.array([[0.0, 0.02, 0.01], [0.0, -0.01, 0.02], [0.0, 0.015, -0.005]])
    lin = DiscreteLinear(b, np.array([1.0, -1.6, 0.7]), 1e-4)
    u = np.cumsum(rng.normal(0, 0.1, (4000, 3)), axis=0)
    bw = np.array([0.2, 1.5, 0.4, 0.1, 2.0, -0.6, 0.3, 0.8, 0.2])

    def fresh(params: np.ndarray) -> np.ndarray:
        rows = params.reshape(3, 3)
        x = np.column_stack([u[:, j] - chain.bouc_wen(u[:, j], *rows[j]) for j in range(3)])
        return lin.simulate(x)

    chain._BW_CACHE.clear()
    for params in (bw, bw, bw + np.r_[0.0, 1e-3, 0.0, 0, 0, 0, 0, 0, 0], bw):
        m = ChainModel(lin, bouc_wen=tuple(params))
        assert np.array_equal(m.simulate(u), fresh(params))
    assert 0 < len(chain._BW_CACHE) <= chain._BW_CACHE.size
    # a changed command is a new key, never a stale loop
    m = ChainModel(lin, bouc_wen=tuple(bw))
    assert np.array_equal(
        m.simulate(1.01 * u),
        lin.simulate(
            np.column_stack(
                [
                    1.01 * u[:, j] - chain.bouc_wen(1.01 * u[:, j], *bw.reshape(3, 3)[j])
                    for j in range(3)
                ]
            )
        ),
    )


def test_hysteresis_fit_is_the_same_with_and_without_the_loop_cache(
    rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A three-input Bouc-Wen fit (exact Jacobian from the loops' runs) reaches the same
    parameters and errors with the caches as with every loop computed, with fewer loops
    computed (the Jacobian takes the runs its residual just computed)."""
    from piezo_ros.diagnose import model as chain
    from piezo_ros.diagnose.align import Recording
    from piezo_ros.diagnose.candidates import Hysteresis
    from piezo_ros.diagnose.pipeline import _evidence
    from piezo_ros.diagnose.select import Scorer, SelectionSettings, fit_candidate

    T, n = 1 / 6400, 3000
    u = 2 * signal.lfilter([0.05], [1, -0.95], rng.normal(size=(n, 3)), axis=0)
    u[0] = 0.0
    w = 2 * np.pi * 400
    rows = []
    for g in (1.0, -0.5, 0.3):
        num, den, _ = signal.cont2discrete(
            ([g * 1e-6 * w * w], [1, 2 * 0.05 * w, w * w]), T, method="zoh"
        )
        rows.append(np.ravel(num))
    lin = DiscreteLinear(np.array(rows), np.ravel(den), T)
    truth = ChainModel(lin, bouc_wen=(0.2, 3.0, 0.5, 0.1, 2.0, -0.3, 0.3, 1.0, 0.2))
    y = truth.simulate(u) + 1e-9 * rng.normal(size=n)
    rec = Recording(np.arange(n) * T, u, y, np.ones(n, bool), T)
    base = ChainModel(lin)
    fit = np.arange(n) < 1800
    scorer = Scorer(rec, fit, ~fit, 1e-9)
    e0 = scorer.error(base)
    ev = _evidence(base, rec, e0, 1e-9, y - e0, "m", fit)
    calls = [0]
    runs_of = chain.BoucWenRuns.of

    def counted(*args: float | np.ndarray) -> chain.BoucWenRuns:
        calls[0] += 1
        return runs_of(*args)  # type: ignore[arg-type]  # the loop's own arguments

    monkeypatch.setattr(chain.BoucWenRuns, "of", counted)
    fits, counts = [], []
    for size, runs in ((0, 0), (chain._BW_CACHE.size, chain._BW_RUNS.size)):
        chain._BW_CACHE.clear()
        chain._BW_RUNS.clear()
        monkeypatch.setattr(chain._BW_CACHE, "size", size)
        monkeypatch.setattr(chain._BW_RUNS, "size", runs)
        calls[0] = 0
        fits.append(fit_candidate(Hysteresis(3, ev.x_span), base, scorer, ev, SelectionSettings()))
        counts.append(calls[0])
    assert np.array_equal(fits[0].theta, fits[1].theta)
    assert fits[0].hold_mse == fits[1].hold_mse and fits[0].fit_mse == fits[1].fit_mse
    assert counts[1] < 0.75 * counts[0]
    assert fits[1].hold_mse < 0.1 * float(np.mean(e0[~fit] ** 2))  # the loops are found
