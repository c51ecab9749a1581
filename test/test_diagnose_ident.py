"""The nominal identification's linear least-squares steps against hand-built references."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_ros.diagnose import select
from piezo_ros.diagnose.align import Recording
from piezo_ros.diagnose.ident import fit_arx, solve_tall
from piezo_ros.diagnose.model import ChainModel, DiscreteLinear
from piezo_ros.diagnose.select import (
    CandidateFit,
    Scorer,
    SelectionSettings,
    _linear_sensitivities,
    _numerator_fit,
    refit_with_linear,
)


def _record(rng: np.random.Generator, n: int = 6000) -> Recording:
    u = rng.normal(size=(n, 2))
    u[0] = 0.0  # from rest
    lin = DiscreteLinear(
        np.array([[0.0, 0.3, -0.1], [0.0, -0.2, 0.25]]), np.array([1.0, -1.2, 0.5]), 1e-3
    )
    y = lin.simulate(u) + 0.01 * rng.normal(size=n)
    valid = rng.random(n) > 0.05
    return Recording(np.arange(n) * 1e-3, u, y, valid, 1e-3)


def test_arx_is_the_least_squares_solution_over_rows_with_valid_lags(
    rng: np.random.Generator,
) -> None:
    """fit_arx = the normal equations of A(q) y = B(q) u written out row by row."""
    rec = _record(rng)
    na, nb, stop = 3, 2, 5000
    rows, target = [], []
    for k in range(max(na, nb), stop):
        if not all(rec.valid[k - i] for i in range(na + 1)):
            continue
        rows.append([-rec.y[k - i] for i in range(1, na + 1)]
                    + [rec.u[k - i, j] for j in range(2) for i in range(1, nb + 1)])  # fmt: skip
        target.append(rec.y[k])
    phi, t = np.array(rows), np.array(target)
    theta = np.linalg.solve(phi.T @ phi, phi.T @ t)
    fit = fit_arx(rec, na, nb, stop)
    np.testing.assert_allclose(fit.a[1:], theta[:na], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(fit.b[:, 1:].ravel(), theta[na:], rtol=1e-8, atol=1e-12)
    # the data's own system is found (noise 1 %)
    np.testing.assert_allclose(fit.a[1:3], [-1.2, 0.5], atol=0.05)


@pytest.mark.parametrize("cond", [10.0, 1e3, 3e4])
def test_solve_tall_is_the_svd_least_squares_solution(
    rng: np.random.Generator, cond: float
) -> None:
    """The scaled normal equations with refinement give lstsq's (SVD) solution to 1e-12-1e-9,
    for collinear columns too (condition up to 3e4, where the normal equations alone are off
    by ~1e-8 and more)."""
    n, p = 4000, 24
    q, _ = np.linalg.qr(rng.normal(size=(n, p)))
    v, _ = np.linalg.qr(rng.normal(size=(p, p)))
    phi = (q * np.geomspace(1.0, 1.0 / cond, p)) @ v.T * rng.uniform(0.5, 3.0, p)
    y = phi @ rng.normal(size=p) + 0.1 * rng.normal(size=n)
    s = np.std(phi, axis=0)
    ref = np.linalg.lstsq(phi / s, y, rcond=None)[0] / s
    np.testing.assert_allclose(solve_tall(phi, y), ref, rtol=2e-9, atol=0)


def test_solve_tall_leaves_degenerate_columns_to_lstsq(rng: np.random.Generator) -> None:
    """A column without spread (constant) or two equal columns: the same numbers as lstsq of
    the scaled matrix (its rank truncation decides, the normal equations would not)."""
    n = 500
    base = rng.normal(size=(n, 3))
    y = rng.normal(size=n)
    for phi in (
        np.column_stack([base, np.full(n, 0.3)]),
        np.column_stack([base, base[:, 1]]),
        np.column_stack([base, np.zeros(n)]),
    ):
        s = np.maximum(np.std(phi, axis=0), 1e-300)
        ref = np.linalg.lstsq(phi / s, y, rcond=None)[0] / s
        np.testing.assert_array_equal(solve_tall(phi, y), ref)


def test_numerator_fit_recovers_the_numerators_for_known_poles(rng: np.random.Generator) -> None:
    """With the true poles fixed, the output-error numerator fit returns the true B_j."""
    rec = _record(rng)
    true = DiscreteLinear(
        np.array([[0.0, 0.3, -0.1], [0.0, -0.2, 0.25]]), np.array([1.0, -1.2, 0.5]), 1e-3
    )
    idx = np.flatnonzero(rec.valid[:5000])
    fit = _numerator_fit(true, rec.u[:5000], rec.y[:5000], idx)
    assert fit is not None
    np.testing.assert_allclose(fit.b, true.b, atol=3e-3)


@pytest.mark.xfail(
    strict=True,
    reason="known fault: the DC columns are scaled by their spread (~0); the fix makes the "
    "mirror's nominal refit 18x slower for the same model (docs/diagnose.md)",
)
def test_numerator_fit_recovers_the_numerators_of_a_record_that_does_not_start_at_rest(
    rng: np.random.Generator,
) -> None:
    """A record whose inputs start away from zero (a constant column per input in the fit):
    the numerators are still found (a constant column scaled by its spread, ~0, swamped the
    others and the fit returned ~0 numerators)."""
    true = DiscreteLinear(
        np.array([[0.0, 0.3, -0.1], [0.0, -0.2, 0.25]]), np.array([1.0, -1.2, 0.5]), 1e-3
    )
    n = 6000
    u = rng.normal(size=(n, 2)) + np.array([1.5, -0.8])
    y = true.simulate(u) + 0.01 * rng.normal(size=n)
    idx = np.arange(50, 5000)
    fit = _numerator_fit(true, u[:5000], y[:5000], idx)
    assert fit is not None
    np.testing.assert_allclose(fit.b, true.b, atol=3e-3)


def test_numerator_fit_skips_the_solve_only_where_lstsq_keeps_rank_one(
    rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A record whose start sits away from zero with constant columns of rounding-size spread:
    ``_swamped`` holds and the fit returns zero numerators without solving; lstsq on the same
    matrix (the check switched off) returns numerators whose response is below 1e-12 of the
    data, so both give the same free-run error to the last bit. A record at rest is solved."""
    true = DiscreteLinear(
        np.array([[0.0, 0.3, -0.1], [0.0, -0.2, 0.25]]), np.array([1.0, -1.2, 0.5]), 1e-3
    )
    n = 6000
    u = rng.normal(size=(n, 2)) + 0.3
    u[0] = 0.3  # np.std of 4950 copies of 0.3 is 5.6e-17, not zero
    y = true.simulate(u) + 0.01 * rng.normal(size=n)
    idx = np.arange(50, 5000)
    skipped = _numerator_fit(true, u[:5000], y[:5000], idx)
    assert skipped is not None and not np.any(skipped.b)
    monkeypatch.setattr(select, "_swamped", lambda *args: False)
    solved = _numerator_fit(true, u[:5000], y[:5000], idx)
    assert solved is not None and np.any(solved.b)
    response = solved.simulate(u[:5000])
    assert np.max(np.abs(response)) < 1e-12 * np.std(y)
    np.testing.assert_array_equal(y[:5000] - response, y[:5000] - skipped.simulate(u[:5000]))
    monkeypatch.undo()
    u[0] = 0.0  # at rest: the constant columns are zero and the numerators are solved for
    y = true.simulate(u)
    at_rest = _numerator_fit(true, u[:5000], y[:5000], idx)
    assert at_rest is not None
    np.testing.assert_allclose(at_rest.b, true.b, atol=1e-9)


