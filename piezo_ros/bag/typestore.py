"""One explicit rosbags Typestore: ROS 2 Jazzy plus the project's msg_defs (.msg/.srv).

Why: bags carry project types (``piezo_msgs/msg/ControllerState``) that the stock Jazzy store
does not know; registering the same .msg text that colcon builds gives the same RIHS01 hash as
ROS, so bags written here open in ``ros2 bag`` and Foxglove, and bags from ROS decode here.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import TypesysError

from piezo_ros.errors import BagError

if TYPE_CHECKING:
    from collections.abc import Iterable

    from rosbags.typesys.store import Typestore

__all__ = ["MSG_PACKAGE", "find_msg_dirs", "make_typestore", "project_type_texts"]

MSG_PACKAGE = "piezo_msgs"
"""The interface package name the msg_defs/ types are built under."""

_SOURCE_MSG_DEFS = Path(__file__).resolve().parents[2] / "msg_defs"


def _share_dirs() -> list[Path]:
    """Installed share dirs of piezo_ros and piezo_msgs (ament index, imported lazily)."""
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:
        return []
    dirs: list[Path] = []
    for pkg in ("piezo_ros", MSG_PACKAGE):
        try:
            dirs.append(Path(get_package_share_directory(pkg)))
        except (PackageNotFoundError, ValueError, LookupError, OSError):
            continue
    return dirs


def find_msg_dirs() -> list[Path]:
    """Directories holding ``msg/`` and ``srv/`` definitions, best first.

    The installed share dirs come first (what the running nodes were built from), then the
    source tree's ``msg_defs/``.
    """
    found: list[Path] = []
    for base in [*_share_dirs(), _SOURCE_MSG_DEFS]:
        if (base / "msg").is_dir() and any((base / "msg").glob("*.msg")):
            found.append(base)
    return found


def _srv_types(text: str, name: str) -> dict[str, object]:
    """A .srv as its two messages ``<name>_Request`` and ``<name>_Response`` (as rosidl)."""
    request, _, response = text.partition("\n---")
    types: dict[str, object] = {}
    for part, suffix in ((request, "_Request"), (response.lstrip("-\n"), "_Response")):
        # get_types_from_msg normalises any name to pkg/msg/...; keep rosidl's srv/ name.
        for value in get_types_from_msg(part, f"{name}{suffix}").values():
            types[f"{name}{suffix}"] = value
    return types


def project_type_texts(msg_dirs: Iterable[Path] | None = None) -> dict[str, str]:
    """Map ``piezo_msgs/msg/<Name>`` (and ``/srv/<Name>``) to its definition text.

    The first directory that defines a name wins.
    """
    dirs = list(find_msg_dirs() if msg_dirs is None else msg_dirs)
    texts: dict[str, str] = {}
    for base in dirs:
        for kind, suffix in (("msg", ".msg"), ("srv", ".srv")):
            for path in sorted((base / kind).glob(f"*{suffix}")):
                name = f"{MSG_PACKAGE}/{kind}/{path.stem}"
                if name not in texts:
                    try:
                        texts[name] = path.read_text(encoding="utf-8")
                    except OSError as err:
                        msg = f"{path}: cannot read message definition: {err.strerror}"
                        raise BagError(msg) from None
    return texts


def make_typestore(msg_dirs: Iterable[Path] | None = None) -> Typestore:
    """Jazzy typestore with every project .msg/.srv registered.

    Parameters
    ----------
    msg_dirs : iterable of Path, optional
        Directories with ``msg/`` and ``srv/`` subdirectories; default :func:`find_msg_dirs`.

    Raises
    ------
    BagError
        A definition cannot be read or parsed (names the type).
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, object] = {}
    for name, text in project_type_texts(msg_dirs).items():
        try:
            if "/srv/" in name:
                types.update(_srv_types(text, name))
            else:
                types.update(get_types_from_msg(text, name))
        except (TypesysError, ValueError) as err:
            msg = f"{name}: cannot parse message definition: {err}"
            raise BagError(msg) from None
    try:
        store.register(types)  # type: ignore[arg-type]  # rosbags types it as its own Typesdict alias
    except TypesysError as err:
        msg = f"cannot register project message types: {err}"
        raise BagError(msg) from None
    return store
