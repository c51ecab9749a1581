"""A recorded run through the monitor: the same pairing and core as the live node.

Messages of the two selected series are merged in log-time order and fed to the
:class:`SamplePairer` as the node's callbacks would have received them; every fit the core
asks for is run (inline: offline nothing is dropped), so the node's answers are a subset of
these, window for window and fit for fit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from piezo_ros.monitor.core import (
    LEVEL_NAMES,
    FitResult,
    ModelMonitor,
    MonitorSettings,
    WindowResult,
    run_fit,
)
from piezo_ros.monitor.pairing import SamplePairer, stamp_key
from piezo_ros.physics import PlantDescription

__all__ = ["MonitorRun", "replay_bag", "replay_events"]


@dataclass
class MonitorRun:
    """Everything a replay produced (windows and fits in order)."""

    windows: list[WindowResult] = field(default_factory=list)
    fits: list[FitResult] = field(default_factory=list)
    samples: int = 0
    stale_commands: int = 0
    final: tuple[int, str, dict[str, object]] = (0, "", {})

    def to_json(self) -> dict[str, Any]:
        return {
            "samples": self.samples,
            "stale_commands": self.stale_commands,
            "final": {
                "level": LEVEL_NAMES[self.final[0]],
                "message": self.final[1],
                "values": {k: str(v) for k, v in self.final[2].items()},
            },
            "windows": [
                {
                    "index": w.index,
                    "t_end": w.t_end,
                    "error_rms": w.error_rms,
                    "noise": w.noise,
                    "noise_floor": w.noise_floor,
                    "noise_method": w.noise_method,
                    "level": LEVEL_NAMES[w.level],
                }
                for w in self.windows
            ],
            "fits": [
                {
                    "id": f.id,
                    "t_end": f.t_end,
                    "effect": f.effect,
                    "params": dict(f.params),
                    "units": dict(f.units),
                    "confidence": f.confidence,
                    "holdout_rms_before": f.error_before,
                    "holdout_rms_after": f.error_after,
                }
                for f in self.fits
            ],
        }


# one event: (log time [s], order on ties, "u" or "y", stamp [s], value)
Event = tuple[float, int, str, float, float]


def replay_events(
    events: list[Event],
    desc: PlantDescription,
    settings: MonitorSettings | None = None,
    unit: str = "m",
    on_change: Callable[[WindowResult | FitResult], None] | None = None,
) -> MonitorRun:
    """Feed time-ordered events through pairing and core; run every requested fit."""
    mon = ModelMonitor(desc, settings, unit)
    pairer = SamplePairer()
    run = MonitorRun()
    level = 0
    for _, _, kind, stamp, value in sorted(events, key=lambda e: (e[0], e[1])):
        key = stamp_key(stamp)
        pairs = pairer.output(key, value) if kind == "y" else pairer.command(key, value)
        for u, y in pairs:
            w = mon.add(u, y)
            if w is not None and w.level != level and on_change is not None:
                on_change(w)
            level = mon.level
            req = mon.take_fit_request()
            if req is not None:
                res = run_fit(req, desc, unit)
                mon.apply_fit(res)
                if on_change is not None:
                    on_change(res)
    run.windows, run.fits = mon.windows, mon.fits
    run.samples, run.stale_commands = mon.n_samples, pairer.stale
    run.final = mon.status()
    return run


def replay_bag(
    bag: str | Path,
    desc: PlantDescription,
    input_selector: str,
    output_selector: str,
    settings: MonitorSettings | None = None,
    unit: str = "m",
    on_change: Callable[[WindowResult | FitResult], None] | None = None,
) -> MonitorRun:
    """Read the two series from a bag (header stamps, log times) and replay them."""
    from piezo_ros.bag import read_series

    series = read_series(bag, [input_selector, output_selector])
    s_in, s_out = (series[k] for k in series)
    events: list[Event] = []
    for kind, order, s in (("u", 1, s_in), ("y", 0, s_out)):
        t_log = s.t_log if s.t_log is not None else s.t
        vals = np.asarray(s.values, dtype=float).reshape(len(s.t), -1)[:, 0]
        events += [
            (float(tl), order, kind, float(ts), float(v))
            for tl, ts, v in zip(t_log, s.t, vals, strict=True)
        ]
    return replay_events(events, desc, settings, unit, on_change)
