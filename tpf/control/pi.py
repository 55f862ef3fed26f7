"""The paper's controllers (section II.D, eqs. 4, 7-13): PI control of the estimated temperature, optional feed-forward;
never above ``V_max``, ``V_min`` on a fault; one compiled sample (:func:`controller_step`) serves runs and batches."""

from __future__ import annotations

import math

import numpy as np

from .._jit import njit_cached
from ..arrays import rows_array
from ..errors import ParameterError
from ..models import AngleInverse, angle_inverse_step_jit, drive_scale_jit, inverse_terms_jit, saturate_scalar
from ..params import COPPER_TCR_PER_K, AngleModel, Bridge, ControllerConfig, ThermalModel, expect
from ..rig.interface import Reading
from .estimate import EST_STATE, ModelEstimator, estimator_update
from .interface import TRACE_KEYS, TemperatureEstimator, interlock, interlock_fault

__all__ = ["EstimatedTemperatureController", "FF_PREVIOUS", "CTRL_PARAMS",
           "CTRL_STATE", "controller_step", "control_law", "feedforward_term", "pi_step"]

FF_PREVIOUS = ("desired", "estimated")
#: Layout of the compiled controller's parameter and state vectors (:func:`controller_step`).
CTRL_PARAMS = ("a1", "a2", "a3", "kp", "ki", "dt", "v_min", "v_max", "max_rise", "feedforward", "ff_desired",
               "u_ff_limit", "anti_windup", "tracking_time", "ff_resistance", "tcr", "tcr_den",
               "b1", "b2", "b3", "b4", "b5", "R2")
CTRL_STATE = ("v_last", "integral", "dT_d_prev", "inv_dT", "inv_theta", "fault")
(A1, A2, A3, KP, KI, DT, VMIN, VMAX, MAXRISE, FF, FFDES, ULIM, AW, TT, FFR, TCR, TCRDEN,
 B1, B2, B3, B4, B5, CR2) = range(23)
(VLAST, INTEG, DTDPREV, INVDT, INVTH, FAULT) = range(6)
E_R, E_DR, E_RO, E_READY, E_VALID = (EST_STATE.index(k) for k in ("R", "dR", "R_o", "ready", "valid"))
_DEG = 0.017453292519943295
_NAN = float("nan")


@njit_cached
def pi_step(p, s, e, u_ff):
    """Eq. (9) for the error ``e`` (eq. 10), advancing the integral; anti-windup ``p[AW]``: 0 none, 1 conditional
    integration, 2 back-calculation ``I += dt (V_sat^2 - V_d^2) / (K_i T_t)``."""
    dt, kp, ki = p[DT], p[KP], p[KI]
    integral = s[INTEG] + e * dt
    u_fb = kp * e + ki * integral
    vmax2, vmin2 = p[VMAX] * p[VMAX], p[VMIN] * p[VMIN]
    if p[AW] == 1.0:
        vd2 = u_ff + u_fb
        if (vd2 > vmax2 and e > 0.0) or (vd2 < vmin2 and e < 0.0):
            integral = s[INTEG]
            u_fb = kp * e + ki * integral
    elif p[AW] == 2.0 and ki > 0.0:
        vd2 = u_ff + u_fb
        sat = vmax2 if vd2 > vmax2 else (vd2 if vd2 > vmin2 else vmin2)
        integral = integral + (sat - vd2) * dt / (ki * p[TT])
    s[INTEG] = integral
    return u_fb


@njit_cached
def feedforward_term(p, s, dT_d, dT_est, dR, R, R_o):
    """Eqs. (8) and (11), bounded by ``u_ff_limit``; resistance ``p[FFR]``: 0 measured (the paper's), 1 ``dR = 0``, 2
    the copper law on ``dT_d``."""
    if p[FFR] == 1.0:
        dR, R = 0.0, R_o
    elif p[FFR] == 2.0:
        dR = R_o * p[TCR] / p[TCRDEN] * dT_d
        R = R_o + dR
    prev = s[DTDPREV] if p[FFDES] != 0.0 else dT_est
    num, den = inverse_terms_jit(p[B1], p[B2], p[B3], p[B4], p[B5], dT_d, prev, dR)
    lim = p[ULIM]
    if den <= 1e-9:  # no input reaches the target: ask for the bound in the needed direction
        return lim if num > 0 else -lim
    u = drive_scale_jit(R, p[CR2]) * num / den
    return lim if u > lim else (-lim if u < -lim else u)


@njit_cached
def _finish(p, s, v, dT_d, dT_est, u_ff, u_fb, R, fault):
    s[FAULT] = fault
    s[DTDPREV] = dT_d
    s[VLAST] = v
    return v, dT_d, dT_est, u_ff, u_fb, R, float(fault)


