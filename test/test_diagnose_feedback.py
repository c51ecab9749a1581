"""Feedback-form hysteresis: a play stiffness in feedback recovered from data made by a plain
state-space loop, sample by sample (code independent of ``diagnose.feedback``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from piezo_ros.diagnose.align import Recording
from piezo_ros.diagnose.feedback import (
    FeedbackHysteresis,
    OutputFeedback,
    _filtered,
    _normal_equations,
    fit_feedback,
)
from piezo_ros.diagnose.model import ChainModel, DiscreteLinear
from piezo_ros.diagnose.patch import chain_to_plant, plant_to_chain
from piezo_ros.diagnose.select import Scorer, SelectionSettings
from piezo_ros.errors import DiagnosisError
from piezo_ros.ident import frequency as fq
from piezo_ros.physics import load_plant, save_plant
from piezo_ros.physics.multi_input import MultiInputPlant, MultiInputPlantDescription
from piezo_ros.physics.output_loop import close_output_loop

T = 1.0 / 5000.0
N = 1024  # samples a period
GAINS = np.array([1.0, -0.6, 0.4])  # input directions [um/V at DC, scaled below]
FORCE_DIR = np.array([0.5, 0.3, -0.2])  # how the spring's force enters (as the inputs do)
RADIUS = 0.4e-6  # true play radius [m]
K_PLAY = 0.12  # true play stiffness (share of the structure's stiffness)
K_SOFT = -0.03  # true y|y| / S coefficient (softening)
S = 1.0e-6  # y|y| scale [m]
COMPLIANCE = 1.0e-6  # [m/V]: the spring's force in actuator volts is its deflection / this


def _structure() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two modes (300 and 900 Hz), three inputs, ZOH: state-space (A, B, C)."""
    blocks = []
    for f, z in ((300.0, 0.03), (900.0, 0.02)):
        w = 2 * np.pi * f
        blocks.append(np.array([[0.0, 1.0], [-w * w, -2 * z * w]]))
    a = np.zeros((4, 4))
    a[:2, :2], a[2:, 2:] = blocks
    w1, w2 = 2 * np.pi * 300.0, 2 * np.pi * 900.0
    b = np.zeros((4, 3))
    b[1] = GAINS * w1 * w1 * 1e-6
    b[3] = np.array([0.3, 0.5, -0.4]) * w2 * w2 * 1e-6
    c = np.array([[1.0, 0.0, 1.0, 0.0]])
    ad, bd, cd, _, _ = signal.cont2discrete((a, b, c, np.zeros((1, 3))), T, method="zoh")
    return ad, bd, cd.ravel()


def _loop_plant(u: np.ndarray) -> np.ndarray:
    """The reference: x+ = A x + B (u + F f), y = C x,
    f = -(K_PLAY (P_r(y) - y) + K_SOFT y|y| / S) / COMPLIANCE,
    from rest, one sample at a time (the spring acts through the structure as the inputs do)."""
    ad, bd, cd = _structure()
    x = np.zeros(ad.shape[0])
    play = 0.0
    y = np.empty(u.shape[0])
    for k in range(u.shape[0]):
        yk = float(cd @ x)
        y[k] = yk
        play = min(max(play, yk - RADIUS), yk + RADIUS)
        force = -(K_PLAY * (play - yk) + K_SOFT * yk * abs(yk) / S) / COMPLIANCE
        x = ad @ x + bd @ (u[k] + FORCE_DIR * force)
    return y


def _linear() -> DiscreteLinear:
    ad, bd, cd = _structure()
    nums, den = [], None
    for j in range(3):
        num, den = signal.ss2tf(ad, bd, cd[None, :], np.zeros((1, 3)), input=j)
        nums.append(np.real(num[0]))
    assert den is not None
    return DiscreteLinear(np.array(nums), np.real(den), T)


