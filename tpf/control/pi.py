"""Controllers: the paper's feedback-only and proposed controllers (section II.D).

Every controller implements :class:`Controller`: it is reset with the first
reading, then asked for a command at every sample, given the latest reading
and the desired angle. It sees nothing else of the rig.

:class:`EstimatedTemperatureController` is both of the paper's controllers:

* feedback only (``feedforward=False``): eqs. (4), (7), (9), (10), (12) with
  ``u_FF = 0``, and (13);
* the proposed controller (``feedforward=True``): the same plus the
  model-inverse feed-forward of eqs. (8) and (11).

Safety (for both): the command never exceeds ``V_max``; while the estimator
calibrates, or when a reading is lost or absurd, or when the estimated
temperature rise reaches ``max_rise_K``, the command is ``V_min`` and
:attr:`~EstimatedTemperatureController.fault` says why.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..arrays import rows_array
from ..errors import ParameterError
from .estimate import ModelEstimator
from .interface import FAULT_NONE, TRACE_KEYS, TemperatureEstimator, interlock_fault
from ..models import AngleInverse
from ..params import AngleModel, Bridge, ControllerConfig, ThermalModel, expect
from ..rig.interface import Reading

# the interface (Controller, trace fields, fault codes) is defined in tpf.control.interface
__all__ = ["EstimatedTemperatureController", "FF_PREVIOUS", "feedback_controller", "proposed_controller"]

FF_PREVIOUS = ("desired", "estimated")


class EstimatedTemperatureController:
    """PI control of the estimated temperature, with optional model-inverse feed-forward.

    Parameters
    ----------
    thermal, angle
        Identified models (eqs. 7 and 1).
    bridge
        The sensing module's resistors (for eqs. 11 and 14).
    config
        Gains, ``tau``, ``dt``, ``V_min``, ``V_max`` (paper's values by default).
    feedforward
        ``True`` for the proposed controller, ``False`` for feedback only.
    estimator
        A :class:`~tpf.control.estimate.TemperatureEstimator`; default the paper's
        :class:`~tpf.control.estimate.ModelEstimator`.
    ff_previous
        Which ``dT_{k-1}`` eq. (8) uses: ``"desired"`` (default) the previous
        desired rise ``dT_d,k-1``, so the feed-forward depends on the
        trajectory only (and on the measured ``R``); ``"estimated"`` the
        latest estimate, which turns eq. (8) into a one-step inverse from
        where the fibre is now, a second feedback path.
    max_rise_K
        Interlock: at an estimated rise of this much or more, command V_min
        (default 115 K: 140 degC from a 25 degC start, 10 K under the
        fibre's 150 degC ceiling).
    u_ff_limit
        Bound on ``|u_FF|`` [V^2], so that a near-zero denominator of
        eq. (8) cannot produce an unbounded command (default ``4 V_max^2``).
    """

    def __init__(self, thermal: ThermalModel, angle: AngleModel, bridge: Bridge,
                 config: ControllerConfig | None = None, feedforward: bool = True,
                 estimator: TemperatureEstimator | None = None, ff_previous: str = "desired",
                 max_rise_K: float = 115.0, u_ff_limit: float | None = None) -> None:
        expect(thermal, ThermalModel, "thermal (eq. 7)")
        expect(angle, AngleModel, "angle (eq. 1)")
        expect(bridge, Bridge, "bridge (the rig's rig.bridge)")
        self.config = expect(config, ControllerConfig, "config") if config is not None else ControllerConfig()
        if ff_previous not in FF_PREVIOUS:
            raise ParameterError(f"ff_previous must be one of {FF_PREVIOUS}, got {ff_previous!r}")
        if not max_rise_K > 0:
            raise ParameterError(f"max_rise_K must be > 0, got {max_rise_K}")
        if abs(thermal.dt_s - self.config.dt_s) > 1e-12:
            raise ParameterError(f"thermal model is for dt = {thermal.dt_s} s, controller runs at {self.config.dt_s} s")
        self.thermal = thermal
        self.angle = angle
        self.bridge = bridge
        self.feedforward = bool(feedforward)
        self.ff_previous = ff_previous
        self.max_rise_K = float(max_rise_K)
        c = self.config
        self.u_ff_limit = 4.0 * c.v_max_V**2 if u_ff_limit is None else float(u_ff_limit)
        self.estimator = estimator if estimator is not None else ModelEstimator(thermal, bridge, c.v_min_V, c.dt_s)
        self.name = "proposed" if self.feedforward else "feedback"
        self._inverse = AngleInverse(angle, c.tau_s, c.dt_s)
        self._b = (thermal.b1, thermal.b2, thermal.b3, thermal.b4, thermal.b5)
        self._r2 = bridge.R2_ohm
        self._ff_desired = ff_previous == "desired"
        self.fault = FAULT_NONE

    def reset(self, first: Reading) -> None:
        """Start a run: the drive before ``t_0`` was V_min (the rig's rest)."""
        c = self.config
        self._v_last = c.v_min_V
        self._integral = 0.0
        self._dT_d_prev = 0.0
        self._inverse.reset()
        self.estimator.start(first.v_out, self._v_last)
        self._log: list[tuple] = []  # one row per command: the values of TRACE_KEYS
        self._append = self._log.append
        self._pi_consts = (c.dt_s, c.kp, c.ki)
        self._limits = (c.v_min_V, c.v_max_V, self.max_rise_K)
        self.fault = FAULT_NONE

    def command(self, reading: Reading, theta_d_deg: float) -> tuple[float, float]:
        """One sample: estimate, eq. (4), eqs. (9)-(13). Returns ``(v_in, 0.0)``.

        This runs at every sample of every run, so attributes are read into
        locals once; the arithmetic is that of :class:`~tpf.models.AngleInverse`
        and :func:`~tpf.models.saturate`.
        """
        est = self.estimator
        v_min, v_max, max_rise = self._limits
        dT_est = est.update(reading.v_out, self._v_last)
        dT_d = self._inverse.step(theta_d_deg * 0.017453292519943295)  # eq. (4)
        u_ff = u_fb = 0.0
        fault = interlock_fault(est, dT_est, max_rise)
        if not fault:
            if self.feedforward:
                u_ff = self._feedforward(dT_d, dT_est, est.dR, est.R)
            u_fb = self._pi(dT_d - dT_est, u_ff)  # eqs. (9), (10)
        if fault:
            v = v_min
        else:
            vd2 = u_ff + u_fb  # eq. (12)
            # eq. (13), inlined (tpf.models.saturate)
            v = v_max if vd2 > v_max * v_max else (math.sqrt(vd2) if vd2 > v_min * v_min else v_min)
        self.fault = fault
        self._dT_d_prev = dT_d
        self._v_last = v
        self._append((dT_d, dT_est, u_ff, u_fb, est.R, fault))
        return v, 0.0

    def _pi(self, e: float, u_ff: float) -> float:
        """Eq. (9) for the error ``e`` of eq. (10): returns ``u_FB`` and advances the integral.

        The paper's plain PI (rectangular integration). ``u_ff`` is the
        feed-forward of the same sample; subclasses use it for anti-windup
        (:class:`tpf.control.variants.VariantController`).
        """
        dt, kp, ki = self._pi_consts
        integral = self._integral = self._integral + e * dt
        return kp * e + ki * integral

    def _feedforward(self, dT_d: float, dT_est: float, dR: float, R: float) -> float:
        """Eqs. (8) and (11) with the measured ``R_k`` and ``dR_k``, bounded by ``u_ff_limit``."""
        b1, b2, b3, b4, b5 = self._b
        prev = self._dT_d_prev if self._ff_desired else dT_est
        den = b3 + b5 * dR
        num = dT_d - b1 * prev - dR * (b2 + b4 * dR)
        lim = self.u_ff_limit
        r2 = self._r2
        scale = (R + r2) / r2
        if den <= 1e-9:  # no input reaches the target: ask for the bound in the needed direction
            return lim if num > 0 else -lim
        u = scale * scale * num / den
        return lim if u > lim else (-lim if u < -lim else u)

    def trace(self) -> dict[str, np.ndarray]:
        rows = rows_array(self._log, len(TRACE_KEYS))
        return {k: rows[:, j] for j, k in enumerate(TRACE_KEYS)}


def feedback_controller(thermal: ThermalModel, angle: AngleModel, bridge: Bridge, **kwargs) -> EstimatedTemperatureController:
    """Deprecated: ``tpf.ControllerSpec.of("feedback", ...).build(bridge)`` (or the class itself)."""
    warnings.warn("feedback_controller is deprecated; use tpf.ControllerSpec.of('feedback', ...).build(bridge)",
                  DeprecationWarning, stacklevel=2)
    return EstimatedTemperatureController(thermal, angle, bridge, feedforward=False, **kwargs)


def proposed_controller(thermal: ThermalModel, angle: AngleModel, bridge: Bridge, **kwargs) -> EstimatedTemperatureController:
    """Deprecated: ``tpf.ControllerSpec.of("proposed", ...).build(bridge)`` (or the class itself)."""
    warnings.warn("proposed_controller is deprecated; use tpf.ControllerSpec.of('proposed', ...).build(bridge)",
                  DeprecationWarning, stacklevel=2)
    return EstimatedTemperatureController(thermal, angle, bridge, feedforward=True, **kwargs)
