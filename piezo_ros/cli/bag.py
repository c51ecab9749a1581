"""``piezo-bag``: look into rosbag2 bags without a ROS install.

    piezo-bag info BAG
    piezo-bag plot BAG SELECTOR... -o OUT.png [--xy]
    piezo-bag export BAG SELECTOR... -o OUT.csv|OUT.npz [--resample HZ]
    piezo-bag import SOURCE... -o BAG --map SELECTOR=COLUMN... (--rate HZ | --time COLUMN)
    piezo-bag compare BAG_A BAG_B SELECTOR... -o OUT.png

Selectors are ``TOPIC.FIELD[INDEX]...`` (``/stage/joint_states.position[0]``). Bad input
exits non-zero with one line on stderr; a damaged bag gives what was readable and exit 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from piezo_ros.cli._common import non_negative_float, positive_float, strict_json

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = ["build_parser", "main"]

PROG = "piezo-bag"
EXIT_OK, EXIT_PARTIAL, EXIT_USAGE, EXIT_ERROR = 0, 1, 2, 1


def topic_type(text: str) -> tuple[str, str]:
    """argparse type: ``TOPIC=pkg/msg/Type``."""
    topic, eq, msgtype = text.partition("=")
    if not eq or not topic.startswith("/") or msgtype.count("/") != 2:
        msg = (
            f"{text!r} must be TOPIC=pkg/msg/Type, e.g. /fsm/command=std_msgs/msg/Float64MultiArray"
        )
        raise argparse.ArgumentTypeError(msg)
    return topic, msgtype


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (one sub-command per verb)."""
    parser = argparse.ArgumentParser(
        prog=PROG, description="Inspect, plot, export, import and compare rosbag2 bags."
    )
    sub = parser.add_subparsers(dest="verb", metavar="VERB", required=True)

    p = sub.add_parser("info", help="summary like `ros2 bag info`, plus rates, gaps and drops")
    p.add_argument("bag", help="bag directory (or a .mcap / .db3 file)")
    p.add_argument("--json", action="store_true", help="machine-readable output")

    p = sub.add_parser("plot", help="PNG of selected fields against time (or X-Y with --xy)")
    p.add_argument("bag")
    p.add_argument("selectors", nargs="+", metavar="SELECTOR", help="TOPIC.FIELD[INDEX]...")
    p.add_argument("-o", "--output", required=True, help="OUT.png")
    p.add_argument(
        "--xy", action="store_true", help="plot the second and later selectors against the first"
    )

    p = sub.add_parser("export", help="CSV or NPZ of selected fields")
    p.add_argument("bag")
    p.add_argument("selectors", nargs="+", metavar="SELECTOR")
    p.add_argument("-o", "--output", required=True, help="OUT.csv or OUT.npz")
    p.add_argument(
        "--resample",
        type=positive_float,
        metavar="HZ",
        help="linear interpolation onto one uniform time base [Hz] "
        "(default: the union of the stamps, empty cells elsewhere)",
    )
    p.add_argument(
        "--relative",
        action="store_true",
        help="time from the first exported sample instead of the bag's stamps",
    )

    p = sub.add_parser("import", help="lab data (CSV, NPY, NPZ) into a new bag")
    p.add_argument("sources", nargs="+", metavar="SOURCE", help="data files (.csv .npy .npz)")
    p.add_argument("-o", "--output", required=True, help="bag directory to create")
    p.add_argument(
        "--map",
        dest="mapping",
        action="append",
        required=True,
        metavar="SELECTOR=COLUMN",
        help="e.g. /fsm/joint_states.position[0]=y_100mV_train[:,0,0,:] "
        "(CSV header name, NPZ key or NPY stem; numpy-style index)",
    )
    when = p.add_mutually_exclusive_group(required=True)
    when.add_argument("--rate", type=positive_float, metavar="HZ", help="sample rate [Hz]")
    when.add_argument(
        "--time", dest="time_column", metavar="COLUMN", help="column with the sample times [s]"
    )
    p.add_argument(
        "--start",
        type=non_negative_float,
        default=0.0,
        metavar="S",
        help="time of the first sample [s] (default 0)",
    )
    p.add_argument(
        "--type",
        dest="types",
        type=topic_type,
        action="append",
        default=[],
        metavar="TOPIC=TYPE",
        help="message type of a topic (default from its name)",
    )
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")

    p = sub.add_parser("compare", help="two bags overlaid on one time axis, with the difference")
    p.add_argument("bag_a")
    p.add_argument("bag_b")
    p.add_argument("selectors", nargs="+", metavar="SELECTOR")
    p.add_argument("-o", "--output", required=True, help="OUT.png")
    return parser


def _err(text: str) -> None:
    print(f"{PROG}: error: {text}", file=sys.stderr)


def _warn(text: str) -> None:
    print(f"{PROG}: warning: {text}", file=sys.stderr)


