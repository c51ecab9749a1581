"""MCAP files laid out as the mcap C++ writer of `ros2 bag record` does, built by hand here
(from the MCAP spec, independently of rosbags): schemas and channels outside chunks,
lz4 and zstd chunks with CRCs, message indexes, a loose message, channel metadata with the
QoS and the type hash."""

from __future__ import annotations

import struct
from binascii import crc32
from pathlib import Path

import numpy as np
import pytest

from piezo_ros.bag import PartialReadError, bag_info, make_typestore, open_bag, read_series

TS = make_typestore()
MAGIC = b"\x89MCAP0\r\n"
FLOAT64_DEF = "float64 data\n"
HASH = TS.hash_rihs01("std_msgs/msg/Float64")


def _s(text: str) -> bytes:
    raw = text.encode()
    return struct.pack("<I", len(raw)) + raw


def _rec(op: int, body: bytes) -> bytes:
    return bytes([op]) + struct.pack("<Q", len(body)) + body


def _message(cid: int, seq: int, t: int, value: float) -> bytes:
    data = bytes(
        TS.serialize_cdr(TS.types["std_msgs/msg/Float64"](data=value), "std_msgs/msg/Float64")
    )
    return _rec(0x05, struct.pack("<HIQQ", cid, seq, t, t) + data)


def _chunk(records: bytes, t0: int, t1: int, compression: str) -> bytes:
    if compression == "lz4":
        import lz4.frame

        packed = lz4.frame.compress(records)
    else:
        from backports import zstd

        packed = zstd.compress(records)
    body = struct.pack("<QQQI", t0, t1, len(records), crc32(records)) + _s(compression)
    return _rec(0x06, body + struct.pack("<Q", len(packed)) + packed)


def build_ros2_style_mcap(path: Path, *, corrupt_first_chunk: bool = False) -> None:
    """Header; schema; channel (with offered_qos_profiles and topic_type_hash); two chunks of
    50 messages (lz4, zstd) each followed by a message index; one loose message; data end;
    footer without summary."""
    out = bytearray(MAGIC)
    out += _rec(0x01, _s("ros2") + _s("libmcap 1.4.0"))
    out += _rec(
        0x03, struct.pack("<H", 1) + _s("std_msgs/msg/Float64") + _s("ros2msg") + _s(FLOAT64_DEF)
    )
    meta = (
        _s("offered_qos_profiles")
        + _s("- history: keep_last\n  depth: 10\n  reliability: reliable\n")
        + _s("topic_type_hash")
        + _s(HASH)
    )
    out += _rec(
        0x04,
        struct.pack("<HH", 1, 1)
        + _s("/stage/command")
        + _s("cdr")
        + struct.pack("<I", len(meta))
        + meta,
    )
    k = 0
    for compression in ("lz4", "zstd"):
        records = b"".join(_message(1, k + i, 1000 * (k + i), float(k + i)) for i in range(50))
        chunk = bytearray(_chunk(records, 1000 * k, 1000 * (k + 49), compression))
        if corrupt_first_chunk and compression == "lz4":
            chunk[-20] ^= 0xFF  # inside the compressed payload
        out += chunk
        out += _rec(0x07, struct.pack("<HI", 1, 0))  # (empty) message index
        k += 50
    out += _message(1, k, 1000 * k, float(k))  # a message outside any chunk
    out += _rec(0x0F, struct.pack("<I", 0))  # data end
    out += _rec(0x02, struct.pack("<QQI", 0, 0, 0)) + MAGIC
    path.write_bytes(bytes(out))


def test_ros2_style_mcap_reads_every_message(tmp_path: Path) -> None:
    """101 messages from lz4 and zstd chunks and a loose record, in order, with the hash."""
    path = tmp_path / "rec.mcap"
    build_ros2_style_mcap(path)
    s = read_series(path, ["/stage/command"])["/stage/command"]
    np.testing.assert_array_equal(s.values, np.arange(101, dtype=float))
    np.testing.assert_allclose(s.t_log, np.arange(101) * 1e-6, rtol=1e-12, atol=0)
    meta = open_bag(path).topics()["/stage/command"]
    assert meta.digest == HASH
    assert "reliability: reliable" in meta.qos


def test_chunk_with_bad_checksum_is_skipped_and_named(tmp_path: Path) -> None:
    """A damaged lz4 chunk: its 50 messages are lost, the rest read, the problem named."""
    path = tmp_path / "bad.mcap"
    build_ros2_style_mcap(path, corrupt_first_chunk=True)
    with pytest.raises(PartialReadError, match=r"checksum|decompress") as info:
        read_series(path, ["/stage/command"])
    values = info.value.partial["/stage/command"].values
    np.testing.assert_array_equal(values, np.arange(50, 101, dtype=float))
    assert not bag_info(path).complete
