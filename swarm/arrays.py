"""Array types of the annotations (numpy arrays by element type), and :func:`span`, the bounds of a few integers.

The model's arrays are float64 (maps, log-odds, kernels, times), int64 (cells, offsets, scan
indices) or bool (masks); naming the element type lets mypy check what numpy computes from them.
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
import numpy.typing as npt

FloatArray: TypeAlias = npt.NDArray[np.float64]
"""float64 values: probabilities, log-odds, kernels, times."""
IntArray: TypeAlias = npt.NDArray[np.int64]
"""int64 values: cells ``(k, 2)``, offsets, scan indices, counts."""
BoolArray: TypeAlias = npt.NDArray[np.bool_]
"""Masks."""


def span(values: IntArray) -> tuple[int, int]:
    """The least and the greatest of ``values`` (non-empty integers, any shape).

    The arrays it serves are a batch's detections or offsets, a few values each, where Python's ``min`` and
    ``max`` over their list cost less than NumPy's two reductions.
    """
    flat = values.ravel().tolist()
    return min(flat), max(flat)
