"""Read rosbag2 bags (MCAP or SQLite3, metadata v8/v9, closed or not) into numpy series.

Why: diagnosis, identification and the CLI want ``t`` and ``values`` arrays per field, from
bags recorded here or by ``ros2 bag record``, and a damaged bag must still give what it holds.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

from piezo_ros.bag._storage import (
    MCAP_MAGIC,
    RawConnection,
    StorageScan,
    read_mcap_summary,
    read_sqlite3_topics,
    scan_mcap,
    scan_sqlite3,
)
from piezo_ros.bag.selector import Selector, SelectorError, parse_selector
from piezo_ros.bag.typestore import make_typestore
from piezo_ros.errors import BagError
from piezo_ros.timebase import NS_PER_S, stamp_to_ns

if TYPE_CHECKING:
    from collections.abc import Iterable, Iterator, Sequence

    from rosbags.typesys.store import Typestore

    from piezo_ros._typing import Float1D

__all__ = [
    "Bag",
    "Message",
    "PartialReadError",
    "Series",
    "TopicMeta",
    "open_bag",
    "read_messages",
    "read_series",
]

_SEP = "=" * 80 + "\n"


class PartialReadError(BagError):
    """The bag is truncated or corrupt; ``partial`` holds what was readable."""

    def __init__(self, message: str, partial: Any, problems: Sequence[str]) -> None:
        super().__init__(message)
        self.partial = partial
        self.problems = list(problems)


@dataclass(frozen=True, slots=True, eq=False)
class Series:
    """One selected field over time.

    Attributes
    ----------
    selector : str
        The selector text as asked for (canonical form).
    field : str
        The resolved selector (a bare topic expanded to its one numeric field).
    msgtype : str
        The message type of the topic.
    t : ndarray, float64 [s]
        Header stamp where the message has one (and it is set), else the log time.
    values : ndarray, float64
        The field; NaN where an index was past the end of that message's array.
    t_log : ndarray, float64 [s]
        Log (receive) time.
    stamp_source : str
        ``"header"`` or ``"log"``: where ``t`` comes from.
    """

    selector: str
    field: str
    msgtype: str
    t: Float1D
    values: Float1D
    t_log: Float1D
    stamp_source: str

    def __len__(self) -> int:
        return int(self.values.size)


@dataclass(frozen=True, slots=True)
class TopicMeta:
    """What a bag says about one topic: type, definition, QoS, counts, decodability."""

    name: str
    msgtype: str
    count: int
    qos: str
    digest: str
    decodable: bool
    reason: str = ""


@dataclass(frozen=True, slots=True)
class Message:
    """One decoded message with its topic, type and log time [ns]."""

    topic: str
    msgtype: str
    log_time_ns: int
    msg: Any


@dataclass(slots=True)
class Bag:
    """An opened bag: its files, storage, metadata, connections and decoders.

    Problems met while opening or reading (missing metadata, truncation, undecodable
    messages) accumulate in ``problems``; ``complete`` is False once there is any.
    """

    path: Path
    storage_id: str
    files: list[Path]
    version: int | None
    ros_distro: str
    metadata_counts: dict[str, int] | None
    typestore: Typestore
    compression_mode: str = ""
    compression_format: str = ""
    problems: list[str] = field(default_factory=list)
    connections: dict[tuple[int, int], RawConnection] = field(default_factory=dict)
    _decoders: dict[str, tuple[Typestore | None, str]] = field(default_factory=dict)
    _meta_digests: dict[tuple[str, str], str] = field(default_factory=dict)
    _meta_qos: dict[tuple[str, str], str] = field(default_factory=dict)
    _plain: dict[Path, Path] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """True while nothing was found missing, truncated or corrupt."""
        return not self.problems

    # ------------------------------------------------------------------ raw access
    def raw_messages(
        self, topics: Iterable[str] | None = None, *, want_data: bool = True
    ) -> Iterator[tuple[RawConnection, int, bytes | memoryview]]:
        """Yield ``(connection, log_time_ns, data)`` in storage order (per file)."""
        wanted = None if topics is None else set(topics)
        for index, file in enumerate(self.files):
            scan = StorageScan(file)
            plain = self._plain_file(file, scan)
            if self.storage_id == "mcap":
                rows = scan_mcap(plain, scan, want_data=want_data)
            else:
                rows = scan_sqlite3(plain, scan, want_data=want_data, topics=wanted)
            try:
                for cid, stamp, data in rows:
                    conn = scan.connections.get(cid)
                    if conn is None:
                        scan.problem(f"message on unknown channel {cid}, skipped")
                        continue
                    conn = self._remember(index, conn)
                    if wanted is None or conn.topic in wanted:
                        yield conn, stamp, self._maybe_decompress(data, scan)
            finally:
                for conn in scan.connections.values():
                    self._remember(index, conn)
                for text in scan.problems:
                    if text not in self.problems:
                        self.problems.append(text)

    def _plain_file(self, file: Path, scan: StorageScan) -> Path:
        """A file-compressed storage file (``x.mcap.zstd``) decompressed into a temp file."""
        if self.compression_mode != "file" and file.suffix != ".zstd":
            return file
        import atexit
        import shutil
        import tempfile

        try:
            from backports import zstd
        except ImportError:  # Python >= 3.14
            from compression import zstd  # type: ignore[import-not-found,no-redef]  # stdlib from 3.14, else the backport
        if file in self._plain:
            return self._plain[file]
        tmp = Path(tempfile.mkdtemp(prefix="piezo_bag_"))
        atexit.register(shutil.rmtree, tmp, True)
        plain = tmp / file.with_suffix("").name
        try:
            with zstd.open(file, "rb") as src, plain.open("wb") as dst:
                shutil.copyfileobj(src, dst)
        except Exception as err:  # a damaged archive raises anything
            scan.problem(f"cannot decompress ({self.compression_format or 'zstd'}): {err}")
        self._plain[file] = plain
        return plain

    def _maybe_decompress(self, data: bytes | memoryview, scan: StorageScan) -> bytes | memoryview:
        if self.compression_mode != "message" or not data:
            return data
        try:
            from backports import zstd

            return zstd.decompress(bytes(data))
        except Exception as err:
            scan.problem(f"cannot decompress a message: {err}")
            return b""

    def _remember(self, file_index: int, conn: RawConnection) -> RawConnection:
        key = (file_index, conn.id)
        known = self.connections.get(key)
        if known is not None:
            return known
        meta_key = (conn.topic, conn.msgtype)
        if not conn.digest and meta_key in self._meta_digests:
            conn = _replace(conn, digest=self._meta_digests[meta_key])
        if not conn.qos and meta_key in self._meta_qos:
            conn = _replace(conn, qos=self._meta_qos[meta_key])
        self.connections[key] = conn
        return conn

    def scan_connections(self) -> None:
        """Learn every connection: from the MCAP summary or SQLite topics table when the
        file is intact, else by reading the whole file once without message data."""
        if self.compression_mode != "file" and not any(f.suffix == ".zstd" for f in self.files):
            quick = read_mcap_summary if self.storage_id == "mcap" else read_sqlite3_topics
            found: list[tuple[int, StorageScan]] = []
            for index, file in enumerate(self.files):
                scan = StorageScan(file)
                if not quick(file, scan):
                    break
                found.append((index, scan))
            else:
                for index, scan in found:
                    for conn in scan.connections.values():
                        self._remember(index, conn)
                return
        for _ in self.raw_messages(want_data=False):
            pass

    # ------------------------------------------------------------------ decoding
    def decoder(self, conn: RawConnection) -> tuple[Typestore | None, str]:
        """The typestore that decodes ``conn`` (None when it cannot), and why not."""
        key = f"{conn.msgtype}\0{conn.digest}\0{hash(conn.msgdef)}"
        if key not in self._decoders:
            self._decoders[key] = _make_decoder(self.typestore, conn)
        return self._decoders[key]

    def topics(self) -> dict[str, TopicMeta]:
        """Per-topic metadata: counts from metadata.yaml when present, else from a scan."""
        if not self.connections:
            self.scan_connections()
        counts: dict[str, int] = dict(self.metadata_counts or {})
        out: dict[str, TopicMeta] = {}
        for conn in self.connections.values():
            if conn.topic in out:
                continue
            store, reason = self.decoder(conn)
            out[conn.topic] = TopicMeta(
                name=conn.topic,
                msgtype=conn.msgtype,
                count=counts.get(conn.topic, -1),
                qos=conn.qos,
                digest=conn.digest,
                decodable=store is not None,
                reason=reason,
            )
        return out

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[Message]:
        """Decoded messages; undecodable ones are skipped and counted in ``problems``."""
        bad: dict[str, int] = {}
        try:
            for conn, stamp, data in self.raw_messages(topics):
                store, _reason = self.decoder(conn)
                if store is None:
                    continue  # listed by topics(); read_series refuses to select it
                try:
                    msg = store.deserialize_cdr(bytes(data), conn.msgtype)
                except Exception:  # corrupt CDR raises anything
                    bad[conn.topic] = bad.get(conn.topic, 0) + 1
                    continue
                yield Message(conn.topic, conn.msgtype, stamp, msg)
        finally:
            for topic, n in sorted(bad.items()):
                self.problems.append(f"{topic}: {n} message(s) could not be decoded (corrupt)")


def _replace(conn: RawConnection, **changes: Any) -> RawConnection:
    return replace(conn, **changes)


def _types_from_definition(conn: RawConnection) -> dict[str, Any]:
    if conn.msgdef_format == "ros2msg":
        return dict(get_types_from_msg(conn.msgdef, conn.msgtype))
    types: dict[str, Any] = {}
    if conn.msgdef.startswith(f"{_SEP}IDL: "):
        for part in conn.msgdef.split(_SEP)[1:]:
            _hdr, _, idl = part.partition("\n")
            types.update(get_types_from_idl(idl))
    else:
        types.update(get_types_from_idl(conn.msgdef))
    return types


def _make_decoder(base: Typestore, conn: RawConnection) -> tuple[Typestore | None, str]:
    """Pick a typestore for one connection.

    The project/Jazzy store is used when it knows the type and its hash agrees with the bag's;
    else the definition stored in the bag is parsed into a private store (an older or foreign
    version of a type decodes with its own layout).
    """
    if conn.serialization_format not in ("cdr", ""):
        return None, f"serialization {conn.serialization_format!r} is not CDR"
    known = conn.msgtype in base.fielddefs
    if known:
        try:
            ours = base.hash_rihs01(conn.msgtype)
        except Exception:
            ours = ""
        if not conn.digest or conn.digest == ours:
            return base, ""
    if conn.msgdef and conn.msgdef_format in ("ros2msg", "ros2idl"):
        try:
            store = get_typestore(Stores.EMPTY)
            store.register(_types_from_definition(conn))
            if conn.msgtype in store.fielddefs:
                return store, "" if not known else "decoded with the definition stored in the bag"
        except Exception as err:  # a corrupt definition raises anything
            if known:
                return base, f"definition in the bag unreadable ({err}); used the built-in one"
            return None, f"unknown type and unreadable definition in the bag: {err}"
    if known:
        return base, "hash differs from the built-in definition; decoded with the built-in one"
    return None, f"unknown message type {conn.msgtype!r} and no definition in the bag"


# ---------------------------------------------------------------------- opening


def _load_metadata(path: Path, problems: list[str]) -> dict[str, Any] | None:
    meta_path = path / "metadata.yaml"
    if not meta_path.exists():
        problems.append(
            f"{path.name}: no metadata.yaml (the bag was not closed); scanned the files"
        )
        return None
    try:
        data = yaml.safe_load(meta_path.read_text(encoding="utf-8"))
        info = data["rosbag2_bagfile_information"]
        if not isinstance(info, dict):
            raise TypeError("rosbag2_bagfile_information is not a mapping")
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError) as err:
        problems.append(f"{meta_path}: unreadable ({type(err).__name__}); scanned the files")
        return None
    return info


def _int_or_none(value: Any) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def open_bag(path: str | Path, *, typestore: Typestore | None = None) -> Bag:
    """Open a bag directory (or a lone ``.mcap`` / ``.db3`` file) for reading.

    Raises
    ------
    BagError
        The path does not exist or holds no storage file.
    """
    path = Path(path)
    if not path.exists():
        msg = f"{path}: no such bag"
        raise BagError(msg)
    store = make_typestore() if typestore is None else typestore
    problems: list[str] = []
    info: dict[str, Any] | None = None
    if path.is_file():
        files = [path]
    else:
        info = _load_metadata(path, problems)
        files = []
        if info is not None:
            rel = info.get("relative_file_paths")
            if isinstance(rel, list):
                files = [path / str(x) for x in rel if (path / str(x)).is_file()]
                missing = [str(x) for x in rel if not (path / str(x)).is_file()]
                if missing:
                    problems.append(f"{path.name}: storage file(s) missing: {', '.join(missing)}")
        if not files:
            files = sorted(
                p
                for p in path.iterdir()
                if p.is_file()
                and (p.suffix in (".mcap", ".db3") or p.name.endswith((".mcap.zstd", ".db3.zstd")))
            )
    if not files:
        msg = f"{path}: not a rosbag2 bag (no metadata.yaml and no .mcap/.db3 file)"
        raise BagError(msg)
    storage = _storage_id(files[0], info)
    if storage not in ("mcap", "sqlite3"):
        msg = f"{path}: storage {storage!r} is not supported (mcap, sqlite3)"
        raise BagError(msg)
    bag = Bag(
        path=path,
        storage_id=storage,
        files=files,
        version=_int_or_none((info or {}).get("version")),
        ros_distro=str((info or {}).get("ros_distro", "") or ""),
        metadata_counts=None,
        typestore=store,
        compression_mode=str((info or {}).get("compression_mode", "") or ""),
        compression_format=str((info or {}).get("compression_format", "") or ""),
        problems=problems,
    )
    if info is not None:
        _apply_topic_metadata(bag, info)
    return bag


def _storage_id(file: Path, info: dict[str, Any] | None) -> str:
    declared = str((info or {}).get("storage_identifier", "") or "")
    if declared:
        return declared
    if file.suffix == ".db3" or file.name.endswith(".db3.zstd"):
        return "sqlite3"
    if file.name.endswith(".mcap.zstd"):
        return "mcap"
    try:
        with file.open("rb") as fh:
            head = fh.read(16)
    except OSError:
        return "mcap" if file.suffix == ".mcap" else "unknown"
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(b"SQLite format 3"):
        return "sqlite3"
    return "mcap" if file.suffix == ".mcap" else "unknown"


def _apply_topic_metadata(bag: Bag, info: dict[str, Any]) -> None:
    entries = info.get("topics_with_message_count")
    if not isinstance(entries, list):
        return
    counts: dict[str, int] = {}
    for entry in entries:
        try:
            meta = entry["topic_metadata"]
            name, msgtype = str(meta["name"]), str(meta["type"])
            count = int(entry["message_count"])
        except (KeyError, TypeError, ValueError):
            continue
        counts[name] = counts.get(name, 0) + count
        digest = meta.get("type_description_hash")
        if isinstance(digest, str) and digest:
            bag._meta_digests[(name, msgtype)] = digest
        qos = meta.get("offered_qos_profiles")
        if isinstance(qos, str):
            bag._meta_qos[(name, msgtype)] = qos
        elif isinstance(qos, list):
            bag._meta_qos[(name, msgtype)] = yaml.safe_dump(qos)
    bag.metadata_counts = counts


# ---------------------------------------------------------------------- series


def read_messages(
    bag_path: str | Path, topics: Iterable[str] | None = None, *, typestore: Typestore | None = None
) -> list[Message]:
    """All decodable messages (optionally of some topics) in storage order.

    Raises
    ------
    PartialReadError
        The bag is damaged; ``partial`` is the list of what was read.
    """
    bag = open_bag(bag_path, typestore=typestore)
    out = list(bag.messages(topics))
    if not bag.complete:
        raise PartialReadError(_partial_text(bag), out, bag.problems)
    return out


def _partial_text(bag: Bag) -> str:
    return f"{bag.path}: incomplete: {bag.problems[0]}" + (
        f" (+{len(bag.problems) - 1} more)" if len(bag.problems) > 1 else ""
    )


def _has_header(store: Typestore, msgtype: str) -> bool:
    fields = store.fielddefs[msgtype][1]
    return bool(fields) and fields[0][0] == "header" and fields[0][1][1] == "std_msgs/msg/Header"


def read_series(
    bag_path: str | Path,
    selectors: Iterable[str | Selector],
    *,
    typestore: Typestore | None = None,
    allow_partial: bool = False,
) -> dict[str, Series]:
    """Read selected fields as time series.

    Parameters
    ----------
    bag_path : str or Path
        Bag directory (or a lone ``.mcap``/``.db3``).
    selectors : iterable of str or Selector
        ``TOPIC.FIELD[INDEX]...``; a topic alone selects its one numeric field.
    allow_partial : bool
        Return what is readable from a damaged bag instead of raising.

    Returns
    -------
    dict of str to Series
        Keyed by the canonical selector text, in the order given; samples sorted by log time.

    Raises
    ------
    SelectorError
        Malformed selector, topic not in the bag, field not in the type.
    BagError
        Missing bag, or a selected topic whose type cannot be decoded.
    PartialReadError
        Damaged bag and ``allow_partial`` is False; ``partial`` holds the dict.
    """
    sels = [s if isinstance(s, Selector) else parse_selector(s) for s in selectors]
    if not sels:
        msg = "no selectors given"
        raise SelectorError(msg)
    bag = open_bag(bag_path, typestore=typestore)
    topics = bag.topics()
    resolved: dict[str, tuple[Selector, Selector, str]] = {}
    header: dict[str, bool] = {}
    for sel in sels:
        meta = topics.get(sel.topic)
        if meta is None:
            names = ", ".join(sorted(topics)) or "none"
            msg = f"{sel}: topic {sel.topic!r} is not in {bag.path} (topics: {names})"
            if not bag.complete:
                msg += "; the bag is damaged: " + "; ".join(bag.problems[:2])
                raise BagError(msg)
            raise SelectorError(msg)
        if not meta.decodable:
            msg = f"{sel}: cannot decode {sel.topic} in {bag.path}: {meta.reason}"
            raise BagError(msg)
        conn = next(c for c in bag.connections.values() if c.topic == sel.topic)
        store, _ = bag.decoder(conn)
        assert store is not None
        resolved[str(sel)] = (sel, sel.resolve(store, meta.msgtype), meta.msgtype)
        header[sel.topic] = _has_header(store, meta.msgtype)
    wanted = {s.topic for s, _, _ in resolved.values()}
    cols: dict[str, tuple[list[int], list[int], list[float]]] = {k: ([], [], []) for k in resolved}
    by_topic: dict[str, list[tuple[str, Selector]]] = {}
    for key, (sel, res, _msgtype) in resolved.items():
        by_topic.setdefault(sel.topic, []).append((key, res))
    for message in bag.messages(wanted):
        if header[message.topic]:
            stamp_ns = stamp_to_ns(message.msg.header.stamp)
        else:
            stamp_ns = -1
        for key, res in by_topic[message.topic]:
            try:
                value = res.value(message.msg)
            except (AttributeError, TypeError, ValueError):
                value = float("nan")
            t_list, log_list, v_list = cols[key]
            t_list.append(stamp_ns)
            log_list.append(message.log_time_ns)
            v_list.append(value)
    out: dict[str, Series] = {}
    for key, (sel, res, msgtype) in resolved.items():
        t_list, log_list, v_list = cols[key]
        t_log_ns = np.asarray(log_list, dtype=np.int64)
        stamps = np.asarray(t_list, dtype=np.int64)
        order = np.argsort(t_log_ns, kind="stable")
        t_log_ns, stamps = t_log_ns[order], stamps[order]
        values = np.asarray(v_list, dtype=np.float64)[order]
        use_header = bool(stamps.size) and bool(np.all(stamps >= 0)) and bool(np.any(stamps > 0))
        t_ns = stamps if use_header else t_log_ns
        out[key] = Series(
            selector=str(sel),
            field=str(res),
            msgtype=msgtype,
            t=t_ns.astype(np.float64) / NS_PER_S,
            values=values,
            t_log=t_log_ns.astype(np.float64) / NS_PER_S,
            stamp_source="header" if use_header else "log",
        )
    if not bag.complete and not allow_partial:
        raise PartialReadError(_partial_text(bag), out, bag.problems)
    return out
