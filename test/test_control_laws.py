"""The control laws on exact models: closed-form error recursions, limits, NaN hold, switching."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from piezo_ros.control import (
    ControllerKind,
    ControllerModel,
    ControlOutput,
    make_controller,
    sat,
    switch_controller,
)
from piezo_ros.errors import ConfigError

T = 5e-4
MODEL = ControllerModel.from_transfer_function(
    [58.76], [1.0, 183.7, 1.076e7], T, u_min=-2.0, u_max=10.0, name="ch4"
)


def run_arx(ctrl, r, p, alpha, b, y0=0.0, u0=0.0):
    """Exact ARX plant y_{k+1} = sum alpha y + sum b u + p_k; returns y, u, outputs."""
    n, m = len(alpha), len(b)
    ys = [y0] * (n + 1)
    us = [u0] * (m + 1)
    ctrl.reset(y0, u0)
    y_log, u_log, outs = [], [], []
    for k in range(len(r) - 1):
        y = ys[-1]
        out = ctrl.update(r[k], y, r[k + 1])
        us.append(out.u)
        y_next = (
            sum(alpha[i] * ys[-1 - i] for i in range(n))
            + sum(b[j] * us[-1 - j] for j in range(m))
            + p[k]
        )
        ys.append(y_next)
        y_log.append(y)
        u_log.append(out.u)
        outs.append(out)
    return np.array(y_log), np.array(u_log), outs


ALPHA = MODEL.alpha
B = np.asarray(MODEL.arx_b)


def ramp_ref(n, slope=1e-4):
    return 1e-6 + slope * T * np.arange(n)


def test_sat_is_boundary_layer():
    assert sat(0.5, 1.0) == 0.5
    assert sat(-3.0, 1.0) == -1.0
    assert sat(2.0, 1.0) == 1.0
    assert sat(-0.2, 0.0) == -1.0


def test_iodsmc_tracks_exactly_on_exact_model_with_constant_disturbance():
    """s_{k+1} = -K1 p~_k (7.41): p constant -> p~ = 0 -> e = 0 after the start-up samples."""
    n = 400
    r = ramp_ref(n)
    p = np.full(n, 3e-8)
    ctrl = make_controller("iodsmc", MODEL, {"ks": 0.0})
    y, _, _ = run_arx(ctrl, r, p, ALPHA, B)
    e = y - r[:-1]
    assert np.max(np.abs(e[50:])) < 1e-15


def test_dsmc_error_contracts_by_lambda_ratio():
    """Delta s = 0 with a PI surface (6.14): e_{k+1} = lambda_P / lambda_A e_k exactly (ks = 0)."""
    n = 60
    r = np.full(n, 2e-6)
    ctrl = make_controller(
        "dsmc", MODEL, {"lambda_p": 1.0, "lambda_i": 0.25, "ks": 0.0, "model": "arx"}
    )
    y, _, _ = run_arx(ctrl, r, np.zeros(n), ALPHA, B)
    e = y - r[:-1]
    ratio = e[3:20] / e[2:19]
    np.testing.assert_allclose(ratio, 1.0 / 1.25, rtol=1e-9)


def test_dsmpc_without_weight_cancels_a_ramp_disturbance():
    """w = 0 adds the extrapolation 2 p_{k-1} - p_{k-2} (8.58): a ramp in p leaves no error,
    while the plain ch. 8 DSMC (huge w) keeps an error of the order of the ramp step."""
    n = 600
    r = np.full(n, 5e-6)
    p = 1e-9 * np.arange(n)
    dsmpc = make_controller("dsmpc", MODEL, {"weight": 0.0, "horizon": 10})
    y, _, _ = run_arx(dsmpc, r, p, ALPHA, B)
    err_mp = np.max(np.abs(y[300:] - r[300:-1]))
    dsmc = make_controller("dsmpc", MODEL, {"weight": 1e30, "horizon": 10})
    y2, _, _ = run_arx(dsmc, r, p, ALPHA, B)
    err_plain = np.max(np.abs(y2[300:] - r[300:-1]))
    assert err_mp < 1e-15
    assert err_plain > 1e-10


def test_pid_first_samples_by_hand():
    """Zero history: u0 = (Kp + Ki + Kd) e0; u1 = u0 + Kp (e1 - e0) + Ki e1 + Kd (e1 - 2 e0)."""
    ctrl = make_controller("pid", MODEL, {"kp": 1000.0, "ki": 500.0, "kd": 200.0})
    ctrl.reset(0.0, 0.0)
    o0 = ctrl.update(1e-6, 0.0)
    e0 = 1e-6
    assert o0.u == pytest.approx(1700.0 * e0)
    o1 = ctrl.update(1e-6, 0.4e-6)
    e1 = 0.6e-6
    assert o1.u == pytest.approx(1700.0 * e0 + 1000 * (e1 - e0) + 500 * e1 + 200 * (e1 - 2 * e0))
    assert o1.error == pytest.approx(0.4e-6 - 1e-6)


@pytest.mark.parametrize("kind", [k for k in ControllerKind if k is not ControllerKind.FORCE_PID])
def test_nan_reference_holds_last_command_then_resumes(kind):
    ctrl = make_controller(kind, MODEL, None)
    ctrl.reset(1e-6, 0.5)
    u_prev = ctrl.update(1e-6, 1e-6, 1e-6).u
    out = ctrl.update(math.nan, 1e-6, math.nan)
    assert out.holding and out.u == u_prev
    assert "reference" in out.status
    out = ctrl.update(1e-6, math.inf)
    assert out.holding and out.u == u_prev and "measurement" in out.status
    back = ctrl.update(1e-6, 1e-6, 1e-6)
    assert not back.holding
    assert abs(back.u - u_prev) < 0.05


@pytest.mark.parametrize("kind", ["pid", "dsmc", "iodsmc", "mpoidsmc", "mpdtsmc", "dsmpc"])
def test_command_is_limited_and_flagged(kind):
    ctrl = make_controller(kind, MODEL, None)
    ctrl.reset(0.0, 9.9)
    for _ in range(5):
        out = ctrl.update(1e-3, 0.0, 1e-3)  # 1 mm set-point: far beyond the 10 V range
    assert out.u == MODEL.u_max
    assert out.saturated and out.status == "saturated"


def test_switch_between_all_kinds_at_rest_gives_no_jump():
    """At rest (y = r, constant u) every law continues from the last command exactly."""
    kinds = ["pid", "dsmc", "iodsmc", "dsmpc", "mpoidsmc", "mpdtsmc"]
    y = 4e-6
    u_last = 0.8
    for a in kinds:
        for b in kinds:
            old = make_controller(a, MODEL, None)
            old.reset(y, u_last)
            new = switch_controller(old, make_controller(b, MODEL, None), y)
            out = new.update(y, y, y)
            assert out.u == pytest.approx(u_last, abs=1e-9), (a, b)


def test_output_record_fields():
    out = ControlOutput(u=1.0, error=0.0)
    assert out.holding is False and out.saturated is False and out.status == ""


def test_unknown_parameter_is_named():
    with pytest.raises(ConfigError, match=r"unknown key\(s\) lamda_p"):
        make_controller("dsmc", MODEL, {"lamda_p": 1.0})


def test_negative_boundary_layer_rejected():
    with pytest.raises(ConfigError, match=re.escape("eps = -1.0, must be > 0")):
        make_controller("iodsmc", MODEL, {"eps": -1.0})


def test_kind_parse():
    assert ControllerKind.parse("MPOIDSMC") is ControllerKind.MPOIDSMC
    assert ControllerKind.parse("force_pid") is ControllerKind.FORCE_PID
    with pytest.raises(ConfigError, match="unknown controller algorithm 'lqr'"):
        ControllerKind.parse("lqr")


def test_smith_predictor_makes_a_delayed_exact_plant_track_exactly():
    """Plant = ARX with 2 extra samples of input delay; IODSMC on the delay-free model inside
    DelayCompensated tracks a ramp with a constant disturbance to machine precision."""
    model = MODEL.replace(delay_steps=2)
    ctrl = make_controller("iodsmc", model, {"ks": 0.0})
    assert type(ctrl).__name__ == "DelayCompensated"
    n, d = 500, 2
    r = ramp_ref(n)
    ys = [0.0, 0.0, 0.0]
    us = [0.0] * (2 + d + 1)
    ctrl.reset(0.0, 0.0)
    errs = []
    for k in range(n - 1):
        out = ctrl.update(r[k], ys[-1], r[k + 1])
        us.append(out.u)
        y_next = (
            ALPHA[0] * ys[-1] + ALPHA[1] * ys[-2] + B[0] * us[-1 - d] + B[1] * us[-2 - d] + 2e-8
        )
        ys.append(y_next)
        errs.append(ys[-2] - r[k])
        assert out.error == pytest.approx(ys[-2] - r[k], abs=1e-18)
    assert np.max(np.abs(errs[-100:])) < 1e-14  # no d-sample lag: the preview is extrapolated


from hypothesis import given, settings
from hypothesis import strategies as st


@settings(max_examples=25, deadline=None)
@given(
    kind=st.sampled_from(["pid", "dsmc", "iodsmc", "dsmpc", "mpoidsmc", "mpdtsmc"]),
    y=st.floats(-5e-6, 60e-6),
    u_last=st.floats(-2.0, 10.0),
)
def test_at_rest_every_law_keeps_the_last_command(kind, y, u_last):
    """Bumpless start for any operating point: y = r = r_next and a fresh reset -> u = u_last."""
    ctrl = make_controller(kind, MODEL, None)
    ctrl.reset(y, u_last)
    assert ctrl.update(y, y, y).u == pytest.approx(u_last, abs=1e-9)


@settings(max_examples=50, deadline=None)
@given(s=st.floats(-1e3, 1e3), w=st.floats(1e-9, 1e3))
def test_sat_properties(s, w):
    v = sat(s, w)
    assert -1.0 <= v <= 1.0
    assert v == pytest.approx(s / w) if abs(s) <= w else v == math.copysign(1.0, s)


def test_smith_predictor_does_not_extrapolate_a_step():
    """At a set-point jump the preview is not extrapolated (no d x step kick)."""
    from piezo_ros.control.delay import DelayCompensated

    seen = []
    inner = make_controller("pid", MODEL, {"kp": 0.0, "ki": 1.0, "kd": 0.0})
    original = inner.update

    def spy(r, y, r_next=None):
        seen.append((r, r_next))
        return original(r, y, r_next)

    inner.update = spy  # type: ignore[method-assign]
    ctrl = DelayCompensated(inner, MODEL.alpha, MODEL.arx_b, 3)
    ctrl.reset(0.0, 0.0)
    ctrl.update(0.0, 0.0, 1e-6)  # the jump: passed through unchanged
    ctrl.update(1e-6, 0.0, 1e-6)
    assert seen == [(0.0, 1e-6), (1e-6, 1e-6)]