def test_linear_sensitivities_are_the_difference_quotients_of_the_simulation(
    rng: np.random.Generator,
) -> None:
    """The exact Jacobian of the Hammerstein refit's linear part against central differences
    of ``DiscreteLinear.simulate`` (a record not at rest at its start, rows with gaps)."""
    n = 3000
    x = rng.normal(size=(n, 2)).cumsum(axis=0) * 0.05 + np.array([0.7, -0.4])
    b0 = np.array([[0.0, 0.3, -0.1, 0.05], [0.0, -0.2, 0.25, 0.1]])
    a0 = np.array([1.0, -1.2, 0.5, -0.05])
    idx = np.flatnonzero(rng.random(n) > 0.1)
    jac = _linear_sensitivities(DiscreteLinear(b0, a0, 1e-3), x, idx)

    def sim(theta: np.ndarray) -> np.ndarray:
        b = np.zeros_like(b0)
        b[:, 1:] = theta[3:].reshape(2, 3)
        return DiscreteLinear(b, np.concatenate([[1.0], theta[:3]]), 1e-3).simulate(x)[idx]

    theta = np.concatenate([a0[1:], b0[:, 1:].ravel()])
    h = 1e-6
    ref = np.column_stack(
        [
            (sim(theta + h * np.eye(9)[k]) - sim(theta - h * np.eye(9)[k])) / (2 * h)
            for k in range(9)
        ]
    )
    np.testing.assert_allclose(jac, ref, rtol=1e-6, atol=1e-8 * np.max(np.abs(ref)))


