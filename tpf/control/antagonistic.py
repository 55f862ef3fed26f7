"""Antagonistic drive: both fibres heated, each one's temperature estimated from its own bridge.

The paper's rig is an antagonistic pair, but only one fibre is ever heated:
the angle falls only as fast as that fibre cools in still air, which is why
0.06 Hz is "almost the maximum" (section IV) and why the paper names driving
the opposing fibre as future work (sections IV and V, after Suzuki and
Kamamichi's antagonistic TCPF actuator). This module is that controller.

Design, from the paper's structure
----------------------------------
1. **Desired differential rise.** With both fibres heated the rig's joint
   obeys eq. (1) with the *difference* of the rises,
   ``c (dT_A - dT_B) = b dtheta/dt + k_s theta``, for nominally identical
   fibres (the identified ``c, b, k_s`` belong to the pair). So the low-pass
   inverse of eq. (3), discretised as eq. (4), turns ``theta_d`` into a
   desired differential rise ``D_d = dT_A,d - dT_B,d``.
2. **Split: a hot master and a slave that moves the angle.** ``D_d`` fixes
   only the difference; the common part is free. The optimal-control
   solution (:mod:`tpf.analysis.bound`, the antagonistic bound) shows what to do with
   it: keep the fibre that pulls towards the desired angle (the *master*, A
   while ``D_d >= 0``) hot, near what V_max can hold, and move the angle with
   the other (the *slave*). The angle then rises as the slave cools from a
   high temperature, where natural cooling is fast, and falls as the slave is
   heated, as fast as V_max allows; neither fibre has to cool to ambient, the
   slow tail that limits one fibre. The master's desired rise is
   ``max(bias, |D_d| + floor)`` (:func:`master_rise`); the slave's is the
   master's *estimated* rise minus ``|D_d|``, so that the difference of the
   two estimates follows ``D_d`` whatever the master does (while it warms up,
   for one). The roles swap when ``D_d`` changes sign by more than a
   hysteresis.
3. **Cross-compensation.** When the slave cannot follow because its drive
   is saturated in the direction it needs (at V_min while too hot, at V_max
   while too cold), the master's desired rise is moved by the slave's error,
   through a first-order lag (without it the two loops chatter), so that the
   master helps: it heats more while the slave cannot cool fast enough and
   cools while the slave cannot heat fast enough. The slave follows the
   master's estimate but the master never follows the slave's, so the common
   mode cannot run away.
4. **Per fibre, the paper's controller.** Each fibre has its own
   :class:`~tpf.control.estimate.ModelEstimator` (eq. 14, then eq. 7, with the
   identified thermal model: the fibres are nominally identical) on its own
   bridge, PI feedback on its estimated rise (eqs. 9-10), the model-inverse
   feed-forward (eqs. 8 and 11, with that fibre's measured ``R``; for the
   master on its uncompensated desired rise, which is smooth) and the
   saturation of eq. (13) to ``[V_min, V_max]``. A bridge is excited only by
   its fibre's drive, so the opposing fibre is held at V_min (never 0) from
   the start, which is also when its ``R_o`` is calibrated. The integrators
   stop while their drive is saturated in the direction of the error
   (conditional integration, an anti-windup the paper's single fibre does
   without; it can be switched off).

Safety: both commands stay in ``[V_min, V_max]``; a fibre whose estimated
rise reaches ``max_rise_K`` is held at V_min (as
:class:`~tpf.control.EstimatedTemperatureController` does).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .interface import FAULT_NONE, interlock_fault
from ..errors import ParameterError
from .estimate import EstimatorOptions, ModelEstimator
from ..models import AngleInverse
from ..params import AngleModel, Bridge, ControllerConfig, ThermalModel, expect
from ..rig.interface import Reading, Rig

__all__ = [
    "AntagonisticConfig",
    "AntagonisticController",
    "make_antagonistic_controller",
    "master_rise",
    "DEFAULT_TAU_S",
]

#: Filter constant of eq. (3) in the antagonistic controller's default configuration [s].
DEFAULT_TAU_S = 0.1


@dataclass(frozen=True)
class AntagonisticConfig:
    """Parameters of the antagonistic split (gains, tau and limits are in :class:`~tpf.params.ControllerConfig`).

    Attributes
    ----------
    bias_K
        The master's desired rise [K]: the common mode. It must stay below
        what V_max holds in steady state (about 41 K on the calibrated rig).
        36 K was chosen by the scan in the book's chapter 9, at 0.06 Hz.
    floor_K
        Least desired rise of the slave [K]: where ``|D_d|`` needs more than
        ``bias - floor``, the master is asked for more instead.
    cross_compensation
        Move the master's desired rise by the slave's error while the slave
        is saturated (step 3 of the module's design).
    compensate_both_ways
        Also while the slave is at V_max and too cold (the master then
        cools); without it, only while the slave is at V_min and too hot.
    compensation_tau_s
        Time constant of the first-order lag on the compensation [s].
    anti_windup
        Conditional integration: hold a fibre's integral while its drive is
        saturated in the direction of its error.
    role_hysteresis_K
        The roles swap when ``D_d`` passes ``-role_hysteresis_K`` (to B) or
        ``+role_hysteresis_K`` (back to A). The paper's trajectory dips to
        about -0.4 K before each trough, which then swaps nothing.
    max_rise_K
        Interlock: a fibre whose estimated rise reaches this gets V_min.
    """

    bias_K: float = 36.0
    floor_K: float = 1.0
    cross_compensation: bool = True
    compensate_both_ways: bool = True
    compensation_tau_s: float = 0.2
    anti_windup: bool = True
    role_hysteresis_K: float = 2.0
    max_rise_K: float = 115.0

    def __post_init__(self) -> None:
        for name in ("bias_K", "floor_K", "max_rise_K", "role_hysteresis_K", "compensation_tau_s"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"AntagonisticConfig.{name} must be finite")
        if not self.floor_K >= 0 or not self.bias_K >= self.floor_K:
            raise ParameterError("AntagonisticConfig: need 0 <= floor_K <= bias_K")
        if not self.role_hysteresis_K >= 0 or not self.compensation_tau_s >= 0:
            raise ParameterError("AntagonisticConfig: role_hysteresis_K and compensation_tau_s must be >= 0")
        if not self.max_rise_K > 0:
            raise ParameterError("AntagonisticConfig.max_rise_K must be > 0")


def master_rise(D_abs_K: float, bias_K: float, floor_K: float) -> float:
    """Step 2: the master's desired rise [K] for a desired differential of magnitude ``D_abs_K``.

    ``max(bias, |D_d| + floor)``: the common mode ``bias``, raised where the
    slave would otherwise be asked to cool below ``floor``.
    """
    return max(bias_K, D_abs_K + floor_K)


class _Fibre:
    """One fibre's loop state: estimator, integral, last command, eq. (8) memory."""

    __slots__ = ("est", "v_last", "integral", "dT_d_prev", "fault")

    def __init__(self, est: ModelEstimator) -> None:
        self.est = est
        self.v_last = 0.0
        self.integral = 0.0
        self.dT_d_prev = 0.0
        self.fault = FAULT_NONE


class AntagonisticController:
    """Angle control of the antagonistic pair by heating both fibres (see the module docstring).

    Parameters
    ----------
    thermal, angle
        Identified models (eqs. 7 and 1); the fibres are nominally identical,
        so one thermal model serves both estimators.
    bridge
        The sensing module's resistors (both fibres have the same).
    config
        Gains, ``tau``, ``dt``, ``V_min``, ``V_max`` (paper's values by default).
    antagonistic
        The split and its options (:class:`AntagonisticConfig`).
    estimator_options
        For both :class:`~tpf.control.estimate.ModelEstimator` s.
    u_ff_limit
        Bound on ``|u_FF|`` per fibre [V^2] (default ``4 V_max^2``).

    Notes
    -----
    ``command`` returns ``(v_in, v_in_opposing)``; :meth:`trace` logs, per
    fibre, the desired and estimated rises and the two parts of the command
    (``*_opposing`` for fibre B); :func:`tpf.loop.run` puts the extra ones in
    :attr:`~tpf.loop.RunResult.extra`.
    """

    name = "antagonistic"

    def __init__(self, thermal: ThermalModel, angle: AngleModel, bridge: Bridge,
                 config: ControllerConfig | None = None, antagonistic: AntagonisticConfig | None = None,
                 estimator_options: EstimatorOptions | None = None, u_ff_limit: float | None = None) -> None:
        expect(thermal, ThermalModel, "thermal (eq. 7)")
        expect(angle, AngleModel, "angle (eq. 1)")
        self.config = config if config is not None else ControllerConfig()
        self.antagonistic = antagonistic if antagonistic is not None else AntagonisticConfig()
        c = self.config
        if abs(thermal.dt_s - c.dt_s) > 1e-12:
            raise ParameterError(f"thermal model is for dt = {thermal.dt_s} s, controller runs at {c.dt_s} s")
        self.thermal = thermal
        self.angle = angle
        self.bridge = bridge
        self.u_ff_limit = 4.0 * c.v_max_V**2 if u_ff_limit is None else float(u_ff_limit)
        self.estimators = (ModelEstimator(thermal, bridge, c.v_min_V, c.dt_s, options=estimator_options),
                           ModelEstimator(thermal, bridge, c.v_min_V, c.dt_s, options=estimator_options))
        self._inverse = AngleInverse(angle, c.tau_s, c.dt_s)
        self._fibres = (_Fibre(self.estimators[0]), _Fibre(self.estimators[1]))
        ac = self.antagonistic
        self._comp_gain = c.dt_s / (ac.compensation_tau_s + c.dt_s)  # backward-difference first-order lag
        self._comp = 0.0
        self._a_master = True
        self.fault = FAULT_NONE
        self._log: dict[str, list] = {}

    # ------------------------------------------------------------------ interface
    def reset(self, first: Reading) -> None:
        """Start a run. Fibre A rested at V_min; fibre B was undriven, so its first reading is void."""
        c = self.config
        self._inverse.reset()
        self._a_master = True
        self._comp = 0.0
        a, b = self._fibres
        for f in (a, b):
            f.v_last = c.v_min_V
            f.integral = 0.0
            f.dT_d_prev = 0.0
            f.fault = FAULT_NONE
        a.est.start(first.v_out, c.v_min_V)
        # the opposing bridge was not excited at t_0 (v_e = 0 gives no resistance): its R_o is
        # taken from the readings that follow, while it is held at V_min
        b.est.start(first.v_out_opposing, 0.0)
        self.fault = FAULT_NONE
        self._log = {k: [] for k in ("dT_d", "dT_est", "u_ff", "u_fb", "R", "fault", "D_d", "D_est",
                                     "dT_d_opposing", "dT_est_opposing", "u_ff_opposing", "u_fb_opposing",
                                     "R_opposing")}

    def command(self, reading: Reading, theta_d_deg: float) -> tuple[float, float]:
        """One sample: both estimates, eq. (4), the split, then eqs. (8)-(13) per fibre."""
        c = self.config
        ac = self.antagonistic
        a, b = self._fibres
        dTa = a.est.update(reading.v_out, a.v_last)
        dTb = b.est.update(reading.v_out_opposing, b.v_last)
        D_d = self._inverse.step(theta_d_deg * 0.017453292519943295)  # eq. (4), on the pair
        # roles: the master pulls towards the desired angle and holds the common mode; they swap
        # only when D_d has clearly changed sign (hysteresis), not at every small dip near zero
        if self._a_master and D_d < -ac.role_hysteresis_K:
            self._a_master, self._comp = False, 0.0
        elif not self._a_master and D_d > ac.role_hysteresis_K:
            self._a_master, self._comp = True, 0.0
        if self._a_master:
            master, slave, dT_m, dT_s, D_ms = a, b, dTa, dTb, D_d
        else:
            master, slave, dT_m, dT_s, D_ms = b, a, dTb, dTa, -D_d
        m_ff = master_rise(D_ms, ac.bias_K, ac.floor_K)  # the master's desired rise (step 2)
        s_d = dT_m - D_ms  # the slave follows the master's estimate, so dT_m - dT_s tracks |D_d|
        if ac.cross_compensation:
            e_s = s_d - dT_s
            raw = 0.0
            if (slave.v_last <= c.v_min_V and e_s < 0.0) or (ac.compensate_both_ways and slave.v_last >= c.v_max_V
                                                            and e_s > 0.0):
                raw = -e_s  # the slave is saturated: the master takes up its error (step 3) ...
            # ... through a first-order lag, so that the gate cannot make the two loops chatter
            self._comp += self._comp_gain * (raw - self._comp)
        m_d = m_ff + self._comp
        v_min2, v_max2 = c.v_min_V * c.v_min_V, c.v_max_V * c.v_max_V
        res = {}
        for f, dT, dT_d, dT_ff in ((master, dT_m, m_d, m_ff), (slave, dT_s, s_d, s_d)):
            est = f.est
            u_ff = u_fb = 0.0
            fault = interlock_fault(est, dT, ac.max_rise_K)
            if not fault:
                e = dT_d - dT  # eq. (10)
                integral = f.integral + e * c.dt_s
                u_ff = self._feedforward(est, dT_ff, f.dT_d_prev)  # eqs. (8), (11)
                u_fb = c.kp * e + c.ki * integral  # eq. (9)
                vd2 = u_ff + u_fb  # eq. (12)
                if ac.anti_windup and ((vd2 > v_max2 and e > 0.0) or (vd2 < v_min2 and e < 0.0)):
                    u_fb = c.kp * e + c.ki * f.integral  # conditional integration: hold the integral
                else:
                    f.integral = integral
            if fault:
                v = c.v_min_V
            else:
                vd2 = u_ff + u_fb
                # eq. (13)
                v = c.v_max_V if vd2 > v_max2 else (math.sqrt(vd2) if vd2 > v_min2 else c.v_min_V)
            f.fault = fault
            f.dT_d_prev = dT_ff
            f.v_last = v
            res[id(f)] = (v, dT_d, u_ff, u_fb)
        self.fault = a.fault or b.fault
        va, a_d, uffa, ufba = res[id(a)]
        vb, b_d, uffb, ufbb = res[id(b)]
        log = self._log
        log["dT_d"].append(a_d)
        log["dT_est"].append(dTa)
        log["u_ff"].append(uffa)
        log["u_fb"].append(ufba)
        log["R"].append(a.est.R)
        log["fault"].append(self.fault)
        log["D_d"].append(D_d)
        log["D_est"].append(dTa - dTb)
        log["dT_d_opposing"].append(b_d)
        log["dT_est_opposing"].append(dTb)
        log["u_ff_opposing"].append(uffb)
        log["u_fb_opposing"].append(ufbb)
        log["R_opposing"].append(b.est.R)
        return va, vb

    def _feedforward(self, est: ModelEstimator, dT_d: float, dT_d_prev: float) -> float:
        """Eqs. (8) and (11) for one fibre, with its measured ``R_k``, bounded by ``u_ff_limit``."""
        th = self.thermal
        dR = est.dR
        den = th.b3 + th.b5 * dR
        num = dT_d - th.b1 * dT_d_prev - dR * (th.b2 + th.b4 * dR)
        lim = self.u_ff_limit
        if den <= 1e-9:
            return lim if num > 0 else -lim
        scale = (est.R + self.bridge.R2_ohm) / self.bridge.R2_ohm
        u = scale * scale * num / den
        return lim if u > lim else (-lim if u < -lim else u)

    def trace(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, dtype=float) for k, v in self._log.items()}


