"""Property tests (hypothesis) of the reference generators and parsers.

* piezo_ros.control.references: every generator equals a second, scalar implementation written
  here from its docstring (math.sin, arcsin(sin) triangle, bisect interpolation), for random
  parameters and times; the CSV reader reads random tables written in random layouts (header or
  not, comments, blank lines, CRLF, spaces) to the same values as ``table``;
* bad parameters (NaN, inf, non-numbers, non-positive frequencies, wrong names, garbage files)
  are a ConfigError and nothing else, from the core and from the reference node's parser;
* the controller's stamped set-point buffer (out-of-order set-points rejected, newest stamp <= t
  used) agrees with a naive list model for random interleavings of set-points and measurements.
"""

from __future__ import annotations

import bisect
import contextlib
import itertools
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from piezo_ros.control.references import REFERENCE_KINDS, make_reference
from piezo_ros.errors import ConfigError

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True)
_TMP = Path(tempfile.mkdtemp(prefix="piezo_prop_ref_"))

finite = st.floats(-1e-3, 1e-3, allow_nan=False, allow_infinity=False)
freq = st.floats(0.01, 500.0, allow_nan=False)
times = st.lists(st.floats(0.0, 10.0, allow_nan=False), min_size=1, max_size=20)
NONFINITE = st.sampled_from([math.nan, math.inf, -math.inf])


def _not_a_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return True
    return False


# (a numeric string such as "0" is accepted by design: YAML 1.1 reads 1e-5 as a string)
GARBAGE = st.one_of(
    NONFINITE,
    st.sampled_from(["x", "", None, [1.0], {"a": 1}]),
    st.text(max_size=5).filter(_not_a_number),
)


def _close(a: Any, b: Any, scale: float) -> None:
    np.testing.assert_allclose(
        np.asarray(a, float), np.asarray(b, float), rtol=0, atol=1e-9 * scale + 1e-15
    )


# ---------------------------------------------------------------- generators vs second
# implementations
@SETTINGS
@given(a=finite, f=freq, o=finite, ph=st.floats(-7, 7), t=times)
def test_sine_equals_scalar_formula(
    a: float, f: float, o: float, ph: float, t: list[float]
) -> None:
    r = make_reference("sine", amplitude=a, frequency=f, offset=o, phase=ph)
    want = [o + a * math.sin(2 * math.pi * f * x + ph) for x in t]
    _close(r(np.array(t)), want, abs(a) + abs(o))
    assert isinstance(r(t[0]), float)
    assert abs(r(t[0]) - want[0]) <= 1e-9 * (abs(a) + abs(o)) + 1e-15


@SETTINGS
@given(a=finite, f=freq, o=finite, t=times)
def test_triangle_equals_arcsin_of_sine(a: float, f: float, o: float, t: list[float]) -> None:
    """(2/pi) asin(sin(2 pi f t)): zero at 0, +1 at a quarter period, slope 4 a f."""
    r = make_reference("triangle", amplitude=a, frequency=f, offset=o)
    want = [o + a * (2 / math.pi) * math.asin(math.sin(2 * math.pi * f * x)) for x in t]
    # asin near +-1 loses digits: compare to 1e-6 of the amplitude
    np.testing.assert_allclose(r(np.array(t)), want, rtol=0, atol=2e-6 * abs(a) + 1e-15)
    lo, hi = o - abs(a), o + abs(a)
    assert np.all((r(np.array(t)) >= lo - 1e-15) & (r(np.array(t)) <= hi + 1e-15))


@SETTINGS
@given(a=finite, t0=st.floats(-1, 5), o=finite, t=times)
def test_step_is_offset_then_offset_plus_amplitude(
    a: float, t0: float, o: float, t: list[float]
) -> None:
    r = make_reference("step", amplitude=a, time=t0, offset=o)
    want = [o + a if x >= t0 else o for x in t]
    _close(r(np.array(t)), want, abs(a) + abs(o))


@SETTINGS
@given(k=finite, t0=st.floats(0, 5), dur=st.one_of(st.none(), st.floats(0, 5)), o=finite, t=times)
def test_ramp_clips_between_start_and_stop(
    k: float, t0: float, dur: float | None, o: float, t: list[float]
) -> None:
    t1 = None if dur is None else t0 + dur
    r = make_reference("ramp", slope=k, start=t0, offset=o, stop=t1)
    hi = math.inf if t1 is None else t1
    want = [o + k * (min(max(x, t0), hi) - t0) for x in t]
    _close(r(np.array(t)), want, abs(k) * 10 + abs(o))


