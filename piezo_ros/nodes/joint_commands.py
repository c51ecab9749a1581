"""Per-joint values in the project's messages, one rule for plant_node and controller_node.

A one-joint stage carries its voltage in ``Command.data`` with ``name`` empty (as before
several joints existed, so ``/ns/command.data`` selects it in any bag); a stage with several
joints names them in ``name`` with one ``joint_data`` value each and leaves ``data`` NaN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from piezo_msgs.msg import Command

__all__ = ["by_name", "command_message", "fill_command"]


def by_name(
    joints: Sequence[str],
    names: Sequence[str],
    values: Sequence[float],
    base: Sequence[float],
    what: str = "values",
) -> list[float] | str:
    """``base`` (one value per joint) with the named joints' ``values`` in place, or why the
    message is rejected: arrays of other lengths (``what`` names the values), an unknown name."""
    if len(values) != len(names):
        return f"{len(names)} names, {len(values)} {what}"
    out = list(base)
    for name, value in zip(names, values, strict=True):
        if name not in joints:
            return f"unknown joint {name!r} (joints: {', '.join(joints)})"
        out[list(joints).index(name)] = float(value)
    return out


def command_message(joints: Sequence[str]) -> Command:
    """A Command for these joints: ``data`` for one, ``name`` / ``joint_data`` for several."""
    msg = Command()
    if len(joints) > 1:
        msg.data = math.nan
        msg.name = list(joints)
        msg.joint_data = [0.0] * len(joints)
    return msg


def fill_command(msg: Command, u: Sequence[float]) -> None:
    """Put one voltage per joint into a message made by :func:`command_message`."""
    if len(msg.name):
        msg.joint_data = [float(x) for x in u]
    else:
        msg.data = float(u[0])
