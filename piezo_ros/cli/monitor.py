"""piezo-monitor: replay a recorded run through the live model monitor (same core as the node).

    piezo-monitor BAG --model PLANT [--input SELECTOR] [--output SELECTOR] [--json OUT.json]
                  [--window S] [--hop S] [--warn X] [--warn-off X] [--error X] [--error-off X]

Prints each level change and each fit (the effect and its parameters), then the final status.
Exit 0 (whatever the level), 2 with one line for unusable input.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from piezo_ros.cli._common import positive_float, strict_json
from piezo_ros.errors import PiezoError

__all__ = ["build_parser", "main", "settings_from_args"]


def build_parser() -> argparse.ArgumentParser:
    from piezo_ros.monitor import MonitorSettings

    d = MonitorSettings()
    p = argparse.ArgumentParser(
        prog="piezo-monitor",
        description="Run the nominal plant in shadow beside a recorded stage: sliding-window "
        "error RMS against the measured noise floor, OK / WARN / ERROR, and the effect named "
        "by the diagnosis candidates when the model stops fitting.",
    )
    p.add_argument("bag", metavar="BAG", help="recorded run (rosbag2 directory or file)")
    p.add_argument("--model", required=True, help="nominal plant: preset name or YAML path")
    p.add_argument(
        "--input",
        default="/stage/command",
        metavar="SELECTOR",
        help="command selector (default %(default)s)",
    )
    p.add_argument(
        "--output",
        default="/stage/joint_states.position[0]",
        metavar="SELECTOR",
        help="measured output selector (default %(default)s)",
    )
    p.add_argument("--unit", choices=("m", "N"), default="m", help="output unit (default m)")
    p.add_argument("--json", help="write windows, fits and the final status here")
    for name, default, text in (
        ("window", d.window, "window length [s]"),
        ("hop", d.hop, "time between judged windows [s]"),
        ("warn", d.warn_on, "WARN above this error RMS / noise floor"),
        ("warn-off", d.warn_off, "back to OK below this ratio"),
        ("error", d.error_on, "ERROR above this ratio"),
        ("error-off", d.error_off, "back to WARN below this ratio"),
    ):
        p.add_argument(
            f"--{name}", type=positive_float, default=default, help=f"{text} (default {default:g})"
        )
    return p


def settings_from_args(args: argparse.Namespace) -> object:
    """MonitorSettings from the parsed options (ConfigError for inconsistent thresholds)."""
    from piezo_ros.monitor import MonitorSettings

    return MonitorSettings(
        window=args.window,
        hop=args.hop,
        warn_on=args.warn,
        warn_off=args.warn_off,
        error_on=args.error,
        error_off=args.error_off,
    )


def _describe(item: object) -> str:
    from piezo_ros.monitor import LEVEL_NAMES, FitResult, WindowResult

    if isinstance(item, WindowResult):
        return (
            f"t={item.t_end:.3f} s  {LEVEL_NAMES[item.level]:5s} error {item.error_rms:.3e} / "
            f"floor {item.noise_floor:.3e} = {item.ratio:.2f}x"
        )
    assert isinstance(item, FitResult)
    params = ", ".join(f"{k}={v:.4g}" for k, v in item.params.items())
    return f"t={item.t_end:.3f} s  fit {item.id}: {item.effect}" + (
        f" ({params})" if params else ""
    )


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        from piezo_ros.monitor import MonitorSettings
        from piezo_ros.monitor.replay import replay_bag
        from piezo_ros.physics.description import plant_from_name

        if not Path(args.bag).exists():
            raise FileNotFoundError(f"bag {args.bag!r} does not exist")
        settings = settings_from_args(args)
        assert isinstance(settings, MonitorSettings)
        desc = plant_from_name(args.model)
        run = replay_bag(
            args.bag,
            desc,
            args.input,
            args.output,
            settings,
            args.unit,
            on_change=lambda item: print("piezo-monitor: " + _describe(item)),
        )
    except (PiezoError, OSError, ValueError, KeyError) as exc:
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"piezo-monitor: error: {text}", file=sys.stderr)
        return 2
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(strict_json(run.to_json()), indent=2), "utf-8")
    level, message, _ = run.final
    from piezo_ros.monitor import LEVEL_NAMES

    print(
        f"piezo-monitor: {run.samples} samples, {len(run.windows)} windows, "
        f"{len(run.fits)} fits; final {LEVEL_NAMES[level]}: {message}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
