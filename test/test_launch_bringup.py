"""Bringup YAML, `piezo-ros launch` (start, SIGINT stop, crash report) and launch/*.launch.py."""

from __future__ import annotations

import contextlib
import importlib.util
import signal
import sys
import textwrap
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from piezo_ros.bringup import load_bringup
from piezo_ros.cli.piezo_ros import main
from piezo_ros.errors import ConfigError

from conftest import CONFIG, REPO
from nodes_support import Launcher, alive


def _load_launch_module(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem.replace(".", "_"), path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---------------------------------------------------------------- bringup parsing
def test_stage_bringup_resolves_params_files_and_common_parameters():
    """bringup_stage.yaml: three nodes in /stage, files found in config/, common params merged."""
    b = load_bringup(CONFIG / "bringup_stage.yaml")
    assert [n.executable for n in b.nodes] == ["plant_node", "controller_node", "reference_node"]
    assert {n.namespace for n in b.nodes} == {"stage"}
    for n in b.nodes:
        assert n.params_files and all(Path(f).is_file() for f in n.params_files)
        assert n.parameters["plant"] == "ch4_stage"
    assert b.nodes[0].required and not b.nodes[1].required


def test_ros_args_order_files_before_inline_values(tmp_path):
    """Inline parameters come after --params-file, so they override the file (as launch_ros)."""
    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    seed: 1\n")
    bu = tmp_path / "b.yaml"
    bu.write_text(
        textwrap.dedent(f"""
        namespace: ns1
        parameters: {{seed: 2}}
        nodes:
          - executable: plant_node
            name: p1
            params_file: {f}
            parameters: {{seed: 3, plant: "a b"}}
            remappings: {{command: cmd2}}
    """)
    )
    (spec,) = load_bringup(bu).nodes
    args = spec.ros_args()
    assert args[:3] == ["--ros-args", "-r", "__node:=p1"]
    assert args.index("--params-file") < args.index("seed:=3")
    assert "seed:=2" not in args  # the node's own value wins over the common one
    assert "command:=cmd2" in args and "__ns:=/ns1" in args
    assert "plant:=a b" in args


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("nodes: []", r"nodes = \[\], must be a non-empty list"),
        (
            "nodes:\n  - {executable: plant_node, colour: red}",
            r"nodes\[0\]\.colour: unknown key\(s\) colour",
        ),
        ("nodes:\n  - {name: x}", r"nodes\[0\] = .* must be a mapping with key 'executable'"),
        (
            "nodes:\n  - {executable: a, params_file: missing.yaml}",
            r"params_file = 'missing.yaml', no such file",
        ),
        ("nodes:\n  - {executable: a}\n  - {executable: a}", r"duplicate node name"),
        ("nodes: [\n  {executable: a", r"bad\.yaml:\d+: invalid YAML"),
        ("speed: 3\nnodes: [{executable: a}]", r"unknown key\(s\) speed"),
    ],
)
def test_bad_bringup_names_file_key_and_rule(tmp_path, text, match):
    """Every malformed bringup is one ConfigError that names the file and the key."""
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_bringup(p)
    assert str(p) in str(info.value)


