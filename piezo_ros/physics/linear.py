"""Continuous linear parts of the plant and their exact zero-order-hold discretisation.

Each additive part (a mode, the transfer function, a creep term) becomes one state-space
block; ``scipy.signal.cont2discrete(..., method="zoh")`` is called once per block and sample
time. Because every part is strictly proper, y_k = C x_k depends only on u_0..u_{k-1}.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy import linalg, signal

if TYPE_CHECKING:
    from piezo_ros.physics.description import PlantDescription

__all__ = [
    "DiscreteBlock",
    "continuous_parts",
    "dc_gain",
    "discretise_parts",
    "linear_model",
    "ss_to_tf",
    "zoh",
]


def zoh(a: np.ndarray, b: np.ndarray, sample_time: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation (Ad = e^{A T}, Bd = int_0^T e^{A s} ds B), (4.7)-(4.8)."""
    n, m = b.shape
    c = np.zeros((1, n))
    d = np.zeros((1, m))
    ad, bd, _, _, _ = signal.cont2discrete((a, b, c, d), sample_time, method="zoh")
    return np.asarray(ad, dtype=float), np.asarray(bd, dtype=float)


@dataclass(frozen=True)
class DiscreteBlock:
    """One additive part, continuous (a, b, c) and ZOH-discretised (ad, bd).

    ``kind`` is "dynamics" (the force acts on it) or "creep". ``num``/``den`` are the discrete
    transfer functions of the position and (without the direct term ``cb``) the velocity.
    """

    kind: str
    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    ad: np.ndarray
    bd: np.ndarray
    num: np.ndarray
    den: np.ndarray
    vnum: np.ndarray
    vden: np.ndarray
    cb: float


def continuous_parts(
    desc: PlantDescription,
) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """State-space (kind, A, B, C) of every additive linear part, input in actuator volts."""
    parts: list[tuple[str, np.ndarray, np.ndarray, np.ndarray]] = []
    for num, den in desc.dynamics.tfs():
        a, b, c, _ = signal.tf2ss(np.asarray(num, dtype=float), np.asarray(den, dtype=float))
        # companion forms of SI models span ~1e7 in scale: balance the states (exact similarity
        # by powers of 2) so that the ZOH matrices and the step recursion stay well conditioned
        _, (scale, _) = linalg.matrix_balance(a, permute=False, separate=True)
        a = a * scale[None, :] / scale[:, None]
        b = b / scale[:, None]
        c = c * scale[None, :]
        parts.append(("dynamics", np.atleast_2d(a), np.atleast_2d(b), np.atleast_2d(c)))
    if desc.creep is not None:
        for g, tau in zip(desc.creep.gains, desc.creep.time_constants, strict=False):
            parts.append(
                ("creep", np.array([[-1.0 / tau]]), np.array([[1.0 / tau]]), np.array([[g]]))
            )
    return parts


def ss_to_tf(ad: np.ndarray, bd: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Discrete TF of a strictly proper SISO (ad, bd, c) from its Markov parameters.

    ``scipy.signal.ss2tf`` forms the numerator as a difference of two characteristic
    polynomials and loses up to ~1e-9 of the DC gain on badly scaled companion forms; here
    b_j = h_j + sum_{i<j} a_i h_{j-i} with h_k = c ad^(k-1) bd, which has no cancellation.
    """
    n = ad.shape[0]
    den = np.real(np.poly(ad))
    h = np.empty(n)
    x = bd[:, 0].copy()
    for k in range(n):
        h[k] = float(c[0] @ x)
        x = ad @ x
    num = np.zeros(n + 1)
    for j in range(1, n + 1):
        num[j] = h[j - 1] + sum(den[i] * h[j - 1 - i] for i in range(1, j))
    return num, den


def discretise_parts(desc: PlantDescription) -> list[DiscreteBlock]:
    """ZOH of every part at ``desc.sample_time`` (called once per Plant)."""
    out: list[DiscreteBlock] = []
    for kind, a, b, c in continuous_parts(desc):
        ad, bd = zoh(a, b, desc.sample_time)
        num, den = ss_to_tf(ad, bd, c)
        vnum, vden = ss_to_tf(ad, bd, c @ a)
        out.append(DiscreteBlock(kind, a, b, c, ad, bd, num, den, vnum, vden, float((c @ b)[0, 0])))
    return out


def combined(blocks: list[DiscreteBlock]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Block-diagonal continuous (A, B, C) and the mask of dynamics states."""
    a = linalg.block_diag(*[blk.a for blk in blocks])
    b = np.vstack([blk.b for blk in blocks])
    c = np.hstack([blk.c for blk in blocks])
    mask = np.concatenate([np.full(blk.a.shape[0], blk.kind == "dynamics") for blk in blocks])
    return a, b, c, mask


def _sum_tfs(
    tfs: list[tuple[tuple[float, ...], tuple[float, ...]]],
) -> tuple[np.ndarray, np.ndarray]:
    num: np.ndarray = np.zeros(1)
    den: np.ndarray = np.ones(1)
    for n, d in tfs:
        num = np.polyadd(np.polymul(num, d), np.polymul(n, den))
        den = np.polymul(den, d)
    return np.trim_zeros(num, "f") if np.any(num) else np.zeros(1), den


def linear_model(
    desc: PlantDescription, include_creep: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Continuous TF (num, den), command volts -> metres: amplifier gain x linear dynamics.

    Hysteresis, dead zone, delay, saturation and contact are left out; creep only on request.
    """
    tfs = list(desc.dynamics.tfs())
    if include_creep and desc.creep is not None:
        tfs += [
            ((g,), (tau, 1.0))
            for g, tau in zip(desc.creep.gains, desc.creep.time_constants, strict=False)
        ]
    num, den = _sum_tfs(tfs)
    scale = den[0]
    return desc.amplifier.gain * num / scale, den / scale


def dc_gain(desc: PlantDescription, include_creep: bool = False) -> float:
    """Static gain of :func:`linear_model` [m/V] (command volts)."""
    g = desc.dynamics.dc_gain()
    if include_creep and desc.creep is not None:
        g += sum(desc.creep.gains)
    return desc.amplifier.gain * g
