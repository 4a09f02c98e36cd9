"""Type aliases the package's annotations share (``mypy --strict lapgrasp`` is part of ``make lint``)."""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
import numpy.typing as npt

#: An array of float64, the package's numbers (states, gains, torques, samples).
FloatArray: TypeAlias = npt.NDArray[np.float64]
#: An array of int64 (indices, counts, status codes).
IntArray: TypeAlias = npt.NDArray[np.int64]
#: An array of booleans (masks).
BoolArray: TypeAlias = npt.NDArray[np.bool_]
#: Anything numpy reads as an array: a number, a sequence, an array.
ArrayLike: TypeAlias = npt.ArrayLike

__all__ = ["ArrayLike", "BoolArray", "FloatArray", "IntArray"]
