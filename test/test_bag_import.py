"""piezo-bag import: CSV / NPY / NPZ with a column mapping into standard message types."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from piezo_ros.bag import import_to_bag, open_bag, parse_mapping, read_series
from piezo_ros.bag.importer import parse_column_ref
from piezo_ros.cli.bag import main as cli_main
from piezo_ros.data import FSM_DIR
from piezo_ros.errors import ConfigError

FSM = FSM_DIR


def test_csv_columns_by_header_with_time_column(tmp_path: Path) -> None:
    """CSV header names map to selectors; --time column gives the header stamps."""
    t = np.array([0.0, 0.001, 0.0025, 0.004])
    u, y = np.array([0.0, 1.0, 2.0, 3.0]), np.array([1e-6, 2e-6, 3e-6, 4e-6])
    src = tmp_path / "lab.csv"
    src.write_text(
        "time,u,y\n" + "".join(f"{a},{b},{c}\n" for a, b, c in zip(t, u, y, strict=False))
    )
    res = import_to_bag(
        tmp_path / "bag",
        [src],
        parse_mapping(["/stage/command=u", "/stage/joint_states.position[0]=y"]),
        time_column="time",
    )
    assert res.samples == 4
    assert res.counts == {"/stage/command": 4, "/stage/joint_states": 4}
    out = read_series(tmp_path / "bag", ["/stage/command", "/stage/joint_states.position[0]"])
    np.testing.assert_array_equal(out["/stage/command"].values, u)
    np.testing.assert_array_equal(out["/stage/joint_states.position[0]"].values, y)
    np.testing.assert_allclose(out["/stage/joint_states.position[0]"].t, t, atol=1e-9)
    topics = open_bag(tmp_path / "bag").topics()
    assert topics["/stage/command"].msgtype == "std_msgs/msg/Float64"
    assert topics["/stage/joint_states"].msgtype == "sensor_msgs/msg/JointState"


def test_npy_index_flattens_with_axis_zero_fastest(tmp_path: Path) -> None:
    """arr[:, 1, :] of shape (N, P) becomes period 0's N samples, then period 1's (order F)."""
    arr = np.arange(5 * 2 * 3, dtype=float).reshape(5, 2, 3)
    np.save(tmp_path / "y.npy", arr)
    import_to_bag(
        tmp_path / "bag",
        [tmp_path / "y.npy"],
        {"/m/joint_states.position[2]": "y[:, 1, :]"},
        rate_hz=100.0,
        start_s=3.0,
    )
    s = read_series(tmp_path / "bag", ["/m/joint_states.position[2]"])[
        "/m/joint_states.position[2]"
    ]
    expected = np.concatenate([arr[:, 1, p] for p in range(3)])
    np.testing.assert_array_equal(s.values, expected)
    np.testing.assert_allclose(s.t, 3.0 + np.arange(15) / 100.0, atol=1e-9)


def test_npz_keys_and_explicit_type(tmp_path: Path) -> None:
    """NPZ keys are columns; --type picks the message type; data[i] -> Float64MultiArray."""
    np.savez(tmp_path / "d.npz", a=np.arange(6.0), b=-np.arange(6.0))
    import_to_bag(
        tmp_path / "bag",
        [tmp_path / "d.npz"],
        {"/x/command.data[1]": "b", "/x/force.wrench.force.z": "a"},
        rate_hz=10.0,
        types={"/x/force": "geometry_msgs/msg/WrenchStamped"},
    )
    topics = open_bag(tmp_path / "bag").topics()
    assert topics["/x/command"].msgtype == "std_msgs/msg/Float64MultiArray"
    out = read_series(
        tmp_path / "bag", ["/x/command.data[1]", "/x/command.data[0]", "/x/force.wrench.force.z"]
    )
    np.testing.assert_array_equal(out["/x/command.data[1]"].values, -np.arange(6.0))
    assert np.all(np.isnan(out["/x/command.data[0]"].values))  # grown with NaN, never set
    np.testing.assert_array_equal(out["/x/force.wrench.force.z"].values, np.arange(6.0))


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"mapping": {"/a/command": "nope"}, "rate_hz": 1.0}, r"no such column \(known: u, y\)"),
        ({"mapping": {"/a/command": "u"}}, "exactly one of"),
        ({"mapping": {"/a/command": "u"}, "rate_hz": -5.0}, "must be a finite number > 0"),
        (
            {"mapping": {"/a/command": "u[0,0]"}, "rate_hz": 1.0},
            "too many indices|IndexError|index",
        ),
        ({"mapping": {"/a/thing.foo": "u"}, "rate_hz": 1.0}, "no message type known"),
        ({"mapping": {"/a/joint_states.posit[0]": "u"}, "rate_hz": 1.0}, "has no field 'posit'"),
        ({"mapping": {}, "rate_hz": 1.0}, "no mapping"),
    ],
)
def test_bad_import_requests_are_config_errors(tmp_path: Path, kwargs: dict, pattern: str) -> None:
    """Every mistake names the column, option or field."""
    src = tmp_path / "lab.csv"
    src.write_text("u,y\n1,2\n3,4\n")
    mapping = kwargs.pop("mapping")
    with pytest.raises(ConfigError, match=pattern):
        import_to_bag(tmp_path / "bag", [src], mapping, **kwargs)


def test_column_reference_parser() -> None:
    """NAME[ints and slices] with numpy semantics."""
    assert parse_column_ref("y_100mV_train[:,0,0,:]") == (
        "y_100mV_train",
        (slice(None), 0, 0, slice(None)),
    )
    assert parse_column_ref("u[1:5:2, -1]") == ("u", (slice(1, 5, 2), -1))
    assert parse_column_ref("time") == ("time", ())
    with pytest.raises(ConfigError, match="step must not be 0"):
        parse_column_ref("u[::0]")
    with pytest.raises(ConfigError, match="must be NAME"):
        parse_column_ref("u v")


def test_fsm_mirror_data_imports_as_in_the_readme(tmp_path: Path) -> None:
    """The worked example: channel 0 of realisation 0, both periods, at 6400 Hz."""
    out = tmp_path / "fsm_100mV"
    code = cli_main(
        [
            "import",
            str(FSM / "u_100mV_train.npy"),
            str(FSM / "y_100mV_train.npy"),
            "-o",
            str(out),
            "--rate",
            "6400",
            "--map",
            "/fsm/command.data[0]=u_100mV_train[:,0,0,:]",
            "--map",
            "/fsm/joint_states.position[0]=y_100mV_train[:,0,0,:]",
        ]
    )
    assert code == 0
    y = np.load(FSM / "y_100mV_train.npy", mmap_mode="r")
    s = read_series(out, ["/fsm/joint_states.position[0]"])["/fsm/joint_states.position[0]"]
    np.testing.assert_array_equal(s.values, np.concatenate([y[:, 0, 0, 0], y[:, 0, 0, 1]]))
    assert s.t[-1] == pytest.approx((2 * 8192 - 1) / 6400.0, abs=1e-9)
