"""What controllers and estimators promise: the protocols, the trace every controller keeps, the fault codes.

The closed loop (:func:`tpf.loop.run`) needs nothing from a controller but
:class:`Controller`; a controller of the paper's kind needs nothing from its
estimator but :class:`TemperatureEstimator`. A student's own controller
implements the first, a Kalman filter the second.
"""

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

FAULT_NONE = 0
FAULT_CALIBRATING = 1
FAULT_READING = 2
FAULT_OVERTEMPERATURE = 3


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
    """The interlock's verdict: a fault code, :data:`FAULT_NONE` when the control law may act.

    ``estimator`` is a :class:`TemperatureEstimator` after its ``update``,
    ``dT_est`` its estimate [K], ``max_rise_K`` the largest rise allowed [K].
    In this order: still calibrating (:data:`FAULT_CALIBRATING`), a lost or
    absurd reading (:data:`FAULT_READING`), the rise at or above
    ``max_rise_K`` (:data:`FAULT_OVERTEMPERATURE`). On any fault every
    controller commands ``V_min``.
    """
    return interlock(bool(estimator.ready), bool(estimator.valid), float(dT_est), float(max_rise_K))


@runtime_checkable
class Controller(Protocol):
    """The interface between the closed-loop runner and any controller.

    ``reset(first)`` starts a run with the reading at ``t_0``; ``command(reading, theta_d_deg)`` returns
    ``(v_in, v_in_opposing)`` [V], finite, held until the next sample; ``trace()`` a dict of per-command
    signals (``{}`` if none). A controller may read ``v_out`` and ``v_out_opposing`` of each
    :class:`~tpf.rig.Reading` (``angle_deg`` only if it says it uses angle feedback: in the paper the
    controller never sees the angle; never the camera) and, of its rig, ``rig.bridge`` and
    ``sample_period_s``; never the true state. Trace keys (:data:`TRACE_FIELDS`): ``dT_d``, ``dT_est``,
    ``u_ff``, ``u_fb``, ``R``, ``fault``; any other key of one value per command goes to ``extra``.
    """

    name: str

    def reset(self, first: Reading) -> None: ...

    def command(self, reading: Reading, theta_d_deg: float) -> tuple[float, float]: ...

    def trace(self) -> dict[str, np.ndarray]: ...


@runtime_checkable
class TemperatureEstimator(Protocol):
    """What a controller needs from a temperature estimator.

    ``start(v_out, v_e)`` with the first reading, ``update(v_out, v_e)`` with every later one (``v_e`` the
    drive that excited the bridge, the previous command) returns the rise estimate [K]. ``ready`` is false
    while calibrating; after ``update``, ``R`` and ``dR`` are the measured resistance and its change (for
    eq. 8) and ``valid`` says whether the reading was plausible.
    """

    R: float
    dR: float
    estimate: float
    ready: bool
    valid: bool

    def start(self, v_out: float, v_e: float) -> None: ...

    def update(self, v_out: float, v_e: float) -> float: ...
