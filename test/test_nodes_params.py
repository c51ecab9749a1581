"""Node plumbing without DDS: parameter specs, config files vs declared defaults, buffers."""

from __future__ import annotations

import math

import pytest
import yaml

from piezo_ros.errors import ConfigError
from piezo_ros.nodes.controller_node import PARAMS as CONTROLLER_PARAMS
from piezo_ros.nodes.controller_node import ReferenceBuffer
from piezo_ros.nodes.params import ParamSpec, param_table
from piezo_ros.nodes.plant_node import PARAMS as PLANT_PARAMS
from piezo_ros.nodes.reference_node import PARAMS as REFERENCE_PARAMS

from conftest import CONFIG

FILES = {
    "plant_params.yaml": PLANT_PARAMS,
    "controller_params.yaml": CONTROLLER_PARAMS,
    "reference_params.yaml": REFERENCE_PARAMS,
}


def _flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


@pytest.mark.parametrize("fname", sorted(FILES))
def test_config_file_holds_valid_choices(fname):
    """A params file holds a bringup's choices only: declared names with valid values."""
    data = yaml.safe_load((CONFIG / fname).read_text())
    values = _flatten(data["/**"]["ros__parameters"])
    values.pop("use_sim_time", None)
    specs = {s.name: s for s in FILES[fname]}
    assert set(values) <= set(specs)
    for name, value in values.items():
        assert specs[name].validate(value) is None, name


@pytest.mark.parametrize(
    ("value", "reason"),
    [
        (0.05, "must be >= 0.1"),
        (11.0, "must be <= 10"),
        (math.nan, "must be finite"),
        (math.inf, "must be finite"),
        ("1", "must be of type double"),
        (True, "must be of type double"),
    ],
)
def test_float_spec_rejects_with_a_reason(value, reason):
    """Range, finiteness and type each give their own reason naming the parameter."""
    spec = ParamSpec("gap", 1.0, "a gap", "m", lo=0.1, hi=10.0)
    got = spec.validate(value)
    assert got is not None and got.startswith("gap = ") and reason in got


def test_int_and_choice_specs():
    """Ints accept ints only; choices accept their members only; a good value gives None."""
    n = ParamSpec("n", 3, "count", lo=1, hi=5)
    assert n.validate(4) is None
    assert "must be of type int" in n.validate(4.0)
    assert "must be <= 5" in n.validate(6)
    c = ParamSpec("mode", "a", "mode", choices=("a", "b"))
    assert c.validate("b") is None and "must be one of a, b" in c.validate("c")
    assert ParamSpec("x", 1.0, "x", lo=0.0).validate(2) is None  # int for a double is fine


def test_descriptor_carries_unit_and_range():
    """The ParameterDescriptor has the unit in its text and the declared FloatingPointRange."""
    d = ParamSpec("lockstep_timeout", 0.5, "wait", "s", lo=1e-4, hi=60.0).descriptor()
    assert d.description.endswith("[s]")
    (r,) = d.floating_point_range
    assert (r.from_value, r.to_value) == (1e-4, 60.0)
    i = ParamSpec("n", 2, "n", lo=1, hi=9).descriptor()
    assert (i.integer_range[0].from_value, i.integer_range[0].to_value) == (1, 9)


def test_invalid_default_is_a_config_error():
    """A spec whose default breaks its own rule cannot be built."""
    with pytest.raises(ConfigError, match=r"default 5\.0 invalid"):
        ParamSpec("x", 5.0, "x", hi=1.0)


def test_param_table_lists_every_parameter():
    """The --help table has one row per parameter, with its unit."""
    table = param_table(PLANT_PARAMS).splitlines()
    assert len(table) == len(PLANT_PARAMS) + 1
    assert any(line.startswith("lockstep_timeout") and " s " in line for line in table)


def test_reference_buffer_picks_newest_not_after_t():
    """For t: the newest stamp <= t; older entries dropped; future-only -> newest received."""
    b = ReferenceBuffer(100)
    for k in range(5):  # stamps 0, 10, 20, 30, 40 ns
        assert b.push(k * 10, float(k), math.nan) is None
    r, f, r_next = b.lookup(25, 10)
    assert (r, r_next) == (2.0, 3.0) and math.isnan(f)  # 20 <= 25; 30 within one period
    assert len(b) == 3  # 0 and 10 dropped
    assert b.lookup(40, 10)[0] == 4.0
    assert "older than the newest" in b.push(5, 9.0, math.nan)
    c = ReferenceBuffer(10)
    c.push(100, 7.0, 1.5)
    assert c.lookup(50, 10) == (7.0, 1.5, 7.0)  # everything in the future: newest received
    assert all(math.isnan(v) for v in ReferenceBuffer(3).lookup(0, 1))


