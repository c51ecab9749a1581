"""Plots of a demo run: position, force and command against time, phases shaded."""

from __future__ import annotations

from pathlib import Path

from piezo_ros.demo.analysis import Record, grasp_slices, load_record
from piezo_ros.demo.driver import NS
from piezo_ros.grasp import phase_segments

__all__ = ["plot_runs"]

_PHASE_COLOURS = {
    "closing": "#cfe2f3",
    "contact": "#fce5cd",
    "hold": "#d9ead3",
    "opening": "#ead1dc",
}


def plot_runs(
    bag: Path,
    output: Path,
    schemes: tuple[str, ...],
    namespace: str = NS,
    rec: Record | None = None,
) -> list[Path]:
    """Position, force and command against time, phases shaded; one PNG per scheme."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = load_record(bag, namespace) if rec is None else rec
    paths = []
    for scheme, sl in grasp_slices(rec, schemes).items():
        t = rec.t[sl] - rec.t[sl][0]
        fig, axes = plt.subplots(3, 1, sharex=True, figsize=(9, 8))
        axes[0].plot(t, rec.position[sl] * 1e6, lw=0.6, label="measured")
        axes[0].plot(t, rec.position_target[sl] * 1e6, lw=1.0, ls="--", label="set-point")
        axes[0].set_ylabel("position [um]")
        axes[1].plot(t, rec.force[sl] * 1e3, lw=0.6, label="force sensor")
        axes[1].axhline(rec.grip_force * 1e3, color="k", ls=":", lw=0.8, label="f_grip")
        axes[1].set_ylabel("force [mN]")
        axes[2].plot(t, rec.command[sl], lw=0.6)
        axes[2].set_ylabel("command [V]")
        axes[2].set_xlabel("time since grasp request [s]")
        for name, t0, t1 in phase_segments(t, rec.phase[sl]):
            colour = _PHASE_COLOURS.get(name)
            if colour:
                for ax in axes:
                    ax.axvspan(t0, t1, color=colour, alpha=0.6, lw=0)
                axes[0].text(
                    (t0 + t1) / 2, axes[0].get_ylim()[1], name, ha="center", va="bottom", fontsize=8
                )
        axes[0].legend(loc="upper right", fontsize=8)
        axes[1].legend(loc="upper right", fontsize=8)
        fig.suptitle(f"grasp-hold-release of a 300 um wire: {scheme} scheme (bag {bag.name})")
        fig.tight_layout()
        path = output / f"grasp_{scheme}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
