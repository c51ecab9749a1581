#!/usr/bin/env python3
"""Repair the CMake paths baked into the ROS 2 Jazzy PyPI wheels, inside one venv only.

The wheels were built under ``/opt/python/cp311-cp311`` and their exported CMake files and
ament ``parent_prefix_path`` markers still name it, so ``find_package(std_msgs)`` fails when
colcon builds an interface package.  This rewrites those *text* files to the venv's real
paths (Python include dir, numpy include dir, venv prefix).  Idempotent; shared libraries are
left alone.  Re-run after installing further ROS wheels.

Usage: python tools/repair_ros_wheels.py [VENV]   (default: the running interpreter's prefix)
"""

from __future__ import annotations

import sys
import sysconfig
from pathlib import Path

BAKED = "/opt/python/cp311-cp311"


def _replacements(prefix: Path) -> list[tuple[str, str]]:
    import numpy  # installed in the venv being repaired

    py_include = sysconfig.get_paths()["include"]
    return [
        (f"{BAKED}/include/python3.11", py_include),
        (f"{BAKED}/lib/python3.11/site-packages/numpy/_core/include", numpy.get_include()),
        (BAKED, str(prefix)),
    ]


def repair(prefix: Path) -> int:
    """Rewrite every text file under ``prefix/share`` that names the baked path; return count."""
    rules = _replacements(prefix)
    changed = 0
    for path in (prefix / "share").rglob("*"):
        if not path.is_file() or path.suffix in {".so", ".pyc"}:
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue
        if BAKED not in text:
            continue
        for old, new in rules:
            text = text.replace(old, new)
        path.write_text(text, encoding="utf-8")
        changed += 1
    return changed


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    prefix = Path(args[0]).resolve() if args else Path(sys.prefix)
    if not (prefix / "share").is_dir():
        print(
            f"repair_ros_wheels: {prefix}/share not found: is this a venv with ROS wheels?",
            file=sys.stderr,
        )
        return 2
    print(f"repair_ros_wheels: rewrote {repair(prefix)} files under {prefix}/share")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
