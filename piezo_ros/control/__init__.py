"""piezo_ros.control: the book's position controllers, gain design and reference trajectories.

Pure numpy/scipy (no rclpy).  Every controller has ``reset(y_meas, u_last)`` and
``update(r, y, r_next=None) -> ControlOutput`` and is incremental in the applied command, so
``switch_controller`` hands over without a jump.  See docs/CONTRACTS.md and docs/control.md.
"""

from __future__ import annotations

from piezo_ros.control import references
from piezo_ros.control._base import Controller, ControllerBase, ControllerKind, ControlOutput, sat
from piezo_ros.control.design import (
    StateSlidingDesign,
    ch4_closed_loop_matrices,
    ch4_design,
    ch5_integral_gain,
    incremental_pid_coefficients,
    is_minimum_phase,
    jury_stable_quadratic,
    observer_gain,
    oidsmc_closed_loop,
)
from piezo_ros.control.factory import (
    PARAMS_CLASSES,
    default_params,
    make_controller,
    switch_controller,
)
from piezo_ros.control.iodsmc import (
    DSMCParams,
    DSMPCParams,
    InputOutputSMC,
    IODSMCParams,
    euler_arx,
    predictive_gains,
)
from piezo_ros.control.metrics import (
    hysteresis_width,
    max_abs_error,
    peak_to_peak_error,
    rmse,
    total_variation,
)
from piezo_ros.control.model import (
    ControllerModel,
    load_controller_config,
    load_controller_model,
    model_from_mapping,
    model_to_mapping,
    save_controller_model,
    zoh_arx,
    zoh_state_space,
)
from piezo_ros.control.observer_smc import (
    MPDTSMCParams,
    MPOIDSMCParams,
    OutputIntegralSMC,
    StateSMC,
)
from piezo_ros.control.pid import IncrementalPID, PIDParams
from piezo_ros.control.references import REFERENCE_KINDS, book_sine, make_reference

__all__ = [
    "PARAMS_CLASSES",
    "REFERENCE_KINDS",
    "ControlOutput",
    "Controller",
    "ControllerBase",
    "ControllerKind",
    "ControllerModel",
    "DSMCParams",
    "DSMPCParams",
    "IODSMCParams",
    "IncrementalPID",
    "InputOutputSMC",
    "MPDTSMCParams",
    "MPOIDSMCParams",
    "OutputIntegralSMC",
    "PIDParams",
    "StateSMC",
    "StateSlidingDesign",
    "book_sine",
    "ch4_closed_loop_matrices",
    "ch4_design",
    "ch5_integral_gain",
    "default_params",
    "euler_arx",
    "hysteresis_width",
    "incremental_pid_coefficients",
    "is_minimum_phase",
    "jury_stable_quadratic",
    "load_controller_config",
    "load_controller_model",
    "make_controller",
    "make_reference",
    "max_abs_error",
    "model_from_mapping",
    "model_to_mapping",
    "observer_gain",
    "oidsmc_closed_loop",
    "peak_to_peak_error",
    "predictive_gains",
    "references",
    "rmse",
    "sat",
    "save_controller_model",
    "switch_controller",
    "total_variation",
    "zoh_arx",
    "zoh_state_space",
]
