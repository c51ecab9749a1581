"""ADSMGIC (ch. 10): impedance enforced exactly on the model (10.4), observer, adaptive gain."""

from __future__ import annotations

import numpy as np
import pytest

from piezo_ros.control import ControllerModel, make_controller
from piezo_ros.control.adsmgic import ADSMGIC, ADSMGICParams, ForceObserver1042, LinearFreeMotion

T = 0.02
MODEL = ControllerModel.from_transfer_function(
    [112.92], [1.0, 126.8, 5.943e6], T, u_min=-50.0, u_max=50.0, name="ch10"
)


def _ref(n):
    t = np.arange(n) * T
    return 9e-6 * 0.5 * (1 - np.cos(np.pi * np.clip(t / 2.0, 0, 1)))


def _grasp(
    p: ADSMGICParams,
    n: int = 200,
    f_const: float = 4e-3,
    f_ref: float = 5e-3,
    f_rate: float = 0.0,
):
    """Closed loop on the exact backward-Euler model (10.4) with P = 0 and a known force
    F = f_const + f_rate j at sample j (the sensor reads the force of the sample it reads)."""
    c = ADSMGIC(p, T, -50.0, 50.0)
    r = _ref(n)
    xs = [0.0, 0.0, 0.0]  # book x_{k-3}, x_{k-2}, x_{k-1}
    c.reset(0.0, 0.0)
    es, ss = [], []
    for k in range(len(r) - 1):
        c.set_force(f_const + f_rate * (len(xs) - 1))
        c.set_force_reference(f_ref, f_ref)
        o = c.update(r[k], xs[-1], r[k + 1])
        es.append(xs[-1] - r[k])
        ss.append(o.sliding_variable)
        f_new = f_const + f_rate * len(xs)
        xs.append((c.db * o.u - f_new - c.mb * xs[-2] - c.bb * xs[-1]) / c.kb)
    es = np.array(es)
    imp = c.Mb * es[:-2] + c.Bb * es[1:-1] + c.Kb * es[2:] + c.Kfb * (f_const - f_ref)
    return c, es, np.array(ss), imp


def test_equivalent_control_holds_the_sliding_function_constant():
    """(10.23)-(10.25): Delta s = 0 exactly on the model, so (10.21) gives imp = (1-K5) s."""
    c, _, ss, imp = _grasp(ADSMGICParams(ks=0.0, k5=0.43))
    scale = c.Kb * 9e-6
    assert np.max(np.abs(np.diff(ss[3:]))) < 1e-9 * scale
    np.testing.assert_allclose(imp[3:], (1 - 0.43) * ss[5:], atol=1e-9 * scale)


def test_switching_reaches_the_surface_and_the_impedance_then_holds():
    """Theorem 10.1 with the boundary layer (10.32): (10.28) inside the layer is
    s_k = (1 - Kb K_S / (kb delta)) s_{k-1}; delta = 2 Kb K_S / kb halves s every step."""
    c0 = ADSMGIC(ADSMGICParams(), T, -50.0, 50.0)
    p = ADSMGICParams(ks=0.05, delta=2 * c0.Kb * 0.05 / c0.kb, k5=0.43)
    c, es, ss, imp = _grasp(p, n=300)
    scale = c.Kb * 9e-6
    assert np.max(np.abs(ss[-100:])) < 1e-6 * scale
    assert np.max(np.abs(imp[-100:])) < 1e-6 * scale
    # steady state (10.38): K (x - x_r) = K_f (F_r - F)
    assert es[-1] == pytest.approx(p.kf_ratio * (5e-3 - 4e-3), rel=1e-4)


