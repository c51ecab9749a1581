"""Array aliases used across the core (axis 0 is time; one channel is 1-D)."""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
import numpy.typing as npt

__all__ = ["Float1D", "Float2D", "FloatArray"]

FloatArray: TypeAlias = npt.NDArray[np.float64]
Float1D: TypeAlias = npt.NDArray[np.float64]
Float2D: TypeAlias = npt.NDArray[np.float64]
