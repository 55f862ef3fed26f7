"""Temperature estimators replayed over records and scored against the truth (chapter 7, ``tpf reproduce``).

:func:`replay` feeds a record of readings to any
:class:`~tpf.control.estimate.TemperatureEstimator` as a controller would;
:func:`estimation_rms_K` scores eq. (7) and the two-node Kalman filter of
:mod:`tpf.control` over the paper's tracking runs; :class:`OneNodeKalmanEstimator` is eq. (7) corrected
by the bridge (a design from :func:`one_node_design`). :func:`coverage_across_seeds` scores the two-node
filter's band over sixty closed-loop runs; the chapter loads that study from
``book/data/stored/kalman-coverage-seeds.json`` (:func:`coverage_study`, remade by
``python -m tpfbook stored kalman-coverage-seeds --force``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from tpf import (AngleModel, Bridge, EstimatorOptions, IdentificationResult, ModelEstimator, ParameterError,
                 RigParams, RunResult, ThermalModel, VirtualRig, paper, tracking_run)
from tpf.control import (FIBRE_NOISE_FACTOR, EstimatorTrace, KalmanDesign, KalmanEstimatorBase, make_estimator,
                         make_kalman_controller, replay)
from tpf.errors import DataError, ProvenanceError
from tpf.identify import PreparedTrial
from tpf.models import r2_voltage, simulate_angle, simulate_thermal

from . import designs, stored

__all__ = [
    "OneNodeDesign",
    "OneNodeKalmanEstimator",
    "one_node_design",
    "one_node_process_noise",
    "replay_estimators",
    "readings_of_run",
    "low_drive_mask",
    "rerun_series",
    "nis_bounds",
    "pooled_rms",
    "two_sigma_coverage",
    "estimation_rms_K",
    "COVERAGE_SEEDS",
    "COVERAGE_FREQUENCIES_HZ",
    "TUNING_SEEDS",
    "TUNING_FREQUENCIES_HZ",
    "coverage_across_seeds",
    "FIBRE_VOLTAGES",
    "MEDIAN_ABS_NORMAL",
    "fibre_median_z",
    "design_difference",
    "KALMAN_COVERAGE",
    "SeedCoverage",
    "coverage_designs",
    "compute_coverage_study",
    "save_coverage_study",
    "coverage_study",
]

#: Seeds and frequencies on which the Kalman design's rules were chosen (never scored).
TUNING_SEEDS = tuple(range(101, 111))
TUNING_FREQUENCIES_HZ = (0.04, 0.08)
#: Seeds and frequencies on which its consistency is scored (none of them was used to choose anything).
COVERAGE_SEEDS = tuple(range(2, 12))
COVERAGE_FREQUENCIES_HZ = (0.03, 0.06, 0.1)
#: The identification trials whose encoder sizes the fibre's process noise (:func:`tpf.control.fibre_process_noise`).
FIBRE_VOLTAGES = (4.0, 3.6, 3.0, 2.4, 1.8)
#: The median of ``|N(0, 1)|``, the value :func:`tpf.control.fibre_process_noise` gives :func:`fibre_median_z`.
MEDIAN_ABS_NORMAL = float(stats.norm.ppf(0.75))


def one_node_process_noise(thermal: ThermalModel, trials: list[PreparedTrial]) -> float:
    """Variance ``q`` [K^2 per step] of white noise on eq. (7)'s state, ``gamma(1) (1 - b1^2) / b1``."""
    num = den = 0.0
    for p in trials:
        e = simulate_thermal(thermal, p.dR, p.dV2) - p.dT
        num += float(np.sum(e[1:] * e[:-1]))
        den += len(e) - 1
    g1 = num / den
    if not g1 > 0:
        raise DataError(f"eq. (7)'s residuals have lag-one autocovariance {g1:.3g} K^2")
    return g1 * (1.0 - thermal.b1 ** 2) / thermal.b1