def test_delayed_force_increment_keeps_s_on_a_force_ramp_and_the_held_one_leaves_its_error():
    """(10.25) needs F_k, not measured yet.  Held at F_{k-1}, a force rising by rho per
    sample leaves P~ = (1 - Kf_ k_/K_) rho in (10.28) every step (from (10.22) and
    (10.21)); estimated by its one-step-delayed increment it is exact on a ramp, and the
    equivalent control keeps s constant again (K_S = 0, P = 0)."""
    rho = 2e-5  # N per sample
    held, _, s_held, _ = _grasp(ADSMGICParams(ks=0.0, k5=0.43), f_rate=rho)
    p_tilde = held.estimation_error(s_held, np.zeros(s_held.size))  # fixed K_S = 0
    expect = (1.0 - held.Kfb * held.kb / held.Kb) * rho
    assert 0.5 * rho < expect < rho
    np.testing.assert_allclose(p_tilde[4:], expect, rtol=1e-6)
    delayed, _, s_del, _ = _grasp(
        ADSMGICParams(ks=0.0, k5=0.43, delayed_force_increment=True), f_rate=rho
    )
    scale = delayed.Kb * 9e-6
    assert np.max(np.abs(np.diff(s_del[4:]))) < 1e-9 * scale
    # with switching inside the layer (c = 0.5) the estimate is the same P~
    c0 = ADSMGIC(ADSMGICParams(), T, -50.0, 50.0)
    sw = ADSMGICParams(ks=0.05, delta=c0.Kb * 0.05 / (c0.kb * 0.5), k5=0.43)
    held_sw, _, s_sw, _ = _grasp(sw, f_rate=rho)
    p_sw = held_sw.estimation_error(s_sw, np.full(s_sw.size, sw.ks))
    assert np.max(np.abs(s_sw)) > 1e-3 * sw.delta  # the switching term acts
    np.testing.assert_allclose(p_sw[4:], expect, rtol=1e-6)
    # the held one drifts by (10.28): Delta s = -(K_/k_) P~
    np.testing.assert_allclose(np.diff(s_held[4:]), -held.Kb / held.kb * expect, rtol=1e-6)


def test_force_observer_recovers_a_static_contact_force():
    """x = x1 - F s_p in a static grasp -> (10.42) gives F (G^-1 of a constant is itself)."""
    p = ADSMGICParams()
    wn = 2 * np.pi * p.natural_frequency
    free = LinearFreeMotion(p.gain, wn, p.damping_ratio, T)
    obs = ForceObserver1042(free, p.stiffness, p.gain, wn, p.damping_ratio, T)
    obs.reset(0.5)
    force = 7e-3
    x1 = free.position()
    for _ in range(5):
        f, d = obs.estimate(x1 - force / p.stiffness, 0.0)
        obs.commit(d, 0.5)
    assert x1 == pytest.approx(0.5 * p.gain, rel=1e-9)
    assert f == pytest.approx(force, rel=1e-9)


def test_adaptive_gain_rises_before_the_surface_and_stays_non_negative():
    c = make_controller("adsmgic", MODEL, {"adaptive": True, "ks": 0.0, "gamma": 1e-5})
    assert isinstance(c, ADSMGIC)
    c.reset(0.0, 0.0)
    ks = []
    for _ in range(5):  # s keeps its sign while the error builds: K_S grows
        c.set_force(0.0)
        c.set_force_reference(5e-3, 5e-3)
        c.update(0.0, 0.0, 0.0)
        ks.append(c.ks)
    assert ks[-1] > ks[0] >= 0.0
    assert all(k >= 0.0 for k in ks)


def test_ch10_config_builds_adsmgic_on_the_arm_dynamics_of_10_43():
    from pathlib import Path

    from piezo_ros.control import load_controller_config

    model, gains = load_controller_config(
        Path(__file__).resolve().parents[1] / "config" / "controller_ch10.yaml"
    )
    c = make_controller("adsmgic", model, gains["adsmgic"])
    assert c.params.gain == pytest.approx(112.92 / 5.943e6, rel=1e-9)  # DC 19.0 um/V
    assert c.params.natural_frequency == pytest.approx(np.sqrt(5.943e6) / (2 * np.pi))
    assert c.params.adaptive
    # Table 10.2 case I as the bench runs it: the book's layer, from zero, its rate rule
    from piezo_ros.bench.control_book import CH10_BOOK_DELTA, CH10_CASE_I, ch10_case_i_params

    assert c.params.delta == CH10_BOOK_DELTA and c.params.ks == 0.0
    assert c.params.gamma == pytest.approx(ch10_case_i_params(CH10_CASE_I)[1], rel=1e-3)


