"""ControllerModel: YAML round trip, validation messages, from_plant on the physics presets."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from piezo_ros.control import (
    ControllerModel,
    load_controller_config,
    load_controller_model,
    model_from_mapping,
    model_to_mapping,
    save_controller_model,
)
from piezo_ros.errors import ConfigError
from piezo_ros.physics import dc_gain, linear_model, load_preset

from conftest import CONFIG


def book_model() -> ControllerModel:
    return ControllerModel.from_transfer_function(
        [58.76], [1.0, 183.7, 1.076e7], 5e-4, u_min=-2.0, u_max=10.0, name="ch4"
    )


def test_arx_is_the_zoh_of_the_continuous_model():
    m = book_model()
    numd, dend, _ = signal.cont2discrete(([58.76], [1.0, 183.7, 1.076e7]), 5e-4, method="zoh")
    np.testing.assert_allclose(m.arx_a, np.ravel(dend)[1:], rtol=1e-12)
    np.testing.assert_allclose(m.arx_b, np.ravel(numd)[1:], rtol=1e-12)
    assert m.arx_dc_gain == pytest.approx(m.dc_gain, rel=1e-9)
    assert m.dc_gain == pytest.approx(5.46097e-6, rel=1e-5)  # digest: 5.46097 um/V


def test_yaml_round_trip(tmp_path):
    m = book_model().replace(delay_steps=2)
    path = tmp_path / "model.yaml"
    save_controller_model(m, path, controllers={"pid": {"kp": 1.0, "ki": 2.0, "kd": 0.0}})
    assert load_controller_model(path) == m
    model, gains = load_controller_config(path)
    assert model == m and gains == {"pid": {"kp": 1.0, "ki": 2.0, "kd": 0.0}}
    assert model_from_mapping(model_to_mapping(m)) == m


def test_bad_sample_time_names_key_and_rule():
    data = model_to_mapping(book_model())
    data["sample_time"] = -1.0
    with pytest.raises(ConfigError, match=r"x.yaml: sample_time = -1.0, must be > 0"):
        model_from_mapping(data, source="x.yaml")


def test_unknown_key_rejected():
    data = model_to_mapping(book_model())
    data["gain"] = 3
    with pytest.raises(ConfigError, match=r"unknown key\(s\) gain"):
        model_from_mapping(data, source="x.yaml")


def test_zero_b1_rejected():
    with pytest.raises(ConfigError, match="b_1 must be non-zero"):
        ControllerModel(sample_time=1e-3, num=(1.0,), den=(1.0, 1.0), arx_a=(0.5,), arx_b=(0.0,))


@pytest.mark.parametrize("preset", ["ch4_stage", "ch7_stage"])
def test_from_plant_uses_linear_model_and_limits(preset):
    desc = load_preset(preset)
    m = ControllerModel.from_plant(desc)
    num, den = linear_model(desc)
    np.testing.assert_allclose(m.num, np.atleast_1d(num))
    np.testing.assert_allclose(m.den, np.atleast_1d(den))
    assert m.dc_gain == pytest.approx(dc_gain(desc), rel=1e-9)
    assert (m.u_min, m.u_max) == (desc.amplifier.v_min, desc.amplifier.v_max)
    assert m.sample_time == desc.sample_time
    expected_delay = 0 if desc.delay is None else round(desc.delay.time / desc.sample_time)
    assert m.delay_steps == expected_delay


def test_second_order_reduction_keeps_dc_gain_and_first_mode():
    m = ControllerModel.from_plant(load_preset("ch7_stage"))
    num2, den2 = m.second_order()
    assert num2[0] / den2[-1] == pytest.approx(m.dc_gain, rel=1e-9)
    wn = np.sqrt(den2[-1])
    assert wn / (2 * np.pi) == pytest.approx(244.0, rel=1e-6)  # preset's first mode


@pytest.mark.parametrize(
    "name",
    [
        "controller_ch4.yaml",
        "controller_ch5.yaml",
        "controller_ch6.yaml",
        "controller_ch7.yaml",
        "controller_ch11.yaml",
    ],
)
def test_shipped_controller_configs_load_and_build(name):
    from piezo_ros.control import make_controller

    model, gains = load_controller_config(CONFIG / name)
    assert gains
    for kind, params in gains.items():
        base = kind.split("@")[0]
        ctrl = make_controller(base, model, params)
        ctrl.reset(0.0, 0.0)
        assert np.isfinite(ctrl.update(1e-6, 0.0, 1e-6).u)