def _multisine(rng: np.random.Generator, n_real: int) -> np.ndarray:
    """Random-phase multisines up to 1.5 kHz, (N, 3, R) [V]."""
    k = np.arange(1, int(1500 * N * T))
    spec = np.zeros((N // 2 + 1, 3, n_real), dtype=complex)
    spec[k] = np.exp(2j * np.pi * rng.random((k.size, 3, n_real)))
    u = np.fft.irfft(spec, n=N, axis=0)
    return 0.5 * u / np.std(u)


def _record(rng: np.random.Generator, n_real: int, periods: int = 4) -> Recording:
    """Each realisation from rest over ``periods`` periods; only the last two are valid."""
    us, ys, ok = [], [], []
    for uu in np.moveaxis(_multisine(rng, n_real), 2, 0):
        u = np.tile(uu, (periods, 1))
        us.append(u)
        ys.append(_loop_plant(u) + rng.normal(0.0, 1e-9, u.shape[0]))
        ok.append(np.arange(u.shape[0]) >= (periods - 2) * N)
    uu = np.concatenate(us)
    return Recording(
        np.arange(uu.shape[0]) * T, uu, np.concatenate(ys), np.concatenate(ok), T, name="loop"
    )


def _true_d(lin: DiscreteLinear) -> np.ndarray:
    """The loop numerators the reference implies: D_play = -K_PLAY sum_j F_j B_j, D_soft alike."""
    num = FORCE_DIR @ lin.b
    return np.vstack([-K_PLAY * num, -K_SOFT * num]) / COMPLIANCE


def test_normal_equations_equal_the_explicit_regressor_matrix() -> None:
    rng = np.random.default_rng(3)
    blk = OutputFeedback(np.array([1.0, -1.5, 0.7]), np.zeros((3, 5)), np.array([0.3, 0.8]), 1.0)
    y, e = rng.normal(size=(64, 2)), rng.normal(size=(64, 2))
    zf = _filtered(blk, y)
    gram, rhs = _normal_equations(zf, np.fft.rfft(e, axis=0), 64, 4)
    z = np.fft.irfft(zf, n=64, axis=0)
    phi = np.stack([np.roll(z[:, j, :], k, axis=0).ravel() for j in range(3) for k in range(1, 5)])
    np.testing.assert_allclose(gram, phi @ phi.T, atol=1e-12 * np.abs(gram).max())
    np.testing.assert_allclose(rhs, phi @ e.ravel(), atol=1e-12 * np.abs(rhs).max())


def test_time_domain_loop_reaches_the_periodic_steady_state() -> None:
    lin = _linear()
    rng = np.random.default_rng(5)
    u = _multisine(rng, 1)
    blk = OutputFeedback(lin.a, _true_d(lin), np.array([RADIUS]), S)
    v = fq.periodic_predict(lin.b, lin.a, u)
    y_per = blk.close_periodic(v)
    assert y_per is not None
    y_time = blk.close(np.tile(v[:, 0], 4))
    np.testing.assert_allclose(y_time[-N:], y_per[:, 0], atol=1e-9 * np.abs(y_per).max())
    # and the reference loop in state space gives the same steady state
    y_ref = _loop_plant(np.tile(u[:, :, 0], (4, 1)))
    np.testing.assert_allclose(y_ref[-N:], y_per[:, 0], atol=1e-6 * np.abs(y_per).max())


def _direct_form_loop(
    v: np.ndarray, a: np.ndarray, d: np.ndarray, radii: np.ndarray, scale: float, absq: bool
) -> np.ndarray:
    """The loop as its difference equation, sample by sample (direct form I: past features
    and past loop outputs, no filter state): z_k = sum_i d_i . w_{k-i} - sum_i a_i z_{k-i}."""
    n = v.size
    m = d.shape[0]
    w = np.zeros((n, m))
    z = np.zeros(n)
    y = np.zeros(n)
    play = np.full(radii.size, v[0])
    for k in range(n):
        for i in range(1, d.shape[1]):
            if k - i >= 0:
                z[k] += d[:, i] @ w[k - i]
        for i in range(1, a.size):
            if k - i >= 0:
                z[k] -= a[i] * z[k - i]
        y[k] = v[k] + z[k]
        play = np.clip(play, y[k] - radii, y[k] + radii)
        w[k, : radii.size] = play - y[k]
        if absq:
            w[k, -1] = y[k] * abs(y[k]) / scale
    return y


@pytest.mark.parametrize(
    ("n", "block", "n_radii", "absq"),
    [
        (300, 32, 3, True),
        (257, 16, 1, True),
        (64, 32, 2, False),
        (5, 32, 0, True),
        (40, 1, 3, True),
    ],
)
def test_blocked_loop_equals_the_difference_equation(
    n: int, block: int, n_radii: int, absq: bool
) -> None:
    # lightly damped modes (order 12) and a loop that matters
    rng = np.random.default_rng(3)
    poles = [0.97 * np.exp(s * 2j * np.pi * f) for f in (0.02, 0.07, 0.15, 0.22, 0.3, 0.41)
             for s in (1, -1)]  # fmt: skip
    a = np.real(np.poly(poles))
    m = n_radii + int(absq)
    d = np.zeros((m, a.size))
    d[:, 1:] = 0.003 * rng.normal(size=(m, a.size - 1))
    k = np.arange(n)
    v = 1e-7 * (np.sin(0.05 * k) + 0.5 * np.sin(0.31 * k + 1.0) + 0.2 * rng.normal(size=n))
    radii = np.linspace(0.2, 1.0, n_radii) * float(np.std(v) or 1e-7)
    scale = float(np.std(v) or 1.0)
    ref = _direct_form_loop(v, a, d, radii, scale, absq)
    got = close_output_loop(v, a, d, radii, scale, absq, block=block)
    assert np.std(ref - v) > 1e-3 * np.std(ref)  # the loop does something
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10 * np.max(np.abs(ref)))


def test_play_stiffness_in_feedback_is_recovered() -> None:
    lin = _linear()
    rec = _record(np.random.default_rng(11), 3)
    from piezo_ros.diagnose.feedback import periodic_data

    data = periodic_data(ChainModel(lin), rec)
    assert data is not None and data.v.shape == (N, 3)
    nd = lin.a.size - 1
    # the true radius and a wrong one: the wrong one's numerator must come out ~0
    found = fit_feedback(lin.a, [data], [RADIUS, 3 * RADIUS], nd, S)
    d_true = _true_d(lin)
    d = found.block.d
    assert np.linalg.norm(d[0] - d_true[0]) < 0.02 * np.linalg.norm(d_true[0])
    assert np.linalg.norm(d[2] - d_true[1]) < 0.05 * np.linalg.norm(d_true[1])
    assert np.linalg.norm(d[1]) < 0.02 * np.linalg.norm(d_true[0])
    y = found.block.close_periodic(data.v)
    assert y is not None
    assert np.sqrt(np.mean((y - data.y) ** 2)) < 2e-9  # the noise of the period means


def test_candidate_names_the_loop_and_patches_it_in_the_time_domain() -> None:
    from piezo_ros.diagnose import diagnose
    from piezo_ros.diagnose.candidates import GainMismatch, Resonance

    lin = _linear()
    rng = np.random.default_rng(21)
    real = _record(rng, 4)
    y_sim = ChainModel(lin).simulate(real.u) + rng.normal(0.0, 1e-9, real.n)
    sim = Recording(real.t, real.u, y_sim, real.valid, T, name="sim")
    lib = (FeedbackHysteresis(radii_of_rms=(0.2, 0.5, 1.0)), GainMismatch(), Resonance())
    res = diagnose(sim, real, model=ChainModel(lin), library=lib)
    assert res.names[0] == "hysteresis"
    eff = res.effects[0]
    assert eff.fit.holdout_rmse_after < 0.1 * eff.fit.holdout_rmse_before
    assert res.patched.feedback is not None
    assert "play radii" in eff.evidence and eff.units["radius_0"] == "m"
    # the patch is the time-domain chain: it reproduces the reference loop on new inputs
    u_new = np.tile(_multisine(np.random.default_rng(99), 1)[:, :, 0], (3, 1))
    y_ref = _loop_plant(u_new)[-N:]
    y_pat = res.patched.simulate(u_new)[-N:]
    err = np.sqrt(np.mean((y_pat - y_ref) ** 2)) / np.std(y_ref)
    err_nominal = np.sqrt(np.mean((lin.simulate(u_new)[-N:] - y_ref) ** 2)) / np.std(y_ref)
    assert err < 0.2 * err_nominal


@pytest.mark.parametrize("n_inputs", [1])
def test_not_offered_for_single_input_records(n_inputs: int) -> None:
    from piezo_ros.diagnose.candidates import Evidence, make_library

    ev = Evidence(T, 1.0, -1.0, 1.0, -1e-6, 1e-6, n_inputs)
    assert not any(isinstance(c, FeedbackHysteresis) for c in make_library(ev))
    ev3 = Evidence(T, 1.0, -1.0, 1.0, -1e-6, 1e-6, 3)
    assert sum(isinstance(c, FeedbackHysteresis) for c in make_library(ev3)) == 1


def test_feedback_patch_round_trips_through_a_plant_file(tmp_path: Path) -> None:
    """--patch writes the loop as ``output_feedback``; the physics core runs it alike."""
    lin = _linear()
    rng = np.random.default_rng(4)
    e = np.zeros((3, lin.a.size))
    e[:, 1:4] = rng.normal(0.0, 1e-8, (3, 3))
    loop = OutputFeedback(lin.a, _true_d(lin), np.array([RADIUS]), S, True, e, np.full(3, 0.5))
    chain = ChainModel(lin, feedback=loop)
    desc = chain_to_plant(chain, effects=("hysteresis",), name="loop")
    assert isinstance(desc, MultiInputPlantDescription) and desc.output_feedback is not None
    path = tmp_path / "patched.yaml"
    save_plant(desc, path)
    loaded = load_plant(path)
    assert loaded == desc
    u = np.tile(_multisine(rng, 1)[:, :, 0], (2, 1))
    u[0] = 0.0  # both simulators start at rest
    y_chain = chain.simulate(u)
    y_phys = MultiInputPlant(loaded).simulate(u).position
    assert np.max(np.abs(y_phys - y_chain)) < 1e-9 * np.max(np.abs(y_chain))
    # the loop matters here (else the test could not fail), and the file reads back as a chain
    assert np.max(np.abs(ChainModel(lin).simulate(u) - y_chain)) > 0.05 * np.max(np.abs(y_chain))
    back = plant_to_chain(loaded)
    assert np.max(np.abs(back.simulate(u) - y_phys)) < 1e-9 * np.max(np.abs(y_phys))
    with pytest.raises(DiagnosisError, match="feedback loop"):
        chain_to_plant(chain.replace(mode=(1500.0, 0.03, 0.2)))


def _own_response_loop(lin: DiscreteLinear, rng: np.random.Generator) -> OutputFeedback:
    """A loop with every input feature: x|x|, x^3, and each input's own response v_i's
    v|v|, v^3 and plays (two radii for input 0, one for the others), and the linear x rows."""
    n_in = lin.b.shape[0]
    v_scale = np.array([0.3e-6, 0.2e-6, 0.15e-6])
    radii = np.array([[0.1e-6, 0.3e-6], [0.1e-6, 0.0], [0.05e-6, 0.0]])[:, :1]
    rows = n_in * 3 + 2 * n_in + radii.size  # x|x|, x^3, v|v|, v^3, plays, x (linear)
    e = np.zeros((rows, lin.a.size))
    e[:, 1:4] = rng.normal(0.0, 5e-9, (rows, 3))
    return OutputFeedback(
        lin.a, _true_d(lin), np.array([RADIUS]), S, True, e, np.full(n_in, 0.5), True, lin.b,
        v_scale, radii, input_linear=True,
    )  # fmt: skip


def _input_part_by_hand(loop: OutputFeedback, lin: DiscreteLinear, u: np.ndarray) -> np.ndarray:
    """E/A of the input features, written out: lfilter from zero, plays sample by sample."""
    assert loop.e is not None and loop.input_scale is not None
    assert loop.partial_scale is not None and loop.partial_radii is not None
    feats = []
    s = loop.input_scale
    feats += [u[:, i] * np.abs(u[:, i]) / s[i] for i in range(3)]
    feats += [u[:, i] ** 3 / s[i] ** 2 for i in range(3)]
    v = [signal.lfilter(lin.b[i], lin.a, u[:, i]) for i in range(3)]
    sv = loop.partial_scale
    feats += [v[i] * np.abs(v[i]) / sv[i] for i in range(3)]
    feats += [v[i] ** 3 / sv[i] ** 2 for i in range(3)]
    for i in range(3):
        for r in loop.partial_radii[i]:
            p, out = v[i][0], np.empty(u.shape[0])
            for k, vk in enumerate(v[i]):
                p = min(max(p, vk - r), vk + r)
                out[k] = p - vk
            feats.append(out)
    feats += [u[:, i] / s[i] for i in range(3)]
    return sum(signal.lfilter(e, lin.a, f) for e, f in zip(loop.e, feats, strict=True))


def test_own_response_features_agree_in_time_and_periodic_steady_state() -> None:
    lin = _linear()
    rng = np.random.default_rng(8)
    loop = _own_response_loop(lin, rng)
    u = _multisine(rng, 1)
    u_time = np.tile(u[:, :, 0], (5, 1))
    u_time[0] = 0.0  # from rest: the hand-written reference starts its filters at zero
    part = loop.to_plant_loop().input_part(u_time)
    ref = _input_part_by_hand(loop, lin, u_time)
    assert np.std(ref) > 0.05 * np.std(lin.simulate(u_time))  # the features matter
    np.testing.assert_allclose(part, ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))
    # the periodic path (FFT filters, plays over two copies) reaches the time domain's steady state
    u_per = u.copy()
    u_per[0] = 0.0
    v = fq.periodic_predict(lin.b, lin.a, u_per)
    y_per = loop.close_periodic(v, u_per)
    assert y_per is not None
    v_time = lin.simulate(np.tile(u_per[:, :, 0], (5, 1)))
    y_time = loop.close(v_time, np.tile(u_per[:, :, 0], (5, 1)))
    np.testing.assert_allclose(y_time[-N:], y_per[:, 0], atol=1e-7 * np.abs(y_per).max())


