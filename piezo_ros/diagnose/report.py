"""The one-minute report: a markdown page and three PNGs (errors, evidence, fit).

Report units follow the output: nm / um for a position [m], mN for a force [N]; they appear
only here (plot axes, printed numbers); the JSON stays SI.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from piezo_ros.diagnose.candidates import format_quantity
from piezo_ros.diagnose.result import DiagnosisResult

__all__ = ["write_report"]

# plot scale per output unit: (factor, error unit, signal factor, signal unit, signal name)
_SCALES = {"m": (1e9, "nm", 1e6, "um", "position"), "N": (1e3, "mN", 1e3, "mN", "force")}


def _scale(unit: str) -> tuple[float, str, float, str, str]:
    return _SCALES.get(unit, (1.0, unit, 1.0, unit, "output"))


def _plots(res: DiagnosisResult, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import signal

    a = res.arrays
    t, v = a["t"], a["valid"]
    k, eu, ks, su, what = _scale(res.unit)
    e0, e1 = a["e_before"] * k, a["e_after"] * k
    names = []
    fig, ax = plt.subplots(figsize=(9, 3.6))
    ax.plot(t[v], e0[v], lw=0.5, label="before (nominal model)")
    ax.plot(t[v], e1[v], lw=0.5, label="after (patched model)")
    ax.axvline(res.split_time, color="k", ls="--", lw=1, label="fit | held-out")
    for loc in res.locations:
        ax.axvspan(loc.t_start, loc.t_end, color="tab:red", alpha=0.12)
    ax.axhline(res.noise_floor * k, color="grey", lw=0.8)
    ax.axhline(-res.noise_floor * k, color="grey", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"simulation error [{eu}]")
    ax.set_title("Free-run simulation error y_real - y_model(u_real); shaded: located intervals")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "errors.png", dpi=110)
    plt.close(fig)
    names.append("errors.png")

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    x = a["x"]
    dx = np.diff(x, prepend=x[0])
    up, dn = v & (dx > 0), v & (dx < 0)
    a1.plot(x[up], e0[up], ".", ms=1, alpha=0.4, label="rising command")
    a1.plot(x[dn], e0[dn], ".", ms=1, alpha=0.4, label="falling command")
    a1.set_xlabel("actuator signal [V]")
    a1.set_ylabel(f"error before [{eu}]")
    a1.set_title("Error against the operating point")
    a1.legend(fontsize=8, markerscale=8)
    fs = 1.0 / res.sample_time
    nper = int(min(4096, max(64, t.size // 16)))
    for e, lab in ((e0, "before"), (e1, "after")):
        f, p = signal.welch(np.where(v, e, 0.0), fs=fs, nperseg=nper)
        a2.semilogy(f, np.sqrt(p), lw=0.8, label=lab)
    a2.axhline(
        res.noise_floor * k / np.sqrt(fs / 2),
        color="grey",
        ls="--",
        lw=0.8,
        label="noise floor (white level)",
    )
    a2.set_xlabel("frequency [Hz]")
    a2.set_ylabel(f"error ASD [{eu}/sqrt(Hz)]")
    a2.set_title("Error spectrum")
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "evidence.png", dpi=110)
    plt.close(fig)
    names.append("evidence.png")

    fig, ax = plt.subplots(figsize=(9, 3.6))
    k0 = int(np.searchsorted(t, res.split_time))
    sl = slice(k0, min(t.size, k0 + max(2000, (t.size - k0) // 4)))
    ax.plot(t[sl], a["y"][sl] * ks, lw=0.8, label="real")
    ax.plot(t[sl], a["y_nominal"][sl] * ks, lw=0.8, label="nominal model")
    ax.plot(t[sl], a["y_patched"][sl] * ks, lw=0.8, ls="--", label="patched model")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{what} [{su}]")
    ax.set_title("Held-out span: real measurement and the two models")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fit.png", dpi=110)
    plt.close(fig)
    names.append("fit.png")
    return names


def _fmt(v: float, unit: str) -> str:
    return format_quantity(v, unit)


def write_report(
    res: DiagnosisResult, directory: str | Path, title: str = "piezo-diagnose"
) -> Path:
    """Write ``report.md`` and the PNGs into ``directory``; return the markdown path."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    pngs = _plots(res, out)
    s = res.summary
    u = res.unit

    def q(v: float) -> str:
        return format_quantity(v, u)

    lines = [f"# {title}", "", f"**Verdict:** {res.summary_text()}.", ""]
    lines += [
        "| | fit span | held-out span |",
        "|---|---|---|",
        f"| RMSE before | {q(s.rmse_before)} | {q(s.holdout_rmse_before)} |",
        f"| RMSE after | {q(s.rmse_after)} | {q(s.holdout_rmse_after)} |",
        f"| noise floor (from the data) | {q(res.noise_floor)} | |",
        "",
    ]
    if res.noise is not None:
        how = {
            "repetition": f"period-to-period differences (the command repeats every "
            f"{res.noise.period_samples} samples)",
            "out_of_band": f"the error spectrum where the command has no excitation "
            f"({res.noise.band_hz[0]:.0f}-{res.noise.band_hz[1]:.0f} Hz)",
            "near_nyquist": "the error spectrum near Nyquist (the command excites the "
            "whole band: an upper bound if the model misfits there)",
        }
        lines += [f"Noise floor measured from {how.get(res.noise.method, res.noise.method)}.", ""]
    lines += [f"Nominal model: {res.nominal_source}."]
    if np.isfinite(res.nominal_fit_rmse):
        sim_n = f" (sim noise {q(res.sim_noise.rms)})" if res.sim_noise is not None else ""
        lines += [
            f"On the sim recording it leaves {q(res.nominal_fit_rmse)} RMS{sim_n}, a "
            f"misfit of {q(res.nominal_misfit)} beside the noise."
        ]
    lines += [""]
    for w in res.warnings:
        lines.append(f"> **warning:** {w}")
    if res.warnings:
        lines.append("")
    if res.effects:
        lines += ["## Effects (most important first)", ""]
        for i, eff in enumerate(res.effects, 1):
            lines.append(f"### {i}. {eff.name} (confidence {eff.confidence:.2f})")
            lines.append("")
            lines.append(f"Evidence: {eff.evidence}.")
            lines.append("")
            lines += ["| parameter | value | 1-sigma |", "|---|---|---|"]
            for k, val in eff.parameters.items():
                unit = eff.units.get(k, "")
                sig = eff.uncertainties.get(k)
                sig_txt = _fmt(sig, unit) if sig is not None and np.isfinite(sig) else "-"
                lines.append(f"| {k} | {_fmt(val, unit)} | {sig_txt} |")
            f = eff.fit
            lines += [
                "",
                f"Held-out RMSE {q(f.holdout_rmse_before)} -> "
                f"{q(f.holdout_rmse_after)} (fit span {q(f.rmse_before)} -> "
                f"{q(f.rmse_after)}).",
                "",
            ]
    if res.locations:
        lines += [
            "## Where the real data leaves the model",
            "",
            "| t start [s] | t end [s] | band [Hz] | what |",
            "|---|---|---|---|",
        ]
        for loc in res.locations:
            lines.append(
                f"| {loc.t_start:.3f} | {loc.t_end:.3f} | {loc.band_hz[0]:.0f}-"
                f"{loc.band_hz[1]:.0f} | {loc.description} |"
            )
        lines.append("")
    lines += ["## Plots", ""] + [f"![{p}]({p})" for p in pngs] + [""]
    md = out / "report.md"
    md.write_text("\n".join(lines), encoding="utf-8")
    return md
