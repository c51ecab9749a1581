"""piezo-ros: `ros2 run` and `ros2 launch` for pip-only users (no ros2cli, no launch).

``piezo-ros run <node> [--ros-args ...]`` resolves the executable exactly as ros2run does
(``ament_index_python.get_package_prefix`` + ``lib/piezo_ros/<exe>``) and runs it.
``piezo-ros launch <bringup.yaml>`` starts every node of a bringup file in its own process,
with its parameters from config/; Ctrl-C (SIGINT) stops them all, and a node that exits on its
own with a non-zero code is reported.  launch/*.launch.py reads the same bringup file.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from piezo_ros.errors import ConfigError
from piezo_ros._process import stop_escalating

__all__ = [
    "Bringup",
    "NodeSpec",
    "build_parser",
    "get_executable_path",
    "launch",
    "load_bringup",
    "main",
]

PACKAGE = "piezo_ros"
DEFAULT_STOP_TIMEOUT = 5.0   # [s] SIGINT -> SIGTERM -> SIGKILL grace per stage


class PackageNotFoundError(ConfigError):
    """The package is not in the ament index (install/setup.bash not sourced?)."""


# ---------------------------------------------------------------- ros2run, re-done
def get_executable_paths(package_name: str = PACKAGE) -> list[str]:
    """Every executable file under <prefix>/lib/<package>, as ros2run lists them."""
    from ament_index_python.packages import PackageNotFoundError as _NotFound
    from ament_index_python.packages import get_package_prefix

    try:
        prefix = get_package_prefix(package_name)
    except (_NotFound, KeyError, ValueError):
        msg = (f"package {package_name!r} not found in the ament index "
               "(source install/setup.bash or tools/env.sh)")
        raise PackageNotFoundError(msg) from None
    base = os.path.join(prefix, "lib", package_name)
    paths: list[str] = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for filename in sorted(filenames):
            path = os.path.join(dirpath, filename)
            if os.access(path, os.X_OK):
                paths.append(path)
    return paths


def get_executable_path(executable: str, package_name: str = PACKAGE) -> str:
    """The one executable named ``executable`` in the package (ros2run's rule)."""
    matches = [p for p in get_executable_paths(package_name) if os.path.basename(p) == executable]
    if not matches:
        msg = f"no executable {executable!r} found in package {package_name!r}"
        raise ConfigError(msg)
    if len(matches) > 1:
        msg = f"multiple executables {executable!r} found: {', '.join(matches)}"
        raise ConfigError(msg)
    return matches[0]


def run_executable(path: str, argv: Sequence[str], prefix: Sequence[str] = ()) -> int:
    """Run and wait, as ros2run does: Ctrl-C reaches the child, which shuts down on its own."""
    process = subprocess.Popen([*prefix, path, *argv])  # noqa: S603 - the user's own command
    while process.returncode is None:
        try:
            process.communicate()
        except KeyboardInterrupt:
            pass
    return process.returncode


# ---------------------------------------------------------------- bringup files
@dataclass(frozen=True)
class NodeSpec:
    """One process of a bringup: which executable, its name, namespace and parameters."""

    executable: str
    name: str
    namespace: str = ""
    params_files: tuple[str, ...] = ()
    parameters: Mapping[str, Any] = field(default_factory=dict)
    remappings: Mapping[str, str] = field(default_factory=dict)
    required: bool = False

    def ros_args(self) -> list[str]:
        """The ``--ros-args`` part of the command line (same for launch and piezo-ros)."""
        args = ["--ros-args", "-r", f"__node:={self.name}"]
        if self.namespace:
            args += ["-r", f"__ns:=/{self.namespace.strip('/')}"]
        for src, dst in self.remappings.items():
            args += ["-r", f"{src}:={dst}"]
        for f in self.params_files:
            args += ["--params-file", f]
        for key, value in self.parameters.items():
            args += ["-p", f"{key}:={_yaml_scalar(value)}"]
        return args


@dataclass(frozen=True)
class Bringup:
    """A graph: nodes, each its own process; ``source`` is the file it came from."""

    nodes: tuple[NodeSpec, ...]
    source: str = "<bringup>"


def _yaml_scalar(value: Any) -> str:
    # One line whatever the length: a -p value split across lines is a different value.
    text = yaml.safe_dump(value, default_flow_style=True, width=float("inf")).strip()
    return text.removesuffix("\n...").removesuffix("...").strip()


_NODE_KEYS = {"executable", "name", "namespace", "params_file", "params_files", "parameters",
              "remappings", "required"}
_TOP_KEYS = {"namespace", "parameters", "nodes", "description"}


def load_bringup(path: str | os.PathLike[str]) -> Bringup:
    """Read a bringup YAML (see config/bringup_stage.yaml); errors name file, key and value.

    Params files are resolved as given, else relative to the bringup file, else in config/.
    Top-level ``parameters`` go to every node (before its own), ``namespace`` is the default.
    """
    p = Path(path)
    src = str(p)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        msg = f"{src}: no such bringup file"
        raise ConfigError(msg) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        msg = f"{src}:{where} not valid YAML ({getattr(exc, 'problem', exc)})"
        raise ConfigError(msg) from None
    if not isinstance(data, Mapping):
        msg = f"{src}: top level must be a mapping with key 'nodes'"
        raise ConfigError(msg)
    _reject_unknown(src, data, _TOP_KEYS)
    nodes = data.get("nodes")
    if not isinstance(nodes, list) or not nodes:
        msg = f"{src}: nodes = {nodes!r}, must be a non-empty list"
        raise ConfigError(msg)
    default_ns = str(data.get("namespace") or "")
    common = data.get("parameters") or {}
    if not isinstance(common, Mapping):
        msg = f"{src}: parameters = {common!r}, must be a mapping"
        raise ConfigError(msg)
    specs: list[NodeSpec] = []
    names: set[tuple[str, str]] = set()
    for i, entry in enumerate(nodes):
        where = f"{src}: nodes[{i}]"
        if not isinstance(entry, Mapping) or "executable" not in entry:
            msg = f"{where} = {entry!r}, must be a mapping with key 'executable'"
            raise ConfigError(msg)
        _reject_unknown(where, entry, _NODE_KEYS)
        exe = entry["executable"]
        if not isinstance(exe, str) or not exe.strip() or "/" in exe:
            msg = f"{where}.executable = {exe!r}, must be an executable name of the package"
            raise ConfigError(msg)
        name = str(entry.get("name") or exe)
        ns = str(entry.get("namespace", default_ns) or "")
        files = entry.get("params_files", entry.get("params_file", ()))
        if isinstance(files, str):
            files = (files,)
        if not isinstance(files, (list, tuple)):
            msg = f"{where}.params_file = {files!r}, must be a file name or a list of them"
            raise ConfigError(msg)
        resolved = tuple(_resolve_params_file(str(f), p.parent, f"{where}.params_file") for f in files)
        params = entry.get("parameters") or {}
        remaps = entry.get("remappings") or {}
        for key, value in (("parameters", params), ("remappings", remaps)):
            if not isinstance(value, Mapping):
                msg = f"{where}.{key} = {value!r}, must be a mapping"
                raise ConfigError(msg)
        if (ns, name) in names:
            msg = f"{where}.name = {name!r}: duplicate node name in namespace {ns!r}"
            raise ConfigError(msg)
        names.add((ns, name))
        specs.append(NodeSpec(
            executable=exe, name=name, namespace=ns, params_files=resolved,
            parameters={**common, **params}, remappings={str(k): str(v) for k, v in remaps.items()},
            required=bool(entry.get("required", False)),
        ))
    return Bringup(nodes=tuple(specs), source=src)


def _reject_unknown(where: str, data: Mapping[Any, Any], allowed: set[str]) -> None:
    unknown = sorted(str(k) for k in set(data) - allowed)
    if unknown:
        msg = f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(sorted(allowed))}"
        raise ConfigError(msg)