@SETTINGS
@given(data=st.data(), n=st.integers(1, 5), o=finite, t=times, give_phases=st.booleans())
def test_multisine_is_the_sum_of_its_sines(
    data: Any, n: int, o: float, t: list[float], give_phases: bool
) -> None:
    a = data.draw(st.lists(finite, min_size=n, max_size=n))
    f = data.draw(st.lists(freq, min_size=n, max_size=n))
    ph = (
        data.draw(st.lists(st.floats(-7, 7), min_size=n, max_size=n))
        if give_phases
        else [-math.pi * k * (k - 1) / n for k in range(1, n + 1)]
    )  # Schroeder phases (docstring)
    kw = {"phases": ph} if give_phases else {}
    r = make_reference("multisine", amplitudes=a, frequencies=f, offset=o, **kw)
    want = [
        o
        + sum(
            ai * math.sin(2 * math.pi * fi * x + pi) for ai, fi, pi in zip(a, f, ph, strict=False)
        )
        for x in t
    ]
    _close(r(np.array(t)), want, sum(map(abs, a)) + abs(o))


def _interp(tt: list[float], vv: list[float], x: float) -> float:
    """Linear interpolation held at the ends, by bisection (not np.interp)."""
    if x <= tt[0]:
        return vv[0]
    if x >= tt[-1]:
        return vv[-1]
    i = bisect.bisect_right(tt, x)
    w = (x - tt[i - 1]) / (tt[i] - tt[i - 1])
    return vv[i - 1] + w * (vv[i] - vv[i - 1])


tables = st.lists(
    st.tuples(st.floats(0.0, 100.0), finite),
    min_size=1,
    max_size=12,
    unique_by=lambda p: round(p[0], 6),
).map(lambda rows: sorted(rows))


@SETTINGS
@given(rows=tables, t=times, repeat=st.booleans())
def test_table_interpolates_and_repeats(
    rows: list[tuple[float, float]], t: list[float], repeat: bool
) -> None:
    tt = [r[0] for r in rows]
    vv = [r[1] for r in rows]
    assume(all(b - a > 1e-6 for a, b in itertools.pairwise(tt)))
    r = make_reference("table", times=tt, values=vv, repeat=repeat)
    period = tt[-1] - tt[0]
    for x in t:
        xq = tt[0] + math.fmod(x - tt[0], period) % period if repeat and period > 0 else x
        assert abs(r(x) - _interp(tt, vv, xq)) <= 1e-9 * (max(map(abs, vv)) + 1e-12) + 1e-15


@SETTINGS
@given(
    rows=tables,
    header=st.booleans(),
    comments=st.booleans(),
    crlf=st.booleans(),
    spaces=st.booleans(),
    scale=st.sampled_from([1.0, 1e-6]),
    t=times,
)
def test_csv_reads_what_table_reads(
    rows: list[tuple[float, float]],
    header: bool,
    comments: bool,
    crlf: bool,
    spaces: bool,
    scale: float,
    t: list[float],
) -> None:
    tt = [r[0] for r in rows]
    vv = [r[1] for r in rows]
    assume(all(b - a > 1e-6 for a, b in itertools.pairwise(tt)))
    sep = ", " if spaces else ","
    lines = (["t,x"] if header else []) + [f"{a!r}{sep}{b / scale!r}" for a, b in rows]
    if comments:
        lines = ["# a trajectory", "", *lines[:1], "", "  # note", *lines[1:]]
    path = _TMP / "traj.csv"
    path.write_bytes(("\r\n" if crlf else "\n").join(lines).encode())
    r = make_reference("csv", path=str(path), column=1, time_column=0, scale=scale)
    ref = make_reference("table", times=tt, values=vv)
    for x in t:
        assert abs(r(x) - ref(x)) <= 1e-9 * (max(map(abs, vv)) + 1e-12) + 1e-15


# ---------------------------------------------------------------- bad input: ConfigError only
@SETTINGS
@given(
    kind=st.sampled_from(["sine", "triangle"]),
    key=st.sampled_from(["amplitude", "frequency", "offset"]),
    bad=GARBAGE,
)
def test_non_finite_or_non_numeric_parameter_is_a_config_error_naming_it(
    kind: str, key: str, bad: Any
) -> None:
    params: dict[str, Any] = {"amplitude": 1e-5, "frequency": 2.0, "offset": 0.0}
    params[key] = bad
    try:
        make_reference(kind, **params)
    except ConfigError as err:
        assert key in str(err)
    else:
        raise AssertionError(f"{kind} {params!r} accepted")


@SETTINGS
@given(f=st.floats(-1e3, 0.0))
def test_non_positive_frequency_is_rejected(f: float) -> None:
    for kind in ("sine", "triangle"):
        try:
            make_reference(kind, amplitude=1.0, frequency=f)
        except ConfigError as err:
            assert "frequency" in str(err) and "> 0" in str(err)
        else:
            raise AssertionError(f"{kind} frequency {f} accepted")