@njit_cached
def control_law(p, s, dT_est, theta_deg, ready, valid, dR, R, R_o):
    """Eq. (4), the interlock, eqs. (8)-(13) for one sample; returns ``(v, dT_d, dT_est, u_ff, u_fb, R, fault)``."""
    theta = theta_deg * _DEG
    dT_d = angle_inverse_step_jit(p[A1], p[A2], p[A3], s[INVDT], theta, s[INVTH])
    s[INVDT], s[INVTH] = dT_d, theta
    u_ff = u_fb = 0.0
    fault = interlock(ready, valid, dT_est, p[MAXRISE])
    v = p[VMIN]
    if fault == 0:
        if p[FF] != 0.0:
            u_ff = feedforward_term(p, s, dT_d, dT_est, dR, R, R_o)
        u_fb = pi_step(p, s, dT_d - dT_est, u_ff)
        v = saturate_scalar(u_ff + u_fb, p[VMIN], p[VMAX])  # eqs. (12), (13)
    return _finish(p, s, v, dT_d, dT_est, u_ff, u_fb, R, fault)


@njit_cached
def controller_step(p, s, ep, es, v_out, theta_deg):
    """One sample of the paper's controller and estimator (:func:`~tpf.control.estimate.estimator_update`)."""
    dT_est = estimator_update(ep, es, v_out, s[VLAST])
    return control_law(p, s, dT_est, theta_deg, es[E_READY] != 0.0, es[E_VALID] != 0.0, es[E_DR], es[E_R], es[E_RO])


