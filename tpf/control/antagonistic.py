"""Antagonistic drive (the paper's future work, sections IV, V): eq. (4) on the pair gives a desired differential rise
``D_d``; the hot *master* fibre (:func:`master_rise`) and the *slave* at the master's estimate minus ``|D_d|`` (roles
swap with hysteresis) each run the paper's controller (eqs. 7-13), in ``[V_min, V_max]``, V_min at ``max_rise_K``."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..models import AngleInverse, feedforward_input, saturate, thermal_step
from ..params import AngleModel, Bridge, ControllerConfig, ThermalModel, expect
from ..rig.interface import Reading, Rig
from .estimate import EstimatorOptions, ModelEstimator
from .interface import FAULT_NONE, interlock_fault

__all__ = ["AntagonisticConfig", "AntagonisticController", "make_antagonistic_controller", "master_rise",
           "DEFAULT_TAU_S"]

#: Filter constant of eq. (3) in the antagonistic controller's default configuration [s].
DEFAULT_TAU_S = 0.1
_LOG_KEYS = ("dT_d", "dT_est", "u_ff", "u_fb", "R", "fault", "D_d", "D_est", "dT_d_opposing", "dT_est_opposing",
             "u_ff_opposing", "u_fb_opposing", "R_opposing")


@dataclass(frozen=True)
class AntagonisticConfig:
    """The antagonistic split: the master's rise ``bias_K`` [K] (below V_max's about 41 K), the slave's least
    ``floor_K`` [K], cross-compensation (at V_min and too hot; ``compensate_both_ways``: at V_max and too cold)
    through a lag ``compensation_tau_s`` [s], ``anti_windup``, ``role_hysteresis_K`` [K], the interlock
    ``max_rise_K`` [K]. ParameterError: non-finite, ``floor_K > bias_K``, negative floor, hysteresis or lag."""

    bias_K: float = 36.0
    floor_K: float = 1.0
    cross_compensation: bool = True
    compensate_both_ways: bool = True
    compensation_tau_s: float = 0.2
    anti_windup: bool = True
    role_hysteresis_K: float = 2.0
    max_rise_K: float = 115.0

    def __post_init__(self) -> None:
        if bad := [n for n in ("bias_K", "floor_K", "max_rise_K", "role_hysteresis_K", "compensation_tau_s")
                   if not math.isfinite(getattr(self, n))]:
            raise ParameterError(f"AntagonisticConfig.{bad[0]} must be finite")
        if not self.floor_K >= 0 or not self.bias_K >= self.floor_K:
            raise ParameterError("AntagonisticConfig: need 0 <= floor_K <= bias_K")
        if not self.role_hysteresis_K >= 0 or not self.compensation_tau_s >= 0:
            raise ParameterError("AntagonisticConfig: role_hysteresis_K and compensation_tau_s must be >= 0")
        if not self.max_rise_K > 0:
            raise ParameterError("AntagonisticConfig.max_rise_K must be > 0")


def master_rise(D_abs_K: float, bias_K: float, floor_K: float) -> float:
    """Step 2: the master's desired rise [K], ``max(bias, |D_d| + floor)``, for ``D_abs_K = |D_d|`` [K]."""
    return max(bias_K, D_abs_K + floor_K)


@dataclass(slots=True)
class _Fibre:
    """One fibre's loop state: estimator, integral, last command, eq. (8) memory."""

    est: ModelEstimator
    v_last: float = 0.0
    integral: float = 0.0
    dT_d_prev: float = 0.0
    fault: int = FAULT_NONE