def _resolve_params_file(name: str, base: Path, where: str) -> str:
    for cand in (Path(name).expanduser(), base / name, _config_dir_no_ros() / name):
        if cand.is_file():
            return str(cand.resolve())
    msg = f"{where} = {name!r}: no such file (looked beside the bringup file and in config/)"
    raise ConfigError(msg)


def _config_dir_no_ros() -> Path:
    """config/ of the source tree, else share/piezo_ros/config (no rclpy needed)."""
    here = Path(__file__).resolve().parents[2] / "config"
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(PACKAGE)) / "config"
    except Exception:  # noqa: BLE001
        return here


# ---------------------------------------------------------------- the launcher
def _set_pdeathsig() -> None:
    """Child dies with the launcher, even if the launcher is SIGKILLed (Linux)."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001, S110 - best effort, not Linux
        pass


@dataclass
class _Proc:
    spec: NodeSpec
    popen: subprocess.Popen[bytes]
    reader: threading.Thread
    reported: bool = False


def _pump(proc: subprocess.Popen[bytes], label: str, out: Any) -> None:
    assert proc.stdout is not None
    for raw in iter(proc.stdout.readline, b""):
        out.write(f"[{label}] {raw.decode(errors='replace').rstrip()}\n")
        out.flush()


def launch(bringup: Bringup, *, out: Any = None, stop_timeout: float = DEFAULT_STOP_TIMEOUT) -> int:
    """Start every node, wait; SIGINT/SIGTERM stops all.  Exit 0 iff nothing crashed.

    A node that exits on its own is reported with its exit code; a ``required`` node's exit
    stops the whole graph.  The launcher's exit code is 1 if any node crashed (exited non-zero
    before it was asked to stop) or failed to stop cleanly, else 0.
    """
    out = out or sys.stdout
    procs: list[_Proc] = []
    stop = threading.Event()
    stopping_by_signal = False

    def on_signal(signum: int, _frame: Any) -> None:
        nonlocal stopping_by_signal
        stopping_by_signal = True
        stop.set()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    crashed = False
    try:
        for spec in bringup.nodes:
            path = get_executable_path(spec.executable)
            cmd = [path, *spec.ros_args()]
            popen = subprocess.Popen(  # noqa: S603
                cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                start_new_session=True, preexec_fn=_set_pdeathsig,  # noqa: PLW1509
            )
            label = f"{spec.namespace.strip('/') + '/' if spec.namespace else ''}{spec.name}"
            reader = threading.Thread(target=_pump, args=(popen, label, out), daemon=True)
            reader.start()
            procs.append(_Proc(spec, popen, reader))
            out.write(f"[launch] started {label} (pid {popen.pid}): {' '.join(cmd)}\n")
        out.flush()
        while not stop.is_set():
            alive = 0
            for p in procs:
                rc = p.popen.poll()
                if rc is None:
                    alive += 1
                    continue
                if not p.reported:
                    p.reported = True
                    label = p.spec.name
                    if rc != 0:
                        crashed = True
                        out.write(f"[launch] ERROR: {label} (pid {p.popen.pid}) crashed: "
                                  f"{_describe_rc(rc)}\n")
                    else:
                        out.write(f"[launch] {label} (pid {p.popen.pid}) exited cleanly\n")
                    out.flush()
                    if p.spec.required:
                        out.write(f"[launch] {label} is required: stopping the graph\n")
                        stop.set()
            if alive == 0:
                break
            stop.wait(0.05)
    except ConfigError as exc:
        out.write(f"[launch] ERROR: {exc}\n")
        crashed = True
    finally:
        if not _stop_all(procs, out, stop_timeout):
            crashed = True
        for p in procs:
            p.reader.join(timeout=1.0)
        for s, h in old.items():
            signal.signal(s, h)
    if stopping_by_signal:
        out.write("[launch] stopped by signal\n")
    out.flush()
    return 1 if crashed else 0


def _describe_rc(rc: int) -> str:
    if rc < 0:
        try:
            return f"killed by {signal.Signals(-rc).name}"
        except ValueError:
            return f"killed by signal {-rc}"
    return f"exit code {rc}"


def _stop_all(procs: list[_Proc], out: Any, timeout: float) -> bool:
    """SIGINT everything still running, then SIGTERM, then SIGKILL.  True if all stopped cleanly."""
    clean = True
    by_name = [(p.spec.name, p.popen) for p in procs]
    for sig, names in stop_escalating(by_name, timeout, group=False, poll=0.02):
        if sig != signal.SIGKILL:
            out.write(f"[launch] {', '.join(names)} still running after {sig.name}; escalating\n")
            clean = False
    for p in procs:
        rc = p.popen.wait()
        if not p.reported:
            p.reported = True
            if rc != 0:
                # ROS 2 Jazzy nodes exit 0 on SIGINT; anything else is a failure to stop cleanly.
                clean = False
                out.write(f"[launch] ERROR: {p.spec.name} stopped with {_describe_rc(rc)}\n")
    return clean


# ---------------------------------------------------------------- argv front end
def build_parser() -> argparse.ArgumentParser:
    """piezo-ros run | launch | list."""
    parser = argparse.ArgumentParser(
        prog="piezo-ros", description=__doc__.split("\n\n")[0] if __doc__ else None)
    sub = parser.add_subparsers(dest="verb", required=True)
    run = sub.add_parser("run", help="run one node executable (as `ros2 run piezo_ros <node>`)")
    run.add_argument("executable", help="e.g. plant_node, controller_node, reference_node "
                     "(a leading package name piezo_ros is accepted, as in ros2 run)")
    run.add_argument("--prefix", default="", help="command prefix, e.g. 'gdb -ex run --args'")
    run.add_argument("argv", nargs=argparse.REMAINDER, help="passed on, e.g. --ros-args -p mode:=lockstep")
    lau = sub.add_parser("launch", help="start every node of a bringup YAML, each its own process")
    lau.add_argument("bringup", help="bringup YAML (a path, or a name in config/, e.g. bringup_stage.yaml)")
    lau.add_argument("--stop-timeout", type=_positive_float, default=DEFAULT_STOP_TIMEOUT,
                     help=f"grace per stop stage [s] (default {DEFAULT_STOP_TIMEOUT})")
    lau.add_argument("--print", action="store_true", dest="dry_run",
                     help="print the command lines and exit")
    sub.add_parser("list", help="list the package's executables")
    return parser


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return v


def _find_bringup(name: str) -> Path:
    p = Path(name).expanduser()
    if p.is_file():
        return p
    q = _config_dir_no_ros() / name
    if q.is_file():
        return q
    return p  # load_bringup reports it


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of piezo-ros."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.verb == "list":
            for path in get_executable_paths():
                print(os.path.basename(path))
            return 0
        if args.verb == "run":
            exe, rest = args.executable, list(args.argv)
            if exe == PACKAGE and rest and not rest[0].startswith("-"):
                exe, rest = rest[0], rest[1:]     # `piezo-ros run piezo_ros plant_node`, as ros2 run
            path = get_executable_path(exe)
            prefix = args.prefix.split() if args.prefix else []
            if rest[:1] == ["--"]:
                rest = rest[1:]
            return run_executable(path, rest, prefix)
        bringup = load_bringup(_find_bringup(args.bringup))
        if args.dry_run:
            for spec in bringup.nodes:
                print(" ".join([get_executable_path(spec.executable), *spec.ros_args()]))
            return 0
        return launch(bringup, stop_timeout=args.stop_timeout)
    except ConfigError as exc:
        print(f"piezo-ros: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
