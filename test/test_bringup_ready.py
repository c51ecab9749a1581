"""Every lock-step bringup starts sample 0 only once its nodes with a ``~/ready`` say so.

A node's ``~/ready`` (piezo_ros.nodes.ready) says its endpoints matched; a lock-step plant that
starts before it loses what that node would have heard or sent first.  In the stage bringups
the reference node's /clock reader could still be unmatched when sample 0 came: the trajectory
started hundreds of samples late (test_nodes_xy, on a loaded machine).  Which executables
advertise ``~/ready`` is read from their source, so a node that gains one is checked at once.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from piezo_ros.bringup import load_bringup

from conftest import CONFIG, REPO

NODES = REPO / "piezo_ros" / "nodes"


def _ready_executables() -> set[str]:
    """The node executables whose module calls advertise_ready (so they have ``~/ready``)."""
    return {
        p.stem
        for p in NODES.glob("*_node.py")
        if re.search(r"\badvertise_ready\(", p.read_text(encoding="utf-8"))
    }


def _plant_mode(spec: Any) -> str:
    """The plant's ``mode``: inline, else from its params files, else the default lockstep."""
    if "mode" in spec.parameters:
        return str(spec.parameters["mode"])
    for f in reversed(spec.params_files):
        params = yaml.safe_load(Path(f).read_text(encoding="utf-8")) or {}
        for section in params.values():
            mode = (section or {}).get("ros__parameters", {}).get("mode")
            if mode is not None:
                return str(mode)
    return "lockstep"


def test_the_ready_nodes_are_found():
    """The scan finds the nodes known to advertise ``~/ready`` (it cannot come back empty)."""
    assert {"controller_node", "reference_node", "recorder_node"} <= _ready_executables()


def _plant(path: Path) -> Any:
    return next(n for n in load_bringup(path).nodes if n.executable == "plant_node")


# a free-running plant does not wait for its peers: only the lock-step bringups are checked
LOCKSTEP = [
    p for p in sorted(CONFIG.glob("bringup_*.yaml")) if _plant_mode(_plant(p)) == "lockstep"
]


def test_the_lockstep_bringups_are_found():
    """The filter keeps the shipped lock-step bringups (it cannot come back empty)."""
    names = {p.name for p in LOCKSTEP}
    assert {"bringup_stage.yaml", "bringup_xy_stage.yaml", "bringup_gripper.yaml"} <= names


@pytest.mark.parametrize("path", LOCKSTEP, ids=lambda p: p.name)
def test_a_lockstep_plant_waits_for_every_ready_node_of_its_bringup(path):
    """The lock-step plant's ``wait_for_publishers`` lists ``<name>/ready`` of every node of the
    bringup (same namespace) whose executable advertises ``~/ready``."""
    nodes = load_bringup(path).nodes
    plant = _plant(path)
    ready = _ready_executables()
    waits = set(plant.parameters.get("wait_for_publishers", ()))
    missing = [
        f"{n.name}/ready"
        for n in nodes
        if n.executable in ready
        and n.namespace == plant.namespace
        and f"{n.name}/ready" not in waits
    ]
    assert not missing, f"{path.name}: the plant does not wait for {missing}"
