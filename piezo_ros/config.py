"""Where configuration files are found: one precedence for every node, tool and launch file.

A name is looked up, in this order, (1) as a path as given (absolute, or relative to the working
directory), (2) beside the file that names it (a bringup names its params files), (3) in the
package's ``config/`` directory.  ``config/`` is the source tree's when running from a checkout
(colcon ``--symlink-install`` links share/ back there), else the installed
``share/piezo_ros/config``.  No rclpy needed: the CLI and launch files use it before any node
starts.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

from piezo_ros.errors import ConfigError

__all__ = ["PACKAGE", "config_dir", "find_config"]

PACKAGE = "piezo_ros"


@functools.cache
def config_dir() -> Path:
    """The package's config/ directory: the source tree's, else the installed share/."""
    here = Path(__file__).resolve().parents[1] / "config"
    if here.is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(PACKAGE)) / "config"
    except (ImportError, LookupError, ValueError):
        return here  # not installed through ament: errors name the source-tree guess


def find_config(
    name: str | os.PathLike[str], *, beside: Path | None = None, what: str = "file"
) -> Path:
    """The file ``name`` (see the module docstring for the order); ConfigError if none.

    ``beside``: the directory of the file that names ``name``.
    """
    text = os.fspath(name)
    if not text:
        msg = f"empty {what} name"
        raise ConfigError(msg)
    candidates = [Path(text).expanduser()]
    if beside is not None:
        candidates.append(beside / text)
    candidates.append(config_dir() / text)
    for p in candidates:
        if p.is_file():
            return p
    looked = ", ".join(str(p.parent) for p in candidates[1:])
    msg = f"{text}: no such {what} (also looked in {looked})"
    raise ConfigError(msg)