def test_cli_launch_bad_file_is_one_line_exit_2(tmp_path, capsys):
    """`piezo-ros launch missing.yaml`: exit 2 and one line on stderr."""
    assert main(["launch", str(tmp_path / "missing.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such bringup file" in err[0]


def test_launch_file_imports_without_launch_and_matches_piezo_ros(monkeypatch):
    """launch/stage.launch.py imports with `launch` absent and yields the same graph."""
    monkeypatch.setitem(sys.modules, "launch", None)  # import launch -> ImportError
    monkeypatch.setitem(sys.modules, "launch_ros", None)
    path = REPO / "launch" / "stage.launch.py"
    module = _load_launch_module(path)
    kws = module.node_kwargs("bringup_stage.yaml")
    ref = load_bringup(CONFIG / "bringup_stage.yaml").nodes
    assert [k["executable"] for k in kws] == [n.executable for n in ref]
    for k, n in zip(kws, ref, strict=False):
        assert k["package"] == "piezo_ros"
        assert k["name"] == n.name and k["namespace"] == n.namespace
        assert k["parameters"] == [*n.params_files, dict(n.parameters)]
    with pytest.raises(ImportError):
        module.generate_launch_description()


def _fake_launch(monkeypatch) -> dict[str, list]:
    """Minimal stand-ins of launch / launch_ros (not on PyPI): record what the file builds."""
    seen: dict[str, list] = {"args": [], "nodes": []}

    class _Action:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    class _Declare(_Action):
        def __init__(self, name, **kwargs):
            super().__init__(name, **kwargs)
            seen["args"].append((name, kwargs["default_value"]))

    class _Node(_Action):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            seen["nodes"].append(kwargs)

    class _Lifecycle(_Node):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            seen.setdefault("lifecycle", []).append(kwargs["name"])

    class _Config:
        def __init__(self, name):
            self.name = name

        def perform(self, context):
            return context[self.name]

    def module(name, **attrs):
        m = type(sys)(name)
        m.__dict__.update(attrs)
        monkeypatch.setitem(sys.modules, name, m)
        return m

    module("launch", LaunchDescription=lambda actions: list(actions))
    module(
        "launch.actions", DeclareLaunchArgument=_Declare, OpaqueFunction=_Action, Shutdown=_Action
    )
    module("launch.substitutions", LaunchConfiguration=_Config)
    module("launch_ros")
    module("launch_ros.actions", Node=_Node, LifecycleNode=_Lifecycle)
    module("launch.events", matches_action=lambda node: ("matches", node))
    module("launch_ros.event_handlers", OnStateTransition=_Action)
    module("launch_ros.events")
    module("launch_ros.events.lifecycle", ChangeState=_Action)
    module(
        "launch.actions",
        **{
            **sys.modules["launch.actions"].__dict__,
            "EmitEvent": _Action,
            "RegisterEventHandler": _Action,
        },
    )
    return seen


@pytest.mark.parametrize(
    ("launch_file", "bringup"),
    [
        ("stage.launch.py", "bringup_stage.yaml"),
        ("gripper.launch.py", "bringup_gripper.yaml"),
    ],
)
def test_launch_arguments_namespace_plant_use_sim_time(monkeypatch, launch_file, bringup):
    """namespace, plant, use_sim_time: declared (default "": the bringup's choice) and applied
    as launch runs the file -- every node moved, every plant replaced, use_sim_time on all
    but the plant (the /clock publisher); everything else as the bringup file says."""
    seen = _fake_launch(monkeypatch)
    description = _load_launch_module(REPO / "launch" / launch_file).generate_launch_description()
    assert dict(seen["args"]) == {
        "bringup": bringup,
        "namespace": "",
        "plant": "",
        "use_sim_time": "",
        "autostart": "",
    }
    (opaque,) = [a for a in description if "function" in a.kwargs]
    context = {
        "bringup": bringup,
        "namespace": "/other_ns",
        "plant": "ch7_stage",
        "use_sim_time": "False",
        "autostart": "",
    }
    opaque.kwargs["function"](context)
    ref = load_bringup(CONFIG / bringup).nodes
    assert [n["name"] for n in seen["nodes"]] == [n.name for n in ref]
    for node, spec in zip(seen["nodes"], ref, strict=True):
        assert node["namespace"] == "other_ns" != spec.namespace
        *files, inline = node["parameters"]
        assert files == list(spec.params_files)
        assert inline["plant"] == "ch7_stage" != spec.parameters["plant"]
        if spec.executable == "plant_node":
            assert inline.get("use_sim_time") == spec.parameters.get("use_sim_time")
        else:
            assert inline["use_sim_time"] is False
        rest = {k: v for k, v in inline.items() if k not in ("plant", "use_sim_time")}
        assert rest == {
            k: v for k, v in spec.parameters.items() if k not in ("plant", "use_sim_time")
        }
        assert node["remappings"] == list(spec.remappings.items())
        assert (node["on_exit"] is not None) == spec.required


def test_launch_arguments_empty_keep_the_bringup(monkeypatch):
    """All three empty: the same node arguments as the bringup file alone."""
    monkeypatch.setitem(sys.modules, "launch", None)
    module = _load_launch_module(REPO / "launch" / "stage.launch.py")
    assert module.node_kwargs("bringup_stage.yaml", "", "", "") == module.node_kwargs()


def test_bad_launch_arguments_are_config_errors(tmp_path, monkeypatch):
    """use_sim_time other than true/false, or a plant for a bringup without one: ConfigError."""
    monkeypatch.setitem(sys.modules, "launch", None)
    module = _load_launch_module(REPO / "launch" / "stage.launch.py")
    with pytest.raises(ConfigError, match=r"use_sim_time.*'maybe'.*must be true or false"):
        module.node_kwargs("bringup_stage.yaml", use_sim_time="maybe")
    bu = tmp_path / "b.yaml"
    bu.write_text("nodes:\n  - {executable: reference_node, parameters: {kind: sine}}\n")
    with pytest.raises(ConfigError, match=r"plant.*the bringup gives no node a plant"):
        module.node_kwargs(str(bu), plant="ch4_stage")


def test_every_launch_file_parses():
    """Each launch/*.launch.py compiles and defines generate_launch_description."""
    files = sorted((REPO / "launch").glob("*.launch.py"))
    assert files
    for f in files:
        module = _load_launch_module(f)
        assert callable(module.generate_launch_description)


# ---------------------------------------------------------------- the launcher, for real
def _bringup(tmp_path: Path, extra: str = "") -> Path:
    p = tmp_path / "bringup.yaml"
    p.write_text(
        textwrap.dedent("""
        namespace: launchtest
        nodes:
          - executable: reference_node
            name: ref_a
            parameters: {time_source: wall, rate: 1000.0, use_sim_time: false}
          - executable: reference_node
            name: ref_b
            parameters: {time_source: wall, rate: 500.0, use_sim_time: false}
    """)
        + extra
    )
    return p


@pytest.mark.ros
def test_launch_starts_every_node_and_sigint_stops_all_with_exit_0(tmp_path):
    """Two nodes start as their own processes; SIGINT to the launcher stops both; exit 0."""
    la = Launcher(_bringup(tmp_path))
    try:
        la.wait_for(r"\[launchtest/ref_a\] .*sine", 45)
        la.wait_for(r"\[launchtest/ref_b\] .*sine", 45)
        pids = la.child_pids()
        assert len(pids) == 2 and all(alive(p) for p in pids)
        assert la.proc.pid not in pids
        la.proc.send_signal(signal.SIGINT)
        assert la.proc.wait(30) == 0, "\n".join(la.lines)
        assert not any(alive(p) for p in pids)
        assert not any("ERROR" in line for line in la.lines), "\n".join(la.lines)
    finally:
        la.close()


@pytest.mark.ros
def test_launch_reports_a_crashed_node_and_keeps_the_others(tmp_path):
    """A node that exits with an error is reported by name and code; the rest keep running."""
    extra = textwrap.indent(
        textwrap.dedent("""
        - executable: reference_node
          name: ref_bad
          parameters: {kind: no_such_kind, use_sim_time: false}
    """),
        "  ",
    )
    la = Launcher(_bringup(tmp_path, extra))
    try:
        la.wait_for(r"\[launch\] ERROR: ref_bad \(pid \d+\) crashed: exit code 1", 45)
        la.wait_for(r"\[launchtest/ref_bad\] .*kind = 'no_such_kind'", 5)
        pids = la.child_pids()
        running = [p for p in pids if alive(p)]
        assert len(running) == 2
        la.proc.send_signal(signal.SIGINT)
        assert la.proc.wait(30) == 1  # a crash happened: non-zero exit
        assert not any(alive(p) for p in pids)
    finally:
        la.close()


# ---------------------------------------------------------------- property-based

_yaml_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=12),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=10), inner, max_size=4)
    ),
    max_leaves=12,
)


