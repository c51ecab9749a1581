"""Bringup files: which node processes a graph has, with which parameters (config/bringup_*.yaml).

``piezo-ros launch``, ``ros2 launch piezo_ros stage.launch.py``, ``make demo``, the soak and the
tests all read a graph through :func:`load_bringup`, and start it through
:mod:`piezo_ros.process`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from piezo_ros.config import find_config
from piezo_ros.errors import ConfigError
from piezo_ros.validation import check_keys, config_error, load_yaml_file, require, with_line

__all__ = [
    "TIME_MASTER",
    "Bringup",
    "NodeSpec",
    "find_bringup",
    "load_bringup",
    "with_overrides",
    "yaml_scalar",
]

TIME_MASTER = "plant_node"  # publishes /clock: it never runs on simulated time itself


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

    @property
    def label(self) -> str:
        """``<namespace>/<name>`` as the launcher prints it."""
        ns = self.namespace.strip("/")
        return f"{ns}/{self.name}" if ns else self.name

    def ros_args(self) -> list[str]:
        """The ``--ros-args`` part of the command line (params files before inline values,
        as launch_ros orders them, so inline values win)."""
        args = ["--ros-args", "-r", f"__node:={self.name}"]
        if self.namespace:
            args += ["-r", f"__ns:=/{self.namespace.strip('/')}"]
        for src, dst in self.remappings.items():
            args += ["-r", f"{src}:={dst}"]
        for f in self.params_files:
            args += ["--params-file", f]
        for key, value in self.parameters.items():
            args += ["-p", f"{key}:={yaml_scalar(value)}"]
        return args


@dataclass(frozen=True)
class Bringup:
    """A graph: nodes, each its own process; ``source`` is the file it came from."""

    nodes: tuple[NodeSpec, ...]
    source: str = "<bringup>"


class _RclDumper(yaml.SafeDumper):
    """PyYAML's safe dumper, quoting the strings rcl's YAML 1.1 reads as bools (``y``, ``n``:
    PyYAML writes them bare, so joint names ``[x, y]`` became a string and a bool)."""


def _rcl_str(dumper: yaml.SafeDumper, data: str) -> yaml.ScalarNode:
    style = "'" if data in {"y", "Y", "n", "N"} else None
    return dumper.represent_scalar("tag:yaml.org,2002:str", data, style=style)


_RclDumper.add_representer(str, _rcl_str)


def yaml_scalar(value: Any) -> str:
    """A parameter value as one ``-p key:=value`` text (a value split across lines would be
    another value)."""
    text = yaml.dump(value, Dumper=_RclDumper, default_flow_style=True, width=float("inf"))
    text = text.strip()
    return text.removesuffix("\n...").removesuffix("...").strip()


_NODE_KEYS = (
    "executable",
    "name",
    "namespace",
    "params_file",
    "params_files",
    "parameters",
    "remappings",
    "required",
)
_TOP_KEYS = ("namespace", "parameters", "nodes", "description")


def find_bringup(name: str | os.PathLike[str]) -> Path:
    """A bringup file by path or by its name in config/ (e.g. ``bringup_gripper.yaml``)."""
    return find_config(name, what="bringup file")


def load_bringup(path: str | os.PathLike[str]) -> Bringup:
    """Read a bringup YAML (see config/bringup_stage.yaml); errors name file, line, key, value.

    Params files are found as :func:`piezo_ros.config.find_config` does, beside the bringup
    file before config/.  Top-level ``parameters`` go to every node (before its own);
    ``namespace`` is the default of every node.
    """
    data, lines, src = load_yaml_file(Path(path), "bringup file")
    try:
        return _bringup_from_mapping(data, src, Path(path).parent)
    except ConfigError as err:
        raise with_line(err, lines) from None


def _bringup_from_mapping(data: Any, src: str, base: Path) -> Bringup:
    require(isinstance(data, Mapping), src, "<root>", data, "must be a mapping with key 'nodes'")
    check_keys(data, _TOP_KEYS, src, "")
    nodes = data.get("nodes")
    require(
        isinstance(nodes, list) and bool(nodes), src, "nodes", nodes, "must be a non-empty list"
    )
    default_ns = str(data.get("namespace") or "")
    common = data.get("parameters") or {}
    require(isinstance(common, Mapping), src, "parameters", common, "must be a mapping")
    specs: list[NodeSpec] = []
    names: set[tuple[str, str]] = set()
    for i, entry in enumerate(nodes):
        where = f"nodes[{i}]"
        require(
            isinstance(entry, Mapping) and "executable" in entry,
            src,
            where,
            entry,
            "must be a mapping with key 'executable'",
        )
        check_keys(entry, _NODE_KEYS, src, where)
        exe = entry["executable"]
        require(
            isinstance(exe, str) and bool(exe.strip()) and "/" not in exe,
            src,
            f"{where}.executable",
            exe,
            "must be an executable name of the package",
        )
        name = str(entry.get("name") or exe)
        ns = str(entry.get("namespace", default_ns) or "")
        files = entry.get("params_files", entry.get("params_file", ()))
        if isinstance(files, str):
            files = (files,)
        require(
            isinstance(files, (list, tuple)),
            src,
            f"{where}.params_file",
            files,
            "must be a file name or a list of them",
        )
        resolved = tuple(_params_file(str(f), base, src, f"{where}.params_file") for f in files)
        params = entry.get("parameters") or {}
        remaps = entry.get("remappings") or {}
        require(
            isinstance(params, Mapping), src, f"{where}.parameters", params, "must be a mapping"
        )
        require(
            isinstance(remaps, Mapping), src, f"{where}.remappings", remaps, "must be a mapping"
        )
        require(
            (ns, name) not in names,
            src,
            f"{where}.name",
            name,
            f"duplicate node name in namespace {ns!r}",
        )
        names.add((ns, name))
        specs.append(
            NodeSpec(
                executable=exe,
                name=name,
                namespace=ns,
                params_files=resolved,
                parameters={**common, **params},
                remappings={str(k): str(v) for k, v in remaps.items()},
                required=bool(entry.get("required", False)),
            )
        )
    return Bringup(nodes=tuple(specs), source=src)


def _params_file(name: str, base: Path, src: str, key: str) -> str:
    try:
        return str(find_config(name, beside=base, what="params file").resolve())
    except ConfigError:
        raise config_error(
            src, key, name, "no such file (looked beside the bringup file and in config/)"
        ) from None


def with_overrides(
    bringup: Bringup,
    *,
    namespace: str = "",
    plant: str = "",
    use_sim_time: bool | None = None,
) -> Bringup:
    """The graph with a launch's arguments applied ("" / None keeps the bringup's choice).

    ``namespace`` moves every node; ``plant`` replaces the ``plant`` parameter wherever the
    bringup gives one (a bringup that gives none cannot take it: ConfigError); ``use_sim_time``
    goes to every node but the time master, which publishes ``/clock``.  Topic names written
    out in full in the bringup (e.g. a recorder's topic list) are not rewritten.
    """
    require(
        not plant or any("plant" in n.parameters for n in bringup.nodes),
        bringup.source,
        "parameters.plant",
        plant,
        "cannot be overridden: the bringup gives no node a plant",
    )
    nodes = []
    for spec in bringup.nodes:
        params = dict(spec.parameters)
        if plant and "plant" in params:
            params["plant"] = plant
        if use_sim_time is not None and spec.executable != TIME_MASTER:
            params["use_sim_time"] = use_sim_time
        ns = namespace.strip("/") if namespace else spec.namespace
        nodes.append(replace(spec, namespace=ns, parameters=params))
    return replace(bringup, nodes=tuple(nodes))
