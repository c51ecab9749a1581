"""Plant YAML: errors name file, line, dotted key, value and rule; presets round-trip."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from piezo_ros.errors import ConfigError
from piezo_ros.physics import (
    Amplifier,
    load_plant,
    load_preset,
    plant_from_mapping,
    plant_to_mapping,
    preset_names,
    preset_path,
    save_plant,
)

from conftest import REPO, run_code

EXPECTED_PRESETS = {"ch3_bimorph", "ch4_stage", "ch6_bimorph", "ch7_stage", "ch11_gripper"}


def _write_variant(tmp_path: Path, old: str, new: str, name: str = "plant_x.yaml") -> Path:
    text = (REPO / "config" / "plant_ch4_stage.yaml").read_text(encoding="utf-8")
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


def _line_of(path: Path, needle: str) -> int:
    return next(i for i, line in enumerate(path.read_text().splitlines(), 1) if needle in line)


def test_preset_names_lists_every_book_preset_and_no_parameter_files() -> None:
    """config/plant_<name>.yaml presets are found; plant_params.yaml (node file) is not one."""
    names = set(preset_names())
    assert names >= EXPECTED_PRESETS
    assert "params" not in names


@pytest.mark.parametrize("name", sorted(EXPECTED_PRESETS))
def test_every_preset_round_trips_through_mapping_and_yaml(name: str, tmp_path: Path) -> None:
    """plant_from_mapping(plant_to_mapping(d)) == d, and save_plant/load_plant too."""
    desc = load_preset(name)
    assert desc.name == name
    assert desc.source.startswith("Xu & Tan (2016)")
    assert plant_from_mapping(plant_to_mapping(desc), "<rt>") == desc
    out = tmp_path / f"plant_{name}.yaml"
    save_plant(desc, out)
    assert load_plant(out) == desc
    # the mapping is plain YAML data
    assert yaml.safe_load(yaml.safe_dump(plant_to_mapping(desc))) == plant_to_mapping(desc)


def test_every_preset_comments_where_its_numbers_come_from() -> None:
    """Each numeric line of a preset has a comment, or its block comment says book/assumed."""
    for name in EXPECTED_PRESETS:
        text = preset_path(name).read_text(encoding="utf-8")
        assert "source:" in text
        assert text.count("#") >= 10, name
        low = text.lower()
        assert "book" in low and ("assumed" in low or "derived" in low), name


def test_negative_gain_names_file_line_key_value_and_rule(tmp_path: Path) -> None:
    """config/plant_x.yaml:<line>: amplifier.gain = -1.0, must be > 0."""
    path = _write_variant(tmp_path, "gain: 10.0", "gain: -1.0")
    line = _line_of(path, "gain: -1.0")
    with pytest.raises(ConfigError) as info:
        load_plant(path)
    assert str(info.value).startswith(f"{path}:{line}: amplifier.gain = -1.0, must be > 0")
    assert info.value.key == "amplifier.gain"


@pytest.mark.parametrize(
    ("old", "new", "pattern"),
    [
        ("  v_max: 10.0", "  v_max: -3.0", r"amplifier\.v_max = -3\.0, must be > v_min = -2\.0"),
        (
            "  gain: 10.0",
            "  gian: 10.0",
            r":\d+: amplifier\.gian: unknown key\(s\) gian; allowed: gain, v_max, v_min",
        ),
        ("  beta: 0.03", "  beta: fast", r"hysteresis\.beta = 'fast', must be a number"),
        ("  type: bouc_wen", "  type: duhem", r"hysteresis\.type = 'duhem', must be one of"),
        (
            "  den: [1.0, 183.7, 1.076e7]",
            "  den: [1.0, -183.7, 1.076e7]",
            r"dynamics\.den = \[1\.0, -183\.7, 10760000\.0\], must be stable",
        ),
        ("  num: [5.876]", "  num: [1.0, 2.0, 5.876]", r"dynamics\.num = .*strictly proper"),
        (
            "  noise_std: 3.0e-9",
            "  noise_std: -3.0e-9",
            r"sensor\.noise_std = -3e-09, must be >= 0",
        ),
        ("sample_time: 0.0005", "sample_time: .nan", r"sample_time = nan, must be finite"),
        ("delay: null", "delay: {time: 0.0003}", r"delay\.time = 0\.0003, must be a whole number"),
        (
            "creep: null",
            "creep: {gains: [1.0e-8], time_constants: [0.0]}",
            r"creep\.time_constants\[0\] = 0\.0, must be > 0",
        ),
    ],
)
def test_invalid_values_are_reported_with_file_line_and_dotted_key(
    tmp_path: Path, old: str, new: str, pattern: str
) -> None:
    """Each rule violation: one line naming the file, its line, the key, the value, the rule."""
    path = _write_variant(tmp_path, old, new)
    line = _line_of(path, new.strip().split(":")[0] + ":" + new.strip().split(":", 1)[1])
    with pytest.raises(ConfigError, match=pattern) as info:
        load_plant(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}:")
    assert "\n" not in msg
    assert getattr(info.value, "line", None) in {line, line - 1, line + 1}


def test_missing_required_key_points_at_its_block(tmp_path: Path) -> None:
    """A missing amplifier.v_min is reported against the amplifier mapping's line."""
    path = _write_variant(tmp_path, "  v_min: -2.0", "")
    with pytest.raises(ConfigError, match=r":\d+: amplifier\.v_min: missing required key"):
        load_plant(path)


