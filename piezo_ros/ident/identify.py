"""One call from a recording (t, command, position) to the controller model piezo-ident writes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from piezo_ros._typing import Float1D
from piezo_ros.control.model import ControllerModel, zoh_arx
from piezo_ros.errors import IdentificationError
from piezo_ros.ident.arx import ArxFit, select_arx
from piezo_ros.ident.second_order import (
    FrequencyResponse,
    SecondOrderFit,
    estimate_frf,
    fit_second_order,
)

__all__ = ["IdentResult", "estimate_delay", "identify", "resample_uniform"]


@dataclass(frozen=True, slots=True)
class IdentResult:
    """Both fits of one recording, and the FRF they were judged on."""

    sample_time: float
    frf: FrequencyResponse
    second_order: SecondOrderFit
    arx: ArxFit
    delay_steps: int = 0

    def to_controller_model(
        self,
        u_min: float = -10.0,
        u_max: float = 10.0,
        sample_time: float | None = None,
        name: str = "identified",
        source: str = "piezo-ident",
    ) -> ControllerModel:
        """ControllerModel: continuous = the second-order fit, ARX = the selected ARX.

        If the controller runs at another rate than the recording, the ARX part is replaced by
        the ZOH of the second-order fit at that rate (an ARX model is tied to its sample time).
        """
        dt = self.sample_time if sample_time is None else float(sample_time)
        if abs(dt - self.sample_time) > 1e-12 * dt:
            arx = zoh_arx(self.second_order.num, self.second_order.den, dt)
        else:
            arx = (self.arx.a, self.arx.b)
        steps = self.delay_steps
        if abs(dt - self.sample_time) > 1e-12 * dt:
            steps = round(self.delay_steps * self.sample_time / dt)
        return ControllerModel.from_transfer_function(
            self.second_order.num,
            self.second_order.den,
            dt,
            u_min=u_min,
            u_max=u_max,
            name=name,
            source=source,
            arx=arx,
            delay_steps=steps,
        )

    def summary(self) -> str:
        """Two lines for the terminal."""
        return (
            f"{self.second_order.summary()}\n{self.arx.summary()}\n"
            f"input delay: {self.delay_steps} sample(s) beyond the ZOH sample"
        )


def resample_uniform(
    t: Float1D, x: Float1D, dt: float | None = None
) -> tuple[Float1D, Float1D, float]:
    """Linear interpolation of (t, x) onto a uniform grid (median spacing unless ``dt``)."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if t.size < 2 or t.shape != x.shape:
        msg = "resample_uniform: need equal-length time and value arrays with >= 2 samples"
        raise IdentificationError(msg)
    if np.any(np.diff(t) <= 0):
        order = np.argsort(t, kind="stable")
        t, x = t[order], x[order]
        keep = np.concatenate([[True], np.diff(t) > 0])
        t, x = t[keep], x[keep]
    step = float(np.median(np.diff(t))) if dt is None else float(dt)
    grid = t[0] + np.arange(int(np.floor((t[-1] - t[0]) / step)) + 1) * step
    return grid, np.interp(grid, t, x), step


def estimate_delay(u: Float1D, y: Float1D, max_delay: int = 6) -> int:
    """Extra input delay d (u_k first acts on y_{k+1+d}) by ARX hold-out scores.

    For each d the ARX orders {(2, 2), (3, 3), (4, 4)} are scored on the shifted data; a delay
    shorter than the true one fits as well (with leading b's near 0), a longer one fits worse,
    so the largest d within 5 % of the best score is taken.
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    scores = []
    for d in range(max_delay + 1):
        uu, yy = (u[:-d], y[d:]) if d else (u, y)
        try:
            fit = select_arx(uu, yy, orders=[(2, 2), (3, 3), (4, 4)])
        except IdentificationError:
            scores.append(np.inf)
            continue
        scores.append(fit.holdout_nrmse)
    best = min(scores)
    if not np.isfinite(best):
        msg = "estimate_delay: no delay gives a usable ARX model"
        raise IdentificationError(msg)
    if best > 0.3:
        msg = (
            f"estimate_delay: the best ARX model leaves {100 * best:.0f} % of the held-out "
            "response unexplained (too little excitation for the noise); give the delay"
        )
        raise IdentificationError(msg)
    return max(d for d, sc in enumerate(scores) if sc <= 1.05 * best + 1e-12)


def identify(
    u: Float1D,
    y: Float1D,
    dt: float,
    *,
    band_hz: tuple[float, float] | None = None,
    arx_orders: list[tuple[int, int]] | None = None,
    criterion: str = "holdout",
    min_coherence: float = 0.6,
    delay: int | str = 0,
) -> IdentResult:
    """FRF + second-order fit + ARX with order selection on uniformly sampled (u, y).

    ``delay`` is the extra input delay in samples, or "auto" (:func:`estimate_delay`); the
    ARX model is fitted on the shifted data and the delay goes to the controller model.
    """
    if not dt > 0.0:
        msg = f"identify: sample time {dt!r} must be > 0"
        raise IdentificationError(msg)
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    d = estimate_delay(u, y) if delay == "auto" else int(delay)
    if d < 0:
        msg = f"identify: delay = {delay!r}, must be >= 0 or 'auto'"
        raise IdentificationError(msg)
    frf = estimate_frf(u, y, dt)
    so = fit_second_order(frf, dt, band_hz=band_hz, min_coherence=min_coherence)
    uu, yy = (u[:-d], y[d:]) if d else (u, y)
    arx = select_arx(uu, yy, orders=arx_orders, criterion=criterion)
    return IdentResult(sample_time=dt, frf=frf, second_order=so, arx=arx, delay_steps=d)
