"""Property tests (hypothesis) of the bag selector parser, piezo_ros.bag.parse_selector.

* parse_selector agrees with a second implementation (one regular expression for the whole
  grammar ``TOPIC(.FIELD | [INDEX])*``) on arbitrary text: the same texts are accepted, giving
  the same topic and path; everything else is a SelectorError naming the text;
* str() is canonical: parse(str(parse(s))) == parse(s) and surrounding whitespace is ignored;
* resolving against the Jazzy typestore accepts exactly the paths that lead to a number in the
  message definition (walked here independently), and ``Selector.value`` reads that number from
  a message built with random values;
* read_series with random selectors of a random bag gives back the values written.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from piezo_ros.bag import make_typestore, parse_selector, read_series, write_series_bag
from piezo_ros.bag.selector import NUMERIC_TYPES, Selector, SelectorError

SETTINGS = settings(max_examples=200, deadline=None, derandomize=True)
TOKEN = r"[A-Za-z_][A-Za-z0-9_]*"
# the whole grammar in one expression (the parser under test walks it piece by piece)
GRAMMAR = re.compile(rf"(/{TOKEN}(?:/{TOKEN})*)((?:\.{TOKEN})(?:\.{TOKEN}|\[-?[0-9]+\])*)?")
PART = re.compile(rf"\.({TOKEN})|\[(-?[0-9]+)\]")
_TMP = Path(tempfile.mkdtemp(prefix="piezo_prop_sel_"))
TS = make_typestore()


def reference_parse(text: str) -> tuple[str, tuple[str | int, ...]] | None:
    src = text.strip()
    m = GRAMMAR.fullmatch(src)
    if m is None:
        return None
    path: list[str | int] = []
    for name, idx in PART.findall(m.group(2) or ""):
        path.append(name if name else int(idx))
    if any(isinstance(p, int) and abs(p) >= 2**31 for p in path):
        return None
    return m.group(1), tuple(path)


token = st.from_regex(TOKEN, fullmatch=True).filter(lambda s: len(s) <= 12)
topics = st.lists(token, min_size=1, max_size=3).map(lambda xs: "/" + "/".join(xs))
parts = st.lists(st.one_of(token, st.integers(-(2**31) + 1, 2**31 - 1)), max_size=5)


@st.composite
def selectors(draw: Any) -> Selector:
    topic = draw(topics)
    path = draw(parts)
    if path and not isinstance(path[0], str):
        path = [draw(token), *path]
    return Selector(topic, tuple(path))


# texts near the grammar: pieces of valid selectors glued with noise
near = st.lists(
    st.one_of(
        st.sampled_from(
            [
                "/",
                ".",
                "[",
                "]",
                "-",
                "0",
                "12",
                "a",
                "_x",
                " ",
                "/a",
                ".b",
                "[3]",
                "[-1]",
                "..",
                "//",
                "\t",
                "é",
                "[99999999999]",
            ]
        ),
        token,
    ),
    max_size=8,
).map("".join)


@SETTINGS
@given(text=st.one_of(near, st.text(max_size=30), selectors().map(str)))
def test_parser_agrees_with_the_one_regex_grammar(text: str) -> None:
    want = reference_parse(text)
    try:
        got = parse_selector(text)
    except SelectorError as err:
        assert want is None, (text, want, str(err))
        assert str(err).startswith(f"selector {text!r}: "), (text, str(err))
        return
    assert want is not None, (text, got)
    assert (got.topic, got.path) == want


@SETTINGS
@given(sel=selectors(), pad=st.sampled_from(["", " ", "\t", "  \n"]))
def test_str_is_canonical_and_whitespace_is_ignored(sel: Selector, pad: str) -> None:
    text = str(sel)
    assert parse_selector(pad + text + pad) == sel
    assert str(parse_selector(text)) == text


# ---------------------------------------------------------------- against message definitions
MSGTYPES = [
    "sensor_msgs/msg/JointState",
    "geometry_msgs/msg/WrenchStamped",
    "std_msgs/msg/Float64",
    "piezo_msgs/msg/ControllerState",
    "piezo_msgs/msg/ForceEstimate",
    "piezo_msgs/msg/GraspStatus",
    "diagnostic_msgs/msg/DiagnosticArray",
]


def _fields(msgtype: str) -> list[tuple[str, Any]]:
    return list(TS.fielddefs[msgtype][1])


def _numeric_paths(msgtype: str, depth: int = 0) -> list[tuple[tuple[str | int, ...], str]]:
    """(path, leaf kind) of every number reachable in msgtype; sequences indexed [0] and [-1]."""
    out: list[tuple[tuple[str | int, ...], str]] = []
    if depth > 4:
        return out
    for name, (kind, detail) in _fields(msgtype):
        kname = getattr(kind, "name", str(kind))
        if kname == "BASE" and detail[0] in NUMERIC_TYPES:
            out.append(((name,), detail[0]))
        elif kname == "NAME":
            out += [((name, *p), k) for p, k in _numeric_paths(detail, depth + 1)]
        elif kname in ("ARRAY", "SEQUENCE"):
            sub_kind, sub = detail[0]
            sub_name = getattr(sub_kind, "name", str(sub_kind))
            for idx in (0, -1):
                if sub_name == "BASE" and sub[0] in NUMERIC_TYPES:
                    out.append(((name, idx), sub[0]))
                elif sub_name == "NAME":
                    out += [((name, idx, *p), k) for p, k in _numeric_paths(sub, depth + 1)]
    return out


PATHS = {m: _numeric_paths(m) for m in MSGTYPES}


@SETTINGS
@given(msgtype=st.sampled_from(MSGTYPES), data=st.data())
def test_every_numeric_path_of_a_type_resolves(msgtype: str, data: Any) -> None:
    path, _ = data.draw(st.sampled_from(PATHS[msgtype]))
    sel = Selector("/t", path)
    assert sel.resolve(TS, msgtype) == sel


@SETTINGS
@given(msgtype=st.sampled_from(MSGTYPES), extra=token, data=st.data())
def test_a_field_the_type_lacks_is_rejected_naming_it(msgtype: str, extra: str, data: Any) -> None:
    names = {n for n, _ in _fields(msgtype)}
    if extra in names:
        return
    path, _ = data.draw(st.sampled_from(PATHS[msgtype]))
    cut = data.draw(st.integers(0, len(path) - 1))
    bad = (*path[:cut], extra) if cut == 0 or isinstance(path[cut - 1], (str, int)) else path
    sel = Selector("/t", bad) if isinstance(bad[0], str) else Selector("/t", (extra,))
    try:
        sel.resolve(TS, msgtype)
    except SelectorError as err:
        assert extra in str(err) or "not a" in str(err)
    else:
        raise AssertionError(f"{sel} resolved on {msgtype}")


@settings(max_examples=40, deadline=None, derandomize=True)
@given(x=st.floats(-1e3, 1e3), v=st.floats(-1e3, 1e3), f=st.floats(-1.0, 1.0), n=st.integers(1, 3))
def test_selector_value_reads_the_number_from_a_message(
    x: float, v: float, f: float, n: int
) -> None:
    js = TS.types["sensor_msgs/msg/JointState"]
    hdr = TS.types["std_msgs/msg/Header"]
    stamp = TS.types["builtin_interfaces/msg/Time"]
    msg = js(
        header=hdr(stamp=stamp(sec=1, nanosec=2), frame_id="a"),
        name=["j"] * n,
        position=np.full(n, x),
        velocity=np.full(n, v),
        effort=np.array([], dtype=float),
    )
    assert parse_selector(f"/t.position[{n - 1}]").value(msg) == x
    assert parse_selector("/t.velocity[0]").value(msg) == v
    assert parse_selector("/t.position[-1]").value(msg) == x
    assert np.isnan(parse_selector(f"/t.position[{n}]").value(msg))  # past the end: NaN
    assert np.isnan(parse_selector("/t.effort[0]").value(msg))
    ws = TS.types["geometry_msgs/msg/WrenchStamped"]
    wrench = TS.types["geometry_msgs/msg/Wrench"]
    vec = TS.types["geometry_msgs/msg/Vector3"]
    w = ws(
        header=hdr(stamp=stamp(sec=0, nanosec=0), frame_id=""),
        wrench=wrench(force=vec(x=f, y=0.0, z=0.0), torque=vec(x=0.0, y=0.0, z=f)),
    )
    assert parse_selector("/t.wrench.force.x").value(w) == f
    assert parse_selector("/t.wrench.torque.z").value(w) == f


@settings(max_examples=15, deadline=None, derandomize=True)
@given(
    n=st.integers(1, 40),
    seed=st.integers(0, 2**16),
    ns=st.from_regex(r"[a-z][a-z0-9_]{0,6}", fullmatch=True),
)
def test_read_series_returns_what_was_written(n: int, seed: int, ns: str) -> None:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(1e-4, 1e-2, n))
    cols = {
        f"/{ns}/joint_states.position[0]": rng.normal(0, 1e-5, n),
        f"/{ns}/command.data": rng.normal(0, 5, n),
        f"/{ns}/force.wrench.force.x": rng.normal(0, 1e-2, n),
    }
    path = _TMP / f"bag_{seed}_{n}_{ns}"
    counts = write_series_bag(path, t, cols)
    assert all(c == n for c in counts.values())
    # bare topic of a one-number type resolves to its field
    got = read_series(path, [*cols, f"/{ns}/command"])
    for key, values in cols.items():
        s = got[str(parse_selector(key))]
        np.testing.assert_array_equal(s.values, values)
        np.testing.assert_allclose(s.t, t, atol=1e-9)
    np.testing.assert_array_equal(got[f"/{ns}/command"].values, cols[f"/{ns}/command.data"])
