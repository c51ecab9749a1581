"""piezo_ros.validation and ConfigError: one error shape for every reader, fields not text."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from piezo_ros.bringup import load_bringup
from piezo_ros.errors import UNSET, ConfigError
from piezo_ros.physics import load_plant
from piezo_ros.validation import check_keys, relocate, require, with_line


def test_fields_are_attributes_and_build_the_message() -> None:
    err = ConfigError(source="a.yaml", key="amplifier.gain", value=-1.0, rule="must be > 0", line=7)
    assert (err.source, err.key, err.value, err.rule, err.line) == (
        "a.yaml",
        "amplifier.gain",
        -1.0,
        "must be > 0",
        7,
    )
    assert str(err) == "a.yaml:7: amplifier.gain = -1.0, must be > 0"
    assert (
        str(ConfigError(source="s", key="k", rule="missing required key"))
        == "s: k: missing required key"
    )
    free = ConfigError("free text")
    assert (
        str(free) == "free text"
        and free.key is None
        and free.value is UNSET
        and not free.structured
    )


def test_relocate_and_line_change_fields_not_text() -> None:
    inner = ConfigError(source="<python>", key="gain", value=0.0, rule="must be != 0")
    moved = with_line(relocate(inner, "p.yaml", "sensor"), {"sensor": 3, "sensor.gain": 5})
    assert (moved.source, moved.key, moved.line) == ("p.yaml", "sensor.gain", 5)
    assert str(moved) == "p.yaml:5: sensor.gain = 0.0, must be != 0"
    # a missing key points at its nearest parent's line
    missing = with_line(
        ConfigError(source="p.yaml", key="sensor.noise", rule="missing"), {"sensor": 3}
    )
    assert missing.line == 3


def test_pickle_keeps_every_field() -> None:
    err = ConfigError(source="s", key="k", value=[1, 2], rule="r", line=2)
    back = pickle.loads(pickle.dumps(err))
    assert (back.source, back.key, back.value, back.rule, back.line, str(back)) == (
        "s",
        "k",
        [1, 2],
        "r",
        2,
        str(err),
    )


def test_require_and_unknown_keys_name_the_first_unknown_key() -> None:
    with pytest.raises(ConfigError) as info:
        require(False, "src", "x", 3, "must be even")
    assert (info.value.key, info.value.value, info.value.rule) == ("x", 3, "must be even")
    with pytest.raises(ConfigError) as info:
        check_keys({"a": 1, "zz": 2, "yy": 3}, ["a"], "src", "block")
    assert info.value.key == "block.zz"
    assert info.value.rule == "unknown key(s) zz, yy; allowed: a"


def test_plant_file_and_bringup_file_errors_carry_the_line(tmp_path: Path) -> None:
    """Two readers, one layer: a plant file and a bringup file report key, value, rule and line."""
    from conftest import CONFIG

    text = (CONFIG / "plant_ch4_stage.yaml").read_text(encoding="utf-8")
    lines = text.splitlines()
    k = next(i for i, s in enumerate(lines) if s.strip().startswith("gain:"))
    lines[k] = lines[k].split(":")[0] + ": -3.0"
    bad = tmp_path / "plant_bad.yaml"
    bad.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_plant(bad)
    assert (info.value.value, info.value.line) == (-3.0, k + 1)
    assert info.value.key is not None and info.value.key.endswith("gain")
    bringup = tmp_path / "b.yaml"
    bringup.write_text("nodes:\n  - executable: plant_node\n    colour: red\n", encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_bringup(bringup)
    assert (info.value.key, info.value.line) == ("nodes[0].colour", 3)
