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

    ``reset(first)`` starts a run with the reading at ``t_0``;
    ``command(reading, theta_d_deg)`` returns the two drive voltages
    ``(v_in, v_in_opposing)`` [V] to hold until the next sample (finite
    numbers: :func:`tpf.run` refuses a NaN or infinite one, naming the
    sample; the rig's amplifier clips one outside its supply range).
    ``trace()`` returns the controller's internal signals for the result: a
    dict of sequences keyed by name, one value per command (``{}`` if it
    keeps none; anything but a dict is a :class:`~tpf.errors.ParameterError`).

    What a controller may read, as on the paper's rig:

    * from each :class:`~tpf.rig.Reading`: ``v_out`` (the bridge amplifier's
      output [V], the only measurement the paper's controllers use: the
      temperature is estimated from it by eqs. 14 and 7) and
      ``v_out_opposing`` (the opposing fibre's bridge, when it is driven).
      ``angle_deg`` (the encoder) is there for evaluation and for angle
      feedback designs, which must say that they use it: in the paper the
      controller never sees the angle. ``camera_C`` is for identification only;
    * of the rig, when it is built (:func:`tpf.build_controller` passes the rig):
      ``rig.bridge`` (the sensing module's resistors, for eq. 14) and
      ``rig.sample_period_s``; never its true state (``snapshot``, ``state``).

    The trace keys the runner records and plots (:data:`TRACE_FIELDS`):
    ``dT_d`` desired rise [K] (eqs. 3-4), ``dT_est`` estimated rise [K]
    (eq. 7), ``u_ff`` and ``u_fb`` the feed-forward and feedback terms
    [V^2] (eqs. 8-11), ``R`` the resistance by eq. (14) [ohm], ``fault`` the
    fault code (:data:`FAULT_NONE` ...). A missing key is ``nan`` in the
    :class:`~tpf.loop.RunResult`; any other key of one value per command goes
    to its ``extra``.
    """

    name: str

    def reset(self, first: Reading) -> None: ...

    def command(self, reading: Reading, theta_d_deg: float) -> tuple[float, float]: ...

    def trace(self) -> dict[str, np.ndarray]: ...


@runtime_checkable
class TemperatureEstimator(Protocol):
    """What a controller needs from a temperature estimator.

    ``start(v_out, v_e)`` is called with the first reading; ``update(v_out,
    v_e)`` with every later one (``v_e`` is the drive that excited the bridge,
    i.e. the previous command) and returns the temperature-rise estimate [K].
    ``ready`` is false while the estimator is still calibrating (the
    controller then holds V_min). After ``update``, ``R`` and ``dR`` hold the
    measured resistance and its change, which the feed-forward of eq. (8)
    also uses, and ``valid`` says whether the reading was plausible.
    """

    R: float
    dR: float
    estimate: float
    ready: bool
    valid: bool

    def start(self, v_out: float, v_e: float) -> None: ...

    def update(self, v_out: float, v_e: float) -> float: ...