def test_reference_buffer_next_setpoint_within_one_period():
    """r_next is the following set-point only if it lies within one period, else r again."""
    b = ReferenceBuffer(10)
    b.push(0, 1.0, math.nan)
    b.push(30, 2.0, math.nan)
    assert b.lookup(0, 10)[2] == 1.0
    b.push(40, 3.0, math.nan)
    assert b.lookup(30, 10)[2] == 3.0
    b.push(40, 4.0, math.nan)  # same stamp again: replaces
    assert b.lookup(40, 10)[0] == 4.0


def test_controller_algorithms_are_the_controller_kinds():
    """Every ControllerKind is a choice of `algorithm` or `force_algorithm`, with its gains."""
    from piezo_ros.control import ControllerKind

    specs = {s.name: s for s in CONTROLLER_PARAMS}
    choices = set(specs["algorithm"].choices) | set(specs["force_algorithm"].choices)
    assert choices == {k.value for k in ControllerKind}
    assert all(any(n.startswith(f"gains.{k.value}.") for n in specs) for k in ControllerKind)


def test_gain_parameters_are_the_core_dataclass_fields():
    """gains.<kind>.<field> for every field of every core dataclass, default = the field's."""
    import dataclasses

    from piezo_ros.control import ControllerKind
    from piezo_ros.control.factory import FORCE_PID_BOOK, PARAMS_CLASSES

    specs = {s.name: s for s in CONTROLLER_PARAMS}
    gains = {n for n in specs if n.startswith("gains.")}
    want = set()
    for kind in ControllerKind:
        for f in dataclasses.fields(PARAMS_CLASSES[kind]):
            name = f"gains.{kind.value}.{f.name}"
            want.add(name)
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            if kind is ControllerKind.FORCE_PID:
                default = FORCE_PID_BOOK[f.name]
            got = specs[name].default
            assert got == (tuple(default) if isinstance(default, tuple) else default), name
            assert type(got) is type(default), name
    assert gains == want
    # a tuple field is a double array with its own descriptor type, not a string
    from rcl_interfaces.msg import ParameterType

    poles = specs["gains.mpdtsmc.observer_poles"]
    assert poles.descriptor().type == ParameterType.PARAMETER_DOUBLE_ARRAY
    assert poles.validate([-0.1, 0.2]) is None
    assert "must be >= -1" in poles.validate([-2.0, 0.0])
    assert "not a number" in poles.validate(["a"])
    assert "one of" in specs["gains.dsmc.reaching"].validate("fast")
    ks = specs["gains.dsmc.ks"].descriptor()
    assert ks.floating_point_range[0].from_value == 0.0 and "[m]" in ks.description


def test_string_array_spec():
    """A STRING_ARRAY parameter: lists of strings only (a comma string is refused)."""
    spec = {s.name: s for s in PLANT_PARAMS}["wait_for_topics"]
    from rcl_interfaces.msg import ParameterType

    assert spec.descriptor().type == ParameterType.PARAMETER_STRING_ARRAY
    assert spec.validate(["reference", "force"]) is None
    assert "must be a list" in spec.validate("reference,force")
    assert "not a string" in spec.validate(["a", 1])
    assert spec.typed_default().type_.name == "STRING_ARRAY"


@pytest.mark.parametrize(
    ("names", "needle"),
    [
        ({"gains.dsmc"}, "gains.dsmc.lambda_p"),
        ({"gains"}, "gains.dsmc.lambda_p"),
        ({"force_gains"}, "gains.force_pid.kp"),
        ({"gains.dsmc.lamda_p"}, "gains.dsmc has lambda_p, lambda_i"),
        ({"gains.nope.kp"}, "algorithms are pid"),
    ],
)
def test_old_gain_strings_are_named(names, needle):
    """A parameter in the old YAML-string form, or a misspelt gain, names the new keys."""
    from piezo_ros.nodes.gains import old_gain_keys_reason

    reason = old_gain_keys_reason(names, [s.name for s in CONTROLLER_PARAMS])
    assert reason is not None and needle in reason
    declared = [s.name for s in CONTROLLER_PARAMS]
    assert old_gain_keys_reason({"gains.dsmc.lambda_p", "plant"}, declared) is None
