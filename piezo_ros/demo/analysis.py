"""The demo bag -> per-sample arrays -> the figures of Table 11.3 (Xu & Tan 2016) per scheme."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from piezo_ros.cli._common import strict_json
from piezo_ros.demo.driver import NS, DemoError
from piezo_ros.grasp import GraspMetrics, GraspPhase, GraspScheme, grasp_metrics, phase_segments
from piezo_ros.grasp.metrics import SETTLE_TIME
from piezo_ros.timebase import NS_PER_S, stamp_to_ns

__all__ = [
    "BOOK_TABLE_11_3",
    "SCHEMES",
    "SETTLE_TIME",
    "Record",
    "analyse_bag",
    "format_summary",
    "grasp_slices",
    "load_record",
]

SCHEMES = ("switching", "monitoring")
# Table 11.3 (position RMSE [m], force RMSE [N], overall time [s])
BOOK_TABLE_11_3 = {
    "switching": {"position_rmse_m": 0.202e-6, "force_rmse_n": 0.747e-3, "overall_time_s": 5.29},
    "monitoring": {"position_rmse_m": 0.214e-6, "force_rmse_n": 1.135e-3, "overall_time_s": 5.96},
}


@dataclasses.dataclass
class Record:
    """Per-sample arrays of the graph run, aligned on the plant's sample stamps (SI)."""

    t: np.ndarray
    position: np.ndarray
    force: np.ndarray
    command: np.ndarray
    position_target: np.ndarray
    phase: np.ndarray  # phase name in effect for each sample
    scheme: np.ndarray
    grip_force: float


def _by_stamp(t_ns: np.ndarray, stamps_ns: np.ndarray, values: np.ndarray) -> np.ndarray:
    """values at exactly the sample stamps (NaN where missing)."""
    order = np.argsort(stamps_ns, kind="stable")
    s, v = stamps_ns[order], values[order]
    idx = np.searchsorted(s, t_ns)
    idx = np.clip(idx, 0, max(len(s) - 1, 0))
    out = np.full(len(t_ns), np.nan)
    if len(s):
        hit = s[idx] == t_ns
        out[hit] = v[idx[hit]]
    return out


def load_record(bag: Path, namespace: str = NS) -> Record:
    """Read the demo bag into per-sample arrays (the grid is the controller_state stamps)."""
    from piezo_ros.bag import read_messages

    NS = namespace
    topics = [
        f"/{NS}/{t}"
        for t in ("joint_states", "force", "reference", "controller_state", "grasp_status")
    ]
    msgs = read_messages(bag, topics)
    cols: dict[str, list[tuple[int, Any]]] = {t: [] for t in topics}
    for m in msgs:
        cols[m.topic].append((stamp_to_ns(m.msg.header.stamp), m.msg))
    cs = cols[f"/{NS}/controller_state"]
    if not cs:
        msg = f"{bag}: no /{NS}/controller_state messages"
        raise DemoError(msg)
    t_ns = np.array(sorted({s for s, _ in cs}), dtype=np.int64)

    def series(topic: str, fn: Any) -> np.ndarray:
        rows = cols[f"/{namespace}/{topic}"]
        st = np.array([s for s, _ in rows], dtype=np.int64)
        vals = np.array([fn(m) for _, m in rows], dtype=float)
        return _by_stamp(t_ns, st, vals)

    position = series("joint_states", lambda m: m.position[0] if len(m.position) else math.nan)
    force = series("force", lambda m: m.wrench.force.x)
    # the command is the last controller_state of each stamp (a watchdog state repeats a stamp)
    command = series("controller_state", lambda m: m.command)

    def ref_pos(m: Any) -> float:
        """The position set-point (piezo_msgs/Reference); NaN in force mode and in a hold."""
        pos = m.position[0] if len(m.position) else math.nan
        force = m.force[0] if len(m.force) else math.nan
        return math.nan if (math.isfinite(force) or (len(m.hold) and m.hold[0])) else pos

    target = series("reference", ref_pos)
    st = cols[f"/{NS}/grasp_status"]
    st_ns = np.array([s for s, _ in st], dtype=np.int64)
    idx = np.searchsorted(st_ns, t_ns, side="right") - 1
    from piezo_ros.nodes.grasp_codes import name_of  # the codes of the built messages

    phases = [name_of(GraspPhase, m.phase.id) for _, m in st]
    schemes = [name_of(GraspScheme, m.scheme.id) for _, m in st]
    phase = np.array(["idle" if i < 0 else phases[i] for i in idx], dtype=object)
    scheme = np.array(["" if i < 0 else schemes[i] for i in idx], dtype=object)
    grip = [m.force_target for _, m in st if math.isfinite(m.force_target)]
    return Record(
        t=t_ns / NS_PER_S,
        position=position,
        force=force,
        command=command,
        position_target=target,
        phase=phase,
        scheme=scheme,
        grip_force=float(grip[-1]) if grip else 20e-3,
    )


