"""Storage scanners that read what is there: MCAP record by record, SQLite3 row by row.

Why not rosbags' readers: they need metadata.yaml and an MCAP footer, which a recorder killed
with SIGKILL never writes. These scanners stream from the start of the file, stop at the first
record that does not fit, and say where (``problems``), so a truncated or corrupt bag still
gives every message before the damage.
"""

from __future__ import annotations

import shutil
import sqlite3
import struct
import tempfile
from binascii import crc32
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

__all__ = [
    "MCAP_MAGIC",
    "RawConnection",
    "StorageScan",
    "read_mcap_summary",
    "read_sqlite3_topics",
    "scan_mcap",
    "scan_sqlite3",
]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<HIQQ")
_MAX_PROBLEMS = 20


class _Bad(Exception):
    """A record does not fit (truncated or corrupt); carries a short reason."""


@dataclass(frozen=True, slots=True)
class RawConnection:
    """One (topic, type) connection as stored, with its definition and offered QoS text."""

    id: int
    topic: str
    msgtype: str
    msgdef: str = ""
    msgdef_format: str = ""  # ros2msg | ros2idl | ''
    digest: str = ""
    qos: str = ""
    serialization_format: str = "cdr"


@dataclass(slots=True)
class StorageScan:
    """State shared by one scan: connections seen so far and the problems met."""

    path: Path
    connections: dict[int, RawConnection] = field(default_factory=dict)
    problems: list[str] = field(default_factory=list)
    finished_cleanly: bool = False

    def problem(self, text: str) -> None:
        """Record a problem (capped, so a shredded file does not flood the report)."""
        if len(self.problems) < _MAX_PROBLEMS:
            self.problems.append(f"{self.path.name}: {text}")
        elif len(self.problems) == _MAX_PROBLEMS:
            self.problems.append(f"{self.path.name}: more problems not shown")


def _decompressor(name: str) -> Callable[[bytes, int], bytes]:
    if name == "":
        return lambda data, _size: data
    if name == "zstd":
        try:
            from compression import zstd  # type: ignore[import-not-found]  # Python >= 3.14 stdlib only
        except ImportError:
            from backports import zstd
        return lambda data, _size: zstd.decompress(data)
    if name == "lz4":
        from lz4.frame import decompress  # type: ignore[import-untyped]  # lz4 ships no type hints

        return lambda data, _size: decompress(data)
    msg = f"unsupported chunk compression {name!r}"
    raise _Bad(msg)


class _Buf:
    """Bounds-checked little-endian reads from bytes."""

    __slots__ = ("data", "pos")

    def __init__(self, data: bytes | memoryview) -> None:
        self.data = data
        self.pos = 0

    def take(self, n: int) -> bytes | memoryview:
        if n < 0 or self.pos + n > len(self.data):
            msg = f"field of {n} bytes runs past the end of its record"
            raise _Bad(msg)
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return _U16.unpack(self.take(2))[0]

    def u32(self) -> int:
        return _U32.unpack(self.take(4))[0]

    def u64(self) -> int:
        return _U64.unpack(self.take(8))[0]

    def string(self) -> str:
        raw = bytes(self.take(self.u32()))
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            msg = "string is not UTF-8"
            raise _Bad(msg) from None

    def rest(self) -> bytes | memoryview:
        return self.take(len(self.data) - self.pos)


def _str_map(buf: _Buf) -> dict[str, str]:
    sub = _Buf(buf.take(buf.u32()))
    out: dict[str, str] = {}
    while sub.pos < len(sub.data):
        key = sub.string()
        out[key] = sub.string()
    return out


