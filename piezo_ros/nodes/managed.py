"""Managed (lifecycle) nodes: configure loads and checks, activate runs, deactivate holds safe.

Hardware-facing ROS 2 nodes are managed nodes (rclpy.lifecycle): ``configure`` reads and
validates the parameters and the model and opens the topics, ``activate`` starts the loop,
``deactivate`` stops it holding the node's safe command, ``cleanup`` closes the topics, and an
exception in a transition goes to error processing (``on_error``: safe command, topics closed,
back to unconfigured).  ``autostart`` (default true) configures and activates in the
constructor, so ``ros2 run`` alone still gives a running node and a bad start-up parameter is
still one error line and exit code 1.  The parameters are declared (and settable) in every
state; the rules spanning parameters run from ``configure`` on.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable
from typing import Any

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from piezo_ros.errors import ConfigError, PiezoError
from piezo_ros.nodes.params import ParameterizedNode, ParamSpec

__all__ = ["AUTOSTART", "ManagedNode"]

AUTOSTART = ParamSpec(
    "autostart",
    True,
    "configure and activate at start-up; false: the node waits unconfigured for lifecycle "
    "transitions (`piezo-ros lifecycle NODE set configure`, launch_ros LifecycleNode)",
    read_only=True,
)

_OK = TransitionCallbackReturn.SUCCESS


class ManagedNode(ParameterizedNode, LifecycleNode):
    """A ParameterizedNode with the ROS 2 lifecycle.  Subclasses implement ``_open``
    (endpoints and timers, after ``_configure``), ``_activate`` and ``_deactivate``; whatever
    ``_open`` created is destroyed again at cleanup and on error."""

    CONFIGURE_AT_INIT = False

    def __init__(self, name: str, **kwargs: Any) -> None:
        self.active = False
        self.last_error = ""
        self._quiet = False
        self._opened: dict[str, set[Any]] | None = None
        super().__init__(name, **kwargs)

    # -- for subclasses -----------------------------------------------------------------------
    def _open(self) -> None:
        """Create the endpoints and timers of the configured node; override."""

    def _activate(self) -> None:
        """Start the loop; override."""

    def _deactivate(self) -> None:
        """Stop the loop and hold the safe command; override."""

    # -- start-up ------------------------------------------------------------------------------
    def start(self) -> None:
        """With ``autostart``: configure and activate now (ConfigError if either fails)."""
        if not self.get_parameter("autostart").value:
            self.get_logger().info("autostart false: unconfigured, waiting for 'configure'")
            return
        self._quiet = True  # run_node prints the reason once, as for any start-up error
        try:
            if self.trigger_configure() != _OK:
                raise ConfigError(self.last_error or "configure failed")
            if self.trigger_activate() != _OK:
                raise ConfigError(self.last_error or "activate failed")
        finally:
            self._quiet = False

    def lifecycle_state(self) -> str:
        """The current state's label (``unconfigured``, ``inactive``, ``active``, ...)."""
        return str(self._state_machine.current_state[1])

    # -- transitions ---------------------------------------------------------------------------
    def _entities(self) -> dict[str, set[Any]]:
        return {
            "publisher": set(self.publishers),
            "subscription": set(self.subscriptions),
            "timer": set(self.timers),
        }

    def _close_opened(self) -> None:
        if self._opened is None:
            return
        now = self._entities()
        destroy: dict[str, Callable[[Any], Any]] = {
            "publisher": self.destroy_publisher,
            "subscription": self.destroy_subscription,
            "timer": self.destroy_timer,
        }
        for kind, items in now.items():
            for item in items - self._opened[kind]:
                destroy[kind](item)
        self._opened = None
        self.configured = False

    def _failed(self, what: str, exc: BaseException, code: TransitionCallbackReturn) -> Any:
        self.last_error = str(exc) if isinstance(exc, PiezoError) else f"{what}: {exc!r}"
        if self._quiet and isinstance(exc, PiezoError):
            pass
        elif isinstance(exc, PiezoError):
            self.get_logger().error(f"{what} failed: {exc}")
        else:
            self.get_logger().error(f"{what} failed: {traceback.format_exc()}")
        return code

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._opened = self._entities()
        try:
            self.configure_from_parameters()
            self._open()
        except (PiezoError, OSError) as exc:
            self._close_opened()  # a refused configuration: back to unconfigured, say why
            return self._failed("configure", exc, TransitionCallbackReturn.FAILURE)
        except Exception as exc:
            return self._failed("configure", exc, TransitionCallbackReturn.ERROR)
        self.last_error = ""
        return _OK

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._activate()
        except Exception as exc:
            return self._failed("activate", exc, TransitionCallbackReturn.ERROR)
        self.active = True
        self.get_logger().info("active")
        return _OK

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        try:
            self._deactivate()
        except Exception as exc:
            return self._failed("deactivate", exc, TransitionCallbackReturn.ERROR)
        self.get_logger().info("inactive: holding the safe command")
        return _OK

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._close_opened()
        return _OK

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.active:
            self.active = False
            self._deactivate()
        self._close_opened()
        return _OK

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Error processing: hold the safe command, close the topics, go to unconfigured."""
        self.get_logger().error(f"error processing ({self.last_error}); holding the safe command")
        was_active, self.active = self.active, False
        try:
            if was_active or self.configured:
                self._deactivate()
        except Exception as exc:  # already in error processing: report, carry on cleaning
            self.get_logger().error(f"safe command in error processing failed: {exc!r}")
        self._close_opened()
        return _OK
