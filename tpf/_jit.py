"""Numba compilation with the on-disk cache where one can be written, uncached elsewhere. The cache is keyed
on each function's own file: after editing a kernel another module's loop inlines, delete ``*.nbi``/``*.nbc``."""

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
