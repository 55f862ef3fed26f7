"""Model-predictive control on the identified models, over the known trajectory (a receding horizon).

Every ``resolve_every`` samples the controller plans the input over the
next ``horizon_s`` seconds and holds the plan in between. The plan is the
solution of a convex quadratic programme:

* **model**: eq. (7) with ``dR`` tied to the temperature rise by the copper
  heater's coefficient (``dR ~ dR_k + alpha R_o (dT - dT_k)``), linearised
  about the present estimate, and eq. (1) by backward difference, as it was
  identified (:func:`tpf.models.simulate_angle`). With a softening spring
  (``AngleModel.softening_per_K > 0``) eq. (1) is linearised about the rise
  the previous plan predicts (one Gauss-Newton step of the nonlinear
  problem per solve); any other structure of the angle model (a quadratic
  torque, a slow second mode) the same way, through
  :class:`tpf.models.AngleDynamics`. The input enters as ``u = V_in^2`` (eq. 11 turns the
  drive across ``R2`` into it at the measured ``R``), so the model is
  affine in ``u``;
* **state**: the eq. (7) estimate of the temperature rise (the estimator of
  the proposed controller, or any :class:`~tpf.control.interface.TemperatureEstimator`)
  and the angle eq. (1) predicts from that estimate; never the encoder nor
  the true temperature;
* **cost**: squared angle error against the known trajectory
  (:mod:`tpf.control.preview`) every ``resolve_every`` samples of the plan, plus
  ``move_weight`` times the squared change of ``u`` between blocks;
* **constraints**: ``V_min^2 <= u <= V_max^2`` (eq. 13), so no command leaves
  the paper's limits; the interlock of the proposed controller (V_min while
  calibrating, on a lost or absurd reading, and at ``max_rise_K``) is kept.

The input is blocked: over the plan's first ``fine_s`` seconds one
decision holds for ``resolve_every`` samples, further ahead for
``coarse_every`` samples (move blocking), so the default 5 s horizon at
10 ms is 36 decisions (20 of 5 samples, 16 of 25) instead of 100; the
angle error is scored every ``resolve_every`` samples over the whole horizon.
Chapter 10 shows that the coarser far end leaves the study's score the same
to four decimals (1e-4 deg) and cuts the QP's size by a factor of three,
which keeps the 99th percentile of the compute per sample inside half the
sample period.

The QP is dense with bounds only; it is solved with DAQP (dense dual
active-set) through CasADi's ``conic`` interface, warm-started from the
previous plan moved on by ``resolve_every`` samples.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..arrays import rows_array
from ..errors import ParameterError
from ..models import AngleDynamics
from ..params import COPPER_TCR_PER_K, AngleModel, Bridge, ControllerConfig, ThermalModel
from ..rig.interface import Reading
from .estimate import EstimatorOptions, ModelEstimator
from .interface import FAULT_NONE, TRACE_KEYS, interlock_fault
from .preview import PreviewInverse, as_reference

__all__ = ["MPCController", "make_mpc_controller", "DEFAULT_HORIZON_S", "DEFAULT_RESOLVE_EVERY",
           "DEFAULT_MOVE_WEIGHT", "DEFAULT_FINE_S", "DEFAULT_COARSE_EVERY"]

#: Defaults chosen by the study of :mod:`tpf.analysis.predictive` on runs the sweep does not score: the
#: shortest horizon within :data:`~tpf.analysis.predictive.CHOICE_TOLERANCE` of the best score (a longer
#: plan costs compute and gains less than that), and a move weight whose curve is flat to that tolerance.
DEFAULT_HORIZON_S = 5.0
#: Move blocking (chosen with the horizon): the plan's first second in blocks of ``resolve_every``
#: samples, the rest in blocks of a quarter second.
DEFAULT_FINE_S = 1.0
DEFAULT_COARSE_EVERY = 25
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
        Samples per block over the plan's first ``fine_s`` seconds; the QP
        is solved once per such block (and its first block applied).
    fine_s, coarse_every
        Move blocking: after ``fine_s`` seconds the plan's blocks are
        ``coarse_every`` samples long.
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
                 max_rise_K: float = 115.0, fine_s: float = DEFAULT_FINE_S,
                 coarse_every: int = DEFAULT_COARSE_EVERY) -> None:
        self.config = c = config if config is not None else ControllerConfig()
        if abs(thermal.dt_s - c.dt_s) > 1e-12:
            raise ParameterError(f"thermal model is for dt = {thermal.dt_s} s, controller runs at {c.dt_s} s")
        for name, value in (("resolve_every", resolve_every), ("coarse_every", coarse_every)):
            if isinstance(value, bool) or int(value) != value or value < 1:
                raise ParameterError(f"{name} must be a positive integer, got {value}")
        if not (math.isfinite(horizon_s) and horizon_s >= 2 * resolve_every * c.dt_s):
            raise ParameterError(f"horizon_s must cover at least two blocks, got {horizon_s}")
        if not (math.isfinite(fine_s) and fine_s >= 0):
            raise ParameterError(f"fine_s must be >= 0, got {fine_s}")
        if not (math.isfinite(move_weight) and move_weight >= 0):
            raise ParameterError(f"move_weight must be >= 0, got {move_weight}")
        if not max_rise_K > 0:
            raise ParameterError(f"max_rise_K must be > 0, got {max_rise_K}")
        self.thermal, self.angle, self.bridge = thermal, angle, bridge
        self.estimator = estimator if estimator is not None else ModelEstimator(thermal, bridge, c.v_min_V, c.dt_s)
        self.L = int(resolve_every)
        self._lengths = _block_lengths(int(round(horizon_s / c.dt_s)), self.L, int(round(fine_s / c.dt_s)),
                                       int(coarse_every))
        self.M = len(self._lengths)
        n = int(self._lengths.sum())
        self._n = n
        self.horizon_s = n * c.dt_s
        self.move_weight = float(move_weight)
        self.max_rise_K = float(max_rise_K)
        self.name = "mpc"
        self._inverse = PreviewInverse(angle, c.dt_s, 0.0)
        # the angle model in discrete time (eq. 1 and whatever structure was selected), in degrees
        self._dynamics = AngleDynamics(angle, c.dt_s)
        self._rows = np.arange(self.L - 1, n, self.L)  # fine samples scored: every resolve_every-th
        self._start = np.concatenate(([0], np.cumsum(self._lengths)[:-1]))
        j = np.arange(1, n + 1)[:, None]
        self._step_from = np.clip(j - self._start[None, :], 0, n)  # samples since block m began, at sample j
        self._step_to = np.clip(j - self._start[None, :] - self._lengths[None, :], 0, n)  # ... since it ended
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
        self._theta = self._dynamics.initial_state()  # the model's angle state from the estimate [deg]
        self._plan = np.full(self.M, c.v_min_V ** 2)
        self._plan_pos = self.L  # no plan yet: solve at the first ready sample
        self._inverse.reset()
        self.estimator.start(first.v_out, self._v_last)
        self._log: list[tuple] = []
        self.solve_count = 0
        self.solve_failures = 0
        self.fault = FAULT_NONE

    def _theta_next(self, theta: tuple[float, float], dT: float) -> tuple[float, float]:
        """One sample of the angle model's state [deg] (:meth:`tpf.models.AngleDynamics.step`)."""
        return self._dynamics.step(theta, dT)

    def _predict_matrices(self, dT0: float, dR: float, R: float, u0: float, warm: np.ndarray):
        """The affine prediction ``theta[rows] = free + G u`` about the present estimate and the plan ``warm``."""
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
        n = self._n
        aj = a ** np.arange(1, n + 1)
        # eq. (7) linearised: dT_j = a^j dT0 + c0 (1 - a^j)/(1 - a) + (response to the blocks of u)
        dT_free = aj * dT0 + c0 * (1.0 - aj) / (1.0 - a)
        step = np.concatenate(([0.0], h * (1.0 - aj) / (1.0 - a)))  # rise m samples after a unit step of u
        S = step[self._step_from] - step[self._step_to]  # (n, M): rise per unit u of each block
        dT_bar = dT_free + S @ warm
        # the angle model along the planned rise, and its linearisation there
        theta_bar, G = self._dynamics.predict(self._theta, dT_bar, S)
        G = G[self._rows]
        return theta_bar[self._rows] - G @ warm, G

    def _solve(self, dT0: float, dR: float, R: float) -> None:
        c = self.config
        u_prev = self._v_last ** 2
        # the previous plan, one block of resolve_every samples later, on this plan's blocks
        fine = np.repeat(self._plan, self._lengths)
        warm = np.concatenate((fine[self.L:], np.repeat(fine[-1:], self.L)))[self._start]
        free, G = self._predict_matrices(dT0, dR, R, u_prev, warm)
        t = (self._k + self._rows + 1) * c.dt_s
        target = self.reference.angle_deg(t)
        e = free - target
        lam = self.move_weight
        H = G.T @ G + lam * self._DtD
        gvec = G.T @ e
        gvec[0] -= lam * u_prev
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
        fault = interlock_fault(est, dT_est, self.max_rise_K)
        # the model's angle at this sample, eq. (1) from the estimate: the plan starts from it
        self._theta = self._theta_next(self._theta, dT_est)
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
        self.fault = fault
        self._v_last = v
        self._k += 1
        self._log.append((dT_d, dT_est, u, 0.0, est.R, fault))
        return v, 0.0

    def trace(self) -> dict[str, np.ndarray]:
        rows = rows_array(self._log, len(TRACE_KEYS))
        return {k: rows[:, j] for j, k in enumerate(TRACE_KEYS)}


