"""piezo-ident: fit the controllers' models from a recording of command and position.

    piezo-ident RECORDING [-o model.yaml] [--plot bode.png] [--command SEL] [--position SEL]
                [--reference SEL] [--delay auto|N] [--start S] [--force]
    piezo-ident hysteresis RECORDING --model bouc_wen|modified_pi|lssvm_inverse|lssvm_h
                [--controller-model model.yaml] [-o feedforward.yaml]
    piezo-ident redesign --plant PATCHED.yaml [--algorithm pid] [-o controller.yaml]
    piezo-ident experiment [BRINGUP.yaml] --bag DIR [--controller ALGO] [--seconds 8]
                [-o model.yaml]   (records a multisine through the graph, then identifies)

RECORDING is a rosbag2 directory (read with piezo_ros.bag.read_series) or a CSV file with a
time, a command [V] and a position [m] column.  Writes a controller-model YAML
(piezo_ros.control.load_controller_model reads it) and, on request, a Bode plot of the measured
frequency response against both fitted models.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from piezo_ros.cli._common import finite_float, non_negative_int, positive_float
from piezo_ros.errors import PiezoError
from piezo_ros.ident.experiment import stage_selectors
from piezo_ros.ident.trust import IdentificationRefused

__all__ = [
    "build_hysteresis_parser",
    "build_parser",
    "build_redesign_parser",
    "load_csv_recording",
    "load_recording",
    "load_reference",
    "main",
    "run",
    "run_hysteresis",
    "run_redesign",
]

DEFAULT_COMMAND = stage_selectors().command
DEFAULT_POSITION = stage_selectors().position
DEFAULT_U_MIN = -10.0
DEFAULT_U_MAX = 10.0
DEFAULT_MAX_ORDER = 6


class _Fail(Exception):
    """A user-facing failure: one line, exit code 1."""


def _delay(text: str) -> int | str:
    if text == "auto":
        return text
    return non_negative_int(text)


def _band(text: str) -> tuple[float, float]:
    parts = text.split(",")
    if len(parts) != 2:
        msg = f"{text!r}: expected LOW,HIGH in Hz"
        raise argparse.ArgumentTypeError(msg)
    lo, hi = (positive_float(p) for p in parts)
    if lo >= hi:
        msg = f"{text!r}: LOW must be < HIGH"
        raise argparse.ArgumentTypeError(msg)
    return lo, hi


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser (also used by the docs and tests)."""
    p = argparse.ArgumentParser(
        prog="piezo-ident",
        description="Fit a second-order model (swept sine / FRF) and an ARX model with order "
        "selection from a recording of command [V] and position [m]; write the "
        "controller-model YAML and a Bode plot of data against model.",
        epilog="other commands: piezo-ident experiment (record a multisine through the stage "
        "graph and identify it), piezo-ident hysteresis, piezo-ident redesign; each with --help",
    )
    p.add_argument("recording", type=Path, help="rosbag2 directory or CSV file")
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        help="controller-model YAML to write (default: print only)",
    )
    p.add_argument("--plot", type=Path, default=None, help="Bode plot PNG to write")
    _recording_args(p)
    p.add_argument(
        "--delay",
        type=_delay,
        default="auto",
        help="input delay in samples beyond the ZOH sample, or auto (estimated from "
        "ARX hold-out scores; default auto)",
    )
    p.add_argument(
        "--band",
        type=_band,
        default=None,
        help="frequency band LOW,HIGH [Hz] for the second-order fit "
        "(default: lowest frequency to 1.4 x the resonance)",
    )
    p.add_argument(
        "--max-order",
        type=non_negative_int,
        default=DEFAULT_MAX_ORDER,
        help=f"largest ARX order n tried, m <= n (default {DEFAULT_MAX_ORDER})",
    )
    p.add_argument(
        "--criterion",
        choices=("holdout", "aic"),
        default="holdout",
        help="ARX order selection (default holdout: free-run error on held-out blocks)",
    )
    p.add_argument(
        "--u-min",
        type=finite_float,
        default=DEFAULT_U_MIN,
        help=f"command lower limit [V] written to the model (default {DEFAULT_U_MIN})",
    )
    p.add_argument(
        "--u-max",
        type=finite_float,
        default=DEFAULT_U_MAX,
        help=f"command upper limit [V] written to the model (default {DEFAULT_U_MAX})",
    )
    p.add_argument(
        "--sample-time",
        type=positive_float,
        default=None,
        help="controller sample time [s] (default: the recording's)",
    )
    p.add_argument("--name", default="identified", help="model name written to the YAML")
    p.add_argument(
        "--reference",
        default=None,
        metavar="SEL",
        help="bag selector of the recorded reference [m] (closed loop: the reference is the "
        "instrument), e.g. '/stage/reference.position[0]'",
    )
    p.add_argument("--reference-column", default=None, help="CSV: reference column name or index")
    p.add_argument(
        "--start",
        type=finite_float,
        default=0.0,
        help="leave out the first START seconds of the recording (a transient; default 0)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="fit even when the checks refuse (closed loop without reference, poor "
        "excitation); the refusal is printed as a warning",
    )
    return p


HYSTERESIS_MODELS = ("bouc_wen", "modified_pi", "lssvm_inverse", "lssvm_h")


def build_hysteresis_parser() -> argparse.ArgumentParser:
    """Parser of ``piezo-ident hysteresis``: a feed-forward model from an open-loop recording."""
    p = argparse.ArgumentParser(
        prog="piezo-ident hysteresis",
        description="Fit a hysteresis model (Bouc-Wen, modified PI, inverse LSSVM, or the "
        "LSSVM model of h of ch. 3) from an open-loop recording of command [V] and "
        "position [m]; write the controller's `feedforward` mapping as YAML.",
    )
    p.add_argument("recording", type=Path, help="rosbag2 directory or CSV file")
    p.add_argument("--model", choices=HYSTERESIS_MODELS, required=True, help="which model to fit")
    p.add_argument(
        "--controller-model",
        type=Path,
        default=None,
        help="controller-model YAML whose G(s) gives the dynamics (needed by "
        "lssvm_h; makes bouc_wen dynamic)",
    )
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        help="feedforward YAML to write (default: print the summary only)",
    )
    p.add_argument(
        "--identify-dynamics",
        action="store_true",
        help="bouc_wen with --controller-model: fit the dynamics (a1, a0) to the recording "
        "too, from the model's G(s) (the book's ch. 2 seven parameters; default: keep G(s), "
        "as ch. 3)",
    )
    p.add_argument(
        "--cutoff",
        type=positive_float,
        default=50.0,
        help="zero-phase pre-filter cutoff [Hz] for the LSSVM models (default 50)",
    )
    p.add_argument(
        "--velocity-steps",
        default="1",
        help="lssvm_inverse: candidate (2.41) velocity intervals in training-sample spacings, "
        "comma-separated; with several, leave-one-out picks one (default 1, the book's)",
    )
    p.add_argument(
        "--play-fractions",
        default="",
        help="lssvm_inverse: play thresholds as fractions of the largest position, "
        "comma-separated (e.g. 0.1,0.3); their play states join the inputs and the mapping "
        "is written as type lssvm_play (not the book's; default none)",
    )
    _recording_args(p)
    return p