def test_input_part_memo_keeps_the_features_not_the_numerators() -> None:
    """The loop's input part remembers the features of an input, not E/A of them: a second
    loop with other numerators on the same input gets its own filters (the hand-written
    reference), and the periodic features come back equal and read-only."""
    lin = _linear()
    rng = np.random.default_rng(8)
    loop = _own_response_loop(lin, rng)
    u = np.tile(_multisine(rng, 1)[:, :, 0], (3, 1))
    u[0] = 0.0
    first = loop.to_plant_loop().input_part(u)
    other = dataclasses.replace(loop, e=-2.0 * loop.e)
    second = other.to_plant_loop().input_part(u)
    ref = _input_part_by_hand(other, lin, u)
    np.testing.assert_allclose(second, ref, rtol=0, atol=1e-9 * np.max(np.abs(ref)))
    np.testing.assert_allclose(second, -2.0 * first, rtol=1e-12, atol=0)
    x = _multisine(rng, 2)
    feats = loop.input_features(x)
    np.testing.assert_array_equal(feats, loop._input_features(x))
    assert loop.input_features(x.copy()) is feats and not feats.flags.writeable


def test_own_response_loop_round_trips_through_a_plant_file(tmp_path: Path) -> None:
    lin = _linear()
    rng = np.random.default_rng(6)
    chain = ChainModel(lin, feedback=_own_response_loop(lin, rng))
    desc = chain_to_plant(chain, effects=("hysteresis",), name="loop")
    path = tmp_path / "patched.yaml"
    save_plant(desc, path)
    loaded = load_plant(path)
    assert loaded == desc
    assert "partial_radii" in path.read_text() and "input_linear: true" in path.read_text()
    u = np.tile(_multisine(rng, 1)[:, :, 0], (2, 1))
    u[0] = 0.0
    y_chain = chain.simulate(u)
    y_phys = MultiInputPlant(loaded).simulate(u).position
    assert np.max(np.abs(y_phys - y_chain)) < 1e-9 * np.max(np.abs(y_chain))
    back = plant_to_chain(loaded)
    assert back.feedback is not None and back.feedback.partial_b is not None
    assert np.max(np.abs(back.simulate(u) - y_phys)) < 1e-9 * np.max(np.abs(y_phys))