def _block_lengths(samples: int, first: int, fine: int, coarse: int) -> np.ndarray:
    """Samples per block of the plan: blocks of ``first`` over the first ``fine`` samples, then of ``coarse``.

    Move blocking: the input is planned finely where it is applied soon and
    coarsely further ahead, so a long horizon costs few decision variables.
    Every block is a whole number of ``first`` samples (a ``coarse`` that is
    not is rounded up to one), there are at least two fine blocks, and the
    last block is cut to end the horizon at ``samples`` rounded up to a whole
    ``first``.
    """
    samples = max(samples, 2 * first)
    lengths = [first] * max(2, min(-(-fine // first), -(-samples // first)))
    total = sum(lengths)
    while total < samples:
        step = min(max(coarse, first), samples - total)
        step = -(-step // first) * first
        lengths.append(step)
        total += step
    return np.asarray(lengths, dtype=int)


def make_mpc_controller(thermal: ThermalModel, angle: AngleModel, rig, config: ControllerConfig | None = None,
                        *, estimator_options: EstimatorOptions | None = None, estimator=None,
                        **kwargs) -> MPCController:
    """The MPC for ``rig`` (its bridge and sampling period), with the paper's eq. (7) estimator by default."""
    config = config if config is not None else ControllerConfig(dt_s=rig.sample_period_s)
    if estimator is None:
        estimator = ModelEstimator(thermal, rig.bridge, config.v_min_V, config.dt_s,
                                   options=estimator_options if estimator_options is not None else EstimatorOptions())
    return MPCController(thermal, angle, rig.bridge, config=config, estimator=estimator, **kwargs)
