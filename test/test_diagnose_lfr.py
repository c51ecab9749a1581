"""The feedback-hysteresis LFR fit recovers a known play-operator stiffness in feedback.

The data come from a plain sample-by-sample loop (difference equation and an explicit clip
recursion), not from the module's frequency-domain fixed-point solver.
"""

from __future__ import annotations

import numpy as np

from piezo_ros.diagnose import lfr

A = np.array([1.0, -1.6, 0.8])
B = np.array([[0.0, 0.1, 0.05]])
RADIUS = 0.3
D1 = 0.12
N = 256


def _plain_loop(u: np.ndarray, periods: int = 8) -> np.ndarray:
    """y_k = -a1 y_k-1 - a2 y_k-2 + b u + d1 w_k-1,  w = play_r(y) - y; last period returned."""
    uu = np.tile(u, periods)
    y = np.zeros(uu.size)
    w = np.zeros(uu.size)
    p = 0.0
    for k in range(uu.size):
        acc = D1 * w[k - 1] if k >= 1 else 0.0
        for i in (1, 2):
            if k >= i:
                acc += -A[i] * y[k - i] + B[0, i] * uu[k - i]
        y[k] = acc
        p = min(max(p, y[k] - RADIUS), y[k] + RADIUS)
        w[k] = p - y[k]
    return y[-N:]


def _dataset(seed: int) -> lfr.PeriodicSet:
    rng = np.random.default_rng(seed)
    spec = np.zeros(N // 2 + 1, complex)
    spec[1:40] = np.exp(2j * np.pi * rng.random(39))
    us = []
    for _ in range(2):
        spec[1:40] = np.exp(2j * np.pi * rng.random(39))
        x = np.fft.irfft(spec, n=N)
        us.append(x / np.std(x))
    u = np.stack(us, axis=1)[:, None, :]
    y = np.stack([_plain_loop(u[:, 0, r]) for r in range(2)], axis=1)
    return lfr.PeriodicSet(u, y)


def test_closed_loop_solver_matches_the_plain_loop() -> None:
    data = _dataset(1)
    true = lfr.FeedbackHysteresis(B, A, np.array([RADIUS]), np.array([[0.0, D1]]))
    assert lfr.nrmse_pct(data.y, true.simulate(data.u, iters=200)) < 1e-4


def test_output_error_recovers_radius_and_feedback_gain() -> None:
    data = [_dataset(2), _dataset(3)]
    start = lfr.fit_equation_error(B, A, [0.6 * RADIUS], 1, data)
    fitted = lfr.fit_output_error(start, data, max_nfev=40)
    assert abs(fitted.radii[0] / RADIUS - 1.0) < 0.02
    assert np.allclose(fitted.d[0], [0.0, D1], atol=0.02 * D1)
    test = _dataset(4)
    assert lfr.nrmse_pct(test.y, fitted.simulate(test.u, iters=200)) < 0.1
    assert lfr.nrmse_pct(test.y, start.simulate(test.u, iters=200)) > 1.0
