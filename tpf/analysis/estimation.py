"""Temperature estimators replayed over records and scored against the truth (chapter 7, ``tpf reproduce``).

:func:`replay` feeds a record of readings to any
:class:`~tpf.control.estimate.TemperatureEstimator` as a controller would;
:func:`estimation_rms_K` scores eq. (7) and the two-node Kalman filter of
:mod:`tpf.control.kalman` over the paper's tracking runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats

from .. import paper
from ..control.estimate import EstimatorOptions, ModelEstimator
from ..control.kalman import KalmanDesign, design_kalman, make_estimator, make_kalman_controller
from ..errors import ParameterError
from ..loop import RunResult, tracking_run
from ..params import AngleModel, Bridge, RigParams, ThermalModel
from ..rig.virtual import VirtualRig

__all__ = [
    "EstimatorTrace",
    "replay",
    "replay_estimators",
    "readings_of_run",
    "low_drive_mask",
    "rerun_series",
    "nis_bounds",
    "pooled_rms",
    "estimation_rms_K",
]


@dataclass(frozen=True)
class EstimatorTrace:
    """One estimator replayed over a record: estimate, uncertainty and consistency per sample.

    Attributes
    ----------
    estimate_K, sigma_K
        The estimate and its standard deviation (``nan`` for eq. 7) [K].
    nis
        Normalised innovation squared per sample (``nan`` where none).
    ready
        Whether the estimator had finished calibrating ``R_o``.
    wire_K
        The filter's winding estimate, if it has one.
    history
        The filter's full :meth:`history` (empty for eq. 7).
    """

    estimate_K: np.ndarray
    sigma_K: np.ndarray
    nis: np.ndarray
    ready: np.ndarray
    wire_K: np.ndarray | None = None
    history: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def rms(self, truth_K: np.ndarray, mask: np.ndarray | None = None) -> float:
        """RMS of estimate minus ``truth_K`` where ``mask`` (default: wherever the estimator is ready)."""
        m = self.ready if mask is None else (np.asarray(mask, dtype=bool) & self.ready)
        if not m.any():
            raise ParameterError("no samples to score")
        return float(np.sqrt(np.mean((self.estimate_K[m] - truth_K[m]) ** 2)))


def replay(estimator, v_out: np.ndarray, v_e: np.ndarray) -> EstimatorTrace:
    """Feed a record of readings to an estimator as a controller would.

    ``start(v_out[0], v_e[0])``, then ``update(v_out[k], v_e[k])`` for every
    ``k`` from 0, as :class:`~tpf.control.EstimatedTemperatureController`
    does (its first command also processes the first reading). ``v_e[k]`` is
    the drive that excited reading ``k``: the command of row ``k - 1``, the
    rest drive for ``k = 0``.
    """
    v_out = np.asarray(v_out, dtype=float).tolist()
    v_e = np.asarray(v_e, dtype=float).tolist()
    if len(v_out) != len(v_e):
        raise ParameterError("v_out and v_e must have the same length")
    n = len(v_out)
    est = np.empty(n)
    sig = np.full(n, np.nan)
    nis = np.full(n, np.nan)
    ready = np.zeros(n, dtype=bool)
    estimator.start(v_out[0], v_e[0])
    update = estimator.update
    has_sigma = hasattr(estimator, "sigma")
    for k in range(n):
        est[k] = update(v_out[k], v_e[k])
        ready[k] = estimator.ready
        if has_sigma:
            sig[k] = estimator.sigma
            nis[k] = estimator.nis
    wire, h = None, {}
    if hasattr(estimator, "history"):
        h = estimator.history()
        if len(h.get("wire", ())) == n:
            wire = h["wire"]
    return EstimatorTrace(estimate_K=est, sigma_K=sig, nis=nis, ready=ready, wire_K=wire, history=h)


def replay_estimators(design: KalmanDesign, v_out: np.ndarray, v_e: np.ndarray,
                      kinds: Sequence[str] = ("model", "kf", "ekf"), dt_s: float | None = None,
                      options: EstimatorOptions | None = None, record: bool = True) -> dict[str, EstimatorTrace]:
    """Replay the same readings through several estimators.

    Kinds: ``"model"`` (eq. 7, :class:`~tpf.control.estimate.ModelEstimator`), ``"kf"``,
    ``"ekf"``, and ``"ekf-no-ref"`` (the EKF with ``reference_state=False``).
    ``record=False`` skips the filters' histories (a little faster).
    """
    dt = design.thermal.dt_s if dt_s is None else dt_s
    out = {}
    for kind in kinds:
        if kind == "model":
            est = ModelEstimator(design.thermal, design.sensor.bridge, design.v_rest_V, dt, options=options)
        elif kind == "ekf-no-ref":
            est = make_estimator(design, "ekf", dt, options=options, record=record, reference_state=False)
        else:
            est = make_estimator(design, kind, dt, options=options, record=record)
        out[kind] = replay(est, v_out, v_e)
    return out


def low_drive_mask(v_e: np.ndarray, v_min: float) -> np.ndarray:
    """Samples whose reading was excited at ``V_min`` (the cooling phases: weakest bridge signal)."""
    return np.asarray(v_e, dtype=float) <= v_min + 1e-9


def rerun_series(estimate_K: np.ndarray, sigma_K: np.ndarray, prefix: str = "temperature/kalman",
                 label: str = "Kalman") -> dict[str, tuple[np.ndarray, str, tuple[int, int, int]]]:
    """Series for :func:`tpf.record.save_rrd`'s ``extra``: the estimate and its +/- 2 sigma band."""
    est = np.asarray(estimate_K, dtype=float)
    sig = np.nan_to_num(np.asarray(sigma_K, dtype=float), nan=0.0)
    return {f"{prefix}/estimate": (est, f"{label} estimate [K]", (44, 160, 44)),
            f"{prefix}/upper": (est + 2.0 * sig, f"{label} +2 sigma [K]", (152, 223, 138)),
            f"{prefix}/lower": (est - 2.0 * sig, f"{label} -2 sigma [K]", (152, 223, 138))}


