"""Switched contact dynamics for a force output: the gripper's nominal linear part.

Why a block of its own: with the contact force as output nothing is measured out of contact
(the force is zero) and in contact the tip is another linear system (the object's spring acts
back on it), so neither a linear model nor a static one-sided map after it reproduces the
force: the dynamics switch with the contact.

The block works in the output's units.  With the tip's mode p'' = w0^2 (dc v - p - F / k_tip)
- 2 zeta w0 p' and, while touching, F = k (p - p_obj) + d p', the state z = k (p - p_obj) [N]
(the force the tip would press with if the object did not push back) obeys

    z'' = w0^2 (g v - c0 - z - rho F) - 2 zeta w0 z',    F = z + eps z'  (touching, F > 0)

with g = k dc [N/V], c0 = k p_obj [N], rho = k / k_tip [1], eps = d / k [s]; out of contact
F = 0.  These six numbers (w0 = 2 pi f0) are what a force record determines (dc alone is not
observable: it trades against k); a stiffer object k -> r k maps to g, c0, rho -> r g, r c0,
r rho and eps -> eps / r.  Each regime is discretised exactly (ZOH) over sub-steps of at most a
quarter of the contact mode's period; a sub-step that crosses the contact boundary is split at
the crossing (located to 1/16 of it), so a contact mode near or above the sampling rate stays
stable and follows the tip's bounces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import linalg

__all__ = ["ContactDynamics"]

_SPLIT = 16  # resolution of a boundary crossing within a step
SUB_PER_PERIOD = 4.0  # steps per period of the contact mode (at least one per sample)


def _zoh_table(a: np.ndarray, T: float) -> list[tuple[float, ...]]:
    """(a11, a12, a21, a22, b1, b2) of the exact ZOH over j/_SPLIT of T, j = 0.._SPLIT, for an
    input that drives z'' directly; one eigendecomposition (expm per entry is 100x slower)."""
    ts = T * np.arange(_SPLIT + 1) / _SPLIT
    lam, vec = np.linalg.eig(a)
    if np.linalg.cond(vec) > 1e8:  # a (nearly) repeated pole: no eigenbasis, use expm
        es = np.array([linalg.expm(a * t) for t in ts])
    else:
        inv = np.linalg.inv(vec)
        es = np.einsum("ik,jk,kl->jil", vec, np.exp(lam[None, :] * ts[:, None]), inv).real
    bs = np.linalg.solve(a, (es - np.eye(2))[:, :, 1].T).T  # int_0^t e^{As} ds [0, 1]
    return [(e[0, 0], e[0, 1], e[1, 0], e[1, 1], b[0], b[1]) for e, b in zip(es, bs, strict=True)]


@dataclass(frozen=True)
class ContactDynamics:
    """The switched contact block (see the module docstring); SI units, force output [N].

    ``freq`` [Hz] and ``damping`` [1] of the free tip mode, ``gain`` g [N/V], ``onset`` c0 [N]
    (g times the actuator voltage at which the tip meets the object), ``ratio`` rho [1],
    ``eps`` [s], ``sample_time`` [s].
    """

    freq: float
    damping: float
    gain: float
    onset: float
    ratio: float
    eps: float
    sample_time: float

    def resampled(self, sample_time: float) -> ContactDynamics:
        """The same continuous block at another sample time."""
        return ContactDynamics(
            self.freq, self.damping, self.gain, self.onset, self.ratio, self.eps, sample_time
        )

    def with_stiffness_ratio(self, r: float) -> ContactDynamics:
        """The object's stiffness k -> r k (the tip unchanged)."""
        return ContactDynamics(
            self.freq,
            self.damping,
            self.gain * r,
            self.onset * r,
            self.ratio * r,
            self.eps / r,
            self.sample_time,
        )

    def contact_frequency(self) -> float:
        """Natural frequency of the tip while touching [Hz]."""
        return self.freq * math.sqrt(1.0 + self.ratio)

    def simulate(self, v: np.ndarray) -> np.ndarray:
        """Contact force [N] at each sample for the held actuator voltage v [V] (from rest at
        v[0]); sample k depends on v[0..k-1], as the linear part of the chain."""
        v = np.asarray(v, dtype=float).ravel()
        w0 = 2.0 * math.pi * self.freq
        w2 = w0 * w0
        zeta, rho, eps = self.damping, self.ratio, self.eps
        a_free = np.array([[0.0, 1.0], [-w2, -2.0 * zeta * w0]])
        a_touch = np.array([[0.0, 1.0], [-w2 * (1.0 + rho), -2.0 * zeta * w0 - w2 * rho * eps]])
        # sub-steps: the tip can bounce off and back within a sample when the contact mode is
        # near the sampling rate, which one crossing per step cannot follow
        sub = self.substeps()
        tf = _zoh_table(a_free, self.sample_time / sub)
        tc = _zoh_table(a_touch, self.sample_time / sub)
        drive = ((self.gain * v - self.onset) * w2).tolist()  # input of both regimes
        out = [0.0] * v.size
        if sub > 1:  # the held input repeated per sub-step; every sub-th output kept
            drive = [x for x in drive for _ in range(sub)]
            out = [0.0] * len(drive)
        # from rest at the first sample's voltage (free steady state, or touching if pressed)
        z0 = drive[0] / w2 if v.size else 0.0
        z, zd = (z0, 0.0) if z0 <= 0.0 else (z0 / (1.0 + rho), 0.0)
        f0, f1, f2, f3, f4, f5 = tf[_SPLIT]
        c0, c1, c2, c3, c4, c5 = tc[_SPLIT]
        for k, uu in enumerate(drive):
            h0 = z + eps * zd
            touching = z > 0.0 and h0 > 0.0  # the regime of the step, as the physics core
            if touching:
                out[k] = h0
                h0 = min(z, h0)
                nz = c0 * z + c1 * zd + c4 * uu
                nzd = c2 * z + c3 * zd + c5 * uu
            else:
                h0 = min(z, h0)
                nz = f0 * z + f1 * zd + f4 * uu
                nzd = f2 * z + f3 * zd + f5 * uu
            h1 = min(nz, nz + eps * nzd)
            if (h1 > 0.0) != touching:
                # the step crosses the boundary: first regime up to the crossing (the first
                # 1/_SPLIT of the step where the contact test changes), then the other
                first = tc if touching else tf
                j, h_prev = _SPLIT, h0
                for i in range(1, _SPLIT + 1):
                    m = first[i]
                    zi = m[0] * z + m[1] * zd + m[4] * uu
                    hi = min(zi, zi + eps * (m[2] * z + m[3] * zd + m[5] * uu))
                    if (hi > 0.0) != touching:
                        j = i if abs(hi) < abs(h_prev) else i - 1
                        break
                    h_prev = hi
                m1 = first[j]
                m2 = (tf if touching else tc)[_SPLIT - j]
                z1 = m1[0] * z + m1[1] * zd + m1[4] * uu
                zd1 = m1[2] * z + m1[3] * zd + m1[5] * uu
                nz = m2[0] * z1 + m2[1] * zd1 + m2[4] * uu
                nzd = m2[2] * z1 + m2[3] * zd1 + m2[5] * uu
            z, zd = nz, nzd
        return np.asarray(out[::sub], dtype=float)

    def substeps(self) -> int:
        """Steps per sample: at least SUB_PER_PERIOD per period of the contact mode."""
        return max(1, math.ceil(SUB_PER_PERIOD * self.contact_frequency() * self.sample_time))

    def to_physics(self, dc_gain: float = 1.0e-6) -> dict[str, float]:
        """The physics core's parameters of this block for a chosen tip gain ``dc_gain`` [m/V]
        (not observable from a force; any value gives the same force): mode and contact."""
        k = self.gain / dc_gain
        return {
            "dc_gain": dc_gain,
            "natural_frequency": self.freq,
            "damping_ratio": self.damping,
            "object_position": self.onset / k,
            "stiffness": k,
            "tip_stiffness": k / self.ratio,
            "damping": self.eps * k,
        }