_node_entries = st.dictionaries(
    # every key of a node entry (docs/CONTRACTS.md) and one unknown one
    st.sampled_from(
        [
            "executable",
            "name",
            "namespace",
            "params_file",
            "params_files",
            "parameters",
            "remappings",
            "required",
            "colour",
        ]
    ),
    _yaml_values,
    max_size=6,
)
_docs = st.dictionaries(
    st.sampled_from(["nodes", "namespace", "parameters", "x"]), _yaml_values, max_size=4
) | st.fixed_dictionaries(
    {"nodes": st.lists(_node_entries | _yaml_values, max_size=3)},
    optional={"namespace": _yaml_values, "parameters": _yaml_values},
)


@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(doc=_docs)
def test_bringup_loader_only_ever_raises_config_error(tmp_path, doc):
    """Any YAML document: a Bringup or one ConfigError naming the file, never another error."""
    import yaml

    p = tmp_path / "fuzz.yaml"
    p.write_text(yaml.safe_dump(doc))
    try:
        b = load_bringup(p)
    except ConfigError as exc:
        assert str(p) in str(exc)
    else:
        assert b.nodes and all(n.executable for n in b.nodes)


@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(text=st.text(max_size=60))
def test_bringup_loader_survives_arbitrary_text(tmp_path, text):
    """Arbitrary bytes-as-text: a Bringup or a ConfigError."""
    p = tmp_path / "fuzz.yaml"
    p.write_text(text)
    with contextlib.suppress(ConfigError):
        load_bringup(p)