class _Limits:
    """A two-parameter input block (amplifier limits) for the joint refit, without evidence."""

    name = "limits"
    stage = "input"

    def bounds(self, ev: object) -> tuple[np.ndarray, np.ndarray]:
        return np.array([-2.0, 0.2]), np.array([-0.2, 2.0])

    def apply(self, model: ChainModel, theta: np.ndarray) -> ChainModel:
        return model.replace(limits=(float(theta[0]), float(theta[1])))


def test_joint_refit_with_exact_linear_jacobian_matches_difference_quotients(
    rng: np.random.Generator, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The Hammerstein refit (block + linear coefficients) reaches the same optimum with the
    exact linear sensitivities as with scipy's difference quotients, and finds the true
    limits and poles from a distorted start (a record not at rest at its start)."""
    n = 4000
    true = DiscreteLinear(np.array([[0.0, 0.2, 0.1]]), np.array([1.0, -1.3, 0.45]), 1e-3)
    u = np.convolve(rng.normal(size=n), np.ones(5) / 5, mode="same") * 2.0 + 0.3
    plant = ChainModel(true, limits=(-0.6, 0.9))
    y = plant.simulate(u[:, None]) + 1e-3 * rng.normal(size=n)
    rec = Recording(np.arange(n) * 1e-3, u[:, None], y, np.ones(n, bool), 1e-3)
    idx = np.arange(n)
    fit_mask, hold_mask = (idx >= 50) & (idx < 3000), idx >= 3000
    scorer = Scorer(rec, fit_mask, hold_mask, 1e-3)
    start_lin = DiscreteLinear(np.array([[0.0, 0.25, 0.05]]), np.array([1.0, -1.25, 0.4]), 1e-3)
    cand = _Limits()
    theta = np.array([-0.8, 1.1])
    model = cand.apply(ChainModel(start_lin), theta)
    e = scorer.error(model)
    start = CandidateFit(cand, theta, np.full(2, np.inf), model, *scorer.mse(e), e)  # type: ignore[arg-type]
    settings = SelectionSettings()
    exact = refit_with_linear(start, ChainModel(start_lin), scorer, None, settings)  # type: ignore[arg-type]
    monkeypatch.setattr(select, "_plain_output_gain", lambda m: None)
    numeric = refit_with_linear(start, ChainModel(start_lin), scorer, None, settings)  # type: ignore[arg-type]
    assert exact.fit_mse < 0.01 * start.fit_mse
    assert exact.fit_mse == pytest.approx(numeric.fit_mse, rel=0.02)
    np.testing.assert_allclose(exact.theta, [-0.6, 0.9], atol=0.01)
    np.testing.assert_allclose(exact.model.linear.a, true.a, atol=0.01)
