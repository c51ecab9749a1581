"""The discretised Preisach operator against independent references: the closed-form Everett
function of a uniform density, explicit relays, and the wiping-out and congruency properties."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_ros.errors import ConfigError
from piezo_ros.physics import Plant, Preisach, load_preset
from piezo_ros.physics.hysteresis import hysteresis_from_mapping, hysteresis_to_mapping

FLAT = 1e9  # spreads that make the Gaussian constant over the triangle (a uniform density)


def _uniform(mass: float = 30.0, cells: int = 7, v_min: float = 0.0) -> Preisach:
    return Preisach(v_min, 100.0, cells, mass, (0.0, FLAT), (0.0, FLAT))


def _gauss(v_min: float = 0.0, cells: int = 6) -> Preisach:
    return Preisach(v_min, 100.0, cells, 25.0, (10.0, 15.0), (60.0, 25.0), (0.7, 0.9))


def test_uniform_density_has_the_closed_form_everett_function() -> None:
    """mu = M / (R^2 / 2) on the triangle: F(alpha, beta) = M (alpha - beta)^2 / R^2, for
    points in the same cell, in neighbouring cells and far apart."""
    op = _uniform()
    rng = np.random.default_rng(4)
    ab = rng.uniform(0.0, 100.0, (500, 2))
    ab = np.vstack([ab, [[100.0, 0.0], [30.0, 29.0], [14.3, 14.29], [28.6, 14.2]]])
    al, be = ab.max(axis=1), ab.min(axis=1)
    expect = 30.0 * (al - be) ** 2 / 100.0**2
    np.testing.assert_allclose(op.everett(al, be), expect, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(
        [op._everett1(a, b) for a, b in zip(al, be, strict=True)], expect, rtol=1e-12, atol=1e-12
    )


def test_uniform_density_major_loop_is_the_analytic_one() -> None:
    """From rest the rising branch is M (v / R)^2, the falling one from 100 V is
    M (1 - ((100 - v) / R)^2); their gap is largest at mid-range, M / 2."""
    op = _uniform(mass=40.0)
    v_up = np.linspace(0.0, 100.0, 201)
    v = np.concatenate([v_up, v_up[::-1][1:]])
    w = op.apply(v)
    up, down = w[:201], w[200:][::-1]
    np.testing.assert_allclose(up, 40.0 * (v_up / 100.0) ** 2, atol=1e-12)
    np.testing.assert_allclose(down, 40.0 * (1.0 - ((100.0 - v_up) / 100.0) ** 2), atol=1e-12)
    assert np.max(down - up) == pytest.approx(20.0, rel=1e-12)
    assert op.loop_width(0.0, 100.0) == pytest.approx(20.0, rel=1e-9)


def _sub_relays(op: Preisach, sub: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(alpha, beta, weight) of explicit relays: sub x sub per cell at the sub-cells'
    centroids, each with the cell's density times its area."""
    n, h = op.cells, op.step_size
    dens = op.cell_density()
    hs = h / sub
    m = n * sub
    i, j = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
    keep = j <= i
    i, j = i[keep], j[keep]
    diag = i == j
    alpha = op.v_min + (i + 0.5) * hs + np.where(diag, hs / 6.0, 0.0)
    beta = op.v_min + (j + 0.5) * hs - np.where(diag, hs / 6.0, 0.0)
    weight = dens[i // sub, j // sub] * np.where(diag, 0.5, 1.0) * hs * hs
    return alpha, beta, weight


def _relay_reference(op: Preisach, v: np.ndarray, sub: int) -> np.ndarray:
    """Explicit relays (:func:`_sub_relays`): up when v >= alpha, down when v <= beta.  For
    inputs on the sub-grid every sub-cell lies wholly on one side of the staircase: exact."""
    alpha, beta, weight = _sub_relays(op, sub)
    state = np.zeros(alpha.size, dtype=bool)
    for x in (op.v_min, 0.0):  # rest: up from v_min to 0 V
        state = np.where(x >= alpha, True, np.where(x <= beta, False, state))
    rest = float(weight @ state)
    out = np.empty(v.size)
    for k, x in enumerate(v):
        state = np.where(x >= alpha, True, np.where(x <= beta, False, state))
        out[k] = float(weight @ state) - rest + op.reversible_part(x) - op.reversible_part(0.0)
    return out


@pytest.mark.parametrize("v_min", [0.0, -20.0])
def test_output_equals_explicit_relays_for_any_history(v_min: float) -> None:
    """A random walk with reversals everywhere (inputs on a sub-grid of the cells, also below
    v_min and above v_max): the staircase memory gives the relays' output to 1e-12."""
    op = _gauss(v_min)
    sub = 3
    hs = op.step_size / sub
    rng = np.random.default_rng(11)
    k = np.cumsum(rng.integers(-9, 10, 400))
    v = np.clip(op.v_min + hs * np.abs(k), op.v_min - 5 * hs, op.v_max + 5 * hs)
    np.testing.assert_allclose(op.apply(v), _relay_reference(op, v, sub), atol=1e-12)


def test_wiping_out_erases_the_history_inside_a_larger_excursion() -> None:
    """Exceeding a previous maximum erases it and the minima after it: 0 -> 60 -> 20 -> 50 ->
    30 -> 70 ends where 0 -> 70 does (the same output and the same staircase)."""
    op = _gauss()
    path = np.concatenate([np.linspace(a, b, 40) for a, b in ((0, 60), (60, 20), (20, 50))])
    path = np.concatenate([path, np.linspace(50, 30, 30), np.linspace(30, 70, 60)])
    mem_a, mem_b = op.memory(), op.memory()
    wa = [mem_a.update(x) for x in path][-1]
    wb = [mem_b.update(x) for x in np.linspace(0, 70, 50)][-1]
    assert wa == pytest.approx(wb, abs=1e-12)
    assert mem_a.turning_points == mem_b.turning_points == (0.0, 70.0)


def test_swings_that_stop_above_v_min_keep_the_relays_below_their_floor_up() -> None:
    """Return-point memory (why the ch. 2 feed-forwards, identified on swings back to 0 V,
    err upwards on a reference that turns at a floor): after 0 -> M -> m, the rising branch
    from m lies above the one from rest by the mass of the relays with beta < m and
    v < alpha <= M (summed over explicit relays); a return to v_min erases it."""
    op = _gauss()
    sub = 3
    hs = op.step_size / sub
    big, floor = 15 * hs, 2 * hs
    rise = hs * np.arange(2, 16)  # the branch from the floor up to the maximum, on the sub-grid
    up = np.linspace(0.0, big, 40)
    down = np.linspace(big, floor, 40)
    w_floor = op.apply(np.concatenate([up, down, rise]))[-rise.size :]
    w_rest = op.apply(rise)
    w_back = op.apply(np.concatenate([up, up[::-1], rise]))[-rise.size :]
    alpha, beta, weight = _sub_relays(op, sub)
    stuck = [
        float(weight @ ((beta < floor) & (alpha > v + 1e-9) & (alpha < big + 1e-9))) for v in rise
    ]
    np.testing.assert_allclose(w_floor - w_rest, stuck, atol=1e-12)
    assert stuck[0] > 0.05 * op.mass  # not a vanishing effect on this density
    np.testing.assert_allclose(w_back, w_rest, atol=1e-12)


def test_minor_loops_with_the_same_extrema_are_congruent() -> None:
    """Two histories that end at 30 V from above, inside a larger maximum: the loop
    30 -> 60 -> 30 has the same shape after each, shifted by a constant (Mayergoyz)."""
    op = _gauss()
    loop = np.concatenate([np.linspace(30, 60, 61), np.linspace(60, 30, 61)[1:]])
    h1 = np.concatenate([np.linspace(0, 90, 50), np.linspace(90, 30, 50)])
    h2 = np.concatenate([np.linspace(a, b, 30) for a, b in ((0, 75), (75, 10), (10, 70), (70, 30))])
    w1 = op.apply(np.concatenate([h1, loop]))[h1.size :]
    w2 = op.apply(np.concatenate([h2, loop]))[h2.size :]
    shift = w1 - w2
    assert np.ptp(shift) < 1e-12
    assert abs(shift[0]) > 0.1  # the histories differ: the loops are not the same curve
    assert w1[-1] == pytest.approx(w1[0], abs=1e-12)  # a closed minor loop


def test_a_density_on_the_diagonal_only_is_single_valued() -> None:
    """Relays with alpha = beta have no hysteresis: with no mass off the diagonal the output
    is int rho dv, rho linear from 0.6 to 1.0, the same rising and falling."""
    op = Preisach(0.0, 100.0, 5, 0.0, (1.0, 1.0), (50.0, 10.0), (0.6, 1.0))
    v = np.concatenate([np.linspace(0, 100, 51), np.linspace(100, 20, 41), np.linspace(20, 80, 31)])
    expect = 0.6 * v + 0.5 * 0.4 / 100.0 * v**2
    np.testing.assert_allclose(op.apply(v), expect, atol=1e-12)


def test_mappings_round_trip_and_reject_what_is_wrong() -> None:
    op = _gauss(-10.0, 9)
    data = hysteresis_to_mapping(op)
    assert data["type"] == "preisach"
    assert hysteresis_from_mapping(data) == op
    assert Preisach.from_mapping({k: v for k, v in data.items() if k != "type"}) == op
    with pytest.raises(ConfigError, match=r"hysteresis\.cells"):
        hysteresis_from_mapping({**data, "cells": 2.5}, "f.yaml")
    with pytest.raises(ConfigError, match=r"hysteresis\.coercive\[1\]"):
        hysteresis_from_mapping({**data, "coercive": [1.0, 0.0]}, "f.yaml")
    with pytest.raises(ConfigError, match="unknown key"):
        hysteresis_from_mapping({**data, "density": "gauss"}, "f.yaml")
    with pytest.raises(ConfigError, match="preisach"):
        hysteresis_from_mapping({"type": "everett"}, "f.yaml")


def test_plant_step_loop_equals_simulate_with_a_preisach_block() -> None:
    """The closed-loop path (one relay state per plant) and the open-loop replay agree."""
    desc = load_preset("ch2_stage_preisach")
    rng = np.random.default_rng(2)
    u = np.clip(4.0 + 3.0 * np.sin(np.arange(3000) / 150.0) + rng.normal(0, 0.3, 3000), -1, 9)
    plant = Plant(desc, seed=5)
    sim = plant.simulate(u)
    plant.reset()
    steps = np.array([plant.step(x).position for x in u])
    np.testing.assert_allclose(steps, sim.position, rtol=0, atol=1e-15)