def test_frozen_loop_is_exact_at_its_trajectory_and_close_off_it() -> None:
    """The second round's surrogate: the loop linearised about the first effect's trajectory
    with each feature's mean slope.  Exact there (and on prefixes); off it, it misses a gain
    change by 20 % of the change on this strong loop (12 % play stiffness), where the loop's
    part frozen without the slopes misses it by 43 %."""
    lin = _linear()
    rng = np.random.default_rng(12)
    model = ChainModel(lin, feedback=_own_response_loop(lin, rng))
    u = np.tile(_multisine(rng, 1)[:, :, 0], (3, 1))
    u[0] = 0.0
    assert model.feedback is not None
    frozen = model.feedback.frozen_at(model, u)
    y = model.simulate(u)
    # the loop matters here: the surrogate is not the linear part alone
    assert np.std(y - lin.simulate(u)) > 0.05 * np.std(y)
    np.testing.assert_allclose(frozen.simulate(u), y, rtol=0, atol=1e-9 * np.max(np.abs(y)))
    np.testing.assert_allclose(
        frozen.simulate(u[:1500]), y[:1500], rtol=0, atol=1e-9 * np.max(np.abs(y))
    )
    gains = (1.02, 1.0, 0.99)
    moved, moved_frozen = model.replace(input_gains=gains), frozen.replace(input_gains=gains)
    change = np.std(moved.simulate(u) - y)
    assert change > 1e-3 * np.std(y)
    assert np.std(moved_frozen.simulate(u) - moved.simulate(u)) < 0.3 * change
    with pytest.raises(ValueError, match="frozen"):
        frozen.simulate(np.tile(u, (2, 1)))


