"""The README's full-install commands, run as written in a fresh colcon workspace.

The repository is put where the README puts it (``ws/src/piezo_ros``: the tracked files, as a
clone has them), the environment is the venv's alone (as tools/venv_env.sh makes it; never
this checkout's own install/), and the README's ``colcon build`` line runs verbatim.  Both
packages must be found, built and importable from the workspace's install/.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO

README = REPO / "README.md"
PACKAGES = {"piezo_ros": ".", "piezo_msgs": "msg_defs"}


def _full_install_block() -> list[str]:
    """The command lines of the README's full-install code block."""
    text = README.read_text()
    head = text.index("**In a ROS 2 Jazzy workspace**")
    block = re.search(r"```bash\n(.*?)```", text[head:], re.S)
    assert block, "no code block after the full-install heading"
    return [line.split("  #")[0].strip() for line in block.group(1).splitlines() if line.strip()]


def _command(lines: list[str], start: str) -> list[str]:
    (line,) = [ln for ln in lines if ln.startswith(start)]
    return shlex.split(line)


def _option_paths(argv: list[str], option: str) -> list[str]:
    """The values after ``option`` up to the next option."""
    i = argv.index(option) + 1
    out = []
    while i < len(argv) and not argv[i].startswith("-"):
        out.append(argv[i])
        i += 1
    return out


def _tracked_files() -> list[str]:
    if (REPO / ".git").exists() and shutil.which("git"):
        out = subprocess.run(
            ["git", "-C", str(REPO), "ls-files", "-z"], capture_output=True, check=True
        ).stdout
        return [f for f in out.decode().split("\0") if f]
    skip = {".venv", "build", "install", "log", ".git", "bench_output"}
    return [
        str(p.relative_to(REPO))
        for p in REPO.rglob("*")
        if p.is_file() and not (set(p.relative_to(REPO).parts) & skip)
    ]


def _venv_env() -> dict[str, str]:
    """The environment of tools/venv_env.sh, with nothing of this checkout's install/."""
    venv = Path(sys.prefix)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "COLCON_PREFIX_PATH")}
    install = str(REPO / "install")
    for key in ("PATH", "LD_LIBRARY_PATH"):
        parts = [p for p in env.get(key, "").split(os.pathsep) if p and install not in p]
        env[key] = os.pathsep.join(parts)
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env['PATH']}"
    env["VIRTUAL_ENV"] = str(venv)
    env["AMENT_PREFIX_PATH"] = str(venv)
    env["CMAKE_PREFIX_PATH"] = str(venv)
    return env


def _run(argv: list[str], ws: Path, env: dict[str, str], timeout: float = 120.0):
    return subprocess.run(
        argv, cwd=ws, env=env, capture_output=True, text=True, timeout=timeout, check=False
    )


def test_readme_names_both_packages_for_colcon_and_rosdep():
    """colcon and rosdep get the same explicit paths, one per package.xml of the repository."""
    lines = _full_install_block()
    clone = _command(lines, "mkdir -p ~/ws/src")
    assert clone[-1] == "piezo_ros" and "clone" in clone
    build = _command(lines, "colcon build")
    rosdep = _command(lines, "rosdep install")
    paths = _option_paths(build, "--base-paths")
    assert sorted(paths) == sorted(_option_paths(rosdep, "--from-paths"))
    assert "--ignore-src" in rosdep
    expected = sorted(str(Path("src/piezo_ros") / sub) for sub in PACKAGES.values())
    assert sorted(str(Path(p)) for p in paths) == expected
    for sub in PACKAGES.values():
        assert (REPO / sub / "package.xml").is_file()
    assert "source install/setup.bash" in lines