@dataclass(frozen=True)
class OneNodeDesign(KalmanDesign):
    """A :class:`~tpf.control.kalman.KalmanDesign` with eq. (7)'s process noise ``q_one_node_K2`` [K^2 per step]."""

    q_one_node_K2: float = float("nan")


def one_node_design(design: KalmanDesign, trials: list[PreparedTrial]) -> OneNodeDesign:
    """``design`` with :func:`one_node_process_noise` of eq. (7) on ``trials`` (e.g. ``ident.trials``)."""
    values = {f.name: getattr(design, f.name) for f in fields(KalmanDesign)}
    return OneNodeDesign(**values, q_one_node_K2=one_node_process_noise(design.thermal, trials))


class OneNodeKalmanEstimator(KalmanEstimatorBase):
    """Eq. (7) corrected by the bridge, ``z_k = R_o alpha' dT_k + v_k``: a linear Kalman filter on one state."""

    name = "kalman-1node"

    def _init_filter(self) -> None:
        from filterpy.kalman import KalmanFilter

        d = self.design
        th = d.thermal
        kf = KalmanFilter(dim_x=1, dim_z=1, dim_u=4)
        kf.F = np.array([[th.b1]])
        kf.B = np.array([[th.b2, th.b3, th.b4, th.b5]])
        k = d.sensor.ohm_per_K(self._meas.R_o)
        kf.H = np.array([[k]])
        kf.Q = np.array([[d.q_one_node_K2]])
        kf.P = np.array([[self._reference_variance_K2(k)]])
        kf.x = np.zeros((1, 1))
        kf.inv = np.reciprocal  # filterpy's hook for the inverse of S; S is 1x1 here
        self._kf = kf
        self._u = np.zeros((4, 1))
        self._z = np.zeros((1, 1))
        self._v_o2 = r2_voltage(d.v_rest_V, self._conv.R_o, self._r2) ** 2
        self._initialised = True

    def _step(self, v_e: float, dR_meas: float | None, r_var: float) -> None:
        kf = self._kf
        c = self._conv
        dR = c.dR  # eq. (7)'s input, as identified
        v = r2_voltage(v_e, c.R, self._r2) if c.R > 0 else 0.0
        dV2 = v * v - self._v_o2
        u = self._u
        u[0, 0], u[1, 0], u[2, 0], u[3, 0] = dR, dV2, dR * dR, dR * dV2
        kf.predict(u=u)
        nis = innov = float("nan")
        if dR_meas is not None:
            kf.R[0, 0] = r_var
            self._z[0, 0] = dR_meas
            kf.update(self._z)
            innov = float(kf.y[0, 0])
            nis = innov * innov * float(kf.SI[0, 0])
        x, p = float(kf.x[0, 0]), float(kf.P[0, 0])
        sig = math.sqrt(p) if p > 0 else 0.0
        self.estimate, self.sigma, self.nis = x, sig, nis
        if self.record:
            self._log(x, sig, x, sig, nis, innov)


