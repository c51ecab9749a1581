"""`make demo`: grasp, hold and release a 300 um copper wire with both schemes of Xu & Tan (2016), ch. 11.

Starts the gripper graph of config/bringup_gripper.yaml (plant, controller, force observer,
supervisor, recorder: one process each), asks the supervisor's ``grasp`` service for a
grasp-hold-release with the position/force switching scheme and then with position control and
force monitoring, stops the graph (the recorder closes the bag), and computes the figures of
Table 11.3 from the bag: position RMSE, force RMSE, overall time, plus the largest command jump
at a phase switch.  Writes demo_output/summary.json and one PNG per scheme.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from piezo_ros._process import stop_escalating
from piezo_ros.errors import PiezoError
from piezo_ros.grasp import GraspMetrics, GraspPhase, grasp_metrics, phase_segments
from piezo_ros.timebase import NS_PER_S

__all__ = ["BOOK_TABLE_11_3", "analyse_bag", "build_parser", "main", "run_demo"]

NS = "gripper"
DEFAULT_OUTPUT = "demo_output"
DEFAULT_BRINGUP = "bringup_gripper.yaml"
SCHEMES = ("switching", "monitoring")
# Table 11.3 (position RMSE [m], force RMSE [N], overall time [s])
BOOK_TABLE_11_3 = {
    "switching": {"position_rmse_m": 0.202e-6, "force_rmse_n": 0.747e-3, "overall_time_s": 5.29},
    "monitoring": {"position_rmse_m": 0.214e-6, "force_rmse_n": 1.135e-3, "overall_time_s": 5.96},
}
SETTLE_TIME = 0.1      # [s] left out of the position window after each phase start (docs/grasp.md)
SHORT = {"hold_time": 0.6, "approach_speed": 1.0e-4}   # --short: 0.6 s hold, 100 um/s ramps


class DemoError(PiezoError, RuntimeError):
    """The demo graph did not start, did not answer, or produced no usable bag."""


# ---------------------------------------------------------------- the graph
def _bringup_path(name: str) -> Path:
    p = Path(name)
    if p.is_file():
        return p
    here = Path(__file__).resolve().parents[1] / "config" / name
    if here.is_file():
        return here
    from piezo_ros.nodes._common import config_dir  # installed share/ (needs the ROS env)

    return config_dir() / name


class Graph:
    """The node processes of a bringup, each its own process group, logs to files.

    ``kill``/``start_node`` let a test inject a crash and a restart (issue 7).
    """

    def __init__(self, bringup: Path, overrides: dict[str, dict[str, Any]], log_dir: Path,
                 echo: bool = False, exclude: tuple[str, ...] = (), namespace: str | None = None) -> None:
        from piezo_ros.cli.piezo_ros import _set_pdeathsig, get_executable_path, load_bringup

        spec = load_bringup(bringup)
        self.specs = {n.name: n for n in spec.nodes if n.executable not in exclude and n.name not in exclude}
        self.log_dir = log_dir
        self.current: dict[str, subprocess.Popen[bytes]] = {}
        self.all: list[tuple[str, subprocess.Popen[bytes], Any]] = []
        self.killed: set[int] = set()
        self._exe = get_executable_path
        self._preexec = _set_pdeathsig          # a node dies with the demo, even on SIGKILL
        self.overrides = overrides
        self.echo = echo
        self.namespace = namespace

    def start(self) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        for name in self.specs:
            self.start_node(name)

    def start_node(self, name: str) -> subprocess.Popen[bytes]:
        spec = self.specs[name]
        extra = self.overrides.get(spec.executable, {})
        params = {**spec.parameters, **extra}
        if self.namespace is not None:         # a private namespace (tests beside other sessions' graphs)
            old = f"/{spec.namespace.strip('/')}/"
            if isinstance(params.get("topics"), list):
                params["topics"] = [t.replace(old, f"/{self.namespace}/", 1) for t in params["topics"]]
            spec = dataclasses.replace(spec, namespace=self.namespace)
        spec = dataclasses.replace(spec, parameters=params)
        cmd = [self._exe(spec.executable), *spec.ros_args()]
        n = sum(1 for m, _, _ in self.all if m == name)
        log = open(self.log_dir / f"{name}{'' if n == 0 else f'.{n}'}.log", "wb")  # noqa: SIM115 - closed in stop()
        popen = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,  # noqa: S603
                                 stdin=subprocess.DEVNULL, start_new_session=True,
                                 preexec_fn=self._preexec)  # noqa: PLW1509
        self.current[name] = popen
        self.all.append((name, popen, log))
        if self.echo:
            print(f"  started {name} (pid {popen.pid})", flush=True)
        return popen

    def kill(self, name: str, sig: signal.Signals = signal.SIGKILL) -> None:
        """Send ``sig`` to a node (fault injection); it no longer counts as crashed."""
        p = self.current[name]
        self.killed.add(p.pid)
        os.killpg(p.pid, sig)
        p.wait(timeout=10)

    def crashed(self) -> list[str]:
        return [f"{name} (exit {p.returncode})" for name, p in self.current.items()
                if p.poll() is not None and p.pid not in self.killed]

    def stop(self, timeout: float = 10.0) -> list[str]:
        """SIGINT every process group, then SIGTERM, then SIGKILL; return what needed escalation."""
        problems = [f"{', '.join(names)} still running after {sig.name}"
                    for sig, names in stop_escalating([(n, p) for n, p, _ in self.all],
                                                      timeout, group=True)]
        for name, p, log in self.all:
            p.wait()
            log.close()
            if p.returncode not in (0, -signal.SIGINT) and p.pid not in self.killed:
                problems.append(f"{name} exited with {p.returncode}")
        return problems


class Driver:
    """An in-process rclpy node: calls the grasp service and follows grasp_status."""

    def __init__(self, namespace: str = NS) -> None:
        import rclpy
        from piezo_msgs.msg import GraspStatus
        from piezo_msgs.srv import Grasp

        from piezo_ros.nodes._common import STATUS_QOS

        self.rclpy = rclpy
        rclpy.init(args=["piezo_ros_demo"])
        self.node = rclpy.create_node("grasp_demo_driver")
        self.ns = namespace
        self.client = self.node.create_client(Grasp, f"/{namespace}/grasp")
        self.Grasp = Grasp
        self.status: Any = None
        self.node.create_subscription(GraspStatus, f"/{namespace}/grasp_status", self._on_status, STATUS_QOS)

    def _on_status(self, msg: Any) -> None:
        self.status = msg

    def spin_until(self, cond: Any, timeout: float, what: str, graph: Graph) -> None:
        deadline = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > deadline:
                msg = f"timed out after {timeout:g} s waiting for {what}"
                raise DemoError(msg)
            dead = graph.crashed()
            if dead:
                msg = f"node(s) exited while waiting for {what}: {', '.join(dead)} (see {graph.log_dir})"
                raise DemoError(msg)
            self.rclpy.spin_once(self.node, timeout_sec=0.05)

    def wired(self, recorder: bool = True) -> bool:
        """Every subscriber of the graph is matched (so the recorder misses nothing)."""
        n, r, NS = self.node, int(recorder), self.ns  # noqa: N806
        return (self.client.service_is_ready()
                and n.count_subscribers(f"/{NS}/joint_states") >= 2 + r
                and n.count_subscribers(f"/{NS}/joint_states_sync") >= 1
                and n.count_subscribers(f"/{NS}/force_estimate") >= 2 + r
                and n.count_subscribers(f"/{NS}/controller_state") >= 1 + r   # supervisor
                and n.count_subscribers(f"/{NS}/reference") >= 1 + r
                and n.count_subscribers(f"/{NS}/grasp_status") >= 2 + r)

    def grasp(self, scheme: str, graph: Graph, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while True:
            req = self.Grasp.Request(action="grasp", scheme=scheme, force_target=0.0, hold_time=-1.0)
            fut = self.client.call_async(req)
            self.spin_until(fut.done, max(1.0, deadline - time.monotonic()), "the grasp service", graph)
            res = fut.result()
            if res.accepted:
                return
            if time.monotonic() > deadline:
                msg = f"grasp ({scheme}) refused: {res.message}"
                raise DemoError(msg)
            time.sleep(0.2)     # e.g. still reconstructing the phase after start

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.try_shutdown()


def run_demo(output: Path, *, short: bool = False, schemes: tuple[str, ...] = SCHEMES,
             bringup: str = DEFAULT_BRINGUP, timeout: float = 180.0, echo: bool = True,
             namespace: str = NS) -> dict[str, Any]:
    """Run the graph, drive the grasps, analyse the bag; return the summary (also written to disk)."""
    output.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%S")
    bag = (output / f"grasp_{stamp}").resolve()
    sup: dict[str, Any] = dict(SHORT) if short else {}
    overrides = {"recorder_node": {"output": str(bag)}, "supervisor_node": sup}
    graph = Graph(_bringup_path(bringup), overrides, output / "logs", echo=echo,
                  namespace=None if namespace == NS else namespace)
    t0 = time.monotonic()
    driver: Driver | None = None
    try:
        graph.start()
        driver = Driver(namespace)
        driver.spin_until(driver.wired, 60.0, "the graph to connect", graph)
        for scheme in schemes:
            t_req = time.monotonic()
            driver.grasp(scheme, graph, 30.0)
            if echo:
                print(f"  {scheme}: grasp requested", flush=True)
            last = {"phase": "", "started": ""}

            def done(scheme: str = scheme, last: dict[str, str] = last) -> bool:
                s = driver.status if driver is not None else None
                if s is None or s.scheme != scheme:
                    return False
                if echo and s.phase != last["phase"]:
                    print(f"    [{s.phase}] {s.event}", flush=True)
                    last["phase"] = s.phase
                if s.phase not in ("idle", "open", "aborted"):
                    last["started"] = "yes"            # a status of this grasp, not a stale rest one
                return bool(last["started"]) and s.phase in ("open", "aborted")

            driver.spin_until(done, timeout, f"the {scheme} grasp to finish", graph)
            if echo:
                print(f"  {scheme}: done in {time.monotonic() - t_req:.1f} s wall", flush=True)
        # let the last samples reach the recorder before stopping it
        end = time.monotonic() + 0.5
        driver.spin_until(lambda: time.monotonic() > end, 5.0, "the tail", graph)
    finally:
        if driver is not None:
            driver.close()
        problems = graph.stop()
    wall = time.monotonic() - t0
    if problems and echo:
        print("  stop: " + "; ".join(problems), flush=True)
    rec = load_record(bag, namespace)
    summary = analyse_bag(bag, schemes, namespace, rec)
    summary["wall_time_s"] = wall
    summary["short"] = short
    summary["stop_problems"] = problems
    (output / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    try:
        plot_runs(bag, output, schemes, namespace, rec)
    except Exception as exc:  # noqa: BLE001 - plots are a convenience; the summary is the result
        print(f"  plots failed: {exc}", file=sys.stderr)
    return summary


# ---------------------------------------------------------------- analysis
@dataclasses.dataclass
class Record:
    """Per-sample arrays of the graph run, aligned on the plant's sample stamps (SI)."""

    t: np.ndarray
    position: np.ndarray
    force: np.ndarray
    command: np.ndarray
    position_target: np.ndarray
    phase: np.ndarray         # phase name in effect for each sample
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

    NS = namespace  # noqa: N806
    topics = [f"/{NS}/{t}" for t in ("joint_states", "force", "reference", "controller_state", "grasp_status")]
    msgs = read_messages(bag, topics)
    cols: dict[str, list[tuple[int, Any]]] = {t: [] for t in topics}
    for m in msgs:
        cols[m.topic].append((m.msg.header.stamp.sec * NS_PER_S + m.msg.header.stamp.nanosec, m.msg))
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
        pos = m.position[0] if len(m.position) else math.nan
        eff = m.effort[0] if len(m.effort) else math.nan
        return math.nan if (math.isfinite(eff) or (len(m.name) and m.name[0] == "hold")) else pos

    target = series("reference", ref_pos)
    st = cols[f"/{NS}/grasp_status"]
    st_ns = np.array([s for s, _ in st], dtype=np.int64)
    idx = np.searchsorted(st_ns, t_ns, side="right") - 1
    phase = np.array(["idle" if i < 0 else st[i][1].phase for i in idx], dtype=object)
    scheme = np.array(["" if i < 0 else st[i][1].scheme for i in idx], dtype=object)
    grip = [m.force_target for _, m in st if math.isfinite(m.force_target)]
    return Record(t=t_ns / NS_PER_S, position=position, force=force, command=command,
                  position_target=target, phase=phase, scheme=scheme,
                  grip_force=float(grip[-1]) if grip else 20e-3)


