"""Property tests (hypothesis) of the plant YAML loader: piezo_ros.physics.load_plant /
plant_from_mapping.

The files are written by a small emitter of our own that records the line of every dotted key
(an implementation independent of the loader's composer-based line finder).  Properties:

* a valid description (a preset with positive parameters rescaled) loads from the file to the same
  PlantDescription as from the mapping, and survives save/load;
* every malformed description -- a leaf replaced by garbage or a non-finite number, an unknown key
  anywhere, a required key deleted -- is a ConfigError, one line, that names the file, the dotted
  key and the key's line in the file;
* any text or bytes at all is either a plant or a ConfigError: nothing else escapes.
"""

from __future__ import annotations

import copy
import math
import re
import tempfile
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from piezo_ros.errors import ConfigError
from piezo_ros.physics import (
    load_plant,
    load_preset,
    plant_from_mapping,
    plant_to_mapping,
    preset_names,
    save_plant,
)

PRESETS = tuple(preset_names())
MAPPINGS = {name: plant_to_mapping(load_preset(name)) for name in PRESETS}
SETTINGS = settings(
    max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
_TMP = Path(tempfile.mkdtemp(prefix="piezo_prop_yaml_"))


# ---------------------------------------------------------------- an emitter that knows its lines
def _scalar(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return ".nan"
        if math.isinf(v):
            return ".inf" if v > 0 else "-.inf"
        text = repr(v)  # YAML 1.1 floats need a dot and a signed exponent
        if "e" in text and "." not in text.split("e")[0]:
            text = text.replace("e", ".0e", 1)
        return text
    if isinstance(v, int):
        return str(v)
    return (
        yaml.safe_dump(str(v), default_style='"', width=10**9).strip().removesuffix("...").strip()
    )


def emit(mapping: dict[str, Any]) -> tuple[str, dict[str, int]]:
    """Block-style YAML; dicts nested, lists of scalars in flow style, lists of dicts as '- '."""
    lines: list[str] = ["# written by test_property_plant_yaml"]
    where: dict[str, int] = {}

    def block(d: dict[str, Any], indent: int, prefix: str, first_dash: bool = False) -> None:
        for i, (k, v) in enumerate(d.items()):
            key = f"{prefix}.{k}" if prefix else str(k)
            lead = " " * indent
            if first_dash and i == 0:
                lead = " " * (indent - 2) + "- "
            where[key] = len(lines) + 1
            if isinstance(v, dict) and v:
                lines.append(f"{lead}{k}:")
                block(v, indent + 2, key)
            elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
                lines.append(f"{lead}{k}:")
                for j, item in enumerate(v):
                    where[f"{key}[{j}]"] = len(lines) + 1
                    block(item, indent + 4, f"{key}[{j}]", first_dash=True)
            elif isinstance(v, list):
                for j in range(len(v)):
                    where[f"{key}[{j}]"] = len(lines) + 1
                lines.append(f"{lead}{k}: [{', '.join(_scalar(x) for x in v)}]")
            elif isinstance(v, dict):
                lines.append(f"{lead}{k}: {{}}")
            else:
                lines.append(f"{lead}{k}: {_scalar(v)}")

    block(mapping, 0, "")
    return "\n".join(lines) + "\n", where


def test_emitter_writes_what_yaml_reads_back() -> None:
    """The emitter's output parses to the mapping it was given (the line table is trustworthy)."""
    for m in MAPPINGS.values():
        text, where = emit(m)
        assert yaml.safe_load(text) == m
        for key, line in where.items():
            leaf = re.split(r"[.\[]", key)[-1].rstrip("]")
            if not leaf.isdigit():
                assert leaf in text.splitlines()[line - 1]


# ---------------------------------------------------------------- helpers
def _leaves(node: Any, prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _leaves(v, f"{prefix}.{k}" if prefix else k)
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _leaves(v, f"{prefix}[{i}]")
    else:
        out.append((prefix, node))
    return out


def _parts(path: str) -> list[str | int]:
    out: list[str | int] = []
    for name, idx in re.findall(r"([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]", path):
        out.append(name if name else int(idx))
    return out


def _set(m: Any, path: str, value: Any) -> None:
    parts = _parts(path)
    node = m
    for p in parts[:-1]:
        node = node[p]
    node[parts[-1]] = value


def _blocks(m: dict[str, Any]) -> list[str]:
    """Dotted paths of every mapping in the description ('' = the root)."""
    out = [""]

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict):
            for k, v in node.items():
                p = f"{prefix}.{k}" if prefix else k
                if isinstance(v, dict):
                    out.append(p)
                walk(v, p)
        elif isinstance(node, list):
            for i, v in enumerate(node):
                p = f"{prefix}[{i}]"
                if isinstance(v, dict):
                    out.append(p)
                walk(v, p)

    walk(m, "")
    return out


def _get(m: Any, path: str) -> Any:
    node = m
    for p in _parts(path):
        node = node[p]
    return node


def _write(m: dict[str, Any], tag: str) -> tuple[Path, dict[str, int]]:
    text, where = emit(m)
    path = _TMP / f"plant_{tag}.yaml"
    path.write_text(text, encoding="utf-8")
    return path, where


def _load_error(path: Path) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_plant(path)
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert msg.startswith(str(path)), msg
    return info.value


def _line_in(msg: str, path: Path) -> int | None:
    m = re.match(re.escape(str(path)) + r":(\d+): ", msg)
    return int(m.group(1)) if m else None


NUMERIC = {
    name: [p for p, v in _leaves(m) if isinstance(v, float) and not isinstance(v, bool)]
    for name, m in MAPPINGS.items()
}
GARBAGE = st.sampled_from(["fast", [1.0, 2.0], {"x": 1.0}, True, math.nan, math.inf, -math.inf, ""])


# ---------------------------------------------------------------- valid descriptions
@SETTINGS
@given(name=st.sampled_from(PRESETS), data=st.data())
def test_rescaled_valid_description_loads_identically_from_file_and_mapping(
    name: str, data: Any
) -> None:
    """Positive noise, stiffness and gain values rescaled: file and mapping give the same plant."""
    m = copy.deepcopy(MAPPINGS[name])
    scalable = [
        p
        for p in NUMERIC[name]
        if re.search(r"(noise_std|stiffness|natural_frequency|drift_rate|\.gain|time_constants)", p)
        and _get(m, p) > 0
    ]
    chosen = (
        data.draw(st.lists(st.sampled_from(scalable), unique=True, max_size=4)) if scalable else []
    )
    for p in chosen:
        _set(m, p, _get(m, p) * data.draw(st.floats(0.5, 2.0), label=p))
    path, _ = _write(m, "valid")
    from_file = load_plant(path)
    assert from_file == plant_from_mapping(m, str(path))
    again = _TMP / "plant_valid_again.yaml"
    save_plant(from_file, again)
    assert load_plant(again) == from_file


# ---------------------------------------------------------------- malformed descriptions
@SETTINGS
@given(name=st.sampled_from(PRESETS), data=st.data())
def test_garbage_in_a_numeric_leaf_names_file_line_and_key(name: str, data: Any) -> None:
    """A number replaced by text, a list, a mapping, a bool, NaN or inf is rejected at its line."""
    m = copy.deepcopy(MAPPINGS[name])
    path_key = data.draw(st.sampled_from(NUMERIC[name]), label="leaf")
    bad = data.draw(GARBAGE, label="value")
    _set(m, path_key, bad)
    path, where = _write(m, "garbage")
    err = _load_error(path)
    key = getattr(err, "key", None)
    list_key = re.sub(r"\[\d+\]$", "", path_key)
    assert key in {path_key, list_key}, (str(err), path_key)
    assert path_key in str(err) or list_key in str(err)
    assert _line_in(str(err), path) == where[key], (str(err), where[key])


@SETTINGS
@given(
    name=st.sampled_from(PRESETS),
    data=st.data(),
    extra=st.from_regex(r"[a-z][a-z0-9_]{0,12}", fullmatch=True),
)
def test_unknown_key_anywhere_is_rejected_at_its_line(name: str, data: Any, extra: str) -> None:
    """A key no block knows (a typo) never passes silently: error at the key's own line."""
    m = copy.deepcopy(MAPPINGS[name])
    block = data.draw(st.sampled_from(_blocks(m)), label="block")
    target = m if block == "" else _get(m, block)
    assume(extra not in target and extra != "type")
    # a new key in a block whose required keys are all present is unknown wherever it goes
    target[extra] = 1.0
    path, where = _write(m, "unknown")
    full = f"{block}.{extra}" if block else extra
    err = _load_error(path)
    assert f"{full}: unknown key" in str(err), (str(err), full)
    assert _line_in(str(err), path) == where[full]


@SETTINGS
@given(
    name=st.sampled_from(PRESETS),
    key=st.sampled_from(["name", "sample_time", "amplifier", "dynamics", "sensor"]),
)
def test_missing_required_key_is_named(name: str, key: str) -> None:
    """Deleting a required top-level key is a ConfigError naming that key."""
    m = copy.deepcopy(MAPPINGS[name])
    del m[key]
    path, _ = _write(m, "missing")
    err = _load_error(path)
    assert getattr(err, "key", None) == key, str(err)
    assert re.search(rf"(^|: ){key}( =|:)", str(err)), str(err)


@SETTINGS
@given(name=st.sampled_from(PRESETS), data=st.data())
def test_required_key_deleted_inside_a_block_points_at_the_block(name: str, data: Any) -> None:
    """A block without one of its keys: either a default applies (valid plant) or the error names
    the dotted key and the line of the block that lacks it."""
    m = copy.deepcopy(MAPPINGS[name])
    blocks = [b for b in _blocks(m) if b and _get(m, b)]
    block = data.draw(st.sampled_from(blocks), label="block")
    target = _get(m, block)
    key = data.draw(st.sampled_from(sorted(target)), label="key")
    del target[key]
    path, where = _write(m, "missing_inner")
    try:
        load_plant(path)
    except ConfigError as err:
        msg = str(err)
        assert "\n" not in msg and msg.startswith(str(path)), msg
        assert getattr(err, "key", "").startswith(block), (msg, block)
        line = _line_in(msg, path)
        assert line is not None, msg
        assert line in {where[k] for k in where if block.startswith(k) or k.startswith(block)}, msg


# ---------------------------------------------------------------- anything at all
@settings(max_examples=60, deadline=None, derandomize=True)
@given(text=st.text(max_size=300))
def test_any_text_is_a_plant_or_a_config_error(text: str) -> None:
    """Arbitrary text: load_plant raises ConfigError and nothing else, naming the file."""
    path = _TMP / "plant_text.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        load_plant(path)
    except ConfigError as err:
        assert str(err).startswith(str(path))


@settings(max_examples=40, deadline=None, derandomize=True)
@given(name=st.sampled_from(PRESETS), data=st.data())
def test_truncated_or_spliced_preset_is_a_plant_or_a_config_error(name: str, data: Any) -> None:
    """A preset file cut anywhere or with random bytes spliced in: ConfigError or a plant."""
    from piezo_ros.physics import preset_path

    raw = preset_path(name).read_bytes()
    cut = data.draw(st.integers(0, len(raw)), label="cut")
    junk = data.draw(st.binary(max_size=8), label="junk")
    path = _TMP / "plant_bytes.yaml"
    path.write_bytes(raw[:cut] + junk + raw[cut + len(junk) :])
    try:
        load_plant(path)
    except ConfigError as err:
        assert str(err).startswith(str(path))


def test_deep_nesting_is_a_config_error() -> None:
    """YAML nested deeper than the parser's recursion: a ConfigError, not a RecursionError."""
    path = _TMP / "plant_deep.yaml"
    path.write_text("name: " + "[" * 5000 + "]" * 5000 + "\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=re.escape(str(path))):
        load_plant(path)