def test_reweighting_weighs_realisations_by_their_own_error_variance() -> None:
    """Three realisations, two of them with 20x the noise: the reweighted fit (variance per
    realisation unknown) recovers the loop as well as weights of 1 / the true noise std
    (generalised least squares, the reference), and better than weighing them alike."""
    lin = _linear()
    rng = np.random.default_rng(17)
    from dataclasses import replace

    from piezo_ros.diagnose.feedback import periodic_data

    base = periodic_data(ChainModel(lin), _record(rng, 3))
    assert base is not None
    sigma = np.array([1e-9, 20e-9, 20e-9])  # the period means' own noise is ~0.7e-9
    noisy = replace(base, y=base.y + rng.normal(size=base.y.shape) * sigma)
    nd = lin.a.size - 1
    d_true = _true_d(lin)

    def err(weight: np.ndarray, reweight: int) -> float:
        fit = fit_feedback(
            lin.a, [replace(noisy, weight=weight)], [RADIUS], nd, S, reweight=reweight
        )
        return float(np.linalg.norm(fit.block.d - d_true) / np.linalg.norm(d_true))

    alike = err(np.ones(3), 0)
    oracle = err(1.0 / np.hypot(sigma, 0.7e-9), 0)
    ml = err(np.ones(3), 3)
    assert oracle < 0.5 * alike  # the weighting matters on these data
    assert ml < 1.2 * oracle