def build_redesign_parser() -> argparse.ArgumentParser:
    """Parser of ``piezo-ident redesign``: a controller config designed on a plant YAML."""
    p = argparse.ArgumentParser(
        prog="piezo-ident redesign",
        description="Design the controller on a plant description (e.g. the plant "
        "piezo-diagnose --patch wrote): controller model (dominant mode, ARX of the fast part, "
        "delay for the Smith predictor) and, for pid / ff, the inverse-model feed-forward with "
        "the plant's Bouc-Wen hysteresis and creep; write the controller config the controller "
        "node reads (parameter `config`).",
    )
    p.add_argument("--plant", required=True, type=Path, help="plant YAML or preset name")
    p.add_argument(
        "--algorithm",
        default="pid",
        help="controller algorithm (default pid; pid and ff get the feed-forward)",
    )
    p.add_argument(
        "--params",
        default=None,
        help="YAML mapping of gains for the algorithm, merged over the design (optional)",
    )
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        help="controller config YAML to write (default: print only)",
    )
    return p


def run_redesign(args: argparse.Namespace) -> int:
    """``piezo-ident redesign``: design on the plant, print it, write the controller config."""
    import yaml

    from piezo_ros.control import ControllerKind, save_controller_model
    from piezo_ros.control.redesign import design_controller, split_plant
    from piezo_ros.physics.description import plant_from_name

    path: Path = args.plant
    desc = plant_from_name(str(path))
    extra = yaml.safe_load(args.params) if args.params else None
    if extra is not None and not isinstance(extra, dict):
        raise _Fail(f"--params {args.params!r}: must be a YAML mapping")
    kind = ControllerKind.parse(args.algorithm)
    _, model, params = design_controller(desc, kind, extra)
    sp = split_plant(desc)
    den = model.den
    wn = float(np.sqrt(den[2] / den[0]))
    print(
        f"{desc.name}: K = {model.dc_gain * 1e6:.4g} um/V, fn = {wn / (2 * np.pi):.1f} Hz, "
        f"zeta = {den[1] / den[0] / (2 * wn):.4f} (dominant mode of a "
        f"{len(sp.den) - 1}-pole fast part), delay {model.delay_steps} sample(s)"
    )
    ff = params.get("feedforward")
    if ff is not None:
        hyst = f"Bouc-Wen alpha {ff['alpha']:.4g}" if ff["alpha"] > 0 else "no hysteresis (linear)"
        creep = ff.get("creep")
        terms = (
            ", creep "
            + ", ".join(
                f"{g * 1e6:.3g} um/V @ {t:.3g} s"
                for g, t in zip(creep["gains"], creep["time_constants"], strict=True)
            )
            if creep
            else ""
        )
        print(f"feed-forward: inverse of the model (3.4) with {hyst}{terms}")
    if args.output is not None:
        model = model.replace(source=f"piezo-ident redesign --plant {path}")
        save_controller_model(model, args.output, {kind.value: params})
        print(
            f"wrote {args.output} (controller node: config:={args.output} algorithm:={kind.value})"
        )
    return 0


