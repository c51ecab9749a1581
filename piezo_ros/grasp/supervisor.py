"""Grasp-hold-release supervisor: the latched switching logic of Xu & Tan (2016), eq. (11.15).

Phases CLOSING -> CONTACT -> HOLD -> OPENING -> OPEN (or ABORTED).  The supervisor decides *what*
the
controller tracks (a position ramp, a force set-point, or "keep the command"); the controller
decides
the voltage.  Because both controllers are incremental (u(k) = u(k-1) + du, (11.9), (11.14)), a
change of mode starts from the last command and needs no blending.

Eq. (11.15), made a latched state machine (the printed form would re-enter phase I whenever
|f| < f0 during opening):

    CLOSING : x_r(k) = x_start + v_r t                       until |f(k)| >= f0      (DSMC)
    CONTACT : switching: f_r = f_grip (force PID); monitoring: keep the position ramp until f >=
    f_grip
    HOLD    : switching: f_r = f_grip; monitoring: constant command, for the hold time (k_contact)
    OPENING : x_r(k) = x(k_open) - v_r (t - t_open)          until x_r reaches home  (DSMC)

A force above ``force_limit`` in any grasping phase aborts to OPENING and says why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from piezo_ros.grasp._types import ControlMode, GraspPhase, GraspScheme
from piezo_ros.validation import dataclass_from_mapping as from_mapping
from piezo_ros.validation import in_range, positive
from piezo_ros.validation import require as check

if TYPE_CHECKING:
    from collections.abc import Mapping

__all__ = ["GraspParams", "GraspSupervisor", "RequestResult", "SupervisorOutput"]

NAN = float("nan")


@dataclass(frozen=True, slots=True)
class GraspParams:
    """Supervisor parameters (SI).  Defaults: Table 11.2 (f0 = 3.5 mN, f_grip = 20 mN, 2.7 s, 2
    kHz).

    approach_speed (v_r) is not printed in the book [X]; 50 um/s gives Table 11.3's ~1.3 s per
    position phase for a contact some 60 um from home.
    """

    sample_time: float = 5e-4  # [s]    2 kHz (Table 11.2)
    scheme: GraspScheme = GraspScheme.SWITCHING
    contact_force: float = 3.5e-3  # f0 [N] (Table 11.2)
    grip_force: float = 20e-3  # f_grip [N] (Table 11.2)
    hold_time: float = 2.7  # [s] (Table 11.2); 0 = hold until a release request
    approach_speed: float = 50e-6  # v_r [m/s] (assumed)
    abort_speed: float = 100e-6  # opening speed after an abort [m/s]
    home_position: float = 0.0  # [m] where OPENING ends
    max_travel: float = 250e-6  # closing beyond start + this without contact aborts [m]
    force_limit: float = 30e-3  # safety limit [N]
    force_limit_samples: int = 2  # consecutive samples above the limit before aborting
    contact_samples: int = 2  # consecutive samples with |f| >= f0 before switching
    settle_tolerance: float = 2e-3  # |f - f_grip| within this counts as settled [N]
    settle_time: float = 0.02  # settled this long -> HOLD (switching scheme) [s]
    home_tolerance: float = 1.0e-6  # OPENING ends when |x - home| <= this [m] ...
    home_timeout: float = 0.5  # ... or this long after x_r reached home [s]
    source: str = "<GraspParams>"

    def __post_init__(self) -> None:
        src = self.source
        positive(src, "sample_time", self.sample_time)
        check(
            isinstance(self.scheme, GraspScheme),
            src,
            "scheme",
            self.scheme,
            "must be switching or monitoring",
        )
        positive(src, "contact_force", self.contact_force)
        positive(src, "grip_force", self.grip_force)
        check(
            self.grip_force > self.contact_force,
            src,
            "grip_force",
            self.grip_force,
            f"must be > contact_force ({self.contact_force})",
        )
        in_range(src, "hold_time", self.hold_time, 0.0, 3600.0)
        in_range(src, "approach_speed", self.approach_speed, 1e-9, 0.1)
        in_range(src, "abort_speed", self.abort_speed, 1e-9, 0.1)
        in_range(src, "home_position", self.home_position, -1e-2, 1e-2)
        positive(src, "max_travel", self.max_travel)
        check(
            self.force_limit > self.grip_force,
            src,
            "force_limit",
            self.force_limit,
            f"must be > grip_force ({self.grip_force})",
        )
        for key in ("force_limit_samples", "contact_samples"):
            value = getattr(self, key)
            check(isinstance(value, int) and value >= 1, src, key, value, "must be an integer >= 1")
        positive(src, "settle_tolerance", self.settle_tolerance)
        in_range(src, "settle_time", self.settle_time, 0.0, 60.0)
        positive(src, "home_tolerance", self.home_tolerance)
        positive(src, "home_timeout", self.home_timeout)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = "<mapping>") -> GraspParams:
        """Build from a YAML mapping, rejecting unknown keys (errors name the file and key)."""
        return from_mapping(cls, data, source)


@dataclass(frozen=True, slots=True)
class SupervisorOutput:
    """What the controller should do for the next sample, and the status to publish."""

    phase: GraspPhase
    scheme: GraspScheme
    mode: ControlMode
    position_target: float  # [m] (NaN unless mode is POSITION)
    force_target: float  # [N] (NaN unless mode is FORCE)
    time_in_phase: float  # [s]
    event: str  # the newest event ("" before the first)
    changed: bool  # the phase changed at this sample


@dataclass(frozen=True, slots=True)
class RequestResult:
    accepted: bool
    message: str


class GraspSupervisor:
    """The state machine; call ``update(t, position, force)`` once per sample.

    >>> sup = GraspSupervisor(GraspParams())
    >>> sup.request("grasp", t=0.0, position=0.0).accepted
    True
    >>> sup.update(0.0, 0.0, 0.0).phase
    <GraspPhase.CLOSING: 'closing'>
    """

    def __init__(self, params: GraspParams) -> None:
        self.params = params
        self._active = params  # params of the grasp under way (request overrides applied)
        self.phase = GraspPhase.IDLE
        self.event = ""
        self.events: list[tuple[float, str]] = []
        self.aborted = False
        self._t_phase = 0.0
        self._t_now = 0.0
        self._t_hold = NAN  # start of the hold timer
        self._x_start = NAN  # ramp origin
        self._x_rest = params.home_position
        self._x_r = params.home_position
        self._speed = params.approach_speed
        self._count_contact = 0
        self._count_limit = 0
        self._t_settled = NAN
        self._t_home = NAN
        self._t_ramp_origin = 0.0
        self._changed = False
        self._scheduled: list[tuple[float, str, dict[str, Any]]] = []
        self.request_results: list[tuple[float, str, RequestResult]] = []
        # id(token) -> (token, result) of applied scheduled requests, until take_outcome
        self._outcomes: dict[int, tuple[object, RequestResult]] = {}

    # -- requests
    # --------------------------------------------------------------------------------------
    def request(
        self,
        action: str,
        *,
        t: float,
        position: float,
        scheme: GraspScheme | str | None = None,
        force_target: float | None = None,
        hold_time: float | None = None,
        approach_speed: float | None = None,
    ) -> RequestResult:
        """Handle a grasp | release | abort request (piezo_msgs/srv/Grasp semantics).

        ``force_target`` <= 0, ``hold_time`` < 0 and ``approach_speed`` <= 0 (or None) keep the
        configured values."""
        action = (action or "").strip().lower()
        if action == "grasp":
            if not self.phase.at_rest:
                return RequestResult(False, f"grasp refused: phase is {self.phase.value}")
            if not math.isfinite(position):
                return RequestResult(False, "grasp refused: no valid position measurement yet")
            try:
                changes: dict[str, Any] = {"source": "grasp request"}
                if scheme not in (None, ""):
                    changes["scheme"] = (
                        scheme if isinstance(scheme, GraspScheme) else GraspScheme(scheme)
                    )
                if force_target is not None and force_target > 0:
                    changes["grip_force"] = float(force_target)
                if hold_time is not None and hold_time >= 0:
                    changes["hold_time"] = float(hold_time)
                if approach_speed is not None and approach_speed > 0:
                    changes["approach_speed"] = float(approach_speed)
                active = replace(self.params, **changes)
            except ValueError as exc:
                return RequestResult(False, f"grasp refused: {exc}")
            self._active = active
            self.aborted = False
            self._x_start = position
            self._speed = active.approach_speed
            self._enter(
                GraspPhase.CLOSING,
                t,
                f"grasp requested ({active.scheme.value}, "
                f"f_grip {active.grip_force * 1e3:.2f} mN, hold {active.hold_time:g} s)",
            )
            return RequestResult(True, "closing")
        if action == "release":
            if self.phase not in (GraspPhase.CLOSING, GraspPhase.CONTACT, GraspPhase.HOLD):
                return RequestResult(False, f"release refused: phase is {self.phase.value}")
            self._open(t, position, "release requested", self._active.approach_speed)
            return RequestResult(True, "opening")
        if action == "abort":
            if not self.phase.active:
                return RequestResult(
                    False, f"abort refused: nothing to abort (phase {self.phase.value})"
                )
            self.abort("abort requested", t=t, position=position)
            return RequestResult(True, "opening (aborted)")
        return RequestResult(False, f"unknown action {action!r}: use grasp, release or abort")

    def schedule(self, action: str, *, at: float, **options: Any) -> object:
        """Apply a request at the first sample with stamp >= ``at`` [s] (inside :meth:`update`).

        A request handled when it arrives takes effect at whichever sample the node saw last, a
        different one on every run; a scheduled one is decided by sample time alone.  ``options``
        are those of :meth:`request` (scheme, force_target, hold_time); the outcome is appended
        to ``request_results`` as (t, action, RequestResult).  Returns a token for
        :meth:`unschedule`.
        """
        entry = (float(at), action, dict(options))
        self._scheduled.append(entry)
        self._scheduled.sort(key=lambda item: item[0])
        return entry

    def take_outcome(self, token: object) -> RequestResult | None:
        """The result of a scheduled request once :meth:`update` applied it (None before);
        handed out once."""
        found = self._outcomes.get(id(token))
        if found is None or found[0] is not token:
            return None
        del self._outcomes[id(token)]
        return found[1]

    def unschedule(self, token: object) -> bool:
        """Drop a scheduled request that has not been applied yet (True if it was pending)."""
        for i, entry in enumerate(self._scheduled):
            if entry is token:
                del self._scheduled[i]
                return True
        return False

    def abort(self, reason: str, *, t: float, position: float) -> None:
        """Abort to OPENING at the abort speed, recording ``reason`` ("abort: ..." event)."""
        if not self.phase.active:
            return
        self.aborted = True
        if self.phase is GraspPhase.OPENING:  # already opening: only speed up and say why
            self._note(t, f"abort: {reason}")
            self._speed = max(self._speed, self._active.abort_speed)
            return
        self._open(t, position, f"abort: {reason}", self._active.abort_speed)

    def restore(
        self,
        phase: GraspPhase,
        *,
        t: float,
        position: float,
        scheme: GraspScheme | None = None,
        time_in_phase: float = 0.0,
        reason: str = "restored",
    ) -> None:
        """Resume at ``phase`` after a restart (see :func:`piezo_ros.grasp.reconstruct_phase`)."""
        if scheme is not None:
            self._active = replace(self.params, scheme=scheme, source="restore")
        t0 = t - max(0.0, time_in_phase)
        if phase is GraspPhase.OPENING:
            self._open(t, position, reason, self._active.approach_speed)
        elif phase is GraspPhase.CLOSING:
            self._x_start = position
            self._enter(phase, t, reason)
        else:
            self._enter(phase, t, reason)
            if phase in (GraspPhase.CONTACT, GraspPhase.HOLD):
                self._t_hold = t0
                self._x_start, self._t_ramp_origin = position, t
            if phase.at_rest:
                self._x_rest = position if phase is GraspPhase.IDLE else self.params.home_position
            self._t_phase = t0

    # -- one sample
    # ----------------------------------------------------------------------------------
    def update(self, t: float, position: float, force: float) -> SupervisorOutput:
        """Advance the state machine with the newest measurement; return the targets for the next
        sample."""
        self._changed = False
        while self._scheduled and self._scheduled[0][0] <= t:
            entry = self._scheduled.pop(0)
            _, action, options = entry
            result = self.request(action, t=t, position=position, **options)
            self.request_results.append((t, action, result))
            self._outcomes[id(entry)] = (entry, result)
        changed = self._changed
        p = self._active
        self._t_now = t
        phase = self.phase
        f = force if math.isfinite(force) else 0.0
        # safety first: a force above the limit in a grasping phase aborts (a NaN force is treated
        # as 0 here;
        # the observer substitutes its model estimate for a faulty sensor)
        if phase in (GraspPhase.CLOSING, GraspPhase.CONTACT, GraspPhase.HOLD):
            self._count_limit = self._count_limit + 1 if abs(f) > p.force_limit else 0
            if self._count_limit >= p.force_limit_samples:
                self.abort(
                    f"force {abs(f) * 1e3:.2f} mN > limit {p.force_limit * 1e3:.2f} mN",
                    t=t,
                    position=position,
                )
                return self._output()
        if phase is GraspPhase.CLOSING:
            self._x_r = self.position_target_at(t)
            # (11.15) tests |f(k)| >= f0; a gripping force is compressive, so only f >= f0 counts
            # here (a
            # negative estimate is an estimation error, not contact)
            self._count_contact = self._count_contact + 1 if f >= p.contact_force else 0
            if self._count_contact >= p.contact_samples:
                self._t_hold = t
                self._enter(
                    GraspPhase.CONTACT,
                    t,
                    f"contact detected: f = {f * 1e3:.2f} mN >= f0 "
                    f"{p.contact_force * 1e3:.2f} mN at x = {position * 1e6:.2f} um",
                )
                if p.scheme is GraspScheme.MONITORING:
                    self._check_monitoring_grip(t, f)
            elif self._x_r - self._x_start > p.max_travel:
                self.abort(
                    f"no contact within {p.max_travel * 1e6:.0f} um of travel",
                    t=t,
                    position=position,
                )
        elif phase is GraspPhase.CONTACT:
            if p.scheme is GraspScheme.SWITCHING:
                if abs(f - p.grip_force) <= p.settle_tolerance:
                    if math.isnan(self._t_settled):
                        self._t_settled = t
                    if t - self._t_settled >= p.settle_time:
                        self._enter(GraspPhase.HOLD, t, f"force settled at {f * 1e3:.2f} mN")
                else:
                    self._t_settled = NAN
                self._check_hold_done(t, position)
            else:
                self._x_r = self.position_target_at(t)
                self._check_monitoring_grip(t, f)
                if self.phase is GraspPhase.CONTACT and self._x_r - self._x_start > p.max_travel:
                    self.abort(
                        f"f_grip not reached within {p.max_travel * 1e6:.0f} um of travel",
                        t=t,
                        position=position,
                    )
        elif phase is GraspPhase.HOLD:
            self._check_hold_done(t, position)
        elif phase is GraspPhase.OPENING:
            home = p.home_position
            self._x_r = self.position_target_at(t)
            if self._x_r <= home:
                if math.isnan(self._t_home):
                    self._t_home = t
                reached = abs(position - home) <= p.home_tolerance
                if reached or t - self._t_home >= p.home_timeout:
                    done = GraspPhase.ABORTED if self.aborted else GraspPhase.OPEN
                    how = (
                        "home reached"
                        if reached
                        else (
                            f"home timeout: x = {position * 1e6:.2f} um after {p.home_timeout:g} s"
                        )
                    )
                    self._x_rest = home
                    self._enter(
                        done, t, f"{how} ({'aborted' if self.aborted else 'grasp complete'})"
                    )
        else:  # IDLE / OPEN / ABORTED: hold the rest position
            self._x_r = self._x_rest
        self._changed = self._changed or changed
        return self._output()

    def position_target_at(self, t: float) -> float:
        """The position set-point the current phase gives for time ``t`` (NaN unless in position
        mode).

        The node publishes set-points a few samples ahead (stamped for the sample they are for), so
        the
        controller has x_r(k) and x_r(k+1) when sample k arrives.
        """
        p = self._active
        phase = self.phase
        if phase is GraspPhase.CLOSING or (
            phase is GraspPhase.CONTACT and p.scheme is GraspScheme.MONITORING
        ):
            return self._x_start + p.approach_speed * (t - self._t_ramp_origin)
        if phase is GraspPhase.OPENING:
            return max(p.home_position, self._x_start - self._speed * (t - self._t_phase))
        if phase.at_rest:
            return self._x_rest
        return NAN

    # -- helpers
    # -----------------------------------------------------------------------------------------
    def _check_monitoring_grip(self, t: float, f: float) -> None:
        p = self._active
        if f >= p.grip_force:
            self._t_hold = t
            self._enter(
                GraspPhase.HOLD, t, f"f_grip reached: f = {f * 1e3:.2f} mN; holding the command"
            )

    def _check_hold_done(self, t: float, position: float) -> None:
        p = self._active
        if p.hold_time > 0 and t - self._t_hold >= p.hold_time:
            self._open(t, position, f"hold time {p.hold_time:g} s elapsed", p.approach_speed)

    def _open(self, t: float, position: float, reason: str, speed: float) -> None:
        start = position if math.isfinite(position) else self._x_r
        self._x_start = start
        self._x_r = start
        self._speed = speed
        self._t_home = NAN
        self._enter(GraspPhase.OPENING, t, reason)

    def _enter(self, phase: GraspPhase, t: float, event: str) -> None:
        if phase is GraspPhase.CLOSING:
            self._t_ramp_origin = t
            self._count_contact = 0
        if phase is GraspPhase.CONTACT:
            self._t_settled = NAN
        self._count_limit = 0
        self.phase = phase
        self._t_phase = t
        self._changed = True
        self._note(t, event)

    def _note(self, t: float, event: str) -> None:
        self.event = event
        self.events.append((t, event))

    def mode(self) -> ControlMode:
        """The control mode the current phase asks for."""
        phase, scheme = self.phase, self._active.scheme
        if phase in (GraspPhase.CONTACT, GraspPhase.HOLD) and scheme is GraspScheme.SWITCHING:
            return ControlMode.FORCE
        if phase is GraspPhase.HOLD and scheme is GraspScheme.MONITORING:
            return ControlMode.HOLD
        return ControlMode.POSITION

    @property
    def scheme(self) -> GraspScheme:
        return self._active.scheme

    @property
    def active_params(self) -> GraspParams:
        return self._active

    def _output(self) -> SupervisorOutput:
        mode = self.mode()
        return SupervisorOutput(
            phase=self.phase,
            scheme=self._active.scheme,
            mode=mode,
            position_target=self._x_r if mode is ControlMode.POSITION else NAN,
            force_target=self._active.grip_force if mode is ControlMode.FORCE else NAN,
            time_in_phase=max(0.0, self._t_now - self._t_phase),
            event=self.event,
            changed=self._changed,
        )
