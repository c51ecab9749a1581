"""Plant: step loop == simulate for every block and preset; timing, sensor, creep, contact."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from piezo_ros.physics import (
    Amplifier,
    BoucWen,
    Contact,
    Creep,
    DeadZone,
    Delay,
    LinearDynamics,
    Mode,
    ModifiedPI,
    Plant,
    PlantDescription,
    PrandtlIshlinskii,
    Sensor,
    load_preset,
    preset_names,
)

T = 5e-4
DYN = LinearDynamics(num=(5.876,), den=(1.0, 183.7, 1.076e7))  # (4.76) per actuator volt
SENSOR = Sensor(gain=1.01, offset=2e-8, noise_std=3e-9, drift_rate=1e-8, quantisation=1.5e-9)
BASE = PlantDescription(
    name="base",
    sample_time=T,
    amplifier=Amplifier(v_min=-2.0, v_max=10.0, gain=10.0),
    dynamics=DYN,
    sensor=SENSOR,
)
GRIPPER_CONTACT = Contact(object_position=6e-5, stiffness=1e4, tip_stiffness=1e3, damping=0.4)
FORCE_SENSOR = Sensor(offset=2e-6, noise_std=5e-4, quantisation=1e-5)

VARIANTS: dict[str, PlantDescription] = {
    "linear": BASE,
    "dead_zone": dataclasses.replace(BASE, dead_zone=DeadZone(lower=-3.0, upper=5.0)),
    "bouc_wen": dataclasses.replace(BASE, hysteresis=BoucWen(alpha=0.34, beta=0.03, gamma=0.01)),
    "prandtl_ishlinskii": dataclasses.replace(
        BASE, hysteresis=PrandtlIshlinskii((0.0, 10.0, 20.0, 40.0), (0.6, 0.2, 0.1, 0.1))
    ),
    "modified_pi": dataclasses.replace(
        BASE,
        hysteresis=ModifiedPI(
            (0.0, 10.0, 30.0), (0.7, 0.2, 0.1), (0.0, 20.0, 60.0), (1.0, 0.2, -0.1)
        ),
    ),
    "creep": dataclasses.replace(BASE, creep=Creep(gains=(1e-8, 2e-8), time_constants=(0.01, 0.1))),
    "delay": dataclasses.replace(BASE, delay=Delay(time=3 * T)),
    "modes": dataclasses.replace(
        BASE,
        dynamics=LinearDynamics(
            modes=(
                Mode(dc_gain=5e-7, natural_frequency=400.0, damping_ratio=0.05),
                Mode(dc_gain=5e-8, natural_frequency=1500.0, damping_ratio=0.02),
            )
        ),
    ),
    "contact": dataclasses.replace(
        BASE,
        dynamics=LinearDynamics(
            modes=(Mode(dc_gain=1.6e-6, natural_frequency=244.0, damping_ratio=0.3),)
        ),
        contact=GRIPPER_CONTACT,
        force_sensor=FORCE_SENSOR,
        creep=Creep(gains=(1.6e-8,), time_constants=(0.05,)),
    ),
    "contact_first_order": dataclasses.replace(
        BASE,
        dynamics=LinearDynamics(num=(1.6e-6 / 2e-3,), den=(1.0, 1.0 / 2e-3)),
        contact=GRIPPER_CONTACT,
        force_sensor=FORCE_SENSOR,
    ),
}
FIRST_ORDER_TIP = LinearDynamics(num=(1.6413e-6 / 2e-3,), den=(1.0, 1.0 / 2e-3))  # tau = 2 ms


def _command(n: int, rng: np.random.Generator) -> np.ndarray:
    """Sine + steps + noise, reaching past both amplifier limits (-2 .. 10 V)."""
    t = np.arange(n) * T
    u = 4.0 + 7.0 * np.sin(2 * math.pi * 5.0 * t)
    u[n // 3 : n // 2] = 6.5
    return u + rng.normal(0.0, 0.3, n)


def _step_loop(plant: Plant, u: np.ndarray) -> dict[str, np.ndarray]:
    plant.reset()
    outs = [plant.step(float(x)) for x in u]
    return {
        f: np.array([getattr(o, f) for o in outs])
        for f in (
            "position",
            "force",
            "position_true",
            "force_true",
            "velocity",
            "u_applied",
            "saturated",
            "t",
        )
    }


def _assert_same(loop: dict[str, np.ndarray], sim, rel: float = 1e-12) -> None:
    scale = float(np.max(np.abs(sim.position_true))) or 1.0
    np.testing.assert_allclose(loop["position_true"], sim.position_true, rtol=0, atol=rel * scale)
    np.testing.assert_allclose(
        loop["position"], sim.position, rtol=0, atol=rel * float(np.max(np.abs(sim.position)))
    )
    fscale = float(np.max(np.abs(sim.force_true))) or 1.0
    np.testing.assert_allclose(loop["force_true"], sim.force_true, rtol=0, atol=rel * fscale)
    np.testing.assert_allclose(loop["force"], sim.force, rtol=0, atol=rel * fscale, equal_nan=True)
    vscale = float(np.max(np.abs(sim.velocity))) or 1.0
    np.testing.assert_allclose(loop["velocity"], sim.velocity, rtol=0, atol=1e-10 * vscale)
    np.testing.assert_array_equal(loop["u_applied"], sim.u_applied)
    np.testing.assert_array_equal(loop["saturated"], sim.saturated)
    np.testing.assert_allclose(loop["t"], sim.t, rtol=1e-15)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_step_loop_equals_simulate_for_every_block(variant: str, rng: np.random.Generator) -> None:
    """Same seed -> same samples (noise included) from step() and simulate(), to 1e-12."""
    plant = Plant(VARIANTS[variant], seed=7)
    u = _command(3000, rng)
    sim = plant.simulate(u)
    assert np.any(sim.saturated)
    if variant == "contact":
        assert np.any(sim.force_true > 0) and np.any(sim.force_true == 0)
    _assert_same(_step_loop(plant, u), sim)


@pytest.mark.parametrize("name", preset_names())
def test_step_loop_equals_simulate_for_every_preset(name: str, rng: np.random.Generator) -> None:
    """Every shipped preset: step() loop == simulate() (same seed) to 1e-12."""
    plant = Plant(load_preset(name), seed=3)
    amp = plant.desc.amplifier
    n = 2500
    t = np.arange(n)
    u = amp.v_min + (amp.v_max - amp.v_min) * (0.5 + 0.6 * np.sin(2 * math.pi * t / 700))
    u = u + rng.normal(0, 0.02 * (amp.v_max - amp.v_min), n)
    _assert_same(_step_loop(plant, u), plant.simulate(u))


def test_sample_k_is_measured_before_command_k_acts() -> None:
    """y_k depends on u_0..u_{k-1} only: changing u_k changes samples k+1.. but not k."""
    plant = Plant(VARIANTS["bouc_wen"])
    u = np.linspace(0, 5, 50)
    u2 = u.copy()
    u2[30] += 1.0
    a, b = plant.simulate(u).position_true, plant.simulate(u2).position_true
    np.testing.assert_array_equal(a[:31], b[:31])
    assert abs(a[31] - b[31]) > 0
    assert a[0] == 0.0


def test_peek_returns_the_next_sample_without_advancing() -> None:
    """peek() == the sample the next step() returns (noise included); t advances only in step."""
    plant = Plant(VARIANTS["contact"], seed=11)
    plant.step(3.0)
    first = plant.peek()
    again = plant.peek()
    assert plant.k == 1 and plant.t == pytest.approx(T)
    out = plant.step(4.0)
    assert (first.position, first.force, first.t) == (out.position, out.force, out.t)
    assert again == first
    assert out.u_applied == 4.0 and first.u_applied == 3.0


def test_simulate_is_pure_and_reset_restarts_the_noise(rng: np.random.Generator) -> None:
    """simulate() between steps leaves the step state alone; reset() replays the same stream."""
    plant = Plant(VARIANTS["creep"], seed=5)
    u = _command(200, rng)
    ref = [plant.step(x).position for x in u]
    plant.reset()
    got = [plant.step(x).position for x in u[:100]]
    plant.simulate(u[::-1].copy(), seed=99)
    got += [plant.step(x).position for x in u[100:]]
    assert got == ref
    plant.reset(seed=6)
    assert [plant.step(x).position for x in u[:5]] != ref[:5]


def test_saturation_clamps_and_flags() -> None:
    """Commands beyond [v_min, v_max] act as the limit and set saturated."""
    plant = Plant(BASE)
    res = plant.simulate(np.array([-5.0, 0.0, 12.0, 10.0, 9.0]))
    np.testing.assert_array_equal(res.u_applied, [-2.0, 0.0, 10.0, 10.0, 9.0])
    np.testing.assert_array_equal(res.saturated, [True, False, True, False, False])
    clipped = plant.simulate(res.u_applied)
    np.testing.assert_array_equal(clipped.position_true, res.position_true)


def test_delay_shifts_the_response_by_whole_samples(rng: np.random.Generator) -> None:
    """delay = 3 T: the true position is the undelayed one shifted by 3 samples."""
    u = _command(500, rng)
    a = Plant(BASE).simulate(u).position_true
    b = Plant(VARIANTS["delay"]).simulate(u).position_true
    np.testing.assert_array_equal(b[:3], 0.0)
    np.testing.assert_allclose(b[3:], a[:-3], rtol=0, atol=1e-20)


def test_delay_must_be_whole_samples() -> None:
    """A delay that is not a multiple of the sample time is a ConfigError."""
    from piezo_ros.errors import ConfigError

    with pytest.raises(ConfigError, match=r"delay\.time = 0\.0007, must be a whole number"):
        dataclasses.replace(BASE, delay=Delay(time=7e-4))


def test_dead_zone_band_gives_no_motion() -> None:
    """Actuator voltages inside [lower, upper] produce exactly zero displacement."""
    plant = Plant(VARIANTS["dead_zone"])  # band -3..5 V actuator = -0.3..0.5 V command
    res = plant.simulate(np.full(200, 0.45))
    np.testing.assert_array_equal(res.position_true, 0.0)
    res = plant.simulate(np.full(4000, 1.0))  # 10 V actuator -> 5 V beyond the band
    assert res.position_true[-1] == pytest.approx(5.0 * 5.876 / 1.076e7, rel=1e-9)


def test_sensor_gain_offset_drift_and_quantisation_follow_the_formula() -> None:
    """Noise-free reading == q * round((gain x + offset + drift t) / q)."""
    desc = dataclasses.replace(BASE, sensor=dataclasses.replace(SENSOR, noise_std=0.0))
    res = Plant(desc).simulate(np.linspace(0, 8, 1000))
    q = SENSOR.quantisation
    expect = q * np.rint((1.01 * res.position_true + 2e-8 + 1e-8 * res.t) / q)
    np.testing.assert_array_equal(res.position, expect)
    assert np.allclose(res.position / q, np.rint(res.position / q), atol=1e-6)


def test_sensor_noise_has_the_configured_std() -> None:
    """Position and force noise: std within 3 % of the preset (ch. 11: 3 sigma 0.345 um, 1.501
    mN)."""
    desc = load_preset("ch11_gripper")
    res = Plant(desc, seed=1).simulate(np.zeros(40000))
    assert np.std(res.position - res.position_true) == pytest.approx(0.345e-6 / 3, rel=0.03)
    assert np.std(res.force - res.force_true) == pytest.approx(1.501e-3 / 3, rel=0.03)
    assert np.mean(res.position - res.position_true) == pytest.approx(-0.016e-6, abs=3e-9)


def test_non_finite_command_is_rejected() -> None:
    """step(nan) and simulate with inf raise ValueError and leave the state unchanged."""
    plant = Plant(BASE)
    with pytest.raises(ValueError, match="command must be finite"):
        plant.step(math.nan)
    assert plant.k == 0
    with pytest.raises(ValueError, match=r"u\[1\] = inf"):
        plant.simulate(np.array([0.0, math.inf]))


def test_creep_matches_its_closed_form() -> None:
    """Step response of the creep part == sum g_i (1 - exp(-t_k / tau_i)) per actuator volt."""
    creep = Creep(gains=(1e-8, 2e-8), time_constants=(0.01, 0.1))
    u = np.full(2000, 0.5)  # 5 V at the actuator from t = 0
    with_creep = Plant(dataclasses.replace(BASE, creep=creep)).simulate(u).position_true
    without = Plant(BASE).simulate(u).position_true
    t = np.arange(2000) * T
    closed = 5.0 * sum(
        g * (1 - np.exp(-t / tau))
        for g, tau in zip(creep.gains, creep.time_constants, strict=False)
    )
    np.testing.assert_allclose(with_creep - without, closed, rtol=0, atol=1e-12 * closed.max())
    np.testing.assert_allclose(creep.step_response(t) * 5.0, closed, rtol=1e-13, atol=1e-25)


MODE_TIP = LinearDynamics(
    modes=(Mode(dc_gain=1.6413e-6, natural_frequency=244.0, damping_ratio=0.3),)
)


def _contact_plant(creep: Creep | None = None, tip: LinearDynamics = MODE_TIP) -> PlantDescription:
    return PlantDescription(
        name="contact",
        sample_time=T,
        amplifier=Amplifier(v_min=-2.0, v_max=10.0, gain=10.0),
        dynamics=tip,
        sensor=Sensor(),
        force_sensor=Sensor(),
        contact=GRIPPER_CONTACT,
        creep=creep,
    )


def test_contact_force_is_zero_out_of_contact() -> None:
    """Free tip short of the object: zero force and the same motion as without an object."""
    desc = _contact_plant()
    u = np.minimum(np.arange(4000) / 400.0, 3.0)  # slow ramp to 3 V -> 49.2 um < 60 um
    res = Plant(desc).simulate(u)
    free = Plant(dataclasses.replace(desc, contact=None)).simulate(u)
    np.testing.assert_array_equal(res.force_true, 0.0)
    np.testing.assert_allclose(res.position_true, free.position_true, rtol=0, atol=1e-18)


@pytest.mark.parametrize("tip", [MODE_TIP, FIRST_ORDER_TIP], ids=["mode", "first_order"])
def test_contact_force_at_steady_state_is_stiffness_times_penetration(tip: LinearDynamics) -> None:
    """5 V: x = x_c + (x_free - x_c) k_tip / (k_tip + k_c) and F = k_c (x - x_c)."""
    desc = _contact_plant(creep=Creep(gains=(1.6e-8,), time_constants=(0.02,)), tip=tip)
    u = np.full(8000, 5.0)
    res = Plant(desc).simulate(u)
    x_free = 5.0 * 10.0 * (1.6413e-6 + 1.6e-8)
    ct = GRIPPER_CONTACT
    x_ss = ct.object_position + (x_free - ct.object_position) * ct.tip_stiffness / (
        ct.tip_stiffness + ct.stiffness
    )
    assert res.position_true[-1] == pytest.approx(x_ss, rel=1e-9)
    assert res.force_true[-1] == pytest.approx(ct.stiffness * (x_ss - ct.object_position), rel=1e-8)
    # the same as two springs in series acting on the free-motion overlap (~21 mN, f_grip-like)
    k_series = ct.stiffness * ct.tip_stiffness / (ct.stiffness + ct.tip_stiffness)
    assert res.force_true[-1] == pytest.approx(k_series * (x_free - ct.object_position), rel=1e-8)


@pytest.mark.parametrize("tip", [MODE_TIP, FIRST_ORDER_TIP], ids=["mode", "first_order"])
def test_contact_force_includes_damping_while_moving(tip: LinearDynamics) -> None:
    """In contact: F_k = k_c (x_k - x_c) + c v_k exactly (no creep: v is the tip velocity)."""
    desc = _contact_plant(tip=tip)
    t = np.arange(6000) * T
    u = 4.0 + 1.5 * np.sin(2 * math.pi * 3.0 * t)
    res = Plant(desc).simulate(u)
    ct = GRIPPER_CONTACT
    touching = res.force_true > 0
    assert 0.2 < touching.mean() < 0.9
    expect = ct.stiffness * (res.position_true - ct.object_position) + ct.damping * res.velocity
    np.testing.assert_allclose(res.force_true[touching], expect[touching], rtol=1e-12, atol=1e-15)
    assert np.max(np.abs(ct.damping * res.velocity[touching])) > 1e-5  # damping really acts


def test_copied_and_pickled_plants_continue_identically(rng: np.random.Generator) -> None:
    """deepcopy (used by grasp.closed_loop) and pickle keep state, noise stream and contact."""
    import copy
    import pickle

    plant = Plant(VARIANTS["contact"], seed=2)
    u = _command(300, rng)
    for x in u[:150]:
        plant.step(x)
    twins = [copy.deepcopy(plant), pickle.loads(pickle.dumps(plant))]  # own object
    ref = [plant.step(x) for x in u[150:]]
    for twin in twins:
        assert [twin.step(x) for x in u[150:]] == ref


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_every_block_round_trips_through_yaml(variant: str, tmp_path) -> None:
    """save_plant / load_plant and plant_to_mapping / plant_from_mapping are exact inverses."""
    from piezo_ros.physics import load_plant, plant_from_mapping, plant_to_mapping, save_plant

    desc = VARIANTS[variant]
    assert plant_from_mapping(plant_to_mapping(desc)) == desc
    save_plant(desc, tmp_path / "p.yaml")
    assert load_plant(tmp_path / "p.yaml") == desc
