"""Hysteresis operators: Bouc-Wen against its ODE, PI / modified PI inverses (2.11)-(2.18)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from piezo_ros.errors import ConfigError
from piezo_ros.physics import (
    BoucWen,
    ModifiedPI,
    PrandtlIshlinskii,
    bouc_wen_h,
    bouc_wen_update,
    dead_zone_superposition,
    play_operator,
)
from piezo_ros.physics.hysteresis import BoucWenRuns


def _euler_bw(v: np.ndarray, alpha: float, beta: float, gamma: float, sub: int) -> np.ndarray:
    """Independent reference: (2.2) with n = 1 integrated by explicit Euler on a refined path."""
    out = np.empty_like(v)
    h, prev = 0.0, 0.0
    for k, vk in enumerate(v):
        for du in np.full(sub, (vk - prev) / sub):
            h = h + alpha * du - beta * abs(du) * h - gamma * du * abs(h)
        prev = vk
        out[k] = h
    return out


@pytest.mark.parametrize(
    ("alpha", "beta", "gamma"), [(0.3403, 0.03, 0.01), (0.1947, 3.3626, -2.8526), (0.5, 1.0, 0.9)]
)
def test_bouc_wen_jump_solution_converges_to_the_ode(
    alpha: float, beta: float, gamma: float
) -> None:
    """The exact jump update equals (2.2) integrated finely along each held-input jump."""
    scale = 1.0 / beta  # inputs of a few 1/beta: the loop is fully developed
    v = scale * np.array([0.0, 0.5, 2.0, 3.5, 1.0, -2.0, -2.5, 0.3, 0.31, 4.0, -4.0])
    ref = _euler_bw(v, alpha, beta, gamma, sub=20000)
    h = bouc_wen_h(v, 0.0, 0.0, alpha, beta, gamma)
    np.testing.assert_allclose(h, ref, rtol=0, atol=2e-4 * alpha / (beta - abs(gamma)))


def test_bouc_wen_vectorised_equals_scalar_updates(rng: np.random.Generator) -> None:
    """bouc_wen_h (closed form per monotone run) == a loop of bouc_wen_update, to 1e-12."""
    v = np.concatenate(
        [
            np.linspace(0, 100, 300),
            np.linspace(100, -20, 500),
            np.cumsum(rng.normal(0, 2.0, 3000)),
            np.zeros(5),
            [7.0, 7.0, -3.0],
        ]
    )
    a, b, g = 0.3403, 0.03, 0.01
    h, prev, ref = 0.0, 0.0, []
    for vk in v:
        h = bouc_wen_update(h, vk - prev, a, b, g)
        prev = vk
        ref.append(h)
    np.testing.assert_allclose(bouc_wen_h(v, 0.0, 0.0, a, b, g), ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize(("alpha", "gamma"), [(0.34, 0.3), (0.19, -2.9), (0.0, 0.5)])
def test_bouc_wen_runs_end_bit_for_bit_where_the_scalar_segment_does(
    rng: np.random.Generator, alpha: float, gamma: float
) -> None:
    """Each run of ``BoucWenRuns.of`` starts exactly (not to rounding) where
    ``_bw_segment`` ends the run before it: the same float operations in the same order, so
    the loop's bookkeeping (origins, lengths, directions, held runs) is that of the runs."""
    from piezo_ros.physics.hysteresis import _bw_segment

    v = np.concatenate(
        [np.cumsum(rng.normal(0, 0.3, 2000)), np.full(6, 0.7), 5.0 * np.sin(np.arange(400) / 9)]
    )
    beta, h = 3.4, -0.05
    runs = BoucWenRuns.of(v, 0.2, h, alpha, beta, gamma)
    assert np.any(runs.s_runs == 0.0) and runs.starts.size > 500
    ends = np.append(runs.starts[1:], v.size) - 1
    lengths = runs.path[ends] - np.concatenate(([0.0], runs.path))[runs.starts]
    np.testing.assert_array_equal(runs.seg_o[0::2], np.concatenate(([0.0], runs.path))[runs.starts])
    for r, (s, length) in enumerate(zip(runs.s_runs.tolist(), lengths.tolist(), strict=True)):
        assert runs.h_start[r] == h
        if s != 0.0:
            h = _bw_segment(h, length, s, alpha, beta, gamma)


