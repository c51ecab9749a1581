"""Input-delay compensation (Smith predictor) around any controller of this package.

The book's laws predict one sample ahead (u_k acts on y_{k+1}).  With an extra input delay of
d samples (D/A-A/D pipeline, the ch7_stage preset) they would act on stale data, so the
controller is given y*_k = y_k + yhat_k - yhat_{k-d}: the measurement plus the delay-free model's
response to the commands still "in the pipe".  With an exact model y* is the delay-free output
(Smith 1957); a model error only enters through the d-sample difference.
"""
from __future__ import annotations

from collections.abc import Sequence

from piezo_ros.control._base import ControllerBase, ControlOutput

__all__ = ["DelayCompensated"]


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
        self._seeded = True

    def update(self, r: float, y: float, r_next: float | None = None) -> ControlOutput:
        """Control on the Smith-predicted output; the model then advances with the command."""
        if not self._seeded:
            self.reset(y, self.inner.u_last)
        y_star = y + self._yh[0] - self._yh[self.delay]
        out = self.inner.update(r, y_star, r_next)
        # advance the delay-free model with the applied command: yhat_{k+1}
        acc = 0.0
        for a_i, y_i in zip(self._al, self._yh):
            acc += a_i * y_i
        self._uh = [out.u, *self._uh[:-1]]
        for b_j, u_j in zip(self._bl, self._uh):
            acc += b_j * u_j
        self._yh = [acc, *self._yh[:-1]]
        if out.holding:
            return out
        return out._replace(error=y - r)