def test_default_boundary_layer_has_the_books_unit_free_contraction():
    """(10.28) + (10.32): inside the layer s shrinks by c = K_ K_S / (k_ delta) per step.  The
    book's mass-normalised numbers (K_S = 3800, delta = 1e5, (10.43) with m = 1, (10.11) with
    M = 1, zeta = 1, wn = 1000 pi, T = 0.02 s) fix c; the SI defaults must give the same."""
    wn = 1000.0 * np.pi
    kb_book = 1 / T**2 + 126.8 / T + 5.943e6
    imp_book = 1 / T**2 + 2 * wn / T + wn**2
    c_book = imp_book * 3800.0 / (kb_book * 1e5)
    ctrl = ADSMGIC(ADSMGICParams(), T, -2.0, 5.0)
    assert c_book == pytest.approx(0.065, abs=1e-3)
    assert ctrl.contraction == pytest.approx(c_book, rel=2e-3)


@pytest.mark.parametrize("c", [0.5, 1.5])
def test_contraction_is_the_share_of_s_removed_per_step_inside_the_layer(c: float) -> None:
    """(10.28) with (10.32) on the exact model (P = 0): s_k = (1 - c) s_{k-1} while |s| <=
    delta, so c = 1.5 makes s change sign every step (the chattering of Fig. 10.6h)."""
    c0 = ADSMGIC(ADSMGICParams(), T, -50.0, 50.0)
    ks = 0.05
    p = ADSMGICParams(ks=ks, delta=c0.Kb * ks / (c0.kb * c), k5=0.43)
    ctrl, _, ss, _ = _grasp(p, n=120)
    assert ctrl.contraction == pytest.approx(c, rel=1e-12)
    k = np.arange(ss.size - 1)
    big = np.abs(ss[:-1]) > 1e-6 * np.max(np.abs(ss))  # ratios above rounding
    inside = np.flatnonzero((k >= 3) & (np.abs(ss[:-1]) <= p.delta) & big)  # past the start
    assert inside.size > 8
    np.testing.assert_allclose(ss[inside + 1] / ss[inside], 1.0 - c, rtol=1e-6)


def test_k5_trades_position_error_against_force_error():
    """Fig. 10.8: as K_5 rises from 0.1 to 0.9 the position error falls and the force error
    rises (planned trajectories that no single input meets exactly, Fig. 10.5d)."""
    from piezo_ros.bench.control_book import ch10_run

    runs = [ch10_run({"adaptive": True, "k5": k5}) for k5 in (0.1, 0.5, 0.9)]
    pos = [r["position_relative"] for r in runs]
    force = [r["force_relative"] for r in runs]
    assert pos[0] > pos[1] > pos[2]
    assert force[0] < force[1] < force[2]
    # the book's balance: both near 3.3 % at K_5 = 0.43; here the curves cross inside the sweep
    assert pos[0] > force[0] and pos[2] < force[2]


def test_planned_trajectories_keep_planning_errors_within_the_books_band():
    """Fig. 10.5d: the planned curves differ from the actual open-loop outputs, by at most
    about 2 um and 2 mN; the plan spans the book's ~9 um / ~20 mN grasp (Table 10.2)."""
    from piezo_ros.bench.control_book import ch10_plan

    x_r, f_r, dt, planning = ch10_plan()
    assert dt == pytest.approx(T)
    assert planning["position_rmse_m"] > 0.05e-6 and planning["position_max_m"] < 2e-6
    assert planning["force_rmse_n"] > 0.05e-3 and planning["force_max_n"] < 2e-3
    assert 7e-6 < np.ptp(x_r) < 11e-6
    assert 15e-3 < np.ptp(f_r) < 26e-3
