"""The grasp vocabulary: phases, schemes and control modes (choices are Enums, never strings)."""

from __future__ import annotations

from enum import Enum

__all__ = ["ControlMode", "GraspPhase", "GraspScheme", "SensorFault"]


class GraspPhase(Enum):
    """Phase of the grasp-hold-release task (Xu & Tan 2016, ch. 11, phases I/II/III of (11.15))."""

    IDLE = "idle"  # no grasp requested yet; position control at home
    CLOSING = "closing"  # phase I: tips approach at v_r under position control
    # |f| >= f0 seen: force being established (switching) or still ramping (monitoring)
    CONTACT = "contact"
    HOLD = "hold"  # gripping force f_grip held for the hold time
    OPENING = "opening"  # phase III: tips move away at v_r under position control
    OPEN = "open"  # back home after a completed grasp
    ABORTED = "aborted"  # back home after an abort

    @property
    def active(self) -> bool:
        """True while a grasp is under way (a request would interrupt it)."""
        return self in _ACTIVE

    @property
    def at_rest(self) -> bool:
        """True when a new grasp may be started."""
        return not self.active and self is not GraspPhase.OPENING


_ACTIVE = frozenset({GraspPhase.CLOSING, GraspPhase.CONTACT, GraspPhase.HOLD, GraspPhase.OPENING})


class GraspScheme(Enum):
    """The two grasp schemes compared in ch. 11 (Table 11.3)."""

    SWITCHING = "switching"  # position/force switching: DSMC in I/III, incremental force PID in II
    # position control with force monitoring: constant voltage once f_grip is reached
    MONITORING = "monitoring"


class ControlMode(Enum):
    """What the controller is asked to do this sample."""

    POSITION = "position"  # track position_target with the (incremental) position controller
    FORCE = "force"  # track force_target with the incremental force PID
    HOLD = "hold"  # keep the last command constant (monitoring scheme's contact phase)


class SensorFault(Enum):
    """Why the force observer does not trust the force sensor (``NONE`` = trusted)."""

    NONE = ""
    ABSENT = "absent"
    STUCK = "stuck"
    DRIFTING = "drifting"
    OUTLIERS = "outliers"
    NOT_FINITE = "nan"
