"""Small array helpers shared by the closed-loop code."""

from __future__ import annotations

from collections.abc import Sequence
from itertools import chain

import numpy as np

__all__ = ["rows_array"]


def rows_array(rows: Sequence[Sequence[float]], width: int) -> np.ndarray:
    """Stack ``rows`` (each a sequence of ``width`` numbers) into a float array of shape ``(len(rows), width)``.

    The same as ``np.array(rows, dtype=float)`` for equal-length rows, in
    about two-thirds of the time (no shape discovery): runs record one row
    per sample, and this conversion is part of every run's cost.
    """
    flat = np.fromiter(chain.from_iterable(rows), dtype=float, count=len(rows) * width)
    return flat.reshape(len(rows), width)
