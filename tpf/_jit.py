"""Numba compilation with the on-disk cache where one can be written, and without it elsewhere.

``numba.njit(cache=True)`` raises ``RuntimeError: cannot cache function ...:
no locator available`` when it finds no writable place for its cache: neither
the ``__pycache__`` beside the source (a system-wide install), nor the user's
cache directory (no writable ``HOME``), nor ``NUMBA_CACHE_DIR``. Then
``import tpf`` would fail for that user. :func:`njit_cached` compiles the
same function without the cache instead: the same machine code, compiled
again in each new process (a few seconds), and no error.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numba import njit

__all__ = ["njit_cached"]


def njit_cached(fn: Callable[..., Any]) -> Any:
    """``numba.njit(cache=True)(fn)``, or ``numba.njit(fn)`` where no cache can be written."""
    try:
        return njit(cache=True)(fn)
    except RuntimeError as exc:  # numba.core.caching: no writable cache location for this user
        if "cannot cache" not in str(exc):
            raise
        return njit(fn)