def test_one_realisation_skips_the_reweighting_passes_they_would_not_move_the_fit() -> None:
    """One column in all the data: the maximum-likelihood passes are skipped (the fit is the
    unweighted one, bit for bit), and what they would have returned, the fit with the weight
    they compute (a scalar), is the same loop to rounding (the reason for the skip)."""
    from piezo_ros.diagnose.feedback import _fit_feedback, _ml_weights, periodic_data

    lin = _linear()
    data = periodic_data(ChainModel(lin), _record(np.random.default_rng(23), 1))
    assert data is not None and data.y.shape[1] == 1
    nd = lin.a.size - 1
    plain = fit_feedback(lin.a, [data], [RADIUS], nd, S, steps=4)
    skipped = fit_feedback(lin.a, [data], [RADIUS], nd, S, steps=4, reweight=3)
    assert skipped is not plain  # a fit of its own (another memo key), not a memo hit
    np.testing.assert_array_equal(skipped.block.d, plain.block.d)
    weighted = _ml_weights(plain.block, [data])
    assert weighted is not None
    assert not np.allclose(weighted[0].weight, data.weight, rtol=0.1)  # another weight
    args = ([RADIUS], nd, S, True, None, 4, 1e-9, False, None, None, None, False)
    passed = _fit_feedback(lin.a, weighted, *args)
    assert len(passed.path) == len(plain.path)
    np.testing.assert_allclose(passed.block.d, plain.block.d, rtol=1e-9, atol=0)
    # two realisations: the passes run and move the fit
    two = periodic_data(ChainModel(lin), _record(np.random.default_rng(23), 2))
    assert two is not None
    a = fit_feedback(lin.a, [two], [RADIUS], nd, S, steps=4)
    b = fit_feedback(lin.a, [two], [RADIUS], nd, S, steps=4, reweight=1)
    assert not np.array_equal(a.block.d, b.block.d)