@pytest.mark.parametrize(
    ("alpha", "beta", "gamma", "h0"),
    [(0.34, 0.8, 0.3, 0.0), (0.19, 3.4, -2.9, 0.0), (0.5, 1.0, 0.9, -0.2), (0.05, 2.0, -0.5, 0.1)],
)
def test_bouc_wen_sensitivities_equal_central_differences(
    rng: np.random.Generator, alpha: float, beta: float, gamma: float, h0: float
) -> None:
    """d h / d (alpha, beta, gamma) from the runs (closed form inside a run, carried across
    runs by the scan) against central differences of bouc_wen_h: a flipped sign, a dropped
    carry from earlier runs or a wrong zero-crossing term is off by the column's size."""
    v = np.concatenate(
        [
            np.cumsum(rng.normal(0, 0.3, 1500)),  # reversals every 1-3 samples
            np.full(7, 0.4),  # held input: runs of their own
            4.0 * np.sin(np.linspace(0, 12 * np.pi, 900)) / beta,  # full loops: h crosses 0
        ]
    )
    runs = BoucWenRuns.of(v, 0.1, h0, alpha, beta, gamma)
    np.testing.assert_array_equal(runs.h(), bouc_wen_h(v, 0.1, h0, alpha, beta, gamma))
    assert np.any(runs.path > runs.thr[runs.run_id])  # the second segment is exercised
    jac = runs.sensitivities()
    theta = np.array([alpha, beta, gamma])
    for k in range(3):
        step = np.zeros(3)
        step[k] = 1e-6 * max(1.0, abs(theta[k]))
        up = bouc_wen_h(v, 0.1, h0, *(theta + step))
        down = bouc_wen_h(v, 0.1, h0, *(theta - step))
        ref = (up - down) / (2 * step[k])
        assert np.max(np.abs(ref)) > 1e-3  # the parameter moves h
        np.testing.assert_allclose(jac[:, k], ref, rtol=0, atol=1e-6 * np.max(np.abs(ref)))


def test_bouc_wen_saturates_at_its_closed_form_limit() -> None:
    """A long rise drives h to alpha / (beta + gamma); a long fall to -alpha / (beta + gamma)."""
    bw = BoucWen(alpha=0.4, beta=0.05, gamma=0.02)
    v = np.concatenate([np.linspace(0, 1000, 2000), np.linspace(1000, -1000, 4000)])
    h = v - bw.apply(v, v_prev=0.0)
    assert h[1999] == pytest.approx(0.4 / 0.07, rel=1e-9)
    assert h[-1] == pytest.approx(-0.4 / 0.07, rel=1e-9)
    assert np.max(np.abs(h)) <= bw.bound() + 1e-12


def test_bouc_wen_rejects_unbounded_parameters() -> None:
    """beta <= |gamma| gives unbounded loops: a ConfigError naming the rule."""
    with pytest.raises(ConfigError, match=r"beta = 0\.01, must be > \|gamma\|"):
        BoucWen(alpha=0.3, beta=0.01, gamma=0.02)


def test_play_operator_matches_its_definition_on_a_triangle() -> None:
    """Play (2.4): flat for 2r after each reversal, then follows v - r (rising) / v + r
    (falling)."""
    v = np.concatenate([np.linspace(0, 10, 11), np.linspace(9, 0, 10)])
    y = play_operator(v, 2.0, 0.0)
    np.testing.assert_allclose(y[:11], np.maximum(v[:11] - 2.0, 0.0))
    # falling from 10: holds 8 until v + 2 < 8, i.e. v < 6
    np.testing.assert_allclose(y[11:], np.minimum(v[11:] + 2.0, 8.0))


def _random_pi(draw_w: list[float], draw_r: list[float]) -> PrandtlIshlinskii:
    r = np.concatenate([[0.0], np.cumsum(draw_r)])
    return PrandtlIshlinskii(tuple(r), tuple(draw_w[: len(r)]))