class _McapState:
    def __init__(self, scan: StorageScan) -> None:
        self.scan = scan
        self.schemas: dict[int, tuple[str, str, str]] = {}

    def schema(self, body: bytes | memoryview) -> None:
        buf = _Buf(body)
        sid = buf.u16()
        name = buf.string()
        encoding = buf.string()
        raw = bytes(buf.take(buf.u32()))
        try:
            data = raw.decode("utf-8")
        except UnicodeDecodeError:
            data = ""
            self.scan.problem(f"schema {name!r}: definition is not UTF-8, ignored")
        self.schemas[sid] = (name, encoding, data)

    def channel(self, body: bytes | memoryview) -> None:
        buf = _Buf(body)
        cid = buf.u16()
        sid = buf.u16()
        topic = buf.string()
        encoding = buf.string()
        meta = _str_map(buf)
        name, fmt, msgdef = self.schemas.get(sid, ("", "", ""))
        if not name:
            self.scan.problem(f"channel {topic!r} refers to unknown schema {sid}")
        self.scan.connections.setdefault(
            cid,
            RawConnection(
                id=cid,
                topic=topic,
                msgtype=name,
                msgdef=msgdef,
                msgdef_format=fmt if fmt in ("ros2msg", "ros2idl") else "",
                digest=meta.get("topic_type_hash", ""),
                qos=meta.get("offered_qos_profiles", ""),
                serialization_format=encoding or "cdr",
            ),
        )


def _records(buf: _Buf) -> Iterator[tuple[int, int, bytes | memoryview]]:
    """(offset, opcode, body) of each record in ``buf`` until its end."""
    while buf.pos < len(buf.data):
        start = buf.pos
        op = buf.take(1)[0]
        length = buf.u64()
        yield start, op, buf.take(length)


def scan_mcap(
    path: Path, scan: StorageScan, *, want_data: bool = True
) -> Iterator[tuple[int, int, bytes | memoryview]]:
    """Yield ``(channel_id, log_time_ns, data)`` for every readable message, in file order.

    Fills ``scan.connections`` as schema and channel records pass; problems (truncation,
    corrupt record, bad chunk) go to ``scan.problems`` and end or skip the damaged part.
    """
    try:
        with path.open("rb") as fh:
            yield from _scan_mcap_file(fh, scan, want_data=want_data)
    except OSError as err:
        scan.problem(f"cannot read: {err.strerror or err}")


def _read_exact(fh: BinaryIO, n: int) -> bytes:
    data = fh.read(n)
    if len(data) != n:
        msg = f"truncated: needed {n} bytes, file has {len(data)}"
        raise _Bad(msg)
    return data


def _scan_mcap_file(
    fh: BinaryIO, scan: StorageScan, *, want_data: bool
) -> Iterator[tuple[int, int, bytes | memoryview]]:
    state = _McapState(scan)
    size = fh.seek(0, 2)
    fh.seek(0)
    magic = fh.read(8)
    if magic != MCAP_MAGIC:
        scan.problem("not an MCAP file (bad magic)" if magic else "empty file")
        return
    while True:
        offset = fh.tell()
        head = fh.read(9)
        if not head:
            scan.problem(f"truncated at byte {offset}: no footer (bag not closed)")
            return
        try:
            if len(head) != 9:
                msg = f"record header cut short ({len(head)} of 9 bytes)"
                raise _Bad(msg)
            op = head[0]
            length = _U64.unpack_from(head, 1)[0]
            if offset + 9 + length > size:
                msg = f"record of {length} bytes runs past the end of the file ({size} bytes)"
                raise _Bad(msg)
            body = _read_exact(fh, length)
        except (_Bad, struct.error, OverflowError, ValueError) as err:
            scan.problem(f"corrupt or truncated record at byte {offset}: {err}; stopped there")
            return
        if op == 0x02 or op == 0x0F:  # footer, data end: everything before was read
            scan.finished_cleanly = True
            return
        try:
            if op == 0x03:
                state.schema(body)
            elif op == 0x04:
                state.channel(body)
            elif op == 0x05:
                yield _message(body, scan, want_data)
            elif op == 0x06:
                yield from _chunk(body, offset, state, want_data)
            elif op == 0x01 or 0x07 <= op <= 0x0E or op >= 0x80:
                pass  # header, indexes, attachments, metadata, private records: not needed
            else:
                scan.problem(f"unknown record opcode {op:#04x} at byte {offset}; stopped there")
                return
        except (_Bad, struct.error, ValueError) as err:
            scan.problem(f"corrupt record {op:#04x} at byte {offset}: {err}; skipped")


