"""Model-predictive control over the known trajectory: every ``resolve_every`` samples a convex QP (DAQP via CasADi)
plans ``u = V_in^2`` over ``horizon_s`` on eq. (7) and the linearised angle model; eq. (13)'s bounds, interlock kept."""

from __future__ import annotations

import math

import numpy as np

from ..arrays import rows_array
from ..errors import ParameterError
from ..models import AngleDynamics, saturate, thermal_step
from ..params import COPPER_TCR_PER_K, AngleModel, Bridge, ControllerConfig, ThermalModel
from ..rig.interface import Reading
from .estimate import EstimatorOptions, ModelEstimator
from .interface import FAULT_NONE, TRACE_KEYS, interlock_fault
from .preview import PreviewInverse, as_reference

__all__ = ["MPCController", "make_mpc_controller", "DEFAULT_HORIZON_S", "DEFAULT_RESOLVE_EVERY",
           "DEFAULT_MOVE_WEIGHT", "DEFAULT_FINE_S", "DEFAULT_COARSE_EVERY"]

#: Defaults chosen by the book's predictive study (move blocking: the first second in blocks of
#: ``resolve_every`` samples, the rest in quarter seconds).
DEFAULT_HORIZON_S = 5.0
DEFAULT_FINE_S = 1.0
DEFAULT_COARSE_EVERY = 25
DEFAULT_RESOLVE_EVERY = 5
DEFAULT_MOVE_WEIGHT = 1e-3