def readings_of_run(result: RunResult, bridge: Bridge, v_rest: float) -> tuple[np.ndarray, np.ndarray]:
    """The controller's readings of a closed-loop run, rebuilt: ``(v_out, v_e)``.

    ``v_e`` is the previous command (the rest drive first); ``v_out`` is the
    forward bridge of ``R_ohm`` (the resistance eq. 14 gave), which eq. (14)
    inverts exactly, so replaying the run's own estimator reproduces its
    estimate (to rounding).
    """
    v_e = np.concatenate(([v_rest], result.v_in_V[:-1]))
    R = result.R_ohm
    v_out = bridge.gain * v_e * (bridge.R2_ohm / (R + bridge.R2_ohm) - 0.5)
    return v_out, v_e


def nis_bounds(n: int, dof: int = 1, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided chi-square bounds for the mean NIS of ``n`` independent samples of ``dof`` each.

    ``n * mean(NIS)`` is chi-square with ``n dof`` degrees of freedom if the
    filter is consistent, so the mean lies in the returned interval with
    probability ``confidence``.
    """
    if n < 1:
        raise ParameterError("need at least one sample")
    a = (1.0 - confidence) / 2.0
    return float(stats.chi2.ppf(a, n * dof) / n), float(stats.chi2.ppf(1.0 - a, n * dof) / n)


def pooled_rms(results: Sequence[RunResult], mask_fn=None) -> float:
    """Estimation RMS [K] (estimate minus true fibre rise) pooled over runs' scoring windows.

    ``mask_fn(result) -> bool array`` narrows the samples (default the window).
    """
    errs = []
    for r in results:
        m = r.scored_mask(None) if mask_fn is None else mask_fn(r)
        errs.append(r.dT_est_K[m] - r.dT_true_K[m])
    e = np.concatenate(errs)
    return float(np.sqrt(np.mean(e * e)))


def estimation_rms_K(thermal: ThermalModel, angle: AngleModel, design: KalmanDesign | None = None,
                     frequencies: Sequence[float] = paper.TRAJECTORY_FREQUENCIES_HZ, seed: int = 1,
                     rig_params: RigParams | None = None, runs: dict[str, Sequence[RunResult]] | None = None,
                     **kalman_kwargs: Any) -> dict[str, float]:
    """Estimation RMS over the tracking runs, eq. (7) against the Kalman filter: ``{"model": .., "kalman": ..}``.

    Each estimator is scored in its own closed loop against the rig's true
    fibre rise, pooled over the scoring windows of the runs at
    ``frequencies``: ``"model"`` the proposed controller (eq. 7),
    ``"kalman"`` :func:`make_kalman_controller`'s. Pass ``runs={"proposed":
    [...], "kalman": [...]}`` to score runs already made (no new runs).
    """
    if runs is None:
        if design is None:
            design = design_kalman(thermal)
        runs = {"proposed": [], "kalman": []}
        for f in frequencies:
            runs["proposed"].append(tracking_run("proposed", f, thermal, angle, rig_params=rig_params, seed=seed))
            rig = VirtualRig(rig_params, seed=seed, camera=False)
            ctrl = make_kalman_controller(thermal, angle, rig, design=design, **kalman_kwargs)
            runs["kalman"].append(tracking_run(ctrl, f, rig=rig, seed=seed))
    return {"model": pooled_rms(runs["proposed"]), "kalman": pooled_rms(runs["kalman"])}
