"""The grasp enumerations on the wire: Python Enums <-> the uint8 constants of piezo_msgs.

Each enumeration message (``GraspPhase``, ``GraspScheme``, ``ControlMode``, ``SensorFault``)
holds one constant per member of the Enum of the same name in :mod:`piezo_ros.grasp`, matched
by member name, so the numbers are written once, in the .msg files.
"""

from __future__ import annotations

from enum import Enum
from typing import Any, TypeVar

from piezo_msgs.msg import ControlMode as ControlModeMsg
from piezo_msgs.msg import GraspPhase as GraspPhaseMsg
from piezo_msgs.msg import GraspScheme as GraspSchemeMsg
from piezo_msgs.msg import SensorFault as SensorFaultMsg
from piezo_ros.grasp import ControlMode, GraspPhase, GraspScheme, SensorFault

__all__ = ["ENUM_MESSAGES", "RESULT_FIGURES", "Named", "from_code", "name_of", "to_code"]

E = TypeVar("E", bound=Enum)

# the Table 11.3 fields of a piezo_msgs/action/Grasp result (SI: m, N, s, V)
RESULT_FIGURES = (
    "position_rmse",
    "force_rmse",
    "overall_time",
    "max_command_jump",
    "max_in_phase_step",
    "max_force",
    "hold_force_mean",
)

# Enum -> its enumeration message
ENUM_MESSAGES: dict[type[Enum], Any] = {
    GraspPhase: GraspPhaseMsg,
    GraspScheme: GraspSchemeMsg,
    ControlMode: ControlModeMsg,
    SensorFault: SensorFaultMsg,
}
_TO: dict[type[Enum], dict[Enum, int]] = {
    cls: {m: int(getattr(msg, m.name)) for m in cls} for cls, msg in ENUM_MESSAGES.items()
}
_FROM: dict[type[Enum], dict[int, Enum]] = {
    cls: {code: m for m, code in table.items()} for cls, table in _TO.items()
}


def to_code(member: Enum) -> int:
    """The uint8 constant of an Enum member (``GraspPhase.HOLD`` -> ``GraspPhase.msg HOLD``)."""
    return _TO[type(member)][member]


def from_code(cls: type[E], code: int) -> E:
    """The Enum member of a uint8 constant (ValueError for a code the message does not define)."""
    try:
        member = _FROM[cls][int(code)]
    except KeyError:
        known = ", ".join(f"{c}={m.name}" for c, m in sorted(_FROM[cls].items()))
        msg = f"{cls.__name__} code {code!r} is not defined ({known})"
        raise ValueError(msg) from None
    assert isinstance(member, cls)
    return member


def name_of(cls: type[Enum], code: int) -> str:
    """The lower-case value of a code (``"hold"``), or ``"unknown(<code>)"``: for logs, bags."""
    try:
        return str(from_code(cls, code).value)
    except ValueError:
        return f"unknown({code})"


_FIELDS: dict[str, type[Enum]] = {
    "phase": GraspPhase,
    "scheme": GraspScheme,
    "control_mode": ControlMode,
    "final_phase": GraspPhase,
    "sensor_fault": SensorFault,
}


class Named:
    """A message whose enumeration fields (phase, scheme, control_mode, final_phase,
    sensor_fault) read as their lower-case names (``Named(status).phase == "hold"``); every
    other field as it is.  For logs, printouts and tests; nodes compare the codes."""

    __slots__ = ("msg",)

    def __init__(self, msg: Any) -> None:
        self.msg = msg

    def __getattr__(self, name: str) -> Any:
        value = getattr(self.msg, name)
        cls = _FIELDS.get(name)
        return value if cls is None else name_of(cls, value.id)

    def __repr__(self) -> str:
        return f"Named({self.msg!r})"
