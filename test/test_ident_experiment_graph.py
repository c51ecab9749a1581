"""``piezo-ident experiment`` over the real stage graph (composed, lock-step), as a user runs it.

Under MPOIDSMC (the controller of the free-running recording whose H1 fit was 4x off): the
identified DC gain within 5 % and the resonance within 2 % of the preset's linear part, the
book's (4.76), or a refusal that names why; the bag holds command, position and reference.
Ctrl-C while the graph runs leaves no process behind.  (pid, dsmc, iodsmc and the sealed
presets: ``python -m piezo_ros.bench.ident_experiment``, table in docs/ident.md.)
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nodes_support import run_module, session_popen

pytestmark = pytest.mark.ros

# (4.76): 58.76 / (s^2 + 183.7 s + 1.076e7) m per command volt
K_CH4 = 58.76 / 1.076e7
FN_CH4 = math.sqrt(1.076e7) / (2 * math.pi)


def _processes_with(text: str) -> list[int]:
    """Pids whose command line mentions ``text`` (the run's own folder)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (d / "stat").read_text().split()[2]
        except OSError:
            continue
        if text in cmd and state != "Z":
            pids.append(int(d.name))
    return pids


def test_experiment_identifies_the_stage_under_mpoidsmc(tmp_path: Path) -> None:
    from piezo_ros.bag import read_series
    from piezo_ros.control import load_controller_model

    bag, model = tmp_path / "exp_bag", tmp_path / "model.yaml"
    argv = ["piezo_ros.cli.ident", "experiment", "--controller", "mpoidsmc", "--seconds", "4"]
    res = run_module([*argv, "--bag", str(bag), "-o", str(model)], 900.0, "piezo-ident experiment")
    out = res.stdout
    assert _processes_with(str(tmp_path)) == []
    if res.returncode == 1 and "refused:" in out:
        reason = out.split("refused:", 1)[1].strip()
        assert reason.split(":")[0] in ("poor excitation", "closed-loop data"), out
        return
    assert res.returncode == 0, out[-3000:]
    assert "method: closed loop, reference as instrument" in out
    assert "model valid in" in out
    m = load_controller_model(model)
    _, den = m.second_order()
    assert m.dc_gain == pytest.approx(K_CH4, rel=0.05), out
    assert math.sqrt(den[2] / den[0]) / (2 * math.pi) == pytest.approx(FN_CH4, rel=0.02), out
    # the bag: 4.5 s of lock-step samples; the answer to the last sample may come after the
    # plant stopped the graph
    sel = ["/stage/command.data", "/stage/joint_states.position[0]", "/stage/reference.position[0]"]
    s = read_series(bag, sel)
    n = round(4.5 / 5e-4)
    assert s[sel[1]].values.size == n
    assert n - 1 <= s[sel[0]].values.size <= n
    assert s[sel[2]].values.size >= n


def test_ctrl_c_leaves_no_process(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    cmd = [sys.executable, "-m", "piezo_ros.cli.ident", "experiment", "--bag", str(bag)]
    proc = session_popen([*cmd, "--seconds", "600"])
    try:
        log = tmp_path / ".bag.graph" / "logs" / "container.log"
        deadline = time.monotonic() + 120
        while not (log.exists() and "ready:" in log.read_text(errors="replace")):
            assert proc.poll() is None, proc.communicate()[0]
            assert time.monotonic() < deadline, "the graph did not come up"
            time.sleep(0.2)
        assert _processes_with(str(tmp_path / ".bag.graph"))  # the container runs
        proc.send_signal(signal.SIGINT)  # what the terminal sends on Ctrl-C
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, out
    assert "interrupted" in out
    time.sleep(0.5)
    assert _processes_with(str(tmp_path)) == []


def test_a_graph_that_fails_is_named(tmp_path: Path) -> None:
    """A bringup whose reference node cannot start: the container exits, the error says so."""
    from conftest import CONFIG

    text = (CONFIG / "bringup_stage.yaml").read_text()
    assert "parameters: {lead_time: 0.5}" in text
    bad = tmp_path / "bringup_bad.yaml"
    bad.write_text(text.replace("parameters: {lead_time: 0.5}", "parameters: {lead_time: -1.0}"))
    cmd = [sys.executable, "-m", "piezo_ros.cli.ident", "experiment", str(bad)]
    res = subprocess.run(
        [*cmd, "--bag", str(tmp_path / "b"), "--seconds", "1"],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert res.returncode == 1, res.stdout + res.stderr
    assert "piezo-ident: error: the graph" in res.stderr, res.stderr
    assert _processes_with(str(tmp_path)) == []