def _read(bag: str, selectors: Sequence[str], store: object):
    """read_series; a damaged bag gives its readable part and a warning line."""
    from piezo_ros.bag import PartialReadError, read_series

    try:
        return read_series(bag, selectors, typestore=store), True  # type: ignore[arg-type]  # selectors may be text or Selector; read_series parses text
    except PartialReadError as err:
        _warn(f"{err}; using what was readable")
        return err.partial, False


def _check_output(out: str, suffixes: tuple[str, ...]) -> None:
    from piezo_ros.errors import ConfigError

    path = Path(out)
    if path.suffix.lower() not in suffixes:
        msg = f"{out}: output must end in {' or '.join(suffixes)}"
        raise ConfigError(msg)
    if not path.parent.is_dir():
        msg = f"{out}: directory {path.parent} does not exist"
        raise ConfigError(msg)


def _empty(series: dict[str, Any]) -> str | None:
    for key, s in series.items():
        if len(s) == 0:
            return key
    return None


def _cmd_info(args: argparse.Namespace) -> int:
    from piezo_ros.bag import bag_info, format_info

    info = bag_info(args.bag)
    if args.json:
        data = {**dataclasses.asdict(info), "duration_s": info.duration_s}
        print(json.dumps(strict_json(data), indent=2, default=str))  # Paths as text
    else:
        print(format_info(info))
    if not info.complete:
        _err(f"{args.bag}: incomplete: {info.problems[0]}")
        return EXIT_PARTIAL
    return EXIT_OK


def _cmd_plot(args: argparse.Namespace) -> int:
    from piezo_ros.bag import make_typestore
    from piezo_ros.bag.plot import plot_time, plot_xy

    _check_output(args.output, (".png",))
    series, complete = _read(args.bag, args.selectors, make_typestore())
    if (key := _empty(series)) is not None:
        _err(f"{key}: no samples in {args.bag}")
        return EXIT_ERROR
    (plot_xy if args.xy else plot_time)(series, args.output, title=str(args.bag))
    print(f"wrote {args.output}")
    return EXIT_OK if complete else EXIT_PARTIAL


def _cmd_export(args: argparse.Namespace) -> int:
    from piezo_ros.bag import align_union, make_typestore, resample, write_table

    _check_output(args.output, (".csv", ".npz"))
    series, complete = _read(args.bag, args.selectors, make_typestore())
    if (key := _empty(series)) is not None:
        _err(f"{key}: no samples in {args.bag}")
        return EXIT_ERROR
    table = resample(series, args.resample) if args.resample else align_union(series)
    if args.relative:
        table = table.relative()
    write_table(table, args.output)
    print(f"wrote {args.output}: {table.t.size} rows x {len(table.names)} columns")
    return EXIT_OK if complete else EXIT_PARTIAL


def _cmd_import(args: argparse.Namespace) -> int:
    from piezo_ros.bag import import_to_bag, parse_mapping

    result = import_to_bag(
        args.output,
        args.sources,
        parse_mapping(args.mapping),
        rate_hz=args.rate,
        time_column=args.time_column,
        start_s=args.start,
        types=dict(args.types),
        storage=args.storage,
    )
    counts = ", ".join(f"{k}: {v}" for k, v in result.counts.items())
    print(
        f"wrote {result.path}: {result.samples} samples over {result.duration_s:.6f} s ({counts})"
    )
    return EXIT_OK


def _cmd_compare(args: argparse.Namespace) -> int:
    from piezo_ros.bag import make_typestore
    from piezo_ros.bag.plot import compare_series, display_unit

    _check_output(args.output, (".png",))
    store = make_typestore()
    a, ok_a = _read(args.bag_a, args.selectors, store)
    b, ok_b = _read(args.bag_b, args.selectors, store)
    for name, side in ((args.bag_a, a), (args.bag_b, b)):
        if (key := _empty(side)) is not None:
            _err(f"{key}: no samples in {name}")
            return EXIT_ERROR
    rms = compare_series(a, b, args.output, labels=(Path(args.bag_a).name, Path(args.bag_b).name))
    for key, value in rms.items():
        scale, unit = display_unit(a[key])
        print(f"{key}: rms(A - B) = {value * scale:.6g} {unit}".rstrip())
    print(f"wrote {args.output}")
    return EXIT_OK if ok_a and ok_b else EXIT_PARTIAL


_COMMANDS = {
    "info": _cmd_info,
    "plot": _cmd_plot,
    "export": _cmd_export,
    "import": _cmd_import,
    "compare": _cmd_compare,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (0 ok, 1 error or damaged bag, 2 usage)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else EXIT_USAGE
    from piezo_ros.errors import PiezoError

    try:
        return _COMMANDS[args.verb](args)
    except PiezoError as err:
        _err(str(err))
    except OSError as err:
        _err(f"{err.filename or ''}: {err.strerror or err}".lstrip(": "))
    except KeyboardInterrupt:
        _err("interrupted")
    except Exception as err:  # the CLI never shows a traceback
        _err(f"unexpected {type(err).__name__}: {err}")
    return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