def make_antagonistic_controller(thermal: ThermalModel, angle: AngleModel, rig: Rig,
                                 config: ControllerConfig | None = None, **kw) -> AntagonisticController:
    """Build an :class:`AntagonisticController` for ``rig`` (its bridge and sampling period).

    The default ``config`` is the paper's (Kp = 1.4, Ki = 0.14, V_min = 0.1 V,
    V_max = 4.0 V, dt = the rig's) except the filter constant of eq. (3):
    :data:`DEFAULT_TAU_S` = 0.1 s instead of 0.7 s. The paper's 0.7 s sets an
    error floor of its own, whatever the actuator does (1.44 deg RMS at
    0.06 Hz, 2.27 deg at 0.1 Hz); a pair that can drive the angle down as well
    as up can follow a sharper desired rise. Pass
    ``config=ControllerConfig()`` for the paper's 0.7 s (the book's chapter 9
    shows both, and the single-fibre controller with both).

    Keyword arguments go to :class:`AntagonisticController` (``antagonistic``,
    ``estimator_options``, ``u_ff_limit``); the fields of
    :class:`AntagonisticConfig` may also be given directly
    (``bias_K=30.0``).
    """
    config = config if config is not None else ControllerConfig(dt_s=rig.sample_period_s, tau_s=DEFAULT_TAU_S)
    fields = {k: kw.pop(k) for k in list(kw) if k in AntagonisticConfig.__dataclass_fields__}
    if fields:
        if "antagonistic" in kw:
            raise ParameterError("give either antagonistic= or its fields, not both")
        kw["antagonistic"] = AntagonisticConfig(**fields)
    return AntagonisticController(thermal, angle, rig.bridge, config=config, **kw)
