"""Layering: the pure cores never import rclpy; packaging declares what the code imports."""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from conftest import REPO, run_code

CORES = ["physics", "control", "ident", "grasp", "bag", "diagnose", "hardware"]
ROS_LAYERS = {"nodes", "cli", "bench"}


def _imported_modules(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


# ROS packages a core module must never import (rclpy, message packages)
ROS_MODULES = {
    "rclpy",
    "std_msgs",
    "sensor_msgs",
    "geometry_msgs",
    "rosgraph_msgs",
    "piezo_msgs",
    "builtin_interfaces",
    "diagnostic_msgs",
    "rcl_interfaces",
}


@pytest.mark.parametrize("core", CORES)
def test_core_sources_never_import_rclpy(core: str) -> None:
    """No module below nodes/ and cli/ names rclpy or a ROS message package."""
    offenders = {
        str(p.relative_to(REPO)): sorted(_imported_modules(p) & ROS_MODULES)
        for p in (REPO / "piezo_ros" / core).rglob("*.py")
        if _imported_modules(p) & ROS_MODULES
    }
    assert offenders == {}


def test_cores_import_with_rclpy_blocked() -> None:
    """Importing every core subpackage works in a process where `import rclpy` fails."""
    code = (
        "import sys; sys.modules['rclpy'] = None\n"
        + "".join(f"import piezo_ros.{c}\n" for c in CORES)
        + "print('ok')"
    )
    out = run_code(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("ok")


def test_package_xml_declares_every_ros_import() -> None:
    """Each ROS package imported anywhere in piezo_ros is an exec_depend of package.xml."""
    declared = {e.text for e in ET.parse(REPO / "package.xml").getroot().iter("exec_depend")}
    ros_pkgs = {*ROS_MODULES, "ament_index_python"}
    used: set[str] = set()
    for p in (REPO / "piezo_ros").rglob("*.py"):
        used |= _imported_modules(p) & ros_pkgs
    assert used - declared == set()


def test_every_console_script_module_exists() -> None:
    """setup.py's entry points name modules with a main()."""
    sys.path.insert(0, str(REPO))
    text = (REPO / "setup.py").read_text(encoding="utf-8")
    tree = ast.parse(text)
    targets = [
        n.value
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and ":main" in n.value
    ]
    assert len(targets) >= 10
    for target in targets:
        module = target.split(":")[0]
        path = REPO / (module.replace(".", "/") + ".py")
        assert path.is_file(), f"{target}: {path} missing"
        assert "def main(" in path.read_text(encoding="utf-8"), f"{target}: no main()"
