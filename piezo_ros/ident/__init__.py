"""piezo_ros.ident: second-order (swept sine / FRF) and ARX identification (piezo-ident core).

Pure numpy/scipy, no rclpy.  ``identify(u, y, dt)`` fits both models; its result becomes a
``ControllerModel`` with ``to_controller_model``.
"""

from __future__ import annotations

from piezo_ros.ident.arx import ArxCandidate, ArxFit, fit_arx, select_arx, simulate_arx
from piezo_ros.ident.identify import IdentResult, estimate_delay, identify, resample_uniform
from piezo_ros.ident.second_order import (
    FrequencyResponse,
    SecondOrderFit,
    estimate_frf,
    fit_second_order,
    swept_sine,
    zoh_frequency_response,
)

__all__ = [
    "ArxCandidate",
    "ArxFit",
    "FrequencyResponse",
    "IdentResult",
    "SecondOrderFit",
    "estimate_delay",
    "estimate_frf",
    "fit_arx",
    "fit_second_order",
    "identify",
    "resample_uniform",
    "select_arx",
    "simulate_arx",
    "swept_sine",
    "zoh_frequency_response",
]
