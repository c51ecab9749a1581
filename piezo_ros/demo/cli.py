"""``python -m piezo_ros.demo``: the demo's command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from piezo_ros.demo.analysis import SCHEMES, format_summary
from piezo_ros.demo.driver import NS, SHORT_TIMINGS
from piezo_ros.demo.run import DEFAULT_BRINGUP, DEFAULT_OUTPUT, run_demo
from piezo_ros.errors import PiezoError

__all__ = ["build_parser", "main"]

_DESCRIPTION = (
    "grasp, hold and release a 300 um copper wire with both schemes of Xu & Tan (2016), ch. 11"
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m piezo_ros.demo", description=_DESCRIPTION)
    parser.add_argument(
        "--output",
        default=DEFAULT_OUTPUT,
        help=f"output directory for the bag, summary.json and plots (default {DEFAULT_OUTPUT})",
    )
    parser.add_argument(
        "--short",
        action="store_true",
        help=f"short run for tests: hold {SHORT_TIMINGS['hold_time']} s, ramps at "
        f"{SHORT_TIMINGS['approach_speed'] * 1e6:g} um/s",
    )
    parser.add_argument(
        "--schemes",
        default=",".join(SCHEMES),
        help="comma-separated schemes to run (default switching,monitoring)",
    )
    parser.add_argument(
        "--bringup", default=DEFAULT_BRINGUP, help=f"bringup YAML (default {DEFAULT_BRINGUP})"
    )
    parser.add_argument(
        "--timeout", type=float, default=180.0, help="wall-time limit per grasp [s] (default 180)"
    )
    parser.add_argument("--namespace", default=NS, help=f"namespace of the graph (default {NS})")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--composed",
        action="store_true",
        default=True,
        help="every node in one process on one executor (the default)",
    )
    mode.add_argument(
        "--processes", action="store_false", dest="composed", help="one process per node"
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    schemes = tuple(s.strip() for s in args.schemes.split(",") if s.strip())
    bad = [s for s in schemes if s not in SCHEMES]
    if bad or not schemes:
        print(f"demo: --schemes {args.schemes!r}: use switching and/or monitoring", file=sys.stderr)
        return 2
    if not args.timeout > 0:
        print(f"demo: --timeout {args.timeout!r}: must be > 0", file=sys.stderr)
        return 2
    out = Path(args.output)
    print(
        f"piezo_ros demo: grasp-hold-release of a 300 um copper wire ({', '.join(schemes)})",
        flush=True,
    )
    try:
        summary = run_demo(
            out,
            short=args.short,
            schemes=schemes,
            bringup=args.bringup,
            timeout=args.timeout,
            namespace=args.namespace.strip("/") or NS,
            composed=args.composed,
        )
    except KeyboardInterrupt:
        print("demo: interrupted; graph stopped", file=sys.stderr)
        return 130
    except (PiezoError, OSError) as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 1
    print()
    print("Table 11.3 (Xu & Tan 2016) beside this run:")
    print(format_summary(summary))
    print(
        f"\nbag: {summary['bag']}\nsummary: {out / 'summary.json'}\nplots: "
        + ", ".join(str(out / f"grasp_{s}.png") for s in summary["schemes"])
    )
    print(f"wall time {summary['wall_time_s']:.1f} s")
    missing = [s for s in schemes if s not in summary["schemes"]]
    if missing:
        print(f"demo: no complete grasp in the bag for {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0