def _message(
    body: bytes | memoryview, scan: StorageScan, want_data: bool
) -> tuple[int, int, bytes | memoryview]:
    if len(body) < _MSG_HEAD.size:
        msg = "message record too short"
        raise _Bad(msg)
    cid, _seq, log_time, _pub = _MSG_HEAD.unpack_from(body, 0)
    if log_time >= 1 << 63:
        msg = f"log time {log_time} out of range"
        raise _Bad(msg)
    return cid, log_time, (bytes(body[_MSG_HEAD.size :]) if want_data else b"")


def _chunk(
    body: bytes | memoryview, offset: int, state: _McapState, want_data: bool
) -> Iterator[tuple[int, int, bytes | memoryview]]:
    scan = state.scan
    buf = _Buf(body)
    _start, _end, size, crc = (buf.u64(), buf.u64(), buf.u64(), buf.u32())
    compression = buf.string()
    data = buf.take(buf.u64())
    try:
        raw = _decompressor(compression)(bytes(data), size)
    except _Bad:
        raise
    except Exception as err:  # any decompressor failure means a bad chunk
        msg = f"cannot decompress ({compression}): {err}"
        raise _Bad(msg) from None
    if len(raw) != size:
        msg = f"chunk size {len(raw)} != declared {size}"
        raise _Bad(msg)
    if crc and crc32(raw) != crc:
        msg = "chunk checksum mismatch"
        raise _Bad(msg)
    pos, end = 0, len(raw)
    try:
        while pos < end:
            if pos + 9 > end:
                msg = "record header cut short"
                raise _Bad(msg)
            op = raw[pos]
            start = pos + 9
            stop = start + _U64.unpack_from(raw, pos + 1)[0]
            if stop > end:
                msg = f"record of {stop - start} bytes runs past the chunk's end"
                raise _Bad(msg)
            if op == 0x05:
                if stop - start < _MSG_HEAD.size:
                    msg = "message record too short"
                    raise _Bad(msg)
                cid, _seq, log_time, _pub = _MSG_HEAD.unpack_from(raw, start)
                if log_time >= 1 << 63:
                    msg = f"log time {log_time} out of range"
                    raise _Bad(msg)
                yield cid, log_time, (raw[start + _MSG_HEAD.size : stop] if want_data else b"")
            elif op == 0x03:
                state.schema(memoryview(raw)[start:stop])
            elif op == 0x04:
                state.channel(memoryview(raw)[start:stop])
            pos = stop
    except (_Bad, struct.error, ValueError) as err:
        scan.problem(f"corrupt chunk at byte {offset}: {err}; rest of the chunk skipped")


def read_mcap_summary(path: Path, scan: StorageScan) -> bool:
    """Connections from a closed MCAP's summary section (no scan); False if there is none."""
    try:
        with path.open("rb") as fh:
            size = fh.seek(0, 2)
            if size < 8 + 9 + 37:
                return False
            fh.seek(0)
            if fh.read(8) != MCAP_MAGIC:
                return False
            fh.seek(size - 37)
            footer = fh.read(37)
            if footer[-8:] != MCAP_MAGIC or footer[0] != 0x02:
                return False
            summary_start = _U64.unpack_from(footer, 9)[0]
            if not 8 < summary_start < size - 37:
                return False
            fh.seek(summary_start)
            body = _Buf(fh.read(size - 37 - summary_start))
    except OSError:
        return False
    state = _McapState(StorageScan(path))
    try:
        for _pos, op, rec in _records(body):
            if op == 0x03:
                state.schema(rec)
            elif op == 0x04:
                state.channel(rec)
    except (_Bad, struct.error, ValueError):
        return False
    if not state.scan.connections:
        return False
    scan.connections.update(state.scan.connections)
    return True


def read_sqlite3_topics(path: Path, scan: StorageScan) -> bool:
    """Connections from the topics table only (no message rows read)."""
    gen = scan_sqlite3(path, scan, want_data=False, topics_only=True)
    for _ in gen:
        pass
    return bool(scan.connections) and not scan.problems


# --------------------------------------------------------------------------- SQLite3