@settings(max_examples=200, deadline=None)
@given(text=st.text(max_size=60))
def test_reference_parser_raises_only_config_error(text):
    """parse_params: a dict or a ConfigError for any string."""
    from piezo_ros.nodes.reference_node import parse_params

    for parse in (parse_params,):
        try:
            out = parse(text)
        except ConfigError:
            continue
        assert isinstance(out, dict)


def test_launch_autostart_false_drives_the_managed_nodes(monkeypatch):
    """autostart:=false: plant and controller become LifecycleNodes with autostart false, and
    the launch configures each (an emitted ChangeState) and activates it once inactive; the
    other nodes stay plain Nodes."""
    import lifecycle_msgs.msg

    seen = _fake_launch(monkeypatch)
    module = _load_launch_module(REPO / "launch" / "stage.launch.py")
    description = module.generate_launch_description()
    (opaque,) = [a for a in description if "function" in a.kwargs]
    context = {
        "bringup": "bringup_stage.yaml",
        "namespace": "",
        "plant": "",
        "use_sim_time": "",
        "autostart": "false",
    }
    actions = opaque.kwargs["function"](context)
    assert seen["lifecycle"] == ["plant_node", "controller_node"]
    for node in seen["nodes"]:
        inline = node["parameters"][-1]
        assert inline.get("autostart") is (False if node["name"] in seen["lifecycle"] else None)
    changes = [a.kwargs["event"].kwargs["transition_id"] for a in actions if "event" in a.kwargs]
    assert changes == [lifecycle_msgs.msg.Transition.TRANSITION_CONFIGURE] * 2
    handlers = [a for a in actions if a.args and hasattr(a.args[0], "kwargs")]
    goals = [h.args[0].kwargs["goal_state"] for h in handlers]
    assert goals == ["inactive", "inactive"]
    # default: no lifecycle handling, the nodes start themselves
    seen["nodes"].clear()
    seen.pop("lifecycle", None)
    opaque.kwargs["function"]({**context, "autostart": ""})
    assert "lifecycle" not in seen and all(
        "autostart" not in n["parameters"][-1] for n in seen["nodes"]
    )
