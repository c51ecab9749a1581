"""A linear-model start that survives closed-loop data: FIR least squares, then ERA (Kung).

Why: under a linear feedback law u_k is a linear combination of past outputs, so the ARX
regressors [y_{k-i}, u_{k-i}] are nearly collinear and the ARX start (and the output-error fit
refined from it) lands far off.  An FIR regression has only input regressors, and the
eigensystem realisation of its impulse response gives the poles without that collinearity.
"""
from __future__ import annotations

import numpy as np
from scipy import signal

from piezo_ros.diagnose.align import Recording
from piezo_ros.diagnose.model import DiscreteLinear
from piezo_ros.errors import IdentificationError

__all__ = ["fir_era", "fir_estimate"]

_MAX_ROWS = 15_000


def fir_estimate(rec: Recording, n_taps: int, stop: int) -> np.ndarray:
    """Impulse-response coefficients h[i, j] (lag i = 1..n_taps, input j) by least squares on
    samples [n_taps, stop) with valid outputs (an affine term absorbs the operating point)."""
    k = np.arange(n_taps, stop)
    k = k[rec.valid[k]][-_MAX_ROWS:]
    n_in = rec.n_inputs
    if k.size < 2 * n_taps * n_in:
        msg = f"{rec.name}: {k.size} samples for an FIR of {n_taps} taps"
        raise IdentificationError(msg)
    cols = [rec.u[k - i, j] for j in range(n_in) for i in range(1, n_taps + 1)]
    phi = np.column_stack([*cols, np.ones(k.size)])
    scale = np.maximum(np.std(phi, axis=0), 1e-300)
    scale[-1] = 1.0
    theta, *_ = np.linalg.lstsq(phi / scale, rec.y[k], rcond=None)
    theta = theta / scale
    return theta[:-1].reshape(n_in, n_taps).T


def fir_era(rec: Recording, order: int, stop: int, n_taps: int | None = None) -> DiscreteLinear:
    """A MISO model of ``order`` from the FIR estimate's block Hankel matrix (ERA)."""
    if n_taps is None:
        n_taps = int(min(600, max(8 * order, stop // 20)))
    h = fir_estimate(rec, n_taps, stop)  # (n_taps, n_in), h[0] is lag 1
    n_in = h.shape[1]
    rows = n_taps // 2
    cols = n_taps - rows - 1
    if order >= min(rows, cols * n_in):
        msg = f"{rec.name}: order {order} too high for {n_taps} FIR taps"
        raise IdentificationError(msg)
    h0 = np.zeros((rows, cols * n_in))
    h1 = np.zeros_like(h0)
    for i in range(rows):
        for j in range(cols):
            h0[i, j * n_in : (j + 1) * n_in] = h[i + j]
            h1[i, j * n_in : (j + 1) * n_in] = h[i + j + 1]
    u, s, vt = np.linalg.svd(h0, full_matrices=False)
    s = np.maximum(s[:order], 1e-300)
    sr = np.sqrt(s)
    a = (u[:, :order].T @ h1 @ vt[:order].T) / np.outer(sr, sr)
    b = (sr[:, None] * vt[:order, :n_in])
    c = u[:1, :order] * sr[None, :]
    nums = []
    den = np.ones(1)
    for j in range(n_in):
        num, den = signal.ss2tf(a, b[:, j : j + 1], c, np.zeros((1, 1)))
        nums.append(np.real(num[0]))
    return DiscreteLinear(np.array(nums), np.real(den), rec.sample_time)