def _open_sqlite(path: Path, scan: StorageScan) -> tuple[sqlite3.Connection, Path | None]:
    """Open read-only; with a hot journal (killed writer), roll back in a temporary copy."""
    journal = path.with_name(path.name + "-journal")
    wal = path.with_name(path.name + "-wal")
    if (journal.exists() and journal.stat().st_size > 0) or wal.exists():
        tmp = Path(tempfile.mkdtemp(prefix="piezo_bag_"))
        for src in (path, journal, wal):
            if src.exists():
                shutil.copy2(src, tmp / src.name)
        scan.problem("writer did not close the database (journal left); read committed rows")
        return sqlite3.connect(str(tmp / path.name)), tmp
    uri = f"file:{path}?mode=ro"
    return sqlite3.connect(uri, uri=True), None


def scan_sqlite3(
    path: Path,
    scan: StorageScan,
    *,
    want_data: bool = True,
    topics_only: bool = False,
    topics: set[str] | None = None,
) -> Iterator[tuple[int, int, bytes | memoryview]]:
    """Yield ``(topic_id, timestamp_ns, data)`` rows in timestamp order; fill connections.

    ``topics`` limits the rows read to those topics (filtered in SQL).
    """
    tmp: Path | None = None
    conn: sqlite3.Connection | None = None
    try:
        conn, tmp = _open_sqlite(path, scan)
        conn.text_factory = lambda raw: raw.decode("utf-8", errors="replace")
        cur = conn.cursor()
        tables = {r[0] for r in cur.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"topics", "messages"} <= tables:
            scan.problem("not a rosbag2 SQLite3 database (no topics/messages tables)")
            return
        cols = [r[1] for r in cur.execute("PRAGMA table_info(topics)")]
        defs: dict[str, tuple[str, str, str]] = {}
        if "message_definitions" in tables:
            for name, enc, text, digest in cur.execute(
                "SELECT topic_type, encoding, encoded_message_definition, type_description_hash"
                " FROM message_definitions"
            ):
                defs[str(name)] = (str(enc), str(text), str(digest))
        select = ["id", "name", "type", "serialization_format"]
        select += [c for c in ("offered_qos_profiles", "type_description_hash") if c in cols]
        for row in cur.execute(f"SELECT {', '.join(select)} FROM topics"):
            rec = dict(zip(select, row, strict=True))
            enc, text, digest = defs.get(str(rec["type"]), ("", "", ""))
            scan.connections[int(rec["id"])] = RawConnection(
                id=int(rec["id"]),
                topic=str(rec["name"]),
                msgtype=str(rec["type"]),
                msgdef=text,
                msgdef_format=enc if enc in ("ros2msg", "ros2idl") else "",
                digest=str(rec.get("type_description_hash") or digest or ""),
                qos=str(rec.get("offered_qos_profiles") or ""),
                serialization_format=str(rec["serialization_format"] or "cdr"),
            )
        if topics_only:
            return
        what = "topic_id, timestamp, data" if want_data else "topic_id, timestamp, ''"
        bad_rows = 0
        where, args = "", tuple[int, ...]()
        if topics is not None:
            ids = [c.id for c in scan.connections.values() if c.topic in topics]
            where = f" WHERE topic_id IN ({', '.join('?' * len(ids))})" if ids else " WHERE 0"
            args = tuple(ids)
        for topic_id, stamp, data in cur.execute(
            f"SELECT {what} FROM messages{where} ORDER BY timestamp, id", args
        ):
            if not (
                isinstance(topic_id, int)
                and isinstance(stamp, int)
                and 0 <= stamp < 1 << 63
                and isinstance(data, (bytes, str))
            ):
                bad_rows += 1
                continue
            yield topic_id, stamp, data if isinstance(data, bytes) else b""
        if bad_rows:
            scan.problem(f"{bad_rows} message row(s) with impossible values skipped")
        scan.finished_cleanly = True
    except (sqlite3.Error, ValueError, TypeError, OverflowError) as err:
        scan.problem(f"database error: {err}; stopped there")
    except OSError as err:
        scan.problem(f"cannot read: {err.strerror or err}")
    finally:
        if conn is not None:
            conn.close()
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
