"""One call from a recording (t, command, position) to the controller model piezo-ident writes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from piezo_ros._typing import Float1D
from piezo_ros.control.model import ControllerModel, zoh_arx
from piezo_ros.errors import IdentificationError
from piezo_ros.ident.arx import ArxFit, select_arx
from piezo_ros.ident.second_order import (
    FrequencyResponse,
    SecondOrderFit,
    default_nperseg,
    estimate_frf,
    fit_second_order,
)
from piezo_ros.ident.trust import (
    Band,
    FeedbackTest,
    IdentificationRefused,
    closed_loop_frf,
    coherence_bands,
    coherent_band,
    feedback_test,
    suggest_multisine,
)

__all__ = ["IdentResult", "estimate_delay", "identify", "resample_uniform", "zoh_arx_fit"]

EXCITED = 1e-4  # power share of the peak below which a frequency counts as not excited


@dataclass(frozen=True, slots=True)
class IdentResult:
    """Both fits of one recording, the FRF they were judged on, and why they can be trusted.

    ``method``: "open loop (H1)" or "closed loop, reference as instrument"; ``valid_band_hz``:
    the coherent, excited band the model is valid in; ``feedback``: the feedback test;
    ``bands``: coherence per octave; ``warnings``: what a user should know.
    """

    sample_time: float
    frf: FrequencyResponse
    second_order: SecondOrderFit
    arx: ArxFit
    delay_steps: int = 0
    method: str = "open loop (H1)"
    valid_band_hz: tuple[float, float] | None = None
    feedback: FeedbackTest | None = None
    bands: tuple[Band, ...] = ()
    warnings: tuple[str, ...] = ()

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
        """A few lines for the terminal: data checks, both models, where they are valid."""
        lines = [f"method: {self.method}"]
        if self.feedback is not None:
            lines.append(f"feedback test: {self.feedback.summary()}")
        if self.bands:
            lines.append(
                "coherence per octave: "
                + ", ".join(f"{b.low:.3g}-{b.high:.3g} Hz {b.coherence:.2f}" for b in self.bands)
            )
        if self.valid_band_hz is not None:
            lo, hi = self.valid_band_hz
            lines.append(f"model valid in {lo:.3g}-{hi:.3g} Hz (coherent, excited band)")
        lines += [
            self.second_order.summary(),
            self.arx.summary(),
            f"input delay: {self.delay_steps} sample(s) beyond the ZOH sample",
        ]
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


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
    reference: Float1D | None = None,
    band_hz: tuple[float, float] | None = None,
    arx_orders: list[tuple[int, int]] | None = None,
    criterion: str = "holdout",
    min_coherence: float = 0.6,
    delay: int | str = 0,
    check: bool = True,
) -> IdentResult:
    """FRF + second-order fit + ARX on uniformly sampled (u, y), after checking the data.

    Open loop (no ``reference``): the feedback test must pass, then H1 and an ARX model with
    order selection; ``delay`` is the extra input delay in samples or "auto"
    (:func:`estimate_delay`).  With the ``reference`` (closed loop): the reference is the
    instrument (:func:`~piezo_ros.ident.trust.closed_loop_frf`); the ARX part is the ZOH of the
    second-order fit (a direct ARX fit is biased by the feedback) and "auto" picks the delay
    (0-3 samples) with the best FRF fit.  Either way the fit must be backed by coherent,
    excited data from below fn / 5 (the DC gain) to above 1.1 fn (the resonance); otherwise
    (``check``)
    :class:`~piezo_ros.ident.trust.IdentificationRefused` says why and which experiment fixes it.
    """
    if not dt > 0.0:
        msg = f"identify: sample time {dt!r} must be > 0"
        raise IdentificationError(msg)
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if delay != "auto" and int(delay) < 0:
        msg = f"identify: delay = {delay!r}, must be >= 0 or 'auto'"
        raise IdentificationError(msg)
    warnings: list[str] = []
    fb = feedback_test(u, y) if u.size >= 20 * 40 else None
    span = float(np.ptp(y)) if reference is None else float(np.ptp(reference))
    offset = float(np.mean(y)) if reference is None else float(np.mean(reference))

    def refuse(reason: str, f_top: float, f_res: float | None = None) -> IdentificationRefused:
        return IdentificationRefused(reason, suggest_multisine(f_top, span, offset, dt, f_res))

    if reference is not None:
        method = "closed loop, reference as instrument"
        r = np.asarray(reference, dtype=float)
        frf = closed_loop_frf(r, u, y, dt)
        excitation = r
    else:
        method = "open loop (H1)"
        if fb is not None and fb.closed_loop:
            why = (
                f"closed-loop data: {fb.summary()}; the H1 estimate P_yu/P_uu would tend to "
                "the inverse of the controller. Record the reference (--reference) and "
                "excite the band with a multisine reference"
            )
            if check:
                raise refuse(why, 0.4 / dt)
            warnings.append(why)
        frf = estimate_frf(u, y, dt)
        excitation = u
    frf, bands, valid = _excited(frf, excitation, dt, min_coherence)
    if check and (valid is None or valid[1] < 5.5 * valid[0]):
        # fn / 5 .. 1.1 fn spans 5.5x: a narrower coherent band cannot hold both, whatever fn
        why = (
            f"poor excitation: {_band_text(valid)}; a model needs coherent data from fn / 5 "
            "to 1.1 fn"
        )
        raise refuse(why, 0.4 / dt)
    try:
        so, d = _fit_with_delay(frf, dt, band_hz, min_coherence, delay, reference is None)
    except IdentificationError as exc:
        if not check:
            raise
        raise refuse(f"poor excitation: {exc}", 0.4 / dt) from None
    if delay == "auto" and reference is None:
        d = estimate_delay(u, y)
    fn = so.natural_frequency_hz
    need = (fn / 5.0, min(1.1 * fn, 0.45 / dt))
    if valid is None or valid[0] > need[0] or valid[1] < need[1]:
        why = (
            f"poor excitation: {_band_text(valid)}; the fitted model (fn = {fn:.4g} Hz) "
            f"needs coherent data from {need[0]:.3g} Hz (DC gain) to {need[1]:.3g} Hz (resonance)"
        )
        if check:
            raise refuse(why, 2.0 * fn, fn)
        warnings.append(why)
    if reference is None:
        uu, yy = (u[:-d], y[d:]) if d else (u, y)
        arx = select_arx(uu, yy, orders=arx_orders, criterion=criterion)
    else:
        arx = zoh_arx_fit(so, dt)
    return IdentResult(
        sample_time=dt,
        frf=frf,
        second_order=so,
        arx=arx,
        delay_steps=d,
        method=method,
        valid_band_hz=valid,
        feedback=fb,
        bands=tuple(bands),
        warnings=tuple(warnings),
    )


def zoh_arx_fit(so: SecondOrderFit, dt: float) -> ArxFit:
    """The ARX part of a closed-loop identification: the exact ZOH of the second-order fit
    (a direct ARX fit on closed-loop data is biased by the feedback)."""
    a, b = zoh_arx(so.num, so.den, dt)
    return ArxFit(
        tuple(a), tuple(b), 0.0, len(a), len(b), "ZOH of the second-order fit", np.nan, np.nan
    )


def _band_text(valid: tuple[float, float] | None) -> str:
    return (
        "no coherent band"
        if valid is None
        else f"coherent only in {valid[0]:.3g}-{valid[1]:.3g} Hz"
    )


def _excited(
    frf: FrequencyResponse, excitation: Float1D, dt: float, min_coherence: float
) -> tuple[FrequencyResponse, list[Band], tuple[float, float] | None]:
    """The FRF with coherence 0 where the excitation has < ``EXCITED`` of its peak power
    (leakage of a deterministic signal is coherent there too), the octave table of the excited
    frequencies and the valid band."""
    x = np.asarray(excitation, dtype=float)
    f, pxx = signal.welch(x - x.mean(), fs=1.0 / dt, nperseg=default_nperseg(x.size))
    p = np.interp(frf.freq, f, pxx)
    excited = p > EXCITED * float(np.max(p))
    coh = np.where(excited, frf.coherence, 0.0)
    out = FrequencyResponse(frf.freq, frf.h, coh)
    # contiguity over the excited frequencies only (a multisine leaves gaps between its lines);
    # a running median over 5 of them lets a single low bin (leakage next to a line) pass
    ce = coh[excited]
    smooth = signal.medfilt(ce, 5) if ce.size >= 5 else ce
    valid = coherent_band(frf.freq[excited], smooth, min_coherence)
    return out, coherence_bands(frf.freq[excited], coh[excited], p[excited]), valid


def _fit_with_delay(
    frf: FrequencyResponse,
    dt: float,
    band_hz: tuple[float, float] | None,
    min_coherence: float,
    delay: int | str,
    open_loop: bool,
) -> tuple[SecondOrderFit, int]:
    """Second-order fit of frf x z^d; d given, or (closed loop, "auto") the best of 0..3."""
    if delay != "auto":
        d_try = [int(delay)]
    elif open_loop:
        d_try = [0]  # the delay comes from the ARX scores (estimate_delay)
    else:
        d_try = list(range(4))
    best: tuple[SecondOrderFit, int] | None = None
    for d in d_try:
        z = np.exp(2j * np.pi * frf.freq * dt)
        shifted = FrequencyResponse(frf.freq, frf.h * z**d, frf.coherence)
        fit = fit_second_order(shifted, dt, band_hz=band_hz, min_coherence=min_coherence)
        if best is None or fit.fit_error < best[0].fit_error:
            best = (fit, d)
    assert best is not None
    return best