class AntagonisticController:
    """Angle control of the antagonistic pair by heating both fibres (see the module docstring). One identified eq. (7)
    ``thermal`` and eq. (1) ``angle`` serve both (nominally identical) fibres and their ``bridge``; ``u_ff_limit``
    bounds ``|u_FF|`` per fibre [V^2] (default ``4 V_max^2``). :meth:`trace` logs per fibre the desired and estimated
    rises and the command's two parts (``*_opposing`` for B)."""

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
        self.thermal, self.angle, self.bridge = thermal, angle, bridge
        self.u_ff_limit = 4.0 * c.v_max_V**2 if u_ff_limit is None else float(u_ff_limit)
        self.estimators = tuple(ModelEstimator(thermal, bridge, c.v_min_V, c.dt_s, options=estimator_options)
                                for _ in "AB")
        self._inverse = AngleInverse(angle, c.tau_s, c.dt_s)
        self._fibres = (_Fibre(self.estimators[0]), _Fibre(self.estimators[1]))
        ac = self.antagonistic
        self._comp_gain = c.dt_s / (ac.compensation_tau_s + c.dt_s)  # backward-difference first-order lag
        self.fault, self._log = FAULT_NONE, {}

    def reset(self, first: Reading) -> None:
        """Start a run. Fibre A rested at V_min; fibre B was undriven, so its first reading is void."""
        c = self.config
        self._inverse.reset()
        self._comp, self._a_master = 0.0, True
        a, b = self._fibres
        for f in (a, b):
            f.v_last, f.integral, f.dT_d_prev, f.fault = c.v_min_V, 0.0, 0.0, FAULT_NONE
        a.est.start(first.v_out, c.v_min_V)
        # the opposing bridge was not excited at t_0 (v_e = 0 gives no resistance): its R_o is
        # taken from the readings that follow, while it is held at V_min
        b.est.start(first.v_out_opposing, 0.0)
        self.fault, self._log = FAULT_NONE, {k: [] for k in _LOG_KEYS}

    def command(self, reading: Reading, theta_d_deg: float) -> tuple[float, float]:
        """One sample: both estimates, eq. (4), the split, then eqs. (8)-(13) per fibre."""
        c, ac = self.config, self.antagonistic
        a, b = self._fibres
        dTa = a.est.update(reading.v_out, a.v_last)
        dTb = b.est.update(reading.v_out_opposing, b.v_last)
        D_d = self._inverse.step(math.radians(theta_d_deg))  # eq. (4), on the pair
        # the roles swap only when D_d has clearly changed sign (hysteresis), not at every dip near zero
        if (D_d < -ac.role_hysteresis_K) if self._a_master else (D_d > ac.role_hysteresis_K):
            self._a_master, self._comp = not self._a_master, 0.0
        master, slave, dT_m, dT_s, D_ms = (a, b, dTa, dTb, D_d) if self._a_master else (b, a, dTb, dTa, -D_d)
        m_ff = master_rise(D_ms, ac.bias_K, ac.floor_K)  # the master's desired rise (step 2)
        s_d = dT_m - D_ms  # the slave follows the master's estimate, so dT_m - dT_s tracks |D_d|
        if ac.cross_compensation:
            e_s, raw = s_d - dT_s, 0.0
            if (slave.v_last <= c.v_min_V and e_s < 0.0) or (ac.compensate_both_ways and slave.v_last >= c.v_max_V
                                                            and e_s > 0.0):
                raw = -e_s  # the slave is saturated: the master takes up its error through a lag (step 3)
            self._comp += self._comp_gain * (raw - self._comp)
        m_d = m_ff + self._comp
        v_min2, v_max2 = c.v_min_V * c.v_min_V, c.v_max_V * c.v_max_V
        res = {}
        for f, dT, dT_d, dT_ff in ((master, dT_m, m_d, m_ff), (slave, dT_s, s_d, s_d)):
            u_ff = u_fb = 0.0
            v = c.v_min_V
            fault = interlock_fault(f.est, dT, ac.max_rise_K)
            if not fault:
                e = dT_d - dT  # eq. (10)
                integral = f.integral + e * c.dt_s
                u_ff = self._feedforward(f.est, dT_ff, f.dT_d_prev)  # eqs. (8), (11)
                u_fb = c.kp * e + c.ki * integral  # eq. (9)
                vd2 = u_ff + u_fb  # eq. (12)
                if ac.anti_windup and ((vd2 > v_max2 and e > 0.0) or (vd2 < v_min2 and e < 0.0)):
                    u_fb = c.kp * e + c.ki * f.integral  # conditional integration: hold the integral
                else:
                    f.integral = integral
                v = saturate(u_ff + u_fb, c.v_min_V, c.v_max_V)  # eq. (13)
            f.fault, f.dT_d_prev, f.v_last = fault, dT_ff, v
            res[id(f)] = (v, dT_d, u_ff, u_fb)
        self.fault = a.fault or b.fault
        va, a_d, uffa, ufba = res[id(a)]
        vb, b_d, uffb, ufbb = res[id(b)]
        for key, value in zip(_LOG_KEYS, (a_d, dTa, uffa, ufba, a.est.R, self.fault, D_d, dTa - dTb,
                                          b_d, dTb, uffb, ufbb, b.est.R)):
            self._log[key].append(value)
        return va, vb

    def _feedforward(self, est: ModelEstimator, dT_d: float, dT_d_prev: float) -> float:
        """Eqs. (8) and (11) for one fibre, with its measured ``R_k``, bounded by ``u_ff_limit``."""
        th, dR, lim = self.thermal, est.dR, self.u_ff_limit
        if th.b3 + th.b5 * dR <= 1e-9:  # eq. (8) has no solution: the limit, towards the desired rise
            return lim if dT_d > thermal_step(th, dT_d_prev, dR, 0.0) else -lim
        u = feedforward_input(th, dT_d, dT_d_prev, dR, est.R, self.bridge.R2_ohm)
        return min(max(u, -lim), lim)

    def trace(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v, dtype=float) for k, v in self._log.items()}


def make_antagonistic_controller(thermal: ThermalModel, angle: AngleModel, rig: Rig,
                                 config: ControllerConfig | None = None, **kw) -> AntagonisticController:
    """An :class:`AntagonisticController` for ``rig`` (its bridge and sampling period). The default ``config`` is the
    paper's with eq. (3)'s ``tau`` = :data:`DEFAULT_TAU_S` (0.7 s sets an error floor a pair driving both ways need not
    have). Fields of :class:`AntagonisticConfig` may be given directly (``bias_K=30.0``) or as ``antagonistic=``, not
    both (:class:`ParameterError`)."""
    config = config if config is not None else ControllerConfig(dt_s=rig.sample_period_s, tau_s=DEFAULT_TAU_S)
    fields = {k: kw.pop(k) for k in list(kw) if k in AntagonisticConfig.__dataclass_fields__}
    if fields:
        if "antagonistic" in kw:
            raise ParameterError("give either antagonistic= or its fields, not both")
        kw["antagonistic"] = AntagonisticConfig(**fields)
    return AntagonisticController(thermal, angle, rig.bridge, config=config, **kw)
