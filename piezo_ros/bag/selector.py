"""Field selectors ``TOPIC.FIELD[INDEX]...`` (``/stage/joint_states.position[0]``).

Why a small parser of our own: the same text names a column in the CLI, a CSV header and an
import mapping, so it must round-trip (``str(parse_selector(s))`` is canonical) and fail with a
message that points at the offending character.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from rosbags.typesys.base import Nodetype

from piezo_ros.errors import BagError

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = ["NUMERIC_TYPES", "Selector", "SelectorError", "numeric_leaves", "parse_selector"]

NUMERIC_TYPES = frozenset(
    {
        "bool", "byte", "char", "float32", "float64", "int8", "int16", "int32", "int64",
        "uint8", "uint16", "uint32", "uint64", "octet",
    }
)  # fmt: skip

_TOKEN = r"[A-Za-z_][A-Za-z0-9_]*"
_TOPIC_RE = re.compile(rf"/(?:{_TOKEN}(?:/{_TOKEN})*)?")
_FIELD_RE = re.compile(rf"\.({_TOKEN})")
_INDEX_RE = re.compile(r"\[(-?[0-9]+)\]")
_MAX_INDEX = 2**31


class SelectorError(BagError, ValueError):
    """A selector's text is malformed or names a field the message type does not have."""


@dataclass(frozen=True, slots=True)
class Selector:
    """A topic and a path of field names (str) and array indices (int) into its message."""

    topic: str
    path: tuple[str | int, ...] = ()

    def __post_init__(self) -> None:
        if not _TOPIC_RE.fullmatch(self.topic) or self.topic == "/":
            msg = (
                f"selector topic {self.topic!r}: must be an absolute ROS topic name like "
                "/stage/command"
            )
            raise SelectorError(msg)
        if self.path and not isinstance(self.path[0], str):
            msg = f"selector {self.topic}{self.path!r}: must start with a field name, not an index"
            raise SelectorError(msg)
        for part in self.path:
            if isinstance(part, bool) or not isinstance(part, (str, int)):
                msg = f"selector path part {part!r}: must be a field name or an int index"
                raise SelectorError(msg)
            if isinstance(part, str) and not re.fullmatch(_TOKEN, part):
                msg = f"selector field {part!r}: must match {_TOKEN}"
                raise SelectorError(msg)
            if isinstance(part, int) and abs(part) >= _MAX_INDEX:
                msg = f"selector index {part}: must be below {_MAX_INDEX} in magnitude"
                raise SelectorError(msg)

    def __str__(self) -> str:
        out = [self.topic]
        for part in self.path:
            out.append(f"[{part}]" if isinstance(part, int) else f".{part}")
        return "".join(out)

    @property
    def field_text(self) -> str:
        """The path without the topic, e.g. ``position[0]`` ('' for the topic alone)."""
        return str(self)[len(self.topic) :].lstrip(".")

    def resolve(self, typestore: Typestore, msgtype: str) -> Selector:
        """Check the path against ``msgtype``'s definition; expand a bare topic to its one field.

        Raises
        ------
        SelectorError
            Unknown field (lists the known ones), indexing a non-array, or a leaf that is not a
            number; a bare topic whose message has not exactly one numeric field.
        """
        if msgtype not in typestore.fielddefs:
            msg = f"{self}: message type {msgtype!r} is not known (no definition)"
            raise SelectorError(msg)
        if not self.path:
            leaves = numeric_leaves(typestore, msgtype)
            if len(leaves) != 1:
                shown = ", ".join(".".join(map(str, x)) for x in leaves[:8]) or "none"
                msg = (
                    f"{self}: {msgtype} has {len(leaves)} numeric fields ({shown}); "
                    "name one, e.g. TOPIC.FIELD"
                )
                raise SelectorError(msg)
            return Selector(self.topic, leaves[0])
        node: tuple[Any, Any] = (Nodetype.NAME, msgtype)
        where = msgtype
        for part in self.path:
            kind, detail = node
            if isinstance(part, str):
                if kind != Nodetype.NAME:
                    msg = f"{self}: {where} is not a message, it has no field {part!r}"
                    raise SelectorError(msg)
                fields = dict(typestore.fielddefs[detail][1])
                if part not in fields:
                    names = ", ".join(fields) or "none"
                    msg = f"{self}: {detail} has no field {part!r} (fields: {names})"
                    raise SelectorError(msg)
                node = fields[part]
                where = f"{where}.{part}"
            else:
                if kind not in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                    msg = f"{self}: {where} is not an array, it cannot be indexed [{part}]"
                    raise SelectorError(msg)
                size = detail[1]
                if kind == Nodetype.ARRAY and not -size <= part < size:
                    msg = f"{self}: index {part} out of range for {where} (fixed size {size})"
                    raise SelectorError(msg)
                node = detail[0]
                where = f"{where}[{part}]"
        kind, detail = node
        if kind != Nodetype.BASE or detail[0] not in NUMERIC_TYPES:
            what = {
                Nodetype.NAME: f"a message ({detail})",
                Nodetype.ARRAY: "an array (add [INDEX])",
                Nodetype.SEQUENCE: "an array (add [INDEX])",
            }.get(kind, f"a {detail[0] if kind == Nodetype.BASE else kind}")
            msg = f"{self}: selects {what}, not a number"
            raise SelectorError(msg)
        return self

    def value(self, msg: object) -> float:
        """The selected number of one decoded message (NaN when an index is past the end).

        Call :meth:`resolve` first: an unresolved bare topic or a wrong field raises here.
        """
        obj: Any = msg
        for part in self.path:
            if isinstance(part, str):
                obj = getattr(obj, part)
            else:
                try:
                    obj = obj[part]
                except IndexError:
                    return float("nan")
        return float(obj)