class MPCController:
    """Receding-horizon control of the angle through eqs. (7) and (1), bounded input ``u = V_in^2``. ``config``: ``dt``,
    ``V_min``, ``V_max``; ``horizon_s``: the plan [s]; ``resolve_every`` samples per block (one QP each) over the first
    ``fine_s`` [s], then ``coarse_every``; ``move_weight``: of the squared change of ``u`` [V^4] against the angle error
    [deg^2]. ParameterError: another ``dt``, or a value out of range."""

    real_time = True  #: one sample's compute fits in half the sample (p99, measured by the bench)
    SOLVER = "daqp"  #: the CasADi conic plugin: DAQP, dual active-set for dense QPs

    def __init__(self, thermal: ThermalModel, angle: AngleModel, bridge: Bridge, config: ControllerConfig | None = None,
                 estimator=None, horizon_s: float = DEFAULT_HORIZON_S, resolve_every: int = DEFAULT_RESOLVE_EVERY,
                 move_weight: float = DEFAULT_MOVE_WEIGHT, max_rise_K: float = 115.0, fine_s: float = DEFAULT_FINE_S,
                 coarse_every: int = DEFAULT_COARSE_EVERY) -> None:
        self.config = c = config if config is not None else ControllerConfig()
        if abs(thermal.dt_s - c.dt_s) > 1e-12:
            raise ParameterError(f"thermal model is for dt = {thermal.dt_s} s, controller runs at {c.dt_s} s")
        for name, value in (("resolve_every", resolve_every), ("coarse_every", coarse_every)):
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ParameterError(f"{name} must be a positive integer, got {value}")
        for name, value, low in (("horizon_s (two blocks)", horizon_s, 2 * resolve_every * c.dt_s),
                                 ("fine_s", fine_s, 0.0), ("move_weight", move_weight, 0.0)):
            if not (math.isfinite(value) and value >= low):
                raise ParameterError(f"{name} must be finite and >= {low:g}, got {value}")
        if not max_rise_K > 0:
            raise ParameterError(f"max_rise_K must be > 0, got {max_rise_K}")
        self.thermal, self.angle, self.bridge = thermal, angle, bridge
        self.estimator = estimator if estimator is not None else ModelEstimator(thermal, bridge, c.v_min_V, c.dt_s)
        self.L = int(resolve_every)
        self._lengths = _block_lengths(int(round(horizon_s / c.dt_s)), self.L, int(round(fine_s / c.dt_s)),
                                       int(coarse_every))
        self.M = len(self._lengths)
        self._n = n = int(self._lengths.sum())
        self.horizon_s = n * c.dt_s
        self.move_weight, self.max_rise_K, self.name = float(move_weight), float(max_rise_K), "mpc"
        self._inverse = PreviewInverse(angle, c.dt_s, 0.0)
        self._dynamics = AngleDynamics(angle, c.dt_s)  # eq. (1) and any selected structure, in degrees
        self._rows = np.arange(self.L - 1, n, self.L)  # fine samples scored: every resolve_every-th
        self._start, j = np.concatenate(([0], np.cumsum(self._lengths)[:-1])), np.arange(1, n + 1)[:, None]
        self._step_from = np.clip(j - self._start[None, :], 0, n)  # samples since block m began, at sample j
        self._step_to = np.clip(j - self._start[None, :] - self._lengths[None, :], 0, n)  # ... since it ended
        D = np.eye(self.M) - np.eye(self.M, k=-1)
        self._DtD = D.T @ D
        import casadi as ca  # on first use: importing the module stays light
        self._solver = ca.conic("mpc", self.SOLVER, {"h": ca.Sparsity.dense(self.M, self.M),
                                                    "a": ca.Sparsity(0, self.M)}, {"error_on_fail": False})
        self.fault = FAULT_NONE

    def set_reference(self, reference, dt_s: float | None = None) -> None:
        """The run's trajectory, known in advance (see :mod:`tpf.control.preview`)."""
        self.reference = as_reference(reference, dt_s if dt_s is not None else self.config.dt_s)
        self._inverse.set_reference(self.reference)

    def reset(self, first: Reading) -> None:
        if getattr(self, "reference", None) is None:
            raise ParameterError("the MPC needs the trajectory in advance: call set_reference (tpf.loop.run does)")
        c = self.config
        self._v_last, self._k = c.v_min_V, 0
        self._theta = self._dynamics.initial_state()  # the model's angle state from the estimate [deg]
        self._plan = np.full(self.M, c.v_min_V ** 2)
        self._plan_pos = self.L  # no plan yet: solve at the first ready sample
        self._inverse.reset()
        self.estimator.start(first.v_out, self._v_last)
        self._log: list[tuple] = []
        self.solve_count = self.solve_failures = 0
        self.fault = FAULT_NONE

    def _predict_matrices(self, dT0: float, dR: float, R: float, u0: float, warm: np.ndarray):
        """The affine prediction ``theta[rows] = free + G u`` about the present estimate and the plan ``warm``."""
        th, r2 = self.thermal, self.bridge.R2_ohm
        s2 = ((R + r2) / r2) ** 2
        r_o = R - dR  # the estimator's reference resistance (R and dR are in its protocol)
        kappa, dv0 = COPPER_TCR_PER_K * r_o if math.isfinite(r_o) and r_o > 0 else 0.0, u0 / s2
        a = min(max(th.b1 + kappa * (th.b2 + 2.0 * th.b4 * dR + th.b5 * dv0), 0.0), 0.99999)  # d eq. (7)/d dT
        h = (th.b3 + th.b5 * dR) / s2  # per unit u = V_in^2
        f0 = thermal_step(th, dT0, dR, dv0)  # eq. (7) at the present point
        c0, aj = f0 - a * dT0 - h * u0, a ** np.arange(1, self._n + 1)
        # eq. (7) linearised: dT_j = a^j dT0 + c0 (1 - a^j)/(1 - a) + (response to the blocks of u)
        dT_free = aj * dT0 + c0 * (1.0 - aj) / (1.0 - a)
        step = np.concatenate(([0.0], h * (1.0 - aj) / (1.0 - a)))  # rise m samples after a unit step of u
        S = step[self._step_from] - step[self._step_to]  # (n, M): rise per unit u of each block
        theta_bar, G = self._dynamics.predict(self._theta, dT_free + S @ warm, S)
        G = G[self._rows]
        return theta_bar[self._rows] - G @ warm, G

    def _solve(self, dT0: float, dR: float, R: float) -> None:
        c, u_prev = self.config, self._v_last ** 2
        fine = np.repeat(self._plan, self._lengths)
        warm = np.concatenate((fine[self.L:], np.repeat(fine[-1:], self.L)))[self._start]  # last plan, moved on
        free, G = self._predict_matrices(dT0, dR, R, u_prev, warm)
        e = free - self.reference.angle_deg((self._k + self._rows + 1) * c.dt_s)
        lam = self.move_weight
        H, gvec = G.T @ G + lam * self._DtD, G.T @ e
        gvec[0] -= lam * u_prev
        sol = self._solver(h=H, g=gvec, lbx=c.v_min_V ** 2, ubx=c.v_max_V ** 2, x0=warm)
        self.solve_count += 1
        u = np.asarray(sol["x"]).ravel()
        if not np.all(np.isfinite(u)):
            self.solve_failures += 1
            u = warm
        self._plan, self._plan_pos = np.clip(u, c.v_min_V ** 2, c.v_max_V ** 2), 0

    def command(self, reading: Reading, theta_d_deg: float) -> tuple[float, float]:  # noqa: ARG002
        c, est = self.config, self.estimator
        dT_est = est.update(reading.v_out, self._v_last)
        dT_d = self._inverse.step(0.0)
        fault = interlock_fault(est, dT_est, self.max_rise_K)
        # the model's angle at this sample, eq. (1) from the estimate: the plan starts from it
        self._theta = self._dynamics.step(self._theta, dT_est)
        u = 0.0
        if fault:
            v = c.v_min_V
            self._plan_pos = self.L  # re-plan at the next good sample
        else:
            if self._plan_pos >= self.L:
                self._solve(dT_est, est.dR, est.R)
            u = float(self._plan[0])
            self._plan_pos += 1
            v = saturate(u, c.v_min_V, c.v_max_V)  # eq. (13)
        self.fault, self._v_last = fault, v
        self._k += 1
        self._log.append((dT_d, dT_est, u, 0.0, est.R, fault))
        return v, 0.0

    def trace(self) -> dict[str, np.ndarray]:
        rows = rows_array(self._log, len(TRACE_KEYS))
        return {k: rows[:, j] for j, k in enumerate(TRACE_KEYS)}


def _block_lengths(samples: int, first: int, fine: int, coarse: int) -> np.ndarray:
    """Samples per block (move blocking): ``first`` over the first ``fine`` samples, then ``coarse``, each
    a whole number of ``first``; at least two blocks, the last cut to end at ``samples`` (rounded up)."""
    samples = max(samples, 2 * first)
    lengths = [first] * max(2, min(-(-fine // first), -(-samples // first)))
    total = sum(lengths)
    while total < samples:
        step = -(-min(max(coarse, first), samples - total) // first) * first
        lengths.append(step)
        total += step
    return np.asarray(lengths, dtype=int)


def make_mpc_controller(thermal: ThermalModel, angle: AngleModel, rig, config: ControllerConfig | None = None, *,
                        estimator_options: EstimatorOptions | None = None, estimator=None, **kwargs) -> MPCController:
    """The MPC for ``rig`` (its bridge and sampling period), with the paper's eq. (7) estimator by default."""
    config = config if config is not None else ControllerConfig(dt_s=rig.sample_period_s)
    if estimator is None:
        estimator = ModelEstimator(thermal, rig.bridge, config.v_min_V, config.dt_s, options=estimator_options)
    return MPCController(thermal, angle, rig.bridge, config=config, estimator=estimator, **kwargs)
