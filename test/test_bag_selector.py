"""Selectors: parsing, canonical text, resolution against message definitions (+ hypothesis)."""

from __future__ import annotations

import contextlib
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from piezo_ros.bag import Selector, SelectorError, make_typestore, parse_selector
from piezo_ros.bag.selector import numeric_leaves
from piezo_ros.errors import BagError

TS = make_typestore()


@pytest.mark.parametrize(
    ("text", "topic", "path"),
    [
        ("/stage/joint_states.position[0]", "/stage/joint_states", ("position", 0)),
        ("/gripper/force.wrench.force.x", "/gripper/force", ("wrench", "force", "x")),
        ("/stage/command.data", "/stage/command", ("data",)),
        ("/stage/command", "/stage/command", ()),
        ("  /a/b_c.d[2][-1].e  ", "/a/b_c", ("d", 2, -1, "e")),
        ("/clock.clock.sec", "/clock", ("clock", "sec")),
    ],
)
def test_parse_selector_splits_topic_and_path(text: str, topic: str, path: tuple) -> None:
    """Topic up to the first '.', then fields and [indices] in order."""
    sel = parse_selector(text)
    assert sel.topic == topic
    assert sel.path == path
    assert str(sel) == text.strip()


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("stage/command", "absolute topic"),
        ("", "absolute topic"),
        ("/", "absolute topic"),
        ("/stage/", "must not end with '/'|unexpected '/'"),
        ("/a..b", r"unexpected '\.' at position 2"),
        ("/a.b[", r"unexpected '\[' at position 4"),
        ("/a[0]", "expected .FIELD after the topic"),
        ("/a.b[x]", r"unexpected '\['"),
        ("/1a.b", "absolute topic"),
        ("/a.b c", "unexpected ' '"),
        ("/a.b[99999999999]", "too large"),
        ("/a.0b", r"unexpected '\.'"),
    ],
)
def test_parse_selector_rejects_malformed_text_naming_the_position(text: str, pattern: str) -> None:
    """Every malformed selector is a SelectorError (a BagError and ValueError) with a reason."""
    with pytest.raises(SelectorError, match=pattern) as info:
        parse_selector(text)
    assert isinstance(info.value, BagError)
    assert isinstance(info.value, ValueError)


def test_bare_topic_resolves_to_its_only_numeric_field() -> None:
    """std_msgs/Float64 has one numeric field: the topic alone means .data."""
    sel = parse_selector("/stage/command").resolve(TS, "std_msgs/msg/Float64")
    assert sel.path == ("data",)


def test_bare_topic_with_several_numeric_fields_is_rejected() -> None:
    """ControllerState has many numbers: the error lists some of them."""
    with pytest.raises(SelectorError, match=r"has 11 numeric fields \(reference, measurement"):
        parse_selector("/stage/controller_state").resolve(TS, "piezo_msgs/msg/ControllerState")


def test_numeric_leaves_skip_header_and_arrays() -> None:
    """WrenchStamped: six scalars below wrench; the header stamp is not one of them."""
    leaves = numeric_leaves(TS, "geometry_msgs/msg/WrenchStamped")
    assert leaves == [
        ("wrench", "force", "x"), ("wrench", "force", "y"), ("wrench", "force", "z"),
        ("wrench", "torque", "x"), ("wrench", "torque", "y"), ("wrench", "torque", "z"),
    ]  # fmt: skip


@pytest.mark.parametrize(
    ("text", "msgtype", "pattern"),
    [
        ("/s/j.posiion[0]", "sensor_msgs/msg/JointState",
         r"has no field 'posiion' \(fields: header, name, position, velocity, effort\)"),
        ("/s/j.position", "sensor_msgs/msg/JointState", r"an array \(add \[INDEX\]\)"),
        ("/s/j.header", "sensor_msgs/msg/JointState", "a message"),
        ("/s/j.name[0]", "sensor_msgs/msg/JointState", "a string"),
        ("/s/c.data[0]", "std_msgs/msg/Float64", "not an array"),
        ("/s/f.wrench.force.x.y", "geometry_msgs/msg/WrenchStamped", "not a message"),
        ("/s/x.data", "nope_msgs/msg/Nothing", "not known"),
    ],
)  # fmt: skip
def test_resolve_rejects_paths_the_type_does_not_have(
    text: str, msgtype: str, pattern: str
) -> None:
    """Resolution checks the path against the definition, before any message is read."""
    with pytest.raises(SelectorError, match=pattern):
        parse_selector(text).resolve(TS, msgtype)


def test_selector_value_reads_nested_fields_and_nan_past_the_end() -> None:
    """value() walks attributes and indices; an index past a sequence's end is NaN."""
    import numpy as np

    msg = TS.types["sensor_msgs/msg/JointState"](
        header=TS.types["std_msgs/msg/Header"](
            stamp=TS.types["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id=""
        ),
        name=["a", "b"],
        position=np.array([1.5, -2.5]),
        velocity=np.array([]),
        effort=np.array([]),
    )
    assert parse_selector("/j.position[1]").value(msg) == -2.5
    assert parse_selector("/j.position[-2]").value(msg) == 1.5
    assert np.isnan(parse_selector("/j.velocity[0]").value(msg))
    assert parse_selector("/j.header.stamp.nanosec").value(msg) == 2.0


def test_selector_dataclass_validates_its_parts() -> None:
    """Constructing a Selector directly applies the same rules as the parser."""
    with pytest.raises(SelectorError, match="must start with a field name"):
        Selector("/a", (0,))
    with pytest.raises(SelectorError, match="absolute ROS topic"):
        Selector("a", ("x",))
    with pytest.raises(SelectorError, match="field name or an int"):
        Selector("/a", ("x", True))


# ------------------------------------------------------------------ property-based

_token = st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,8}", fullmatch=True)
_topic = st.lists(_token, min_size=1, max_size=4).map(lambda parts: "/" + "/".join(parts))
_part = st.one_of(_token, st.integers(min_value=-(2**31) + 1, max_value=2**31 - 1))


@st.composite
def selectors(draw: st.DrawFn) -> Selector:
    """Valid selectors: a topic, a first field, then fields and indices."""
    topic = draw(_topic)
    first = draw(st.lists(_token, min_size=0, max_size=1))
    rest = draw(st.lists(_part, max_size=5)) if first else []
    return Selector(topic, (*first, *rest))


@settings(max_examples=300, deadline=None)
@given(selectors())
def test_str_and_parse_round_trip(sel: Selector) -> None:
    """parse(str(s)) == s for every valid selector: the text is a faithful name."""
    assert parse_selector(str(sel)) == sel
    assert parse_selector(f"  {sel}\t") == sel


@settings(max_examples=500, deadline=None)
@given(st.text(alphabet=st.sampled_from("/._[]-0123456789abcXYZ \t=:"), max_size=30))
def test_parser_only_ever_raises_selector_error(text: str) -> None:
    """Arbitrary text either parses (and then round-trips) or raises SelectorError, nothing else."""
    try:
        sel = parse_selector(text)
    except SelectorError:
        return
    assert str(sel) == text.strip()
    assert re.fullmatch(r"/[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*", sel.topic)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=40))
def test_parser_survives_any_unicode(text: str) -> None:
    """Any string at all: a Selector or a SelectorError."""
    with contextlib.suppress(SelectorError):
        parse_selector(text)
