"""The switched contact block and the settling drift, against independent references.

The contact block is checked against the physics core's own contact model (``physics.Plant``,
its own discretisation) run 64x finer than the block; the drift against its closed form.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from piezo_ros.bench.diagnose_independent import FAMILIES, make_independent_case
from piezo_ros.diagnose.candidates import Evidence, SensorDriftSettling
from piezo_ros.diagnose.contact import ContactDynamics
from piezo_ros.diagnose.model import ChainModel, DiscreteLinear
from piezo_ros.physics import (
    Amplifier,
    Contact,
    LinearDynamics,
    Mode,
    Plant,
    PlantDescription,
    Sensor,
)

T = 1 / 2000


def _gripper(f0: float, k: float, k_tip: float, d: float) -> PlantDescription:
    return PlantDescription(
        name="g",
        sample_time=T,
        amplifier=Amplifier(v_min=-2.0, v_max=10.0, gain=10.0),
        dynamics=LinearDynamics(modes=(Mode(1.6e-6, f0, 0.3),)),
        sensor=Sensor(),
        force_sensor=Sensor(),
        contact=Contact(object_position=55e-6, stiffness=k, tip_stiffness=k_tip, damping=d),
    )


def _force_fine(desc: PlantDescription, u: np.ndarray, sub: int) -> np.ndarray:
    fine = replace(desc, sample_time=T / sub)
    return Plant(fine).simulate(np.repeat(u, sub)).force_true[::sub]


@pytest.mark.parametrize(
    ("f0", "k", "k_tip", "d"),
    [(250.0, 6e3, 1.2e3, 0.3), (300.0, 1.9e4, 0.8e3, 0.1)],  # contact mode 0.6 / 1.5 kHz
)
def test_contact_block_matches_the_physics_core_run_finer(
    f0: float, k: float, k_tip: float, d: float
) -> None:
    """From rest, in and out of contact many times: the block at the record's rate follows the
    physics core run 64x finer to 0.2 % of the peak force RMS (worst sample 5 %: a bounce in
    and out within one sample), also with the contact mode above the Nyquist rate, where the
    core at the record's rate is far off."""
    desc = _gripper(f0, k, k_tip, d)
    n = 4000
    t = np.arange(n) * T
    ramp = np.clip(t / 0.1, 0.0, 1.0)
    u = ramp * np.clip(
        4 + 3.5 * np.sin(2 * np.pi * 1.7 * t) + 0.4 * np.sin(2 * np.pi * 41 * t), 0, 8
    )
    ref = _force_fine(desc, u, 64)
    m = desc.dynamics.modes[0]
    block = ContactDynamics(f0, m.damping_ratio, k * m.dc_gain, k * 55e-6, k / k_tip, d / k, T)
    got = block.simulate(desc.amplifier.gain * u)
    peak = float(np.max(ref))
    assert peak > 0.02  # the tip pressed
    assert np.sum(ref > 0) > 0.2 * n and np.sum(ref == 0) > 0.2 * n  # in and out of contact
    assert np.max(np.abs(got - ref)) < 0.05 * peak
    assert np.sqrt(np.mean((got - ref) ** 2)) < 2e-3 * peak
    phys = block.to_physics(m.dc_gain)
    assert phys["stiffness"] == pytest.approx(k) and phys["tip_stiffness"] == pytest.approx(k_tip)
    assert phys["object_position"] == pytest.approx(55e-6) and phys["damping"] == pytest.approx(d)


def test_stiffness_ratio_is_the_physics_stiffness_change() -> None:
    """k -> 1.4 k in the block gives the physics core's force with the stiffer object."""
    desc = _gripper(280.0, 8e3, 1.0e3, 0.2)
    n = 3000
    t = np.arange(n) * T
    u = np.clip(t / 0.1, 0.0, 1.0) * (4.0 + 3.0 * np.sin(2 * np.pi * 2.3 * t))
    ct = desc.contact
    assert ct is not None
    stiffer = replace(desc, contact=replace(ct, stiffness=1.4 * ct.stiffness))
    ref = _force_fine(stiffer, u, 64)
    m = desc.dynamics.modes[0]
    k = ct.stiffness
    block = ContactDynamics(280.0, 0.3, k * m.dc_gain, k * 55e-6, k / 1e3, 0.2 / k, T)
    got = block.with_stiffness_ratio(1.4).simulate(10.0 * u)
    assert np.sqrt(np.mean((got - ref) ** 2)) < 2e-3 * float(np.max(ref))


def test_gripper_cases_do_not_depend_on_the_plant_step() -> None:
    """The generator's gripper force is converged: a tuning gripper case is finite and its
    noise-free force moves by less than 0.2x the lowest force noise (RMS) when the plant runs
    twice as fine (the core at the record's rate alternates contact regimes and diverges when the
    contact mode is above its Nyquist rate)."""
    from piezo_ros.bench import diagnose_independent as di

    family = "gripper_none"
    case = make_independent_case(list(FAMILIES).index(family), family)
    assert np.all(np.isfinite(case.sim.y)) and np.all(np.isfinite(case.real.y))
    rng = np.random.default_rng(3)
    desc = di._gripper(rng, T)
    sub = di._contact_substeps(desc, T)
    k = np.arange(3000)
    u = 8.0 * np.clip(k * T / 0.1, 0, 1) * (0.5 + 0.5 * np.sin(k * 0.01))
    a = di._simulate(di._Spec(replace(desc, sample_time=T / sub), sub=sub, output="force"), u)
    b = di._simulate(
        di._Spec(replace(desc, sample_time=T / (2 * sub)), sub=2 * sub, output="force"), u
    )
    assert np.max(a) > 0.01
    assert np.sqrt(np.mean((a - b) ** 2)) < 0.2 * 0.3e-3


def test_settling_drift_is_its_closed_form() -> None:
    """The settling-drift block adds a (1 - exp(-t / tau)) to the model output, whatever the
    command."""
    lin = DiscreteLinear(np.array([[0.0, 0.5]]), np.array([1.0, -0.5]), 1e-3)
    model = ChainModel(lin)
    cand = SensorDriftSettling()
    ev = Evidence(1e-3, 2.0, -1.0, 1.0, -1e-6, 1e-6, 1)
    u = np.sin(np.arange(2000) * 0.01)
    y0 = model.simulate(u)
    y1 = cand.apply(model, np.array([3e-8, 0.4])).simulate(u)
    t = np.arange(2000) * 1e-3
    np.testing.assert_allclose(y1 - y0, 3e-8 * (1 - np.exp(-t / 0.4)), rtol=1e-7, atol=1e-18)
    assert cand.report(model, np.array([3e-8, 0.4]), ev)["rate"] == pytest.approx(3e-8 / 0.4)
    assert cand.param_units(replace(ev, unit="N"))["rate"] == "N/s"
