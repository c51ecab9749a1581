"""piezo-diagnose: find, name and model what the simulator left out (issue 6 contract).

    piezo-diagnose --sim SIM_BAG --real REAL_BAG --input SELECTOR [--input SELECTOR ...]
                   --output SELECTOR [--model PLANT.yaml] --json OUT.json --report DIR
                   [--patch OUT_PLANT.yaml]

Exit 0 whether or not a mismatch is found; 2 with one clear line for unusable input.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from piezo_ros.errors import PiezoError

__all__ = ["build_parser", "main", "output_unit", "run"]

DEFAULT_FRACTION = 0.6
DEFAULT_MAX_ORDER = 40


def _fraction(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not 0.2 <= v <= 0.9:
        raise argparse.ArgumentTypeError(f"{v} must be within [0.2, 0.9]")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="piezo-diagnose",
        description="Compare a simulated and a real recording of the same experiment: locate "
        "where they differ, name the missing physics (hysteresis, creep, resonance, time_delay, "
        "sensor_drift, saturation, dead_zone, gain_mismatch, contact_stiffness) or say none, fit "
        "it, and write a corrected plant.",
    )
    p.add_argument("--sim", required=True, help="simulated run (rosbag2 directory or file)")
    p.add_argument("--real", required=True, help="real recording of the same experiment")
    p.add_argument(
        "--input",
        required=True,
        action="append",
        metavar="SELECTOR",
        help="command selector, e.g. /stage/command (repeat for several inputs)",
    )
    p.add_argument(
        "--output",
        required=True,
        metavar="SELECTOR",
        help="measured output selector, e.g. /stage/joint_states.position[0]",
    )
    p.add_argument("--model", help="nominal plant YAML (default: identify it from --sim)")
    p.add_argument("--json", required=True, help="write the result JSON here")
    p.add_argument("--report", required=True, help="directory for report.md and the PNGs")
    p.add_argument("--patch", help="write the corrected plant description (YAML) here")
    p.add_argument(
        "--fraction",
        type=_fraction,
        default=DEFAULT_FRACTION,
        help=f"share of each record used for fitting, the rest is held out "
        f"(default {DEFAULT_FRACTION})",
    )
    p.add_argument(
        "--max-order",
        type=int,
        default=DEFAULT_MAX_ORDER,
        choices=range(1, 61),
        metavar="N",
        help=f"highest linear order tried (default {DEFAULT_MAX_ORDER})",
    )
    p.add_argument(
        "--unit",
        choices=("auto", "m", "N"),
        default="auto",
        help="unit of the output: m (position) or N (force); auto: N when the "
        "output selector names a force or wrench, else m (default auto)",
    )
    p.add_argument(
        "--progress",
        action="store_true",
        help="show the progress bar even when stderr is not a terminal",
    )
    return p


class _Bar:
    """A one-line progress bar on stderr (only when shown)."""

    def __init__(self, show: bool, total: int) -> None:
        self.show, self.total, self.n = show, max(total, 1), 0

    def __call__(self, text: str) -> None:
        if not self.show:
            return
        self.n = min(self.n + 1, self.total)
        filled = int(30 * self.n / self.total)
        pct = 100 * self.n // self.total
        sys.stderr.write(f"\r[{'#' * filled}{'.' * (30 - filled)}] {pct:3d}% {text:<24.24}")
        sys.stderr.flush()

    def done(self) -> None:
        if self.show:
            sys.stderr.write("\r" + " " * 64 + "\r")
            sys.stderr.flush()


def _load(bag: str, inputs: Sequence[str], output: str, name: str):
    from piezo_ros.bag import read_series
    from piezo_ros.diagnose import TimeSeries, align

    if not Path(bag).exists():
        raise FileNotFoundError(f"{name} bag {bag!r} does not exist")
    series = read_series(bag, [*inputs, output])
    keys = list(series)
    ts = [TimeSeries(series[k].t, series[k].values, series[k].t_log, k) for k in keys]
    return align(ts[:-1], ts[-1], name)


def output_unit(selector: str, choice: str = "auto") -> str:
    """The output's SI unit: as given, or N for a force / wrench selector, else m."""
    if choice != "auto":
        return choice
    low = selector.lower()
    return "N" if ("wrench" in low or "force" in low) else "m"


def run(args: argparse.Namespace) -> dict:
    """Do the work of ``main`` (raises PiezoError/OSError on unusable input)."""
    from piezo_ros.diagnose import Diagnoser
    from piezo_ros.diagnose.candidates import VOCABULARY
    from piezo_ros.diagnose.report import write_report

    show = bool(args.progress or sys.stderr.isatty())
    bar = _Bar(show, 4 + 2 * len(VOCABULARY) + 6)
    bar("reading bags")
    sim = _load(args.sim, args.input, args.output, "sim")
    real = _load(args.real, args.input, args.output, "real")
    model = base = None
    if args.model:
        from piezo_ros.diagnose.patch import plant_to_chain
        from piezo_ros.physics import load_plant

        base = load_plant(args.model)
        model = plant_to_chain(base)
    diag = Diagnoser(
        fraction=args.fraction,
        max_order=args.max_order,
        progress=bar,
        unit=output_unit(args.output, args.unit),
    )
    res = diag.fit(
        sim, real, model, nominal_source=f"given model {args.model}" if args.model else ""
    ).result_
    bar("report")
    data = res.to_json()
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(data, indent=2), encoding="utf-8")
    write_report(res, args.report)
    if args.patch:
        from piezo_ros.diagnose.patch import chain_to_plant
        from piezo_ros.physics import save_plant

        desc = chain_to_plant(res.patched, base=base, effects=res.names, noise_std=res.noise_floor)
        Path(args.patch).parent.mkdir(parents=True, exist_ok=True)
        save_plant(desc, args.patch)
    bar.done()
    return data


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        data = run(args)
    except (PiezoError, OSError, ValueError, KeyError) as exc:
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        print(f"piezo-diagnose: error: {text}", file=sys.stderr)
        return 2
    names = ", ".join(e["name"] for e in data["effects"]) or "none"
    print(
        f"piezo-diagnose: mismatch={str(data['mismatch']).lower()} effects={names} "
        f"noise_floor={data['noise_floor']:.3e} {data['unit']} -> {args.json}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