def test_unknown_top_level_key_and_bad_yaml(tmp_path: Path) -> None:
    """Typos at the top level and YAML syntax errors are ConfigErrors naming the file."""
    path = _write_variant(tmp_path, "contact: null", "contakt: null")
    with pytest.raises(ConfigError, match=r"contakt: unknown key"):
        load_plant(path)
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\namplifier: [1, 2\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"bad\.yaml:\d+: invalid YAML"):
        load_plant(bad)


def test_from_mapping_uses_the_given_source_and_prefix() -> None:
    """Blocks read on their own name the source and the dotted key given."""
    with pytest.raises(ConfigError, match=r"^params: stage\.amplifier\.gain = 0\.0, must be > 0$"):
        Amplifier.from_mapping({"gain": 0.0, "v_min": 0, "v_max": 1}, "params", "stage.amplifier")
    with pytest.raises(ConfigError, match=r"amplifier\.gain = -2\.0, must be > 0"):
        Amplifier(v_min=0.0, v_max=1.0, gain=-2.0)


def test_replace_revalidates() -> None:
    """dataclasses.replace runs __post_init__ again: an invalid change raises."""
    desc = load_preset("ch4_stage")
    with pytest.raises(ConfigError, match=r"sample_time = -1\.0, must be > 0"):
        dataclasses.replace(desc, sample_time=-1.0)


def test_unknown_preset_lists_the_available_ones() -> None:
    """load_preset('nope') -> ConfigError naming the choices; names are sanitised."""
    with pytest.raises(ConfigError, match=r"preset 'nope': not found \(available: .*ch4_stage"):
        load_preset("nope")
    with pytest.raises(ConfigError, match=r"must be letters, digits and '_'"):
        load_preset("../etc/passwd")


def test_presets_come_from_the_package_config_dir() -> None:
    """Every preset is config/plant_<name>.yaml of the package (the one lookup of
    piezo_ros.config)."""
    from piezo_ros.config import config_dir

    names = preset_names()
    assert names == sorted(
        p.stem.removeprefix("plant_")
        for p in (REPO / "config").glob("plant_*.yaml")
        # node parameter files, and stages with several joints (physics.joints)
        if not p.stem.endswith("params") and "\njoints:" not in p.read_text()
    )
    assert all(preset_path(n) == config_dir() / f"plant_{n}.yaml" for n in names)


def test_physics_imports_and_runs_with_rclpy_blocked() -> None:
    """The physics core needs no rclpy: import, load a preset and simulate with rclpy blocked."""
    code = (
        "import sys; sys.modules['rclpy'] = None\n"
        "import numpy as np\n"
        "from piezo_ros.physics import Plant, load_preset\n"
        "r = Plant(load_preset('ch4_stage')).simulate(np.ones(100))\n"
        "print('ok', r.position.size)\n"
    )
    out = run_code(code)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok 100"