def _grasp_slices(rec: Record, schemes: tuple[str, ...]) -> dict[str, slice]:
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


def analyse_bag(bag: Path, schemes: tuple[str, ...] = SCHEMES, namespace: str = NS,
                rec: Record | None = None) -> dict[str, Any]:
    """Table 11.3 figures per scheme from the demo bag (windows: piezo_ros.grasp.metrics)."""
    rec = load_record(bag, namespace) if rec is None else rec
    out: dict[str, Any] = {"bag": str(bag), "schemes": {}}
    for scheme, sl in _grasp_slices(rec, schemes).items():
        m: GraspMetrics = grasp_metrics(rec.t[sl], rec.phase[sl], rec.position[sl], rec.position_target[sl],
                                        rec.force[sl], rec.grip_force, rec.command[sl], settle_time=SETTLE_TIME)
        d = m.to_dict()
        d["phases"] = [list(s) for s in phase_segments(rec.t[sl], rec.phase[sl])]
        d["book"] = BOOK_TABLE_11_3.get(scheme, {})
        d["samples"] = int(sl.stop - sl.start)
        d["missing_samples"] = int(np.sum(~np.isfinite(rec.position[sl]) | ~np.isfinite(rec.force[sl])))
        out["schemes"][scheme] = _finite(d)
    return out


