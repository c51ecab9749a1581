"""Reference generators against their closed forms."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from piezo_ros.control import make_reference
from piezo_ros.control.references import book_sine
from piezo_ros.errors import ConfigError


def test_book_sine_is_the_ch4_swing():
    """ch. 4: x_d = 10 - 10 cos(2 pi 2 t) um."""
    r = book_sine(20e-6, 2.0)
    t = np.linspace(0, 1, 101)
    np.testing.assert_allclose(r(t), 10e-6 - 10e-6 * np.cos(2 * np.pi * 2 * t), atol=1e-18)
    assert r(0.0) == pytest.approx(0.0, abs=1e-18)
    assert isinstance(r(0.1), float)


def test_sine_offset_phase():
    r = make_reference("sine", amplitude=2.0, frequency=5.0, offset=1.0, phase=0.5)
    assert r(0.01) == pytest.approx(1.0 + 2.0 * math.sin(2 * math.pi * 5 * 0.01 + 0.5))


def test_triangle_corners_and_slope():
    r = make_reference("triangle", amplitude=1.0, frequency=1.0)
    assert r(0.0) == pytest.approx(0.0)
    assert r(0.25) == pytest.approx(1.0)
    assert r(0.5) == pytest.approx(0.0, abs=1e-12)
    assert r(0.75) == pytest.approx(-1.0)
    assert r(0.1) == pytest.approx(0.4)  # slope 4 A f


def test_step_and_ramp():
    s = make_reference("step", amplitude=1e-5, time=1.0, offset=1e-6)
    assert s(0.999) == 1e-6 and s(1.0) == pytest.approx(1.1e-5)
    r = make_reference("ramp", slope=2e-5, start=0.5, stop=1.5)
    np.testing.assert_allclose(r(np.array([0.0, 1.0, 2.0])), [0.0, 1e-5, 2e-5])


def test_multisine_sum():
    r = make_reference(
        "multisine", amplitudes=[1.0, 0.5], frequencies=[1.0, 3.0], phases=[0.0, 1.0]
    )
    t = np.array([0.1, 0.37])
    np.testing.assert_allclose(r(t), np.sin(2 * np.pi * t) + 0.5 * np.sin(6 * np.pi * t + 1.0))


def test_csv_reference_interpolates(tmp_path):
    p = tmp_path / "traj.csv"
    p.write_text("t,x_um\n0,0\n1,10\n2,0\n")
    r = make_reference("csv", path=str(p), column="x_um", time_column="t", scale=1e-6)
    assert r(0.5) == pytest.approx(5e-6)
    assert r(3.0) == pytest.approx(0.0)
    rr = make_reference("csv", path=str(p), column=1, scale=1e-6, repeat=True)
    assert rr(2.5) == pytest.approx(5e-6)


def test_errors_name_the_problem(tmp_path):
    with pytest.raises(ConfigError, match=re.escape("frequency = -1.0, must be > 0")):
        make_reference("sine", amplitude=1.0, frequency=-1.0)
    with pytest.raises(ConfigError, match="reference kind 'saw' unknown"):
        make_reference("saw")
    with pytest.raises(ConfigError, match="not found"):
        make_reference("csv", path=str(tmp_path / "missing.csv"))
    with pytest.raises(ConfigError, match="bad parameters"):
        make_reference("sine", amplitude=1.0, frequency=1.0, colour="red")