def test_joint_refit_with_the_loop_stops_once_a_step_gains_little(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """``select.fit_joint`` with the sample-by-sample loop in the pair stops at
    ``_LOOP_FTOL``: at a training cost within 1 % of the refit run to scipy's 1e-8, in no
    more evaluations; a pair without a loop keeps scipy's tolerance."""
    from piezo_ros.diagnose import select
    from piezo_ros.diagnose.candidates import GainMismatch, Resonance
    from piezo_ros.diagnose.pipeline import _evidence
    from piezo_ros.memo import clear_all

    lin = _linear()
    rng = np.random.default_rng(31)
    rec = _record(rng, 2)
    rec = dataclasses.replace(rec, y=1.04 * rec.y)  # a gain error beside the loop
    base = ChainModel(lin)
    fit = rec.valid & (np.arange(rec.n) < 4 * N)
    scorer = Scorer(rec, fit, rec.valid & ~fit, 1e-9)
    e0 = scorer.error(base)
    ev = _evidence(base, rec, e0, 1e-9, rec.y - e0, "m", fit)
    settings = SelectionSettings()
    first = FeedbackHysteresis(radii_of_rms=(0.5,)).fit(base, scorer, ev, settings)
    assert first.model.feedback is not None
    second = select.fit_candidate(GainMismatch(), first.model, scorer, ev, settings)
    solved = []
    least_squares = select.optimize.least_squares

    def spy(*args: object, **kwargs: object) -> object:
        sol = least_squares(*args, **kwargs)  # type: ignore[arg-type]
        solved.append((kwargs.get("ftol"), sol.nfev, sol.cost))
        return sol

    monkeypatch.setattr(select.optimize, "least_squares", spy)
    early = select.fit_joint([first, second], base, scorer, ev, settings)
    clear_all()
    monkeypatch.setattr(select, "_LOOP_FTOL", 1e-8)
    full = select.fit_joint([first, second], base, scorer, ev, settings)
    (ftol_early, nfev_early, cost_early), (ftol_full, nfev_full, cost_full) = solved
    assert ftol_early == 1e-3 and ftol_full == 1e-8
    assert nfev_early <= nfev_full
    assert cost_early <= 1.01 * cost_full
    assert early[-1].fit_mse <= 1.01 * full[-1].fit_mse
    # no loop in the pair: scipy's tolerance
    gain = select.fit_candidate(GainMismatch(), base, scorer, ev, settings)
    mode = select.fit_candidate(Resonance(), gain.model, scorer, ev, settings)
    select.fit_joint([gain, mode], base, scorer, ev, settings)
    assert solved[-1][0] == 1e-8


def test_periodic_loop_gives_up_on_an_iteration_that_grows_at_its_smallest_step(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The loop with its numerators' sign flipped: the damped fixed point moves away from the
    orbit at the smallest step, and ``close_periodic`` refuses it after _DIVERGING such steps,
    in fewer iterations than it takes to exceed 1e3 times the size (the same answer, None);
    the true loop converges to the same orbit, the rule never acting."""
    from piezo_ros.diagnose import feedback as fb
    from piezo_ros.diagnose.feedback import periodic_data

    lin = _linear()
    data = periodic_data(ChainModel(lin), _record(np.random.default_rng(3), 1))
    assert data is not None
    calls = [0]
    features = OutputFeedback.features

    def counted(self: OutputFeedback, y: np.ndarray) -> np.ndarray:
        calls[0] += 1
        return features(self, y)

    monkeypatch.setattr(OutputFeedback, "features", counted)
    runs, rule_in_use = {}, fb._DIVERGING
    for rule in (rule_in_use, 10**9):
        monkeypatch.setattr(fb, "_DIVERGING", rule)
        for sign in (1.0, -1.0):
            calls[0] = 0
            loop = OutputFeedback(lin.a, sign * _true_d(lin), [RADIUS], S, True)
            runs[rule, sign] = (loop.close_periodic(data.v), calls[0])
    (y_rule, n_rule), (y_full, n_full) = runs[rule_in_use, 1.0], runs[10**9, 1.0]
    assert y_rule is not None and y_full is not None
    np.testing.assert_array_equal(y_rule, y_full)
    assert n_rule == n_full
    (y_rule, n_rule), (y_full, n_full) = runs[rule_in_use, -1.0], runs[10**9, -1.0]
    assert y_rule is None and y_full is None
    assert n_rule < 0.5 * n_full


def test_fit_feedback_memo_answers_equal_data_only() -> None:
    """The loop's fit is remembered by its arguments' content: equal data (another copy)
    return the remembered fit, other weights or other data a fit of their own."""
    from dataclasses import replace

    from piezo_ros.diagnose.feedback import periodic_data

    lin = _linear()
    data = periodic_data(ChainModel(lin), _record(np.random.default_rng(21), 2))
    assert data is not None
    nd = lin.a.size - 1
    first = fit_feedback(lin.a, [data], [RADIUS], nd, S, steps=3)
    copy = replace(data, v=data.v.copy(), y=data.y.copy())
    assert fit_feedback(lin.a.copy(), [copy], [RADIUS], nd, S, steps=3) is first
    weighted = fit_feedback(
        lin.a, [replace(data, weight=np.array([1.0, 3.0]))], [RADIUS], nd, S, steps=3
    )
    assert weighted is not first and not np.array_equal(weighted.block.d, first.block.d)
    shifted = replace(data, y=data.y * 1.01)
    moved = fit_feedback(lin.a, [shifted], [RADIUS], nd, S, steps=3)
    assert not np.array_equal(moved.block.d, first.block.d)


def test_training_error_from_the_prefix_equals_the_whole_record() -> None:
    """``Scorer.fit_mse`` simulates only up to the last training sample: with a loop sample
    by sample, input features and plays, the same value as the whole record's error there."""
    from piezo_ros.diagnose.select import Scorer

    lin = _linear()
    rng = np.random.default_rng(5)
    rec = _record(rng, 2)
    model = ChainModel(lin, feedback=_own_response_loop(lin, rng), creep=(0.05, 0.01))
    fit = np.zeros(rec.y.size, bool)
    fit[300:2500] = True  # ends inside a loop block
    scorer = Scorer(rec, fit, ~fit, 1e-9)
    assert scorer.fit_mse(model) == scorer.mse(scorer.error(model))[0]
