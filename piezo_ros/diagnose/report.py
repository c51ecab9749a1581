"""The one-minute report: a markdown page and three PNGs (errors, evidence, fit).

Micrometres and nanometres appear only here (plot axes, printed numbers); the JSON stays SI.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from piezo_ros.diagnose.result import DiagnosisResult

__all__ = ["write_report"]


def _plots(res: DiagnosisResult, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import signal

    a = res.arrays
    t, v = a["t"], a["valid"]
    e0, e1 = a["e_before"] * 1e9, a["e_after"] * 1e9
    names = []
    fig, ax = plt.subplots(figsize=(9, 3.6))
    ax.plot(t[v], e0[v], lw=0.5, label="before (nominal model)")
    ax.plot(t[v], e1[v], lw=0.5, label="after (patched model)")
    ax.axvline(res.split_time, color="k", ls="--", lw=1, label="fit | held-out")
    for loc in res.locations:
        ax.axvspan(loc.t_start, loc.t_end, color="tab:red", alpha=0.12)
    ax.axhline(res.noise_floor * 1e9, color="grey", lw=0.8)
    ax.axhline(-res.noise_floor * 1e9, color="grey", lw=0.8)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("simulation error [nm]")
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
    a1.set_ylabel("error before [nm]")
    a1.set_title("Error against the operating point")
    a1.legend(fontsize=8, markerscale=8)
    fs = 1.0 / res.sample_time
    nper = int(min(4096, max(64, t.size // 16)))
    for e, lab in ((e0, "before"), (e1, "after")):
        f, p = signal.welch(np.where(v, e, 0.0), fs=fs, nperseg=nper)
        a2.semilogy(f, np.sqrt(p), lw=0.8, label=lab)
    a2.axhline(res.noise_floor * 1e9 / np.sqrt(fs / 2), color="grey", ls="--", lw=0.8,
               label="noise floor")
    a2.set_xlabel("frequency [Hz]")
    a2.set_ylabel("error ASD [nm/sqrt(Hz)]")
    a2.set_title("Error spectrum")
    a2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "evidence.png", dpi=110)
    plt.close(fig)
    names.append("evidence.png")

    fig, ax = plt.subplots(figsize=(9, 3.6))
    k0 = int(np.searchsorted(t, res.split_time))
    sl = slice(k0, min(t.size, k0 + max(2000, (t.size - k0) // 4)))
    ax.plot(t[sl], a["y"][sl] * 1e6, lw=0.8, label="real")
    ax.plot(t[sl], a["y_nominal"][sl] * 1e6, lw=0.8, label="nominal model")
    ax.plot(t[sl], a["y_patched"][sl] * 1e6, lw=0.8, ls="--", label="patched model")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position [um]")
    ax.set_title("Held-out span: real measurement and the two models")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fit.png", dpi=110)
    plt.close(fig)
    names.append("fit.png")
    return names


def _fmt(v: float, unit: str) -> str:
    return f"{v:.4g} {unit}".strip()


def write_report(res: DiagnosisResult, directory: str | Path, title: str = "piezo-diagnose") -> Path:
    """Write ``report.md`` and the PNGs into ``directory``; return the markdown path."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    pngs = _plots(res, out)
    s = res.summary
    lines = [f"# {title}", "", f"**Verdict:** {res.summary_text()}.", ""]
    lines += ["| | fit span | held-out span |", "|---|---|---|",
              f"| RMSE before | {s.rmse_before * 1e9:.2f} nm | {s.holdout_rmse_before * 1e9:.2f} nm |",
              f"| RMSE after | {s.rmse_after * 1e9:.2f} nm | {s.holdout_rmse_after * 1e9:.2f} nm |",
              f"| noise floor | {res.noise_floor * 1e9:.2f} nm | |", ""]
    lines += [f"Nominal model: {res.nominal_source}.", ""]
    for w in res.warnings:
        lines.append(f"> warning: {w}")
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
            lines += ["", f"Held-out RMSE {f.holdout_rmse_before * 1e9:.2f} -> "
                      f"{f.holdout_rmse_after * 1e9:.2f} nm (fit span {f.rmse_before * 1e9:.2f} -> "
                      f"{f.rmse_after * 1e9:.2f} nm).", ""]
    if res.locations:
        lines += ["## Where the real data leaves the model", "",
                  "| t start [s] | t end [s] | band [Hz] | what |", "|---|---|---|---|"]
        for loc in res.locations:
            lines.append(f"| {loc.t_start:.3f} | {loc.t_end:.3f} | {loc.band_hz[0]:.0f}-"
                         f"{loc.band_hz[1]:.0f} | {loc.description} |")
        lines.append("")
    lines += ["## Plots", ""] + [f"![{p}]({p})" for p in pngs] + [""]
    md = out / "report.md"
    md.write_text("\n".join(lines), encoding="utf-8")
    return md
