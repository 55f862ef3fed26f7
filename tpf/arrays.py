"""Small array helpers shared by the closed-loop code."""

from __future__ import annotations

from collections.abc import Sequence
from itertools import chain

import numpy as np

__all__ = ["rows_array"]


def rows_array(rows: Sequence[Sequence[float]], width: int) -> np.ndarray:
    """``rows`` as a ``(len(rows), width)`` float array, faster than ``np.array(rows, dtype=float)``."""
    flat = np.fromiter(chain.from_iterable(rows), dtype=float, count=len(rows) * width)
    return flat.reshape(len(rows), width)
