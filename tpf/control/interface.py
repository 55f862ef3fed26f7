"""What controllers and estimators promise: the protocols, the trace every controller keeps, the fault codes."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from .._jit import njit_cached
from ..rig.interface import Reading

__all__ = ["Controller", "TemperatureEstimator", "TRACE_FIELDS", "TRACE_KEYS", "FAULT_NONE", "FAULT_CALIBRATING",
           "FAULT_READING", "FAULT_OVERTEMPERATURE", "interlock_fault", "interlock"]

#: The trace every estimated-temperature controller keeps, one value per command, and the
#: :class:`~tpf.loop.RunResult` field each becomes: desired and estimated rise [K] (eqs. 3, 7),
#: feed-forward and feedback terms [V^2] (eqs. 8-11), resistance by eq. (14) [ohm], fault code.
TRACE_FIELDS = {"dT_d": "dT_d_K", "dT_est": "dT_est_K", "u_ff": "u_ff", "u_fb": "u_fb", "R": "R_ohm", "fault": "fault"}
TRACE_KEYS = tuple(TRACE_FIELDS)

FAULT_NONE, FAULT_CALIBRATING, FAULT_READING, FAULT_OVERTEMPERATURE = 0, 1, 2, 3


@njit_cached
def interlock(ready, valid, dT_est, max_rise_K):
    """The interlock's verdict on one sample (compiled): calibrating, lost or absurd reading, over-temperature."""
    if not ready:
        return FAULT_CALIBRATING
    if not valid:
        return FAULT_READING
    if dT_est >= max_rise_K:
        return FAULT_OVERTEMPERATURE
    return FAULT_NONE


def interlock_fault(estimator, dT_est: float, max_rise_K: float) -> int:
    """The interlock's fault code (calibrating, bad reading, over ``max_rise_K``); on a fault: ``V_min``."""
    return interlock(bool(estimator.ready), bool(estimator.valid), float(dT_est), float(max_rise_K))


@runtime_checkable
class Controller(Protocol):
    """The interface between the closed-loop runner and any controller: ``reset(first)``,
    ``command(reading, theta_d_deg) -> (v_in, v_in_opposing)`` [V], ``trace()`` (``dT_d``, ``dT_est``, ``u_ff``,
    ``u_fb``, ``R``, ``fault``; other keys go to ``extra``). It may read ``v_out``, ``v_out_opposing``, ``angle_deg``
    only if it says so (the paper's controller never sees the angle), ``rig.bridge`` and ``sample_period_s``."""

    name: str

    def reset(self, first: Reading) -> None: ...

    def command(self, reading: Reading, theta_d_deg: float) -> tuple[float, float]: ...

    def trace(self) -> dict[str, np.ndarray]: ...


@runtime_checkable
class TemperatureEstimator(Protocol):
    """What a controller needs from a temperature estimator: ``start(v_out, v_e)``, ``update(v_out, v_e)`` (the rise
    [K]; ``v_e`` the drive that excited the bridge), ``ready``, ``valid``, ``R``, ``dR`` (eq. 8)."""

    R: float
    dR: float
    estimate: float
    ready: bool
    valid: bool

    def start(self, v_out: float, v_e: float) -> None: ...

    def update(self, v_out: float, v_e: float) -> float: ...
