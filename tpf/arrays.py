"""Small array helpers shared by the closed-loop code."""

from __future__ import annotations

from collections.abc import Sequence
from itertools import chain

import numpy as np

__all__ = ["rows_array"]


def rows_array(rows: Sequence[Sequence[float]], width: int) -> np.ndarray:
    """``rows`` (each ``width`` numbers) as a ``(len(rows), width)`` float array: ``np.array(rows, dtype=float)``
    in two-thirds of the time (runs record one row per sample).
    """
    flat = np.fromiter(chain.from_iterable(rows), dtype=float, count=len(rows) * width)
    return flat.reshape(len(rows), width)