def grasp_slices(rec: Record, schemes: tuple[str, ...]) -> dict[str, slice]:
    """Per scheme: from its first CLOSING sample to its first OPEN/ABORTED sample after that."""
    out: dict[str, slice] = {}
    for scheme in schemes:
        closing = np.flatnonzero((rec.phase == GraspPhase.CLOSING.value) & (rec.scheme == scheme))
        if not len(closing):
            continue
        k0 = int(closing[0])
        rest = np.flatnonzero(np.isin(rec.phase[k0:], ["open", "aborted"]))
        k1 = k0 + int(rest[0]) + 1 if len(rest) else len(rec.t)
        out[scheme] = slice(max(0, k0 - 1), k1)
    return out


def analyse_bag(
    bag: Path, schemes: tuple[str, ...] = SCHEMES, namespace: str = NS, rec: Record | None = None
) -> dict[str, Any]:
    """Table 11.3 figures per scheme from the demo bag (windows: piezo_ros.grasp.metrics)."""
    rec = load_record(bag, namespace) if rec is None else rec
    out: dict[str, Any] = {"bag": str(bag), "schemes": {}}
    for scheme, sl in grasp_slices(rec, schemes).items():
        m: GraspMetrics = grasp_metrics(
            rec.t[sl],
            rec.phase[sl],
            rec.position[sl],
            rec.position_target[sl],
            rec.force[sl],
            rec.grip_force,
            rec.command[sl],
            settle_time=SETTLE_TIME,
        )
        d = m.to_dict()
        d["phases"] = [list(s) for s in phase_segments(rec.t[sl], rec.phase[sl])]
        d["book"] = BOOK_TABLE_11_3.get(scheme, {})
        d["samples"] = int(sl.stop - sl.start)
        d["missing_samples"] = int(
            np.sum(~np.isfinite(rec.position[sl]) | ~np.isfinite(rec.force[sl]))
        )
        out["schemes"][scheme] = strict_json(d)
    return out


def format_summary(summary: dict[str, Any]) -> str:
    """The Table 11.3 comparison in micrometres and millinewtons."""

    def f(v: Any, scale: float, digits: int = 3) -> str:
        return "   -  " if v is None else f"{v * scale:.{digits}f}"

    lines = [
        "scheme        position RMSE um    force RMSE mN     overall time s   "
        "max jump V  max in-phase dV",
        "              demo     book       demo    book      demo    book",
    ]
    for scheme, m in summary["schemes"].items():
        b = m.get("book", {})
        lines.append(
            f"{scheme:12s}  {f(m['position_rmse_m'], 1e6)}    "
            f"{f(b.get('position_rmse_m'), 1e6)}      "
            f"{f(m['force_rmse_n'], 1e3)}   {f(b.get('force_rmse_n'), 1e3)}     "
            f"{f(m['overall_time_s'], 1, 2)}    {f(b.get('overall_time_s'), 1, 2)}     "
            f"{f(m['max_command_jump_v'], 1, 4)}      {f(m['max_in_phase_step_v'], 1, 4)}"
        )
    return "\n".join(lines)