def numeric_leaves(typestore: Typestore, msgtype: str) -> list[tuple[str | int, ...]]:
    """Paths of the scalar numeric fields of ``msgtype`` (headers excluded, arrays skipped)."""
    out: list[tuple[str | int, ...]] = []

    def walk(name: str, prefix: tuple[str | int, ...]) -> None:
        for field, (kind, detail) in typestore.fielddefs[name][1]:
            if kind == Nodetype.NAME:
                if detail in ("std_msgs/msg/Header", "builtin_interfaces/msg/Time"):
                    continue
                walk(str(detail), (*prefix, field))
            elif kind == Nodetype.BASE and detail[0] in NUMERIC_TYPES:
                out.append((*prefix, field))

    walk(msgtype, ())
    return out


def parse_selector(text: str) -> Selector:
    """Parse ``TOPIC[.FIELD | [INDEX]]...``; surrounding whitespace is ignored.

    Examples
    --------
    >>> str(parse_selector("/stage/joint_states.position[0]"))
    '/stage/joint_states.position[0]'
    >>> parse_selector("/gripper/force.wrench.force.x").path
    ('wrench', 'force', 'x')

    Raises
    ------
    SelectorError
        Names the text and the position of the first character that does not fit.
    """
    if not isinstance(text, str):
        msg = f"selector {text!r}: must be a string"
        raise SelectorError(msg)
    src = text.strip()
    topic_match = _TOPIC_RE.match(src)
    if topic_match is None or topic_match.end() <= 1:
        msg = f"selector {text!r}: must start with an absolute topic like /stage/joint_states"
        raise SelectorError(msg)
    topic = topic_match.group(0)
    pos = topic_match.end()
    if topic.endswith("/"):
        msg = f"selector {text!r}: topic must not end with '/'"
        raise SelectorError(msg)
    path: list[str | int] = []
    while pos < len(src):
        field = _FIELD_RE.match(src, pos)
        if field is not None:
            path.append(field.group(1))
            pos = field.end()
            continue
        index = _INDEX_RE.match(src, pos)
        if index is not None and path:
            value = int(index.group(1))
            if abs(value) >= _MAX_INDEX:
                msg = f"selector {text!r}: index {value} too large"
                raise SelectorError(msg)
            path.append(value)
            pos = index.end()
            continue
        hint = "expected .FIELD or [INDEX]" if path else "expected .FIELD after the topic"
        msg = f"selector {text!r}: unexpected {src[pos]!r} at position {pos}, {hint}"
        raise SelectorError(msg)
    return Selector(topic, tuple(path))