def _finite(obj: Any) -> Any:
    """NaN/inf -> None so that summary.json is strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


_PHASE_COLOURS = {"closing": "#cfe2f3", "contact": "#fce5cd", "hold": "#d9ead3", "opening": "#ead1dc"}


def plot_runs(bag: Path, output: Path, schemes: tuple[str, ...], namespace: str = NS,
              rec: Record | None = None) -> list[Path]:
    """Position, force and command against time, phases shaded; one PNG per scheme."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = load_record(bag, namespace) if rec is None else rec
    paths = []
    for scheme, sl in _grasp_slices(rec, schemes).items():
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
                axes[0].text((t0 + t1) / 2, axes[0].get_ylim()[1], name, ha="center", va="bottom", fontsize=8)
        axes[0].legend(loc="upper right", fontsize=8)
        axes[1].legend(loc="upper right", fontsize=8)
        fig.suptitle(f"grasp-hold-release of a 300 um wire: {scheme} scheme (bag {bag.name})")
        fig.tight_layout()
        path = output / f"grasp_{scheme}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def format_summary(summary: dict[str, Any]) -> str:
    """The Table 11.3 comparison in micrometres and millinewtons."""
    def f(v: Any, scale: float, digits: int = 3) -> str:
        return "   -  " if v is None else f"{v * scale:.{digits}f}"

    lines = ["scheme        position RMSE um    force RMSE mN     overall time s   max jump V  max in-phase dV",
             "              demo     book       demo    book      demo    book",]
    for scheme, m in summary["schemes"].items():
        b = m.get("book", {})
        lines.append(
            f"{scheme:12s}  {f(m['position_rmse_m'], 1e6)}    {f(b.get('position_rmse_m'), 1e6)}      "
            f"{f(m['force_rmse_n'], 1e3)}   {f(b.get('force_rmse_n'), 1e3)}     "
            f"{f(m['overall_time_s'], 1, 2)}    {f(b.get('overall_time_s'), 1, 2)}     "
            f"{f(m['max_command_jump_v'], 1, 4)}      {f(m['max_in_phase_step_v'], 1, 4)}")
    return "\n".join(lines)


