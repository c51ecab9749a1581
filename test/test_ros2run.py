"""Every executable resolves exactly as `ros2 run piezo_ros <exe>` does, and runs."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO

pytestmark = pytest.mark.ros

import ament_index_python.packages as ament_index


def _setup_py_entry_points() -> dict[str, str]:
    """Names in setup.py's NODES and CLIS (parsed, not imported: setup.py runs setup())."""
    text = (REPO / "setup.py").read_text()
    return dict(re.findall(r'"([\w-]+)":\s*"(piezo_ros\.[\w.]+:main)"', text))


def _ros2run_resolve(package: str, executable: str) -> str:
    """ros2run.api.get_executable_path, written out independently of piezo-ros's copy."""
    prefix = ament_index.get_package_prefix(package)
    base = os.path.join(prefix, "lib", package)
    found = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = [d for d in dirnames if not d.startswith(".")]
        for f in filenames:
            p = os.path.join(dirpath, f)
            if f == executable and os.access(p, os.X_OK):
                found.append(p)
    assert len(found) == 1, found
    return found[0]


def test_every_entry_point_resolves_under_lib_piezo_ros():
    """setup.py's executables are all in <prefix>/lib/piezo_ros and executable."""
    names = _setup_py_entry_points()
    assert {"plant_node", "controller_node", "reference_node", "piezo-ros"} <= set(names)
    prefix = Path(ament_index.get_package_prefix("piezo_ros"))
    for name in names:
        path = Path(_ros2run_resolve("piezo_ros", name))
        assert path.parent == prefix / "lib" / "piezo_ros"


def test_piezo_ros_resolver_matches_ros2run():
    """piezo-ros's get_executable_path gives the same file as ros2run's rule."""
    from piezo_ros.process import executable_path

    for name in _setup_py_entry_points():
        assert executable_path(name) == _ros2run_resolve("piezo_ros", name)


@pytest.mark.parametrize("exe", ["plant_node", "controller_node", "reference_node"])
def test_node_help_lists_its_declared_parameters(exe):
    """`<exe> --help` (through the resolved path) prints every declared parameter and exits 0."""
    import importlib

    path = _ros2run_resolve("piezo_ros", exe)
    proc = subprocess.run(
        [path, "--help", "--ros-args", "-p", "x:=1"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    module = importlib.import_module(f"piezo_ros.nodes.{exe}")
    for spec in module.PARAMS:
        assert re.search(rf"^{re.escape(spec.name)}\s", proc.stdout, re.M), spec.name


@pytest.mark.parametrize(
    ("exe", "arg", "needle"),
    [
        ("plant_node", "mode:=bogus", "mode = 'bogus': must be one of lockstep, free_running"),
        ("plant_node", "plant:=no_such_preset", "preset 'no_such_preset': not found"),
        ("reference_node", "lead_time:=-1.0", "lead_time out of range"),
        ("reference_node", "lead_time:=abc", "expecting type 'DOUBLE'"),
        ("controller_node", "gains.pid.kp:=x", "expecting type 'DOUBLE'"),
        ("controller_node", "gains.dsmc:='{ks: 1}'", "gains.dsmc.lambda_p"),
        ("plant_node", "wait_for_topics:=reference", "a list now"),
    ],
)
def test_cli_run_bad_startup_parameter_is_one_line_exit_1(exe, arg, needle):
    """`piezo-ros run <node> --ros-args -p <bad>`: the node refuses it in one line, exit 1."""
    path = _ros2run_resolve("piezo_ros", "piezo-ros")
    proc = subprocess.run(
        [path, "run", exe, "--ros-args", "-p", arg],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 1
    out = proc.stderr + proc.stdout
    assert needle in out
    assert "Traceback" not in out
    assert len([ln for ln in proc.stderr.splitlines() if "[ERROR]" in ln]) == 1


def test_cli_run_unknown_executable_is_one_line_error():
    """An unknown executable: exit 2, one line naming it, no traceback."""
    proc = subprocess.run(
        [sys.executable, "-m", "piezo_ros.cli.piezo_ros", "run", "nope_node"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
        cwd=REPO,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "'nope_node'" in lines[0]


def test_cli_list_matches_lib_directory():
    """`piezo-ros list` prints exactly the executables of lib/piezo_ros."""
    from piezo_ros.cli.piezo_ros import main

    prefix = Path(ament_index.get_package_prefix("piezo_ros")) / "lib" / "piezo_ros"
    expected = sorted(p.name for p in prefix.iterdir() if os.access(p, os.X_OK) and p.is_file())
    proc = subprocess.run(
        [sys.executable, "-m", "piezo_ros.cli.piezo_ros", "list"],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
        cwd=REPO,
    )
    assert sorted(proc.stdout.split()) == expected
    assert main(["list"]) == 0