def replay_estimators(design: KalmanDesign, v_out: np.ndarray, v_e: np.ndarray,
                      kinds: Sequence[str] = ("model", "kf", "ekf"), dt_s: float | None = None,
                      options: EstimatorOptions | None = None, record: bool = True) -> dict[str, EstimatorTrace]:
    """Replay the same readings through several estimators.

    Kinds: ``"model"`` (eq. 7, :class:`~tpf.control.estimate.ModelEstimator`), ``"kf"`` (an
    :class:`OneNodeDesign` needed),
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
        elif kind == "kf":
            est = OneNodeKalmanEstimator(design, dt, options=options, record=record)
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


def two_sigma_coverage(design: KalmanDesign, results: Sequence[RunResult], bridge: Bridge,
                       v_rest: float) -> dict[str, float]:
    """How honest the two-node filter's band is over closed-loop runs.

    Replays each run's readings through a fresh :class:`TwoNodeEKF` (the
    same filter, fed the same readings, gives the run's own estimate) and
    pools the scoring windows. Returns ``"coverage"``, the share of samples
    whose true fibre rise lies within ``estimate +/- 2 sigma`` (0.95 for a
    consistent Gaussian filter); ``"nees"``, the mean normalised estimation
    error squared ``(e/sigma)^2`` (1 when consistent, only a simulation can
    compute it); ``"nis"``, the mean normalised innovation squared (1 when
    consistent, computable on a real rig); ``"median_sigma_K"``, ``"rms_K"``
    and ``"mean_error_K"`` (estimate minus truth: a consistent filter's is near 0).
    """
    err, sig, nis = [], [], []
    for r in results:
        v_out, v_e = readings_of_run(r, bridge, v_rest)
        tr = replay(make_estimator(design, "ekf", r.time_s[1] - r.time_s[0], record=False), v_out, v_e)
        w = r.scored_mask()
        err.append(tr.estimate_K[w] - r.dT_true_K[w])
        sig.append(tr.sigma_K[w])
        nis.append(tr.nis[w])
    e, s, n = np.concatenate(err), np.concatenate(sig), np.concatenate(nis)
    return {"coverage": float(np.mean(np.abs(e) <= 2.0 * s)), "nees": float(np.mean((e / s) ** 2)),
            "mean_error_K": float(np.mean(e)),
            "nis": float(np.nanmean(n)), "median_sigma_K": float(np.median(s)), "rms_K": float(np.sqrt(np.mean(e * e)))}


def estimation_rms_K(thermal: ThermalModel, angle: AngleModel, design: KalmanDesign | None = None,
                     frequencies: Sequence[float] = paper.TRAJECTORY_FREQUENCIES_HZ, seed: int = 1,
                     rig_params: RigParams | None = None, runs: dict[str, Sequence[RunResult]] | None = None,
                     **kalman_kwargs: Any) -> dict[str, float]:
    """Estimation RMS over the tracking runs, eq. (7) against the Kalman filter: ``{"model": .., "kalman": ..}``.

    Each estimator is scored in its own closed loop against the rig's true
    fibre rise, pooled over the scoring windows of the runs at
    ``frequencies``: ``"model"`` the proposed controller (eq. 7),
    ``"kalman"`` :func:`make_kalman_controller`'s with ``design``. Pass
    ``runs={"proposed": [...], "kalman": [...]}`` to score runs already made
    (no new runs, no design needed).
    """
    if runs is None:
        if design is None:
            raise ProvenanceError("estimation_rms_K needs design= (the KalmanDesign of the identification, "
                                  "tpf.control.design_kalman(ident)) or runs=")
        runs = {"proposed": [], "kalman": []}
        for f in frequencies:
            runs["proposed"].append(tracking_run("proposed", f, thermal, angle, rig_params=rig_params, seed=seed))
            rig = VirtualRig(rig_params, seed=seed, camera=False)
            ctrl = make_kalman_controller(thermal, angle, rig, design=design, **kalman_kwargs)
            runs["kalman"].append(tracking_run(ctrl, f, rig=rig, seed=seed))
    return {"model": pooled_rms(runs["proposed"]), "kalman": pooled_rms(runs["kalman"])}


def fibre_median_z(design: KalmanDesign, ident: IdentificationResult,
                   voltages: Sequence[float] = FIBRE_VOLTAGES) -> float:
    """The median of ``|e_k| / sigma_k`` that :func:`tpf.control.fibre_process_noise` brings to 0.674 (that of
    ``|N(0, 1)|``): the two-node filter replayed over ``ident``'s trials at ``voltages``, ``e_k`` the encoder's
    angle minus eq. (1) refitted on the fibre (``design.angle_fibre``) applied to the estimate, in kelvin."""
    data = ident.require_data("the fibre's process noise")
    by_name = {p.name: p for p in ident.trials}
    gain, dt = design.angle_fibre.gain_rad_per_K, design.thermal.dt_s
    z = []
    for t in (t for t in data.trials if t.v_ref in voltages and t.name in by_name):
        tr = replay(make_estimator(design, "ekf", dt, record=False), t.v_out_V, t.excitation(design.v_rest_V))
        e = (by_name[t.name].theta - simulate_angle(design.angle_fibre, tr.estimate_K, dt)) / gain
        ok = tr.ready & (tr.sigma_K > 0)
        z.append(np.abs(e[ok]) / tr.sigma_K[ok])
    if not z:
        raise DataError(f"{data.directory}: no trial at {list(voltages)} V")
    return float(np.median(np.concatenate(z)))


def design_difference(a: KalmanDesign, b: KalmanDesign) -> float:
    """The largest relative difference between the numbers of two designs (0 if they are equal);
    ParameterError if they do not have the same fields."""
    def numbers(d: Any) -> list[float]:
        out: list[float] = []
        for v in d.values():
            if isinstance(v, dict):
                out += numbers(v)
            elif isinstance(v, (int, float)) and not isinstance(v, bool):
                out.append(float(v))
        return out

    x, y = np.array(numbers(asdict(a))), np.array(numbers(asdict(b)))
    if x.shape != y.shape:
        raise ParameterError("the two designs do not have the same fields")
    same = (x == y) | (np.isnan(x) & np.isnan(y))
    scale = np.maximum(np.abs(x), np.abs(y))
    rel = np.where(same, 0.0, np.abs(x - y) / np.where(scale > 0, scale, 1.0))
    return float(np.max(rel, initial=0.0))


def coverage_across_seeds(design: KalmanDesign, thermal: ThermalModel, angle: AngleModel,
                          frequencies: Sequence[float] = COVERAGE_FREQUENCIES_HZ,
                          seeds: Sequence[int] = COVERAGE_SEEDS, rig_params: RigParams | None = None,
                          runs: dict[tuple[float, int], RunResult] | None = None) -> dict[str, Any]:
    """The two-node filter's 2-sigma coverage (:func:`two_sigma_coverage`) on one tracking run per seed and frequency.

    Each run is the Kalman controller (:func:`make_kalman_controller` with
    ``design``) on a fresh virtual rig with that noise seed. Returns
    ``{"mean": ..., "min": ..., "n": ..., "per_frequency": {f: {"mean", "min",
    "n"}}, "coverage": {f: [per seed]}, "rms_deg": {f: [per seed]},
    "mean_error_K": {f: [per seed]}}`` (the tracking RMS and the estimate's
    mean error of each run);
    ``runs`` (``{(f, seed): RunResult}``) reuses Kalman runs already made.
    """
    if not seeds or not frequencies:
        raise ParameterError("need at least one seed and one frequency")
    params = rig_params if rig_params is not None else RigParams()
    cov: dict[float, list[float]] = {}
    rms: dict[float, list[float]] = {}
    bias: dict[float, list[float]] = {}
    for f in frequencies:
        cov[f], rms[f], bias[f] = [], [], []
        for s in seeds:
            res = (runs or {}).get((f, s))
            if res is None:
                rig = VirtualRig(params, seed=s, camera=False)
                res = tracking_run(make_kalman_controller(thermal, angle, rig, design=design), f, rig=rig, seed=s)
            c = two_sigma_coverage(design, [res], params.bridge, design.v_rest_V)
            cov[f].append(c["coverage"])
            bias[f].append(c["mean_error_K"])
            rms[f].append(res.rms())
    every = np.concatenate([np.asarray(v) for v in cov.values()])

    def stats_of(x) -> dict[str, float]:
        x = np.asarray(x, dtype=float)
        return {"mean": float(np.mean(x)), "min": float(np.min(x)), "n": int(x.size)}

    return {**stats_of(every), "per_frequency": {f: stats_of(v) for f, v in cov.items()},
            "coverage": cov, "rms_deg": rms, "mean_error_K": bias}


# --------------------------------------------------------------------------- the stored coverage study
#: The stored study's name (``book/data/stored/kalman-coverage-seeds.json``).
KALMAN_COVERAGE = "kalman-coverage-seeds"


@dataclass(frozen=True)
class SeedCoverage:
    """The data of one :func:`coverage_across_seeds`: per frequency (rows) and seed (columns), the band's
    coverage, the run's tracking RMS [deg] and the estimate's mean error [K]; :meth:`summary` rebuilds its dict."""

    frequencies_hz: tuple[float, ...]
    seeds: tuple[int, ...]
    coverage: np.ndarray
    rms_deg: np.ndarray
    mean_error_K: np.ndarray

    @classmethod
    def from_summary(cls, out: dict[str, Any], seeds: Sequence[int]) -> "SeedCoverage":
        """The data of ``out``, what :func:`coverage_across_seeds` returned for ``seeds``."""
        freqs = tuple(float(f) for f in out["coverage"])

        def table(key: str) -> np.ndarray:
            return np.array([out[key][f] for f in freqs], dtype=float)

        return cls(freqs, tuple(int(s) for s in seeds), table("coverage"), table("rms_deg"), table("mean_error_K"))

    def summary(self) -> dict[str, Any]:
        """What :func:`coverage_across_seeds` returns: the same keys, the same numbers."""
        def stats_of(x) -> dict[str, float]:
            x = np.asarray(x, dtype=float)
            return {"mean": float(np.mean(x)), "min": float(np.min(x)), "n": int(x.size)}

        def per_f(a: np.ndarray) -> dict[float, list[float]]:
            return {f: [float(v) for v in row] for f, row in zip(self.frequencies_hz, a)}

        cov = per_f(self.coverage)
        return {**stats_of(self.coverage.ravel()), "per_frequency": {f: stats_of(v) for f, v in cov.items()},
                "coverage": cov, "rms_deg": per_f(self.rms_deg), "mean_error_K": per_f(self.mean_error_K)}


def coverage_designs(design: KalmanDesign) -> dict[str, KalmanDesign]:
    """The two designs the study compares: ``"design"`` as given and ``"alone"``, its fibre noise divided by
    :data:`~tpf.control.FIBRE_NOISE_FACTOR` (the median rule alone)."""
    return {"design": design, "alone": replace(design, q_fibre_K2=design.q_fibre_K2 / FIBRE_NOISE_FACTOR)}


def _coverage_inputs(ident: IdentificationResult, design: KalmanDesign) -> dict[str, Any]:
    return {**stored.identification_inputs(ident), "q_fibre_K2": float(design.q_fibre_K2),
            "fibre_noise_factor": float(FIBRE_NOISE_FACTOR), "seeds": list(COVERAGE_SEEDS),
            "frequencies_hz": list(COVERAGE_FREQUENCIES_HZ)}


def compute_coverage_study(ident: IdentificationResult, frequencies: Sequence[float] = COVERAGE_FREQUENCIES_HZ,
                           seeds: Sequence[int] = COVERAGE_SEEDS) -> dict[str, SeedCoverage]:
    """:func:`coverage_across_seeds` of both :func:`coverage_designs` of the stored default design
    (:func:`tpfbook.designs.kalman_design`), one Kalman-controller run per seed and frequency each."""
    both = coverage_designs(designs.kalman_design(ident))
    return {k: SeedCoverage.from_summary(coverage_across_seeds(d, ident.thermal, ident.angle, frequencies, seeds),
                                         seeds) for k, d in both.items()}


def save_coverage_study(ident: IdentificationResult, force: bool = False) -> Path:
    """Compute the coverage study (:func:`compute_coverage_study`) and store it (replacing it only with ``force``)."""
    design = designs.kalman_design(ident)
    return stored.save(KALMAN_COVERAGE, compute_coverage_study(ident), _coverage_inputs(ident, design), force=force)


def coverage_study(ident: IdentificationResult) -> dict[str, dict[str, Any]]:
    """The stored coverage study of ``ident``: ``{"design": ..., "alone": ...}``, each what
    :func:`coverage_across_seeds` returns (StaleResultError if made from other inputs)."""
    design = designs.kalman_design(ident)
    kept = stored.load(KALMAN_COVERAGE, _coverage_inputs(ident, design), types=(SeedCoverage,))
    return {k: v.summary() for k, v in kept.items()}