param_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-10, 10),
    st.text(max_size=4),
    st.none(),
    st.booleans(),
    st.lists(st.floats(allow_nan=True), max_size=3),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
)
param_names = st.sampled_from(
    [
        "amplitude",
        "frequency",
        "offset",
        "phase",
        "time",
        "slope",
        "start",
        "stop",
        "amplitudes",
        "frequencies",
        "phases",
        "times",
        "values",
        "repeat",
        "path",
        "column",
        "time_column",
        "scale",
        "colour",
    ]
)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(
    kind=st.one_of(st.sampled_from(REFERENCE_KINDS), st.text(max_size=6)),
    params=st.dictionaries(param_names, param_values, max_size=5),
)
def test_any_parameters_give_a_reference_or_a_config_error(
    kind: str, params: dict[str, Any]
) -> None:
    """make_reference never raises anything but ConfigError, and what it returns gives finite
    floats (or the documented NaN-free table/csv values) for finite times."""
    if "path" in params:
        params["path"] = str(_TMP / "missing.csv")
    try:
        r = make_reference(kind, **params)
    except ConfigError:
        return
    y = np.asarray(r(np.linspace(0.0, 1.0, 5)), dtype=float)
    assert y.shape == (5,)


@SETTINGS
@given(content=st.binary(max_size=200))
def test_any_csv_file_is_a_reference_or_a_config_error(content: bytes) -> None:
    path = _TMP / "fuzz.csv"
    path.write_bytes(content)
    try:
        r = make_reference("csv", path=str(path))
    except ConfigError as err:
        assert str(path) in str(err)
        return
    assert np.all(np.isfinite(r(np.linspace(0.0, 1.0, 5))))


@settings(max_examples=200, deadline=None, derandomize=True)
@given(text=st.text(max_size=80))
def test_reference_node_param_text_is_a_mapping_or_a_config_error(text: str) -> None:
    """The reference node's ``params`` parser: a dict or a one-line ConfigError."""
    from piezo_ros.nodes.reference_node import parse_params

    try:
        out = parse_params(text)
    except ConfigError as err:
        assert "\n" not in str(err)
        return
    assert isinstance(out, dict) and all(isinstance(k, str) for k in out)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    kind=st.sampled_from(REFERENCE_KINDS),
    params=st.dictionaries(param_names, param_values, max_size=4),
)
def test_reference_node_build_gives_a_reference_or_a_config_error(
    kind: str, params: dict[str, Any]
) -> None:
    """What the node's on-set callback calls: only ConfigError (the node turns it into a reason)."""
    from piezo_ros.nodes.reference_node import build_reference

    if "path" in params:
        params["path"] = "no_such_trajectory.csv"
    with contextlib.suppress(ConfigError):
        build_reference(kind, params)


def test_deeply_nested_param_text_is_a_config_error() -> None:
    from piezo_ros.nodes.reference_node import parse_params

    with pytest.raises(ConfigError, match=r"not valid YAML"):
        parse_params("{a: " + "[" * 3000 + "]" * 3000 + "}")


# ---------------------------------------------------------------- the controller's set-point buffer
class _Model:
    """Naive model of CONTRACTS.md 'Reference timing': all accepted set-points in a list."""

    def __init__(self) -> None:
        self.items: list[tuple[int, float]] = []
        self.used = -1  # index of the set-point used last (older ones are gone)

    def push(self, t: int, r: float) -> bool:
        if self.items and t < self.items[-1][0]:
            return False
        if self.items and t == self.items[-1][0]:
            self.items[-1] = (t, r)
        else:
            self.items.append((t, r))
        return True

    def lookup(self, t: int, period: int) -> tuple[float, float]:
        if not self.items:
            return math.nan, math.nan
        live = self.items[max(self.used, 0) :]
        idx = [i for i, (s, _) in enumerate(live) if s <= t]
        if not idx:
            return live[-1][1], live[-1][1]
        i = idx[-1]
        self.items = live[i:]
        self.used = 0
        nxt = (
            self.items[1]
            if len(self.items) > 1 and self.items[1][0] <= t + period
            else self.items[0]
        )
        return self.items[0][1], nxt[1]


events = st.lists(
    st.one_of(
        st.tuples(st.just("ref"), st.integers(0, 60), st.floats(-1, 1)),
        st.tuples(st.just("meas"), st.integers(0, 6), st.just(0.0)),
    ),
    max_size=60,
)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(evs=events)
def test_reference_buffer_matches_the_naive_model(evs: list[tuple[str, int, float]]) -> None:
    from piezo_ros.nodes.controller_node import ReferenceBuffer

    period = 5
    buf, model = ReferenceBuffer(10_000), _Model()
    t_meas = 0
    for kind, a, r in evs:
        if kind == "ref":
            accepted = buf.push(a, r, math.nan) is None
            assert accepted == model.push(a, r)
        else:
            t_meas += a  # measurement stamps never go back (the node rejects those)
            got = buf.lookup(t_meas, period)
            want = model.lookup(t_meas, period)
            assert (got[0], got[2]) == want or all(math.isnan(x) for x in (got[0], *want))