def _recording_args(p: argparse.ArgumentParser) -> None:
    """The options that say where command and position are in the recording."""
    p.add_argument(
        "--command",
        default=DEFAULT_COMMAND,
        help=f"bag selector of the command [V] (default {DEFAULT_COMMAND})",
    )
    p.add_argument(
        "--position",
        default=DEFAULT_POSITION,
        help=f"bag selector of the position [m] (default {DEFAULT_POSITION})",
    )
    p.add_argument("--time-column", default="t", help="CSV: time column name or index (default t)")
    p.add_argument(
        "--command-column",
        default="command",
        help="CSV: command column name or index (default command)",
    )
    p.add_argument(
        "--position-column",
        default="position",
        help="CSV: position column name or index (default position)",
    )
    p.add_argument(
        "--position-scale",
        type=positive_float,
        default=1.0,
        help="multiply positions by this to get metres (e.g. 1e-6 for um; default 1)",
    )
    p.add_argument(
        "--align",
        choices=("auto", "index", "time"),
        default="auto",
        help="bag: pair command k with position k (index; lock-step recordings) or "
        "interpolate both onto the position times (time); auto = index when "
        "the counts match (default auto)",
    )


def load_csv_recording(
    path: Path, time_col: str, u_col: str, y_col: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t [s], u [V], y) from a CSV with a header row (names) or without (indices)."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise _Fail(f"cannot read {path}: {exc.strerror}") from None
    rows = [ln.split(",") for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    if len(rows) < 2:
        raise _Fail(f"{path}: no data rows")
    header: list[str] | None = None
    try:
        float(rows[0][0])
    except ValueError:
        header = [h.strip() for h in rows[0]]
        rows = rows[1:]

    def col(spec: str) -> int:
        if spec.isdigit():
            return int(spec)
        if header is None or spec not in header:
            have = ", ".join(header) if header else "no header"
            raise _Fail(f"{path}: no column {spec!r} (columns: {have})")
        return header.index(spec)

    idx = [col(time_col), col(u_col), col(y_col)]
    try:
        data = np.array([[float(r[i]) for i in idx] for r in rows])
    except (ValueError, IndexError):
        raise _Fail(f"{path}: a row is not numeric in columns {idx}") from None
    return data[:, 0], data[:, 1], data[:, 2]


def load_reference(args: argparse.Namespace, n: int, dt: float) -> np.ndarray | None:
    """The recorded reference [m] on the samples of :func:`load_recording` (or None).

    CSV: its column, resampled like the others.  Bag: the reference's stamps interpolated
    onto the position's (a reference is smooth; the reference node stamps each set-point).
    """
    from piezo_ros.ident import resample_uniform

    path: Path = args.recording
    col = getattr(args, "reference_column", None)
    sel = getattr(args, "reference", None)
    if path.is_file() and path.suffix.lower() == ".csv":
        if col is None:
            return None
        t, _, r = load_csv_recording(path, args.time_column, args.command_column, col)
        _, rg, _ = resample_uniform(t, r * args.position_scale, dt)
        return _fit_length(rg, n)
    if sel is None:
        return None
    from piezo_ros.bag import read_series

    series = read_series(path, [sel, args.position])
    s_r, s_y = list(series.values())
    r_v = np.asarray(s_r.values, dtype=float).ravel() * args.position_scale
    if abs(r_v.size - n) <= max(2, n // 100):
        return _fit_length(r_v, n)
    y_t = np.asarray(s_y.t, dtype=float)[:n]
    return _fit_length(np.interp(y_t, np.asarray(s_r.t, dtype=float), r_v), n)


def _fit_length(x: np.ndarray, n: int) -> np.ndarray:
    return x[:n] if x.size >= n else np.concatenate([x, np.full(n - x.size, x[-1])])


def load_recording(args: argparse.Namespace) -> tuple[np.ndarray, np.ndarray, float]:
    """Uniformly sampled (u, y [m], dt) from the bag or CSV named in ``args``."""
    from piezo_ros.ident import resample_uniform

    path: Path = args.recording
    if not path.exists():
        raise _Fail(f"{path}: no such file or directory")
    if path.is_file() and path.suffix.lower() == ".csv":
        t, u, y = load_csv_recording(
            path, args.time_column, args.command_column, args.position_column
        )
        y = y * args.position_scale
        _tg, ug, dt = resample_uniform(t, u)
        _, yg, _ = resample_uniform(t, y, dt)
        n = min(ug.size, yg.size)
        return ug[:n], yg[:n], dt
    from piezo_ros.bag import read_series

    series = read_series(path, [args.command, args.position])
    s_u, s_y = list(series.values())
    if s_u.values.size < 64 or s_y.values.size < 64:
        raise _Fail(
            f"{path}: too few samples ({s_u.values.size} commands, "
            f"{s_y.values.size} positions; need >= 64)"
        )
    y_t = np.asarray(s_y.t, dtype=float)
    y_v = np.asarray(s_y.values, dtype=float).ravel() * args.position_scale
    u_v = np.asarray(s_u.values, dtype=float).ravel()
    dt = float(np.median(np.diff(y_t)))
    align = args.align
    if align == "auto":
        align = "index" if abs(u_v.size - y_v.size) <= max(2, y_v.size // 100) else "time"
    if align == "index":
        n = min(u_v.size, y_v.size)
        return u_v[:n], y_v[:n], dt
    # time: both on the log clock (commands carry no stamp); command k holds until k+1
    u_tl = np.asarray(s_u.t_log, dtype=float)
    y_tl = np.asarray(s_y.t_log, dtype=float)
    idx = np.searchsorted(u_tl, y_tl, side="right") - 1
    ok = idx >= 0
    return u_v[idx[ok]], y_v[ok], dt


def _bode_png(path: Path, result: Any, dt: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from piezo_ros.ident import zoh_frequency_response

    f = result.frf.freq
    h = result.frf.h
    so = result.second_order
    h_so = zoh_frequency_response(so.num, so.den, dt, f)
    z = np.exp(2j * np.pi * f * dt)
    a = np.concatenate([[1.0], result.arx.a])
    b = np.concatenate([[0.0], result.arx.b])
    h_arx = np.polyval(b[::-1], 1 / z) / np.polyval(a[::-1], 1 / z)
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    for hh, label, style in (
        (h, "data (H1)", "k."),
        (h_so, "2nd order", "C0-"),
        (h_arx, f"ARX({result.arx.n},{result.arx.m})", "C1--"),
    ):
        ax1.semilogx(f, 20 * np.log10(np.abs(hh) * 1e6), style, label=label, ms=2)
        ax2.semilogx(f, np.unwrap(np.angle(hh)) * 180 / np.pi, style, ms=2)
    ax1.set_ylabel("magnitude [dB re 1 um/V]")
    ax2.set_ylabel("phase [deg]")
    ax2.set_xlabel("frequency [Hz]")
    ax1.legend()
    ax1.set_title(f"piezo-ident: fn = {so.natural_frequency_hz:.1f} Hz, zeta = {so.damping:.4f}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def fit_recording(args: argparse.Namespace) -> tuple[Any, int, int, float]:
    """(IdentResult, samples used, samples left out at the start, dt) of the recording in
    ``args``; raises IdentificationRefused, _Fail or PiezoError."""
    from piezo_ros.ident import identify

    if args.u_min >= args.u_max:
        raise _Fail(f"--u-min {args.u_min} must be < --u-max {args.u_max}")
    u, y, dt = load_recording(args)
    r = load_reference(args, u.size, dt)
    skip = max(0, round(args.start / dt))
    if skip >= u.size - 64:
        raise _Fail(f"--start {args.start:g} s leaves fewer than 64 of {u.size} samples")
    u, y = u[skip:], y[skip:]
    r = None if r is None else r[skip:]
    orders = [(n, m) for n in range(1, max(args.max_order, 1) + 1) for m in range(1, n + 1)]
    result = identify(
        u,
        y,
        dt,
        reference=r,
        band_hz=args.band,
        arx_orders=orders,
        criterion=args.criterion,
        delay=args.delay,
        check=not args.force,
    )
    return result, u.size, skip, dt


def print_refusal(exc: IdentificationRefused) -> None:
    """A refusal as piezo-ident prints it: the reason and the experiment that fixes it."""
    print(f"piezo-ident: refused: {exc.reason}", file=sys.stderr)
    print(_experiment_text(exc.suggestion), file=sys.stderr)


def report(
    args: argparse.Namespace, result: Any, n: int, skip: int, dt: float, notes: tuple[str, ...] = ()
) -> int:
    """Print the trust report (and ``notes``), write the model YAML and the Bode plot."""
    from piezo_ros.control import save_controller_model

    model = result.to_controller_model(
        u_min=args.u_min,
        u_max=args.u_max,
        sample_time=args.sample_time,
        name=args.name,
        source=f"piezo-ident {args.recording}",
    )
    print(f"{args.recording}: {n} samples at {1.0 / dt:.1f} Hz", end="")
    print(f" (from {skip * dt:g} s)" if skip else "")
    print(result.summary())
    for line in notes:
        print(line)
    if args.output is not None:
        save_controller_model(model, args.output)
        print(f"wrote {args.output}")
    if args.plot is not None:
        _bode_png(args.plot, result, dt)
        print(f"wrote {args.plot}")
    return 0


def run(args: argparse.Namespace) -> int:
    """The work behind main(); raises _Fail or PiezoError on bad input."""
    try:
        result, n, skip, dt = fit_recording(args)
    except IdentificationRefused as exc:
        print_refusal(exc)
        return 1
    return report(args, result, n, skip, dt)


def _experiment_text(suggestion: dict[str, Any]) -> str:
    """The experiment that fixes a refusal, as a user types it for the running graph."""
    import yaml

    params = yaml.safe_dump(suggestion["params"], default_flow_style=True, width=10_000).strip()
    return (
        "piezo-ident: the experiment that fixes it: a multisine reference through the running "
        "graph (reference node), recorded with the reference, then "
        f"piezo-ident BAG --reference '{stage_selectors().reference}':\n"
        f"  ros2 param set /reference kind {suggestion['kind']}\n"
        f'  ros2 param set /reference params "{params}"\n'
        "piezo-ident: or all in one go on the stage graph: piezo-ident experiment "
        "[BRINGUP.yaml] --controller ALGO --bag DIR -o model.yaml"
    )


def run_hysteresis(args: argparse.Namespace) -> int:
    """``piezo-ident hysteresis``: fit, print the fit error, write the feedforward YAML."""
    import yaml

    from piezo_ros.control import load_controller_model
    from piezo_ros.ident import hysteresis as hy

    u, y, dt = load_recording(args)
    a1 = a0 = b0 = 0.0
    if args.controller_model is not None:
        num, den = load_controller_model(args.controller_model).second_order()
        a1, a0, b0 = den[1] / den[0], den[2] / den[0], num[-1] / den[0]
    elif args.model == "lssvm_h":
        raise _Fail("--model lssvm_h needs --controller-model (its G(s) defines h (3.6))")
    out: dict[str, Any]
    if args.model == "bouc_wen":
        if args.identify_dynamics and a0 <= 0.0:
            raise _Fail("--identify-dynamics needs --controller-model (its G(s) is the start)")
        fit = hy.fit_bouc_wen(u, y, dt, a1, a0, identify_dynamics=args.identify_dynamics)
        out = fit.to_mapping()
        dynamics = (
            f", dynamics a1 = {fit.a1:.6g} 1/s, a0 = {fit.a0:.6g} 1/s^2 (identified)"
            if args.identify_dynamics
            else ""
        )
        print(
            f"Bouc-Wen: D = {fit.gain:.6g} m/V, alpha = {fit.hysteresis.alpha:.5g}, beta = "
            f"{fit.hysteresis.beta:.5g} 1/V, gamma = {fit.hysteresis.gamma:.5g} 1/V, "
            f"RMSE {fit.rmse * 1e6:.4f} um{dynamics}"
        )
    elif args.model == "modified_pi":
        mpi = hy.fit_mpi(u, y)
        out = {
            "type": "modified_pi",
            **{
                k: [float(v) for v in getattr(mpi, k)]
                for k in ("thresholds", "weights", "dz_thresholds", "dz_weights")
            },
        }
        err = mpi.apply(u[:-1]) - 0.5 * (y[:-1] + y[1:])
        print(
            f"modified PI: {len(mpi.thresholds)} plays, {len(mpi.dz_thresholds)} dead zones, "
            f"RMSE {float(np.sqrt(np.mean(err * err))) * 1e6:.4f} um"
        )
    elif args.model == "lssvm_inverse":
        try:
            steps = [int(v) for v in str(args.velocity_steps).split(",")]
        except ValueError:
            raise _Fail(f"--velocity-steps {args.velocity_steps!r}: integers >= 1") from None
        try:
            fracs = [float(v) for v in str(args.play_fractions).split(",") if v.strip()]
        except ValueError:
            raise _Fail(f"--play-fractions {args.play_fractions!r}: numbers in (0, 1)") from None
        model, info = hy.fit_lssvm_inverse(
            u, y, dt, cutoff=args.cutoff, velocity_steps=steps, play_fractions=fracs
        )
        out = {
            "type": "lssvm_play" if fracs else "lssvm_inverse",
            "velocity_interval": info["velocity_interval"],
            **({"play_thresholds": info["play_thresholds"]} if fracs else {}),
            "lssvm": model.to_mapping(),
        }
        print(
            f"inverse LSSVM: {model.support.shape[0]} support vectors, velocity interval "
            f"{info['velocity_interval'] * 1e3:g} ms, gamma = "
            f"{info['gamma']:g}, sigma = {info['sigma']:g}"
            + (
                f" (chosen by blocked cross-validation, RMSE {info['cv_rmse']:.4g} V)"
                if "cv_rmse" in info
                else ""
            )
            + f", leave-one-out RMSE {info['loo_rmse']:.4g} V"
        )
    else:
        model, reg, info = hy.fit_lssvm_h(u, y, dt, a1, a0, b0, cutoff=args.cutoff)
        out = {"type": "lssvm_h", "m": reg.m, "l": reg.l, "lssvm": model.to_mapping()}
        print(
            f"LSSVM of h: orders m = {reg.m}, l = {reg.l}, gamma = {info['gamma']:g}, "
            f"sigma = {info['sigma']:g}, leave-one-out RMSE {info['loo_rmse']:.4g} m/s^2"
        )
    if args.output is not None:
        args.output.write_text(yaml.safe_dump(out, sort_keys=False), encoding="utf-8")
        print(f"wrote {args.output}")
    return 0


def _experiment_parser() -> argparse.ArgumentParser:
    from piezo_ros.cli.ident_experiment import build_experiment_parser

    return build_experiment_parser()


def _experiment(args: argparse.Namespace) -> int:
    from piezo_ros.cli.ident_experiment import run_experiment

    return run_experiment(args)


SUBCOMMANDS: dict[str, tuple[Any, Any]] = {
    "experiment": (_experiment_parser, _experiment),
    "hysteresis": (build_hysteresis_parser, run_hysteresis),
    "redesign": (build_redesign_parser, run_redesign),
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``piezo-ident``; returns the exit code (0 ok, 1 failed, 2 usage)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    sub = argv[0] if argv and argv[0] in SUBCOMMANDS else ""
    build, work = SUBCOMMANDS.get(sub, (build_parser, run))
    args = build().parse_args(argv[1:] if sub else argv)
    try:
        return work(args)
    except _Fail as exc:
        print(f"piezo-ident: error: {exc}", file=sys.stderr)
    except PiezoError as exc:
        print(f"piezo-ident: error: {exc}", file=sys.stderr)
    except (OSError, ValueError) as exc:
        print(f"piezo-ident: error: {exc}", file=sys.stderr)
    except KeyboardInterrupt:
        print("piezo-ident: interrupted", file=sys.stderr)
        return 130
    return 1


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
