"""read_series / open_bag on bags written directly with rosbags (not with our writer)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from piezo_ros.bag import (
    PartialReadError,
    SelectorError,
    make_typestore,
    open_bag,
    read_messages,
    read_series,
)
from piezo_ros.errors import BagError

TS = make_typestore()
T0_NS = 1_700_000_000_000_000_000  # an epoch-like start: header stamps far from zero
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


def _stamp(t_ns: int):
    return TS.types["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)


def _header(t_ns: int):
    return TS.types["std_msgs/msg/Header"](stamp=_stamp(t_ns), frame_id="stage")


def joint_state(t_ns: int, pos: list[float], vel: list[float]):
    return TS.types["sensor_msgs/msg/JointState"](
        header=_header(t_ns),
        name=[f"j{i}" for i in range(len(pos))],
        position=np.array(pos, dtype=np.float64),
        velocity=np.array(vel, dtype=np.float64),
        effort=np.array([], dtype=np.float64),
    )


def wrench(t_ns: int, fx: float, tz: float):
    v3 = TS.types["geometry_msgs/msg/Vector3"]
    return TS.types["geometry_msgs/msg/WrenchStamped"](
        header=_header(t_ns),
        wrench=TS.types["geometry_msgs/msg/Wrench"](
            force=v3(x=fx, y=0.0, z=0.0), torque=v3(x=0.0, y=0.0, z=tz)
        ),
    )


def float64(x: float):
    return TS.types["std_msgs/msg/Float64"](data=x)


def controller_state(t_ns: int, k: int):
    return TS.types["piezo_msgs/msg/ControllerState"](
        header=_header(t_ns), algorithm="dsmc", reference=1e-6 * k, measurement=2e-6 * k,
        error=1e-6 * k, sliding_variable=0.5, equivalent_control=1.0, switching_control=-1.0,
        disturbance_estimate=0.0, command=0.1 * k, saturated=k % 2 == 0, holding=False,
        hold_requested=False, status="", joint="",
    )  # fmt: skip


N = 200
PERIOD_NS = 1_000_000  # 1 kHz samples
LOG_DELAY_NS = 250_000  # each message logged 0.25 ms after its stamp


def write_reference_bag(path: Path, storage: str, version: int) -> None:
    """Four topics, N samples each, header stamp t_k = T0 + k ms, log time t_k + 0.25 ms."""
    with Writer(path, version=version, storage_plugin=STORAGES[storage]) as w:
        js = w.add_connection("/stage/joint_states", "sensor_msgs/msg/JointState", typestore=TS)
        cmd = w.add_connection("/stage/command", "std_msgs/msg/Float64", typestore=TS)
        force = w.add_connection("/gripper/force", "geometry_msgs/msg/WrenchStamped", typestore=TS)
        cs = w.add_connection(
            "/stage/controller_state", "piezo_msgs/msg/ControllerState", typestore=TS
        )
        for k in range(N):
            t = T0_NS + k * PERIOD_NS
            log = t + LOG_DELAY_NS
            w.write(
                js,
                log,
                TS.serialize_cdr(
                    joint_state(t, [1e-6 * k, -3e-6], [0.5 * k]), "sensor_msgs/msg/JointState"
                ),
            )
            w.write(cmd, log, TS.serialize_cdr(float64(0.01 * k), "std_msgs/msg/Float64"))
            w.write(
                force,
                log,
                TS.serialize_cdr(wrench(t, 1e-3 * k, -k), "geometry_msgs/msg/WrenchStamped"),
            )
            w.write(
                cs, log, TS.serialize_cdr(controller_state(t, k), "piezo_msgs/msg/ControllerState")
            )


@pytest.fixture(
    params=[("mcap", 9), ("mcap", 8), ("sqlite3", 9), ("sqlite3", 8)],
    ids=lambda p: f"{p[0]}-v{p[1]}",
)
def reference_bag(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    storage, version = request.param
    path = tmp_path / f"bag_{storage}_{version}"
    write_reference_bag(path, storage, version)
    return path


def test_nested_fields_and_array_indices_match_what_was_written(reference_bag: Path) -> None:
    """position[0], position[1], velocity[0], wrench.force.x, torque.z, a bare Float64 topic."""
    k = np.arange(N)
    out = read_series(reference_bag, [
        "/stage/joint_states.position[0]", "/stage/joint_states.position[1]",
        "/stage/joint_states.velocity[0]", "/gripper/force.wrench.force.x",
        "/gripper/force.wrench.torque.z", "/stage/command",
        "/stage/controller_state.command", "/stage/controller_state.saturated",
    ])  # fmt: skip
    np.testing.assert_allclose(
        out["/stage/joint_states.position[0]"].values, 1e-6 * k, rtol=0, atol=0
    )
    np.testing.assert_array_equal(out["/stage/joint_states.position[1]"].values, np.full(N, -3e-6))
    np.testing.assert_array_equal(out["/stage/joint_states.velocity[0]"].values, 0.5 * k)
    np.testing.assert_array_equal(out["/gripper/force.wrench.force.x"].values, 1e-3 * k)
    np.testing.assert_array_equal(out["/gripper/force.wrench.torque.z"].values, -k.astype(float))
    np.testing.assert_array_equal(out["/stage/command"].values, 0.01 * k)
    assert out["/stage/command"].field == "/stage/command.data"
    np.testing.assert_array_equal(out["/stage/controller_state.command"].values, 0.1 * k)
    np.testing.assert_array_equal(
        out["/stage/controller_state.saturated"].values, (k % 2 == 0) * 1.0
    )


def test_time_is_header_stamp_where_present_else_log_time(reference_bag: Path) -> None:
    """JointState t = stamp; Float64 (no header) t = log time; t_log always the log time."""
    out = read_series(reference_bag, ["/stage/joint_states.position[0]", "/stage/command.data"])
    stamps = (T0_NS + np.arange(N) * PERIOD_NS) / 1e9
    logs = (T0_NS + np.arange(N) * PERIOD_NS + LOG_DELAY_NS) / 1e9
    js, cmd = out["/stage/joint_states.position[0]"], out["/stage/command.data"]
    assert js.stamp_source == "header"
    assert cmd.stamp_source == "log"
    np.testing.assert_allclose(js.t, stamps, rtol=0, atol=1e-6)
    np.testing.assert_allclose(js.t_log, logs, rtol=0, atol=1e-6)
    np.testing.assert_allclose(cmd.t, logs, rtol=0, atol=1e-6)
    # The 0.25 ms between stamp and log is resolved despite the 1.7e9 s offset.
    np.testing.assert_allclose(js.t_log - js.t, 2.5e-4, rtol=0, atol=1e-6)


def test_open_bag_reports_storage_version_and_counts(reference_bag: Path) -> None:
    """Metadata (storage id, version) and per-topic counts as written."""
    bag = open_bag(reference_bag)
    topics = bag.topics()
    assert bag.storage_id == reference_bag.name.split("_")[1]
    assert bag.version == int(reference_bag.name.split("_")[2])
    assert {t: m.count for t, m in topics.items()} == {
        "/stage/joint_states": N, "/stage/command": N, "/gripper/force": N,
        "/stage/controller_state": N,
    }  # fmt: skip
    assert topics["/stage/controller_state"].msgtype == "piezo_msgs/msg/ControllerState"
    assert all(m.decodable for m in topics.values())
    assert bag.complete


def test_read_messages_decodes_strings_and_bools(reference_bag: Path) -> None:
    """Whole messages come back decoded, in log-time order."""
    msgs = read_messages(reference_bag, ["/stage/controller_state"])
    assert [m.msg.algorithm for m in msgs] == ["dsmc"] * N
    assert [m.log_time_ns for m in msgs] == sorted(m.log_time_ns for m in msgs)


def test_unknown_topic_and_field_name_what_exists(reference_bag: Path) -> None:
    """Errors list the bag's topics or the type's fields."""
    with pytest.raises(
        SelectorError, match=r"topic '/stage/nope' is not in .*\(topics: /gripper/force"
    ):
        read_series(reference_bag, ["/stage/nope.data"])
    with pytest.raises(SelectorError, match="has no field 'posiion'"):
        read_series(reference_bag, ["/stage/joint_states.posiion[0]"])


def test_missing_bag_is_a_bag_error(tmp_path: Path) -> None:
    """A path that does not exist, or a directory that is no bag."""
    with pytest.raises(BagError, match="no such bag"):
        read_series(tmp_path / "nothing", ["/a.b"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="not a rosbag2 bag"):
        read_series(tmp_path / "empty", ["/a.b"])


def test_index_past_the_end_gives_nan_only_where_missing(tmp_path: Path) -> None:
    """position[1] exists in odd messages only: NaN in the even ones."""
    path = tmp_path / "ragged"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/s/joint_states", "sensor_msgs/msg/JointState", typestore=TS)
        for k in range(10):
            pos = [float(k), 10.0 * k] if k % 2 else [float(k)]
            w.write(
                c,
                1000 + k,
                TS.serialize_cdr(joint_state(1000 + k, pos, []), "sensor_msgs/msg/JointState"),
            )
    s = read_series(path, ["/s/joint_states.position[1]"])["/s/joint_states.position[1]"]
    expected = np.array([np.nan if k % 2 == 0 else 10.0 * k for k in range(10)])
    np.testing.assert_array_equal(s.values, expected)


FOREIGN_MSG = "float64 gain\nint32[3] counts\nstring label\n"


def test_type_unknown_to_us_decodes_from_the_bags_definition(tmp_path: Path) -> None:
    """lab_msgs/msg/Probe is in no typestore here: the definition stored in the bag is used."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    foreign = get_typestore(Stores.EMPTY)
    foreign.register(get_types_from_msg(FOREIGN_MSG, "lab_msgs/msg/Probe"))
    path = tmp_path / "foreign"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/lab/probe", "lab_msgs/msg/Probe", typestore=foreign)
        for k in range(5):
            msg = foreign.types["lab_msgs/msg/Probe"](
                gain=0.5 * k, counts=np.array([k, 2 * k, 3 * k], dtype=np.int32), label="p"
            )
            w.write(c, 10 + k, foreign.serialize_cdr(msg, "lab_msgs/msg/Probe"))
    assert "lab_msgs/msg/Probe" not in TS.fielddefs
    out = read_series(path, ["/lab/probe.gain", "/lab/probe.counts[2]"])
    np.testing.assert_array_equal(out["/lab/probe.gain"].values, 0.5 * np.arange(5))
    np.testing.assert_array_equal(out["/lab/probe.counts[2]"].values, 3.0 * np.arange(5))


