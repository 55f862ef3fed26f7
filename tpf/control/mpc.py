"""Model-predictive control on the identified models, over the known trajectory (a receding horizon).

Every ``resolve_every`` samples the controller plans the input over the
next ``horizon_s`` seconds and holds the plan in between. The plan is the
solution of a convex quadratic programme:

* **model**: eq. (7) with ``dR`` tied to the temperature rise by the copper
  heater's coefficient (``dR ~ dR_k + alpha R_o (dT - dT_k)``), linearised
  about the present estimate, and eq. (1) discretised exactly (zero-order
  hold on ``dT``). The input enters as ``u = V_in^2`` (eq. 11 turns the
  drive across ``R2`` into it at the measured ``R``), so the model is
  affine in ``u``;
* **state**: the eq. (7) estimate of the temperature rise (the estimator of
  the proposed controller, or any :class:`~tpf.control.interface.TemperatureEstimator`)
  and the angle eq. (1) predicts from that estimate; never the encoder nor
  the true temperature;
* **cost**: squared angle error against the known trajectory
  (:mod:`tpf.control.preview`) at the end of every block of the plan, plus
  ``move_weight`` times the squared change of ``u`` between blocks;
* **constraints**: ``V_min^2 <= u <= V_max^2`` (eq. 13), so no command leaves
  the paper's limits; the interlock of the proposed controller (V_min while
  calibrating, on a lost or absurd reading, and at ``max_rise_K``) is kept.

The input is blocked (``resolve_every`` samples per decision), so a
``horizon_s`` of 3 s at 10 ms and 5 samples per block is 60 decisions. The
QP is dense with bounds only; it is solved with DAQP (dense dual active-set) through CasADi's
``conic`` interface, warm-started from the previous plan shifted by one
block.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
from scipy import signal

from ..arrays import rows_array
from ..errors import ParameterError
from ..params import COPPER_TCR_PER_K, AngleModel, Bridge, ControllerConfig, ThermalModel
from ..rig.interface import Reading
from .estimate import EstimatorOptions, ModelEstimator
from .interface import FAULT_CALIBRATING, FAULT_NONE, FAULT_OVERTEMPERATURE, FAULT_READING, TRACE_KEYS
from .preview import PreviewInverse, as_reference

__all__ = ["MPCController", "make_mpc_controller", "DEFAULT_HORIZON_S", "DEFAULT_RESOLVE_EVERY",
           "DEFAULT_MOVE_WEIGHT"]

#: Defaults chosen by the study of :mod:`tpf.analysis.predictive` on runs the sweep does not score.
DEFAULT_HORIZON_S = 3.0
DEFAULT_RESOLVE_EVERY = 5
DEFAULT_MOVE_WEIGHT = 1e-3


class MPCController:
    """Receding-horizon control of the angle through eqs. (7) and (1), bounded input ``u = V_in^2``.

    Parameters
    ----------
    thermal, angle
        Identified eq. (7) and eq. (1).
    bridge
        The sensing module's resistors (eqs. 11, 14).
    config
        ``dt``, ``V_min``, ``V_max`` (the PI gains and ``tau`` are unused).
    estimator
        Temperature estimator (default the paper's eq. (7) estimator).
    horizon_s
        Length of the plan [s].
    resolve_every
        Samples per block of the plan; the QP is solved once per block.
    move_weight
        Weight of the squared change of ``u`` [V^4] between blocks, against
        the squared angle error [deg^2].
    max_rise_K
        Interlock, as in the proposed controller.
    """

    #: Whether one sample's compute fits the 10 ms sample with room (measured by ``bench``: p99 < 5 ms).
    real_time = True
    #: The QP solver (a CasADi conic plugin): DAQP, a dual active-set solver for dense QPs.
    SOLVER = "daqp"

    def __init__(self, thermal: ThermalModel, angle: AngleModel, bridge: Bridge,
                 config: ControllerConfig | None = None, estimator=None, horizon_s: float = DEFAULT_HORIZON_S,
                 resolve_every: int = DEFAULT_RESOLVE_EVERY, move_weight: float = DEFAULT_MOVE_WEIGHT,
                 max_rise_K: float = 115.0) -> None:
        self.config = c = config if config is not None else ControllerConfig()
        if abs(thermal.dt_s - c.dt_s) > 1e-12:
            raise ParameterError(f"thermal model is for dt = {thermal.dt_s} s, controller runs at {c.dt_s} s")
        if int(resolve_every) != resolve_every or resolve_every < 1:
            raise ParameterError(f"resolve_every must be a positive integer, got {resolve_every}")
        if not (math.isfinite(horizon_s) and horizon_s >= 2 * resolve_every * c.dt_s):
            raise ParameterError(f"horizon_s must cover at least two blocks, got {horizon_s}")
        if not (math.isfinite(move_weight) and move_weight >= 0):
            raise ParameterError(f"move_weight must be >= 0, got {move_weight}")
        if not max_rise_K > 0:
            raise ParameterError(f"max_rise_K must be > 0, got {max_rise_K}")
        self.thermal, self.angle, self.bridge = thermal, angle, bridge
        self.estimator = estimator if estimator is not None else ModelEstimator(thermal, bridge, c.v_min_V, c.dt_s)
        self.L = int(resolve_every)
        self.M = int(round(horizon_s / (self.L * c.dt_s)))
        self.horizon_s = self.M * self.L * c.dt_s
        self.move_weight = float(move_weight)
        self.max_rise_K = float(max_rise_K)
        self.name = "mpc"
        self._inverse = PreviewInverse(angle, c.dt_s, 0.0)
        self._p = math.exp(-angle.k_s * c.dt_s / angle.b)  # eq. (1), exact ZOH on dT
        self._g = math.degrees(angle.c / angle.k_s)  # deg/K
        n = self.M * self.L
        self._n = n
        self._rows = np.arange(1, self.M + 1) * self.L - 1  # fine samples scored: each block's last
        self._start = np.arange(self.M) * self.L
        D = np.eye(self.M) - np.eye(self.M, k=-1)
        self._DtD = D.T @ D
        self._solver = ca.conic("mpc", self.SOLVER, {"h": ca.Sparsity.dense(self.M, self.M),
                                                    "a": ca.Sparsity(0, self.M)},
                                {"error_on_fail": False})
        self.fault = FAULT_NONE

    def set_reference(self, reference, dt_s: float | None = None) -> None:
        """The run's trajectory, known in advance (see :mod:`tpf.control.preview`)."""
        self.reference = as_reference(reference, dt_s if dt_s is not None else self.config.dt_s)
        self._inverse.set_reference(self.reference)

    def reset(self, first: Reading) -> None:
        if getattr(self, "reference", None) is None:
            raise ParameterError("the MPC needs the trajectory in advance: call set_reference (tpf.loop.run does)")
        c = self.config
        self._v_last = c.v_min_V
        self._k = 0
        self._theta = 0.0  # eq. (1)'s angle from the estimate [deg]
        self._plan = np.full(self.M, c.v_min_V ** 2)
        self._plan_pos = self.L  # no plan yet: solve at the first ready sample
        self._inverse.reset()
        self.estimator.start(first.v_out, self._v_last)
        self._log: list[tuple] = []
        self.solve_count = 0
        self.solve_failures = 0
        self.fault = FAULT_NONE

    def _predict_matrices(self, dT0: float, dR: float, R: float, u0: float):
        """The affine prediction ``theta[rows] = free + G u`` about the present estimate."""
        th = self.thermal
        r2 = self.bridge.R2_ohm
        s2 = ((R + r2) / r2) ** 2
        r_o = R - dR  # the estimator's reference resistance (R and dR are in its protocol)
        kappa = COPPER_TCR_PER_K * r_o if math.isfinite(r_o) and r_o > 0 else 0.0
        dv0 = u0 / s2
        a = th.b1 + kappa * (th.b2 + 2.0 * th.b4 * dR + th.b5 * dv0)
        a = min(max(a, 0.0), 0.99999)
        h = (th.b3 + th.b5 * dR) / s2  # per unit u = V_in^2
        f0 = th.b1 * dT0 + th.b2 * dR + th.b4 * dR * dR + (th.b3 + th.b5 * dR) * dv0
        c0 = f0 - a * dT0 - h * u0
        n, p, g = self._n, self._p, self._g
        j = np.arange(1, n + 1)
        # free response (u = 0): dT_j = a^j dT0 + c0 (1 - a^j)/(1 - a); theta follows eq. (1)
        aj = a ** j
        dT_free = aj * dT0 + c0 * (1.0 - aj) / (1.0 - a)
        # theta_j = p theta_{j-1} + (1 - p) g dT_j
        from_theta = p ** j * self._theta
        th_free = from_theta + _lfilter1(p, (1.0 - p) * g * dT_free)
        # unit step of u from fine sample 0: response of theta
        step_dT = h * (1.0 - aj) / (1.0 - a)
        step_th = _lfilter1(p, (1.0 - p) * g * step_dT)
        S = np.concatenate(([0.0], step_th))  # S[m] = response m samples after the step starts
        rows = self._rows
        i = rows[:, None] + 1  # samples elapsed at the scored row
        start = self._start[None, :]
        a_idx = np.clip(i - start, 0, n)
        b_idx = np.clip(i - start - self.L, 0, n)
        G = S[a_idx] - S[b_idx]
        return th_free[rows], G

    def _solve(self, dT0: float, dR: float, R: float) -> None:
        c = self.config
        u_prev = self._v_last ** 2
        free, G = self._predict_matrices(dT0, dR, R, u_prev)
        t = (self._k + self._rows + 1) * c.dt_s
        target = self.reference.angle_deg(t)
        e = free - target
        lam = self.move_weight
        H = G.T @ G + lam * self._DtD
        gvec = G.T @ e
        gvec[0] -= lam * u_prev
        warm = np.concatenate((self._plan[1:], self._plan[-1:]))
        sol = self._solver(h=H, g=gvec, lbx=c.v_min_V ** 2, ubx=c.v_max_V ** 2, x0=warm)
        self.solve_count += 1
        u = np.asarray(sol["x"]).ravel()
        if not np.all(np.isfinite(u)):
            self.solve_failures += 1
            u = warm
        self._plan = np.clip(u, c.v_min_V ** 2, c.v_max_V ** 2)
        self._plan_pos = 0

    def command(self, reading: Reading, theta_d_deg: float) -> tuple[float, float]:  # noqa: ARG002
        c = self.config
        est = self.estimator
        dT_est = est.update(reading.v_out, self._v_last)
        dT_d = self._inverse.step(0.0)
        if not est.ready:
            fault = FAULT_CALIBRATING
        elif not est.valid:
            fault = FAULT_READING
        elif dT_est >= self.max_rise_K:
            fault = FAULT_OVERTEMPERATURE
        else:
            fault = FAULT_NONE
        u = 0.0
        if fault:
            v = c.v_min_V
            self._plan_pos = self.L  # re-plan at the next good sample
        else:
            if self._plan_pos >= self.L:
                self._solve(dT_est, est.dR, est.R)
            u = float(self._plan[0])
            self._plan_pos += 1
            v = min(max(math.sqrt(u), c.v_min_V), c.v_max_V)  # eq. (13)
        # the model's angle from the estimate, eq. (1) (the next solve starts from it)
        self._theta = self._p * self._theta + (1.0 - self._p) * self._g * dT_est
        self.fault = fault
        self._v_last = v
        self._k += 1
        self._log.append((dT_d, dT_est, u, 0.0, est.R, fault))
        return v, 0.0

    def trace(self) -> dict[str, np.ndarray]:
        rows = rows_array(self._log, len(TRACE_KEYS))
        return {k: rows[:, j] for j, k in enumerate(TRACE_KEYS)}


def _lfilter1(p: float, x: np.ndarray) -> np.ndarray:
    """``y_j = p y_{j-1} + x_j`` from ``y_{-1} = 0`` (the first-order recursion of eq. 1)."""
    return signal.lfilter([1.0], [1.0, -p], x)


def make_mpc_controller(thermal: ThermalModel, angle: AngleModel, rig, config: ControllerConfig | None = None,
                        *, estimator_options: EstimatorOptions | None = None, estimator=None,
                        **kwargs) -> MPCController:
    """The MPC for ``rig`` (its bridge and sampling period), with the paper's eq. (7) estimator by default."""
    config = config if config is not None else ControllerConfig(dt_s=rig.sample_period_s)
    if estimator is None:
        estimator = ModelEstimator(thermal, rig.bridge, config.v_min_V, config.dt_s,
                                   options=estimator_options if estimator_options is not None else EstimatorOptions())
    return MPCController(thermal, angle, rig.bridge, config=config, estimator=estimator, **kwargs)