# ---------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m piezo_ros.demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--output", default=DEFAULT_OUTPUT,
                        help=f"output directory for the bag, summary.json and plots (default {DEFAULT_OUTPUT})")
    parser.add_argument("--short", action="store_true",
                        help=f"short run for tests: hold {SHORT['hold_time']} s, ramps at "
                             f"{SHORT['approach_speed'] * 1e6:g} um/s")
    parser.add_argument("--schemes", default=",".join(SCHEMES),
                        help="comma-separated schemes to run (default switching,monitoring)")
    parser.add_argument("--bringup", default=DEFAULT_BRINGUP, help=f"bringup YAML (default {DEFAULT_BRINGUP})")
    parser.add_argument("--timeout", type=float, default=180.0, help="wall-time limit per grasp [s] (default 180)")
    parser.add_argument("--namespace", default=NS, help=f"namespace of the graph (default {NS})")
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
    print(f"piezo_ros demo: grasp-hold-release of a 300 um copper wire ({', '.join(schemes)})", flush=True)
    try:
        summary = run_demo(out, short=args.short, schemes=schemes, bringup=args.bringup, timeout=args.timeout,
                           namespace=args.namespace.strip("/") or NS)
    except KeyboardInterrupt:
        print("demo: interrupted; graph stopped", file=sys.stderr)
        return 130
    except (PiezoError, OSError) as exc:
        print(f"demo: {exc}", file=sys.stderr)
        return 1
    print()
    print("Table 11.3 (Xu & Tan 2016) beside this run:")
    print(format_summary(summary))
    print(f"\nbag: {summary['bag']}\nsummary: {out / 'summary.json'}\nplots: "
          + ", ".join(str(out / f"grasp_{s}.png") for s in summary["schemes"]))
    print(f"wall time {summary['wall_time_s']:.1f} s")
    missing = [s for s in schemes if s not in summary["schemes"]]
    if missing:
        print(f"demo: no complete grasp in the bag for {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