def test_type_without_definition_is_a_clear_error_and_other_topics_still_read(
    tmp_path: Path,
) -> None:
    """A v8 SQLite bag (as from older ROS) with no definition for an unknown type."""
    path = tmp_path / "nodef"
    with Writer(path, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        good = w.add_connection("/stage/command", "std_msgs/msg/Float64", typestore=TS)
        bad = w.add_connection(
            "/lab/blob", "lab_msgs/msg/Blob", msgdef="", rihs01="RIHS01_" + "0" * 64
        )
        for k in range(4):
            w.write(good, k, TS.serialize_cdr(float64(k), "std_msgs/msg/Float64"))
            w.write(bad, k, b"\x00\x01\x00\x00garbage")
    topics = open_bag(path).topics()
    assert not topics["/lab/blob"].decodable
    assert "unknown message type 'lab_msgs/msg/Blob'" in topics["/lab/blob"].reason
    with pytest.raises(BagError, match=r"cannot decode /lab/blob .*lab_msgs/msg/Blob"):
        read_series(path, ["/lab/blob.x"])
    s = read_series(path, ["/stage/command"])["/stage/command"]
    np.testing.assert_array_equal(s.values, [0.0, 1.0, 2.0, 3.0])


def test_a_lone_mcap_file_reads_without_its_directory(tmp_path: Path) -> None:
    """Foxglove users pass the .mcap file itself."""
    write_reference_bag(tmp_path / "b", "mcap", 9)
    s = read_series(tmp_path / "b" / "b.mcap", ["/stage/command"])["/stage/command"]
    np.testing.assert_array_equal(s.values, 0.01 * np.arange(N))


def test_read_series_sorts_by_log_time(tmp_path: Path) -> None:
    """Messages written out of log-time order come back sorted (stable)."""
    path = tmp_path / "unordered"
    order = [3, 0, 4, 1, 2]
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        c = w.add_connection("/x/command", "std_msgs/msg/Float64", typestore=TS)
        for k in order:
            w.write(c, 1_000 + k, TS.serialize_cdr(float64(10.0 * k), "std_msgs/msg/Float64"))
    s = read_series(path, ["/x/command"])["/x/command"]
    np.testing.assert_array_equal(s.values, [0.0, 10.0, 20.0, 30.0, 40.0])


def test_partial_read_error_carries_the_readable_part(tmp_path: Path) -> None:
    """A bag without metadata.yaml (recorder killed) raises, with the data in .partial."""
    write_reference_bag(tmp_path / "b", "mcap", 9)
    (tmp_path / "b" / "metadata.yaml").unlink()
    with pytest.raises(PartialReadError, match=r"no metadata\.yaml") as info:
        read_series(tmp_path / "b", ["/stage/command"])
    np.testing.assert_array_equal(info.value.partial["/stage/command"].values, 0.01 * np.arange(N))
    ok = read_series(tmp_path / "b", ["/stage/command"], allow_partial=True)
    assert len(ok["/stage/command"]) == N


@pytest.mark.parametrize(
    ("storage", "mode"),
    [
        ("mcap", "STORAGE"),
        ("mcap", "FILE"),
        ("mcap", "MESSAGE"),
        ("sqlite3", "MESSAGE"),
        ("sqlite3", "FILE"),
    ],
)
def test_compressed_bags_read_like_plain_ones(tmp_path: Path, storage: str, mode: str) -> None:
    """zstd chunks (MCAP storage), per-message zstd, and whole-file zstd all decode."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode

    path = tmp_path / f"z_{storage}_{mode}"
    w = Writer(path, version=9, storage_plugin=STORAGES[storage])
    w.set_compression(getattr(CompressionMode, mode), CompressionFormat.ZSTD)
    with w:
        c = w.add_connection("/stage/command", "std_msgs/msg/Float64", typestore=TS)
        for k in range(300):
            w.write(c, 1000 + k, TS.serialize_cdr(float64(k / 7), "std_msgs/msg/Float64"))
    s = read_series(path, ["/stage/command"])["/stage/command"]
    np.testing.assert_array_equal(s.values, np.arange(300) / 7)