@settings(max_examples=25, deadline=None)
@given(
    w=st.lists(st.floats(0.0, 1.0), min_size=13, max_size=13),
    w0=st.floats(0.05, 1.0),
    dr=st.lists(st.floats(0.05, 2.0), min_size=12, max_size=12),
    seed=st.integers(0, 2**16),
)
def test_pi_inverse_recovers_the_input(
    w: list[float], w0: float, dr: list[float], seed: int
) -> None:
    """PI^-1[PI[u]] == u to 1e-9 for n = 12 plays, weights in [0, 1] (book's PSO box)."""
    pi = _random_pi([w0, *w[1:]], dr)
    rng = np.random.default_rng(seed)
    u = np.cumsum(rng.normal(0, 1.0, 400)) + 3.0 * np.sin(np.linspace(0, 20, 400))
    back = pi.inverse().apply(pi.apply(u))
    np.testing.assert_allclose(back, u, rtol=0, atol=1e-9 * max(1.0, np.max(np.abs(u))))


def test_pi_inverse_with_nonzero_initial_states_recovers_the_input(
    rng: np.random.Generator,
) -> None:
    """(2.15): the inverse's initial states make it exact from a history-consistent state."""
    r = (0.0, 0.5, 1.0, 2.0)
    y0 = (1.0, 0.7, 0.4, 0.1)  # consistent with an input that came down to 1.0
    pi = PrandtlIshlinskii(r, (0.6, 0.2, -0.1, 0.3), y0)
    u = 1.0 + np.cumsum(rng.normal(0, 0.5, 300))
    np.testing.assert_allclose(pi.inverse().apply(pi.apply(u)), u, rtol=0, atol=1e-9)


def test_modified_pi_inverse_recovers_the_input(rng: np.random.Generator) -> None:
    """Gamma^-1[Gamma[u]] == u (2.10)-(2.18), n = 12 plays and m = 6 one-sided dead zones."""
    n, m = 12, 6
    umax = 8.0
    r = tuple(i / (n + 1) * umax for i in range(n + 1))  # (2.38)
    d = tuple(j / (m + 1) * 6.0 for j in range(m + 1))  # (2.39)-like thresholds on y
    mpi = ModifiedPI(
        r,
        tuple(rng.uniform(0.0, 1.0, n + 1) + np.r_[0.2, np.zeros(n)]),
        d,
        tuple(rng.uniform(0.0, 1.0, m + 1) + np.r_[0.2, np.zeros(m)]),
    )
    t = np.linspace(0, 10, 2000)
    u = 4.0 + 4.0 * np.sin(2 * math.pi * 0.3 * t) * np.sin(2 * math.pi * 0.05 * t)
    z = mpi.apply(u)
    np.testing.assert_allclose(mpi.inverse().apply(z), u, rtol=0, atol=1e-9)


def test_dead_zone_inverse_is_an_involution() -> None:
    """Applying (2.16)-(2.18) twice returns the forward dead-zone weights and thresholds."""
    mpi = ModifiedPI((0.0,), (1.0,), (0.0, 1.0, 2.5), (0.8, 0.3, -0.2))
    inv = mpi.inverse()
    twice = ModifiedPI((0.0,), (1.0,), inv.dz_thresholds, inv.dz_weights).inverse()
    np.testing.assert_allclose(twice.dz_thresholds, (0.0, 1.0, 2.5), atol=1e-12)
    np.testing.assert_allclose(twice.dz_weights, (0.8, 0.3, -0.2), atol=1e-12)
    y = np.linspace(-3, 6, 50)
    np.testing.assert_allclose(
        dead_zone_superposition(
            dead_zone_superposition(y, (0.0, 1.0, 2.5), (0.8, 0.3, -0.2)),
            inv.dz_thresholds,
            inv.dz_weights,
        ),
        y,
        atol=1e-12,
    )


def test_pi_rejects_non_monotone_weights() -> None:
    """A cumulative weight sum <= 0 has no inverse: ConfigError names the offending weight."""
    with pytest.raises(
        ConfigError, match=r"weights\[1\] = -0\.6, makes a cumulative weight sum <= 0"
    ):
        PrandtlIshlinskii((0.0, 1.0), (0.5, -0.6))
    with pytest.raises(ConfigError, match=r"thresholds\[0\] = 0\.5, must be 0"):
        PrandtlIshlinskii((0.5, 1.0), (0.5, 0.5))