def test_package_manifests_parse_and_declare_what_the_code_imports():
    """Both package.xml are valid format 3 (catkin_pkg, which colcon and rosdep use);
    piezo_ros depends on piezo_msgs and on rclpy >= 7.1.4 (the EventsExecutor)."""
    from catkin_pkg.package import parse_package

    pkgs = {name: parse_package(str(REPO / sub / "package.xml")) for name, sub in PACKAGES.items()}
    for name, pkg in pkgs.items():
        assert pkg.name == name and pkg.package_format == 3
        pkg.validate()
        assert {u.type for u in pkg.urls} >= {"repository", "bugtracker"}
        assert pkg.licenses == ["Apache-2.0"]
    deps = {d.name: d for d in pkgs["piezo_ros"].exec_depends}
    assert "piezo_msgs" in deps
    assert deps["rclpy"].version_gte == "7.1.4"
    assert pkgs["piezo_ros"].version == pkgs["piezo_msgs"].version
    # the lower bounds of the pip-only install, the same for rosdep users
    pip_bounds = dict(
        re.findall(r"^([A-Za-z][\w.-]*)>=([\d.]+)", (REPO / "requirements.txt").read_text(), re.M)
    )
    rosdep_of = {
        "numpy": "python3-numpy",
        "scipy": "python3-scipy",
        "PyYAML": "python3-yaml",
        "matplotlib": "python3-matplotlib",
    }
    assert set(pip_bounds) == set(rosdep_of)
    for pip_name, key in rosdep_of.items():
        assert deps[key].version_gte == pip_bounds[pip_name], key
    assert (REPO / "LICENSE").read_text().count("Apache License") >= 1
    for sub in PACKAGES.values():
        changelog = (REPO / sub / "CHANGELOG.rst").read_text()
        assert re.search(
            rf"^{re.escape(pkgs['piezo_ros'].version)} \(\d{{4}}-\d\d-\d\d\)$", changelog, re.M
        )


@pytest.mark.slow
def test_workspace_build_as_the_readme_writes_it(tmp_path):
    """Clone layout, the README's colcon line verbatim: both packages listed, built, imported."""
    if shutil.which("colcon", path=str(Path(sys.prefix) / "bin")) is None:
        pytest.skip("colcon is not in the venv (make setup installs it)")
    ws = tmp_path / "ws"
    src = ws / "src" / "piezo_ros"
    for rel in _tracked_files():
        dst = src / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / rel, dst)
    env = _venv_env()
    lines = _full_install_block()
    build = _command(lines, "colcon build")

    paths = _option_paths(build, "--base-paths")
    listed = _run(["colcon", "list", "--names-only", "--base-paths", *paths], ws, env)
    assert listed.returncode == 0, listed.stderr
    assert sorted(listed.stdout.split()) == sorted(PACKAGES), listed.stdout + listed.stderr
    # Plain discovery from the workspace root finds only one: why the README names both.
    plain = _run(["colcon", "list", "--names-only"], ws, env)
    assert plain.stdout.split() == ["piezo_ros"], plain.stdout

    built = _run(build, ws, env, timeout=900)
    assert built.returncode == 0, built.stdout[-4000:] + built.stderr[-4000:]

    probe = (
        "import piezo_msgs.msg, piezo_ros, ament_index_python as a;"
        "from piezo_msgs.msg import Command;"
        "print(Command.__name__);"
        "print(piezo_msgs.msg.__file__); print(piezo_ros.__file__);"
        "print(a.get_package_prefix('piezo_ros')); print(a.get_package_prefix('piezo_msgs'))"
    )
    script = f"source install/setup.bash && {shlex.quote(sys.executable)} -c {shlex.quote(probe)}"
    ran = _run(["bash", "-c", script], ws, env)
    assert ran.returncode == 0, ran.stderr
    out = ran.stdout.split("\n")
    for where in out[1:5]:
        assert where.startswith(str(ws / "install")), ran.stdout
    assert (ws / "install" / "piezo_ros" / "lib" / "piezo_ros" / "plant_node").is_file()
    share = ws / "install" / "piezo_ros" / "share" / "piezo_ros"
    assert (share / "LICENSE").read_text() == (REPO / "LICENSE").read_text()
    assert (share / "CHANGELOG.rst").is_file()
