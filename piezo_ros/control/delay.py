"""Input-delay compensation (Smith predictor) around any controller of this package.

The book's laws predict one sample ahead (u_k acts on y_{k+1}).  With an extra input delay of
d samples (D/A-A/D pipeline, the ch7_stage preset) they would act on stale data, so the
controller is given y*_k = y_k + yhat_k - yhat_{k-d}: the measurement plus the delay-free model's
response to the commands still "in the pipe".  With an exact model y* is the delay-free output
(Smith 1957); a model error only enters through the d-sample difference.

y* leads y by d samples, so the inner law is given the set-points d samples ahead.  The
interface only carries r_k and r_{k+1}; they are extrapolated linearly (r_{k+d} = r_k + d dr)
while the reference is smooth (the last two increments agree to 50 %), which removes the
d-sample lag on ramps and sines; at a jump the set-point is used as is (no extrapolated kick).
"""
from __future__ import annotations

from collections.abc import Sequence
from operator import mul

from piezo_ros.control._base import ControllerBase, ControlOutput

__all__ = ["DelayCompensated"]

_new_output = tuple.__new__


class DelayCompensated(ControllerBase):
    """Wraps ``inner`` (a delay-free law) for a plant with ``delay`` extra samples."""

    def __init__(self, inner: ControllerBase, alpha: Sequence[float], b: Sequence[float],
                 delay: int) -> None:
        super().__init__(inner.u_min, inner.u_max)
        if delay < 1:
            msg = f"delay = {delay!r}, must be >= 1 (use the controller itself for 0)"
            raise ValueError(msg)
        self.inner = inner
        self.kind = inner.kind
        self.delay = int(delay)
        self._al = [float(v) for v in alpha]
        self._bl = [float(v) for v in b]
        self._yh: list[float] = []     # yhat_k, yhat_{k-1}, ..., (len = max(n, d) + 1)
        self._uh: list[float] = []     # u_{k-1}, ..., u_{k-m}
        self._dr_prev = 0.0

    @property
    def u_last(self) -> float:
        """The last applied command [V]."""
        return self.inner.u_last

    def reset(self, y_meas: float, u_last: float) -> None:
        """Seed the model at rest under u_last (differences start at zero), then the law."""
        self.inner.reset(y_meas, u_last)
        u0 = self.inner.u_last
        dc = sum(self._bl) / (1.0 - sum(self._al)) if abs(1.0 - sum(self._al)) > 1e-12 else 0.0
        self._yh = [dc * u0] * (max(len(self._al), self.delay) + 1)
        self._uh = [u0] * len(self._bl)
        self._dr_prev = 0.0
        self._seeded = True

    def update(self, r: float, y: float, r_next: float | None = None) -> ControlOutput:
        """Control on the Smith-predicted output; the model then advances with the command."""
        if not self._seeded:
            self.reset(y, self.inner.u_last)
        yh = self._yh
        rn = r if r_next is None else r_next
        dr = rn - r
        if abs(dr - self._dr_prev) <= 0.5 * abs(dr) and dr == dr:
            shift = self.delay * dr                  # smooth: preview d samples further
        else:
            shift = 0.0
        self._dr_prev = dr if dr == dr else 0.0
        out = self.inner.update(r + shift, y + yh[0] - yh[self.delay], rn + shift)
        uh = self._uh
        uh.insert(0, out[0])
        uh.pop()
        # advance the delay-free model with the applied command: yhat_{k+1}
        yh.insert(0, sum(map(mul, self._al, yh)) + sum(map(mul, self._bl, uh)))
        yh.pop()
        if out[7]:   # holding: error already reported against the raw input
            return out
        return _new_output(ControlOutput, (out[0], y - r, *out[2:]))
