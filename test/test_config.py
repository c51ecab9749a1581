"""piezo_ros.config: one precedence for every file a node, tool or bringup names."""

from __future__ import annotations

from pathlib import Path

import pytest

from piezo_ros.config import config_dir, find_config
from piezo_ros.errors import ConfigError

from conftest import CONFIG


def test_config_dir_is_the_checkouts_config() -> None:
    assert config_dir() == CONFIG


def test_path_as_given_wins_then_beside_then_config(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A name is (1) a path as given, (2) beside the naming file, (3) in config/."""
    name = "plant_params.yaml"  # also in config/
    beside = tmp_path / "beside"
    beside.mkdir()
    assert find_config(name) == CONFIG / name  # only config/ has it
    (beside / name).write_text("x: 1\n")
    assert find_config(name, beside=beside) == beside / name
    monkeypatch.chdir(tmp_path)
    Path(name).write_text("x: 2\n")
    assert find_config(name, beside=beside) == Path(name)


def test_missing_file_names_every_place_looked(tmp_path: Path) -> None:
    with pytest.raises(
        ConfigError, match=r"nope\.yaml: no such bringup file \(also looked in "
    ) as info:
        find_config("nope.yaml", beside=tmp_path, what="bringup file")
    assert str(tmp_path) in str(info.value) and str(CONFIG) in str(info.value)
