"""Numba compilation with the on-disk cache where one can be written, without it elsewhere.

``numba.njit(cache=True)`` raises ``RuntimeError: cannot cache function`` where it finds no writable cache
location (a system-wide install, no writable ``HOME``); then the same function is compiled uncached. (The
cache is keyed on each function's own source file: after editing a kernel that another module's compiled
loop inlines, e.g. :mod:`tpf.control.pi` under :mod:`tpf.batch`, delete the ``*.nbi``/``*.nbc`` files.)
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
