"""piezo-diagnose: find, name and model what the simulator left out (issue 6 contract).

    piezo-diagnose --sim SIM_BAG --real REAL_BAG --input SELECTOR [--input SELECTOR ...]
                   --output SELECTOR [--model PLANT.yaml] --json OUT.json --report DIR
                   [--patch OUT_PLANT.yaml]
    piezo-diagnose batch (--manifest FILE | --sim-dir DIR --real-dir DIR) --out DIR ...

Exit 0 whether or not a mismatch is found; 2 with one clear line for unusable input.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from piezo_ros.errors import PiezoError

__all__ = ["batch_main", "build_batch_parser", "build_parser", "main", "output_unit", "run"]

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
    p.add_argument(
        "--pair",
        nargs=2,
        action="append",
        metavar=("SIM", "REAL"),
        help="a further sim/real pair of the same experiment at another amplitude (repeat): "
        "all pairs are diagnosed as one, each with its own held-out part; the JSON's "
        "'pairs' lists the held-out error per pair, --sim/--real first",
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
    if Path(bag).suffix.lower() == ".csv":
        ins, out = _csv_series(bag, inputs, output)
        return align(ins, out, name)
    series = read_series(bag, [*inputs, output])
    keys = list(series)
    ts = [TimeSeries(series[k].t, series[k].values, series[k].t_log, k) for k in keys]
    return align(ts[:-1], ts[-1], name)


def _csv_series(path: str, inputs: Sequence[str], output: str):
    """A CSV record: a time column ``t`` [s] and the selectors as column names."""
    from piezo_ros.bag.importer import load_sources
    from piezo_ros.diagnose import TimeSeries

    cols = load_sources([path])
    missing = [c for c in ("t", *inputs, output) if c not in cols]
    if missing:
        raise ValueError(f"{path}: no column {', '.join(map(repr, missing))}")
    t = cols["t"]
    ts = [TimeSeries(t, cols[c], None, c) for c in (*inputs, output)]
    return ts[:-1], ts[-1]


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
    options = {
        "max_order": args.max_order,
        "progress": bar,
        "unit": output_unit(args.output, args.unit),
    }
    scores = None
    if args.pair:
        from piezo_ros.diagnose.pairs import diagnose_pairs

        pairs = [(sim, real)] + [
            (_load(s, args.input, args.output, "sim"), _load(r, args.input, args.output, "real"))
            for s, r in args.pair
        ]
        res, scores, _ = diagnose_pairs(pairs, args.fraction, model=model, **options)
    else:
        diag = Diagnoser(fraction=args.fraction, **options)
        res = diag.fit(
            sim, real, model, nominal_source=f"given model {args.model}" if args.model else ""
        ).result_
    bar("report")
    data = res.to_json()
    if scores is not None:
        names = [(args.sim, args.real), *map(tuple, args.pair)]
        data["pairs"] = [
            {"sim": s, "real": r, **sc} for (s, r), sc in zip(names, scores, strict=True)
        ]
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


def _one_line(exc: BaseException) -> str:
    """An error's first line (its type name when it says nothing)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def build_batch_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="piezo-diagnose batch",
        description="Diagnose many sim/real pairs (a manifest, or two folders paired by name) "
        "with the single command's code; write summary.csv / summary.md and, per pair, "
        "PAIR/result.json and PAIR/report/. A pair that fails is listed with its reason.",
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--manifest", help="CSV or YAML listing the pairs")
    src.add_argument("--sim-dir", help="folder of simulated records (with --real-dir)")
    p.add_argument("--real-dir", help="folder of real records, paired with --sim-dir by name")
    p.add_argument(
        "--input",
        action="append",
        metavar="SELECTOR",
        help="command selector for rows that give none (repeat for several inputs)",
    )
    p.add_argument("--output", metavar="SELECTOR", help="output selector for rows without one")
    p.add_argument("--model", help="nominal plant YAML for rows without one")
    p.add_argument("--unit", choices=("auto", "m", "N"), default=None, help="output unit")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--jobs",
        type=int,
        default=0,
        metavar="N",
        help="worker processes (default: one per core; 1: in this process)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help='run the pairs on a dask.distributed scheduler (pip install "dask[distributed]")',
    )
    p.add_argument("--quiet", action="store_true", help="no per-pair progress on stderr")
    return p


def batch_main(argv: Sequence[str] | None = None) -> int:
    """``piezo-diagnose batch``: exit 0 when every pair was diagnosed, 1 when some failed,
    2 with one clear line when the batch itself cannot start."""
    from piezo_ros.diagnose import batch

    parser = build_batch_parser()
    args = parser.parse_args(argv)
    if args.sim_dir and not args.real_dir:
        parser.error("--sim-dir needs --real-dir")
    defaults = {
        k: v
        for k, v in (
            ("input", args.input),
            ("output", args.output),
            ("model", args.model),
            ("unit", args.unit),
        )
        if v
    }
    try:
        if args.manifest:
            pairs = batch.read_manifest(args.manifest, defaults)
        else:
            pairs = batch.pairs_from_folders(args.sim_dir, args.real_dir, defaults)
        if not pairs:
            raise ValueError("no pairs to diagnose")
        rows = batch.run_batch(
            pairs,
            args.out,
            jobs=args.jobs,
            scheduler=args.scheduler,
            progress=None if args.quiet else batch.print_progress,
        )
    except (PiezoError, OSError, ValueError, RuntimeError) as exc:
        print(f"piezo-diagnose batch: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    csv_path, md_path = batch.write_summary(rows, args.out)
    failed = sum(r["status"] != "ok" for r in rows)
    print(
        f"piezo-diagnose batch: {len(rows) - failed} diagnosed, {failed} failed "
        f"-> {csv_path}, {md_path}"
    )
    return 1 if failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["batch"]:
        return batch_main(argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        data = run(args)
    except (PiezoError, OSError, ValueError, KeyError) as exc:
        print(f"piezo-diagnose: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    names = ", ".join(e["name"] for e in data["effects"]) or "none"
    print(
        f"piezo-diagnose: mismatch={str(data['mismatch']).lower()} effects={names} "
        f"noise_floor={data['noise_floor']:.3e} {data['unit']} -> {args.json}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