class EstimatedTemperatureController:
    """PI control of the estimated temperature (eqs. 9-13), optional model-inverse feed-forward (8, 11). Compiled
    (:func:`controller_step`) with the paper's estimator and a class that declares ``whole_sample_compiled``; a
    subclass that does not (it may override :meth:`_feedforward` or :meth:`_pi`) runs those methods.
    ``ff_previous``: eq. (8)'s ``dT_{k-1}`` (``"desired"``, ``"estimated"``); ``u_ff_limit`` [V^2]."""

    #: Whether this class's sample is exactly :func:`controller_step` (a subclass that overrides a step says no).
    whole_sample_compiled = True

    def __init__(self, thermal: ThermalModel, angle: AngleModel, bridge: Bridge, config: ControllerConfig | None = None,
                 feedforward: bool = True, estimator: TemperatureEstimator | None = None, ff_previous: str = "desired",
                 max_rise_K: float = 115.0, u_ff_limit: float | None = None) -> None:
        expect(thermal, ThermalModel, "thermal (eq. 7)")
        expect(angle, AngleModel, "angle (eq. 1)")
        expect(bridge, Bridge, "bridge (the rig's rig.bridge)")
        self._config = c = expect(config, ControllerConfig, "config") if config is not None else ControllerConfig()
        if ff_previous not in FF_PREVIOUS:
            raise ParameterError(f"ff_previous must be one of {FF_PREVIOUS}, got {ff_previous!r}")
        if not max_rise_K > 0:
            raise ParameterError(f"max_rise_K must be > 0, got {max_rise_K}")
        if abs(thermal.dt_s - c.dt_s) > 1e-12:
            raise ParameterError(f"thermal model is for dt = {thermal.dt_s} s, controller runs at {c.dt_s} s")
        self.thermal, self.angle, self.bridge = thermal, angle, bridge
        self.estimator = estimator if estimator is not None else ModelEstimator(thermal, bridge, c.v_min_V, c.dt_s)
        self.name = "proposed" if feedforward else "feedback"
        self._inverse = AngleInverse(angle, c.tau_s, c.dt_s)
        u_ff_limit = 4.0 * c.v_max_V**2 if u_ff_limit is None else float(u_ff_limit)
        self.params = np.array([
            self._inverse.a1, self._inverse.a2, self._inverse.a3, c.kp, c.ki, c.dt_s, c.v_min_V, c.v_max_V,
            float(max_rise_K), float(bool(feedforward)), float(ff_previous == "desired"), u_ff_limit,
            0.0, math.inf, 0.0, COPPER_TCR_PER_K, 1.0, thermal.b1, thermal.b2, thermal.b3, thermal.b4, thermal.b5,
            bridge.R2_ohm])
        self.state = np.zeros(len(CTRL_STATE))
        self._log: list[tuple] = []

    # the settings live in ``params`` (the compiled sample reads them there): setting one reaches both paths
    @property
    def max_rise_K(self) -> float:
        """Interlock: at an estimated rise of this much [K] or more, command V_min."""
        return float(self.params[MAXRISE])

    @max_rise_K.setter
    def max_rise_K(self, value: float) -> None:
        if not value > 0:
            raise ParameterError(f"max_rise_K must be > 0, got {value}")
        self.params[MAXRISE] = float(value)

    feedforward = property(lambda self: bool(self.params[FF]), lambda self, v: self.params.__setitem__(FF, float(bool(v))),
                           doc="Whether the model-inverse feed-forward (eqs. 8, 11) is on.")
    ff_previous = property(lambda self: FF_PREVIOUS[0] if self.params[FFDES] else FF_PREVIOUS[1],
                           lambda self, v: self.params.__setitem__(FFDES, float(v == FF_PREVIOUS[0])),
                           doc="Eq. (8)'s ``dT_{k-1}``: ``\"desired\"`` or ``\"estimated\"``.")
    u_ff_limit = property(lambda self: float(self.params[ULIM]), lambda self, v: self.params.__setitem__(ULIM, float(v)),
                          doc="Bound on ``|u_FF|`` [V^2].")
    config = property(lambda self: self._config, doc="The controller's :class:`~tpf.params.ControllerConfig` (fixed).")

    @property
    def ff_coefficients(self) -> tuple[float, ...]:
        """``b1..b5`` of eq. (8) in the feed-forward (the estimator keeps its own); settable."""
        return tuple(self.params[B1:B5 + 1].tolist())

    @ff_coefficients.setter
    def ff_coefficients(self, b) -> None:
        self.params[B1:B5 + 1] = b

    @property
    def v_last(self) -> float:
        """The drive commanded at the previous sample [V] (the one that excited the next reading); settable."""
        return float(self.state[VLAST])

    @v_last.setter
    def v_last(self, v: float) -> None:
        self.state[VLAST] = v

    @property
    def fault(self) -> int:
        """Fault code of the latest command (:data:`~tpf.control.FAULT_NONE` ...)."""
        return int(self.state[FAULT])

    def compiled(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(params, estimator.params)`` if the whole sample runs compiled (:func:`controller_step`), else ``None``."""
        if (type(self).__dict__.get("whole_sample_compiled", False) and type(self.estimator) is ModelEstimator
                and type(self._inverse) is AngleInverse):
            return self.params, self.estimator.params
        return None

    def reset(self, first: Reading) -> None:
        """Start a run: the drive before ``t_0`` was V_min (the rig's rest)."""
        self.state[:] = 0.0
        self.state[VLAST] = self.config.v_min_V
        self._inverse.reset()
        self.estimator.start(first.v_out, self.config.v_min_V)
        self._log = []  # one row per command: v_in, then the values of TRACE_KEYS
        self._append = self._log.append
        self._est_state = None if self.compiled() is None else self.estimator.state

    def command(self, reading: Reading, theta_d_deg: float) -> tuple[float, float]:
        """One sample: estimate, eq. (4), eqs. (9)-(13). Returns ``(v_in, 0.0)``."""
        es = self._est_state
        if es is not None:
            if not -180.0 <= theta_d_deg <= 180.0:
                self._inverse.step(theta_d_deg * _DEG)  # refuses it, naming the unit
            out = controller_step(self.params, self.state, self.estimator.params, es, reading.v_out, theta_d_deg)
            self._append(out)
            return out[0], 0.0
        est, p, s = self.estimator, self.params, self.state
        dT_est = est.update(reading.v_out, s[VLAST])
        dT_d = self._inverse.step(theta_d_deg * _DEG)
        u_ff = u_fb = 0.0
        fault = interlock_fault(est, dT_est, self.max_rise_K)
        v = p[VMIN]
        if not fault:
            if self.feedforward:
                u_ff = self._feedforward(dT_d, dT_est, est.dR, est.R)
            u_fb = self._pi(dT_d - dT_est, u_ff)
            v = saturate_scalar(u_ff + u_fb, p[VMIN], p[VMAX])
        out = _finish(p, s, v, dT_d, dT_est, u_ff, u_fb, est.R, fault)
        self._append(out)
        return out[0], 0.0

    def _pi(self, e: float, u_ff: float) -> float:
        """Eq. (9) (:func:`pi_step`)."""
        return pi_step(self.params, self.state, float(e), float(u_ff))

    def _feedforward(self, dT_d: float, dT_est: float, dR: float, R: float) -> float:
        """Eqs. (8) and (11) (:func:`feedforward_term`)."""
        return feedforward_term(self.params, self.state, float(dT_d), float(dT_est), float(dR), float(R),
                                float(getattr(self.estimator, "R_o", _NAN)))

    def trace(self) -> dict[str, np.ndarray]:
        rows = rows_array(self._log, 1 + len(TRACE_KEYS))
        return {k: rows[:, j + 1] for j, k in enumerate(TRACE_KEYS)}
