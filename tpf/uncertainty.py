"""How certain the identified coefficients are (section III.B, eqs. 1 and 7).

* :func:`thermal_standard_errors`, :func:`angle_standard_errors`: the linearised
  covariance ``s^2 (J^T J)^-1`` (white residuals) and the cluster sandwich (one
  cluster per trial, or per voltage, :func:`voltage_clustered`);
* :func:`bootstrap_over_trials`: whole trials resampled and refitted;
* :func:`leave_one_voltage_out`: fit on four voltages, test on the fifth, and
  :func:`voltage_jackknife`, the spread of those five fits.

**Reported** (``identify --json`` ``std_error``, :func:`identify_report`): the
jackknife over voltages. A voltage's trials share one model error, so the
independent units are the five voltages (clustered by trial the errors come out
1.6-1.9 times smaller); with five clusters a sandwich is biased low and misses
how far a refit moves. The delete-one-voltage jackknife ``Var = (G-1)/G sum_g
(x_(g) - x_bar)^2`` is conservative; a 95 % interval is ``x +/- t_(0.975, G-1) se``
(:data:`T_CRITICAL_95`, 2.78 for ``G = 5``). Eq. (1)'s uncertainties are given for
``c/k_s`` [rad/K] and ``b/k_s`` [s] (the scale is not identifiable).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np

from .errors import DataError, ParameterError
from .identify import (IdentificationResult, PreparedTrial, evaluate, fit_angle, fit_thermal_equation_error,
                       fit_thermal_output_error, output_error_residuals, regressors)
from .models import simulate_angle, simulate_thermal
from .params import AngleModel, ThermalModel

__all__ = ["THERMAL_NAMES", "ANGLE_NAMES", "Uncertainty", "thermal_standard_errors",
           "thermal_standard_errors_equation_error", "angle_standard_errors", "identification_uncertainty",
           "bootstrap_over_trials", "leave_one_voltage_out", "synthetic_trials", "combination_errors", "profile_b1",
           "identify_report", "voltage_jackknife", "leave_one_voltage_out_fits", "JackknifeResult",
           "voltage_clustered", "T_CRITICAL_95"]

THERMAL_NAMES = ("b1", "b2", "b3", "b4", "b5")
ANGLE_NAMES = ("c_over_k_s", "b_over_k_s")


@dataclass(frozen=True)
class Uncertainty:
    """Values, standard errors and correlations of some fitted coefficients.

    Attributes
    ----------
    names, values
        Coefficient names and fitted values.
    covariance
        ``s^2 (J^T J)^-1`` (white residuals).
    robust_covariance
        Cluster sandwich ``(J^T J)^-1 (sum_g J_g^T r_g r_g^T J_g) (J^T J)^-1`` with the
        small-sample factor (one cluster per trial unless ``clusters`` said otherwise).
    residual_std, n_samples
        ``s`` (corrected for the degrees of freedom) and the number of residuals.
    """

    names: tuple[str, ...]
    values: np.ndarray
    covariance: np.ndarray
    robust_covariance: np.ndarray
    residual_std: float
    n_samples: int

    @property
    def std_error(self) -> np.ndarray:
        """Standard errors from :attr:`covariance`."""
        return np.sqrt(np.diag(self.covariance))

    @property
    def robust_std_error(self) -> np.ndarray:
        """Standard errors from :attr:`robust_covariance`."""
        return np.sqrt(np.diag(self.robust_covariance))

    def correlation(self, robust: bool = True) -> np.ndarray:
        """Correlation matrix from :attr:`robust_covariance` (or :attr:`covariance`)."""
        cov = self.robust_covariance if robust else self.covariance
        se = np.sqrt(np.diag(cov))
        return cov / np.outer(se, se)

    def as_dict(self, robust: bool = True) -> dict[str, float]:
        """``{name: standard error}``, trial-robust by default."""
        se = self.robust_std_error if robust else self.std_error
        return {n: float(s) for n, s in zip(self.names, se)}


def _covariances(residuals: list[np.ndarray], jacobians: list[np.ndarray], n_params: int,
                 clusters: Sequence | None = None):
    J = np.vstack(jacobians)
    r = np.concatenate(residuals)
    n = r.size
    if n <= n_params:
        raise DataError(f"{n} residuals cannot determine {n_params} coefficients")
    # the pseudo-inverse via SVD: J^T J is badly conditioned (b1..b5 differ by orders of magnitude)
    u, sv, vt = np.linalg.svd(J, full_matrices=False)
    inv = (vt.T / sv**2) @ vt
    s2 = float(r @ r) / (n - n_params)
    scores: dict[Any, np.ndarray] = {}
    for i, (rg, Jg) in enumerate(zip(residuals, jacobians)):
        key = i if clusters is None else clusters[i]
        scores[key] = scores.get(key, 0.0) + Jg.T @ rg
    meat = np.zeros((n_params, n_params))
    for g in scores.values():
        meat += np.outer(g, g)
    groups = len(scores)
    # the usual small-sample factor of the cluster sandwich (G/(G-1) and (n-1)/(n-p))
    small = groups / (groups - 1) * (n - 1) / (n - n_params) if groups > 1 else np.inf
    return s2 * inv, small * (inv @ meat @ inv), float(np.sqrt(s2)), n


def _thermal_uncertainty(thermal: ThermalModel, trials: Sequence[PreparedTrial], residual_and_jacobian,
                         clusters: Sequence | None = None) -> Uncertainty:
    """Covariances of ``b1..b5`` from ``residual_and_jacobian(x, trial) -> (r, J)`` of each trial."""
    trials = list(trials)
    if not trials:
        raise DataError("no trials")
    x = np.array([thermal.b1, thermal.b2, thermal.b3, thermal.b4, thermal.b5])
    res, jac = zip(*(residual_and_jacobian(x, p) for p in trials))
    cov, rob, s, n = _covariances(list(res), list(jac), 5, clusters)
    return Uncertainty(THERMAL_NAMES, x, cov, rob, s, n)


def thermal_standard_errors(thermal: ThermalModel, trials: Sequence[PreparedTrial],
                            clusters: Sequence | None = None) -> Uncertainty:
    """Uncertainty of ``b1..b5`` of the output-error fit of eq. (7), with its exact Jacobian.

    ``clusters`` labels each trial's cluster (default one per trial; ``[p.v_ref for
    p in trials]`` clusters by voltage).
    """
    return _thermal_uncertainty(thermal, trials, lambda x, p: output_error_residuals(x, [p], [regressors(p)]),
                                clusters)


def _equation_error_residual(x: np.ndarray, p: PreparedTrial) -> tuple[np.ndarray, np.ndarray]:
    A = np.column_stack([p.dT[:-1], regressors(p)[1:]])
    return A @ x - p.dT[1:], A


def thermal_standard_errors_equation_error(thermal: ThermalModel, trials: Sequence[PreparedTrial],
                                           clusters: Sequence | None = None) -> Uncertainty:
    """Uncertainty of ``b1..b5`` of the equation-error fit of eq. (7) (scatter, not its bias)."""
    return _thermal_uncertainty(thermal, trials, _equation_error_residual, clusters)


def _angle_sim(gain: float, tau: float, p: PreparedTrial) -> np.ndarray:
    return simulate_angle(AngleModel(c=gain, b=tau, k_s=1.0), p.dT, p.dt)


def angle_standard_errors(angle: AngleModel, trials: Sequence[PreparedTrial],
                          clusters: Sequence | None = None) -> Uncertainty:
    """Uncertainty of ``c/k_s`` [rad/K] and ``b/k_s`` [s] of the fit of eq. (1) (central differences, step 1e-6).

    Raises
    ------
    ParameterError
        An angle model with a structure beyond eq. (1).
    """
    trials = list(trials)
    if not trials:
        raise DataError("no trials")
    if not angle.is_linear:
        raise ParameterError("angle_standard_errors is for the fit of the paper's eq. (1), "
                             "not for an AngleModel with softening_per_K > 0")
    gain, tau = angle.gain_rad_per_K, angle.time_constant_s
    x0 = np.array([gain, tau])
    res, jac = [], []
    for p in trials:
        res.append(_angle_sim(gain, tau, p) - p.theta)
        jac.append(np.column_stack([(_angle_sim(*(x0 + e), p) - _angle_sim(*(x0 - e), p)) / (2 * e[j])
                                    for j, e in enumerate(np.diag(1e-6 * x0))]))
    cov, rob, s, n = _covariances(res, jac, 2, clusters)
    return Uncertainty(ANGLE_NAMES, np.array([gain, tau]), cov, rob, s, n)


def combination_errors(unc: Uncertainty, robust: bool = True) -> list[tuple[np.ndarray, float]]:
    """The independent combinations of the standardised coefficients, best determined first.

    With ``z_i = (x_i - x_i^hat) / se_i``, the eigenvectors ``d`` of the correlation
    matrix are the combinations ``sum_i d_i z_i`` the data determine independently;
    the square root of each eigenvalue is its standard error in the same units.
    Returns ``(d, standard error)`` pairs, ``d`` of unit norm, largest entry positive.
    """
    w, v = np.linalg.eigh(unc.correlation(robust))
    out = []
    for k in np.argsort(w):
        d = v[:, k] * np.sign(v[np.argmax(np.abs(v[:, k])), k])
        out.append((d, float(np.sqrt(max(w[k], 0.0)))))
    return out


def profile_b1(trials: Sequence[PreparedTrial], b1_values: Sequence[float]) -> dict[str, np.ndarray]:
    """The output-error fit of eq. (7) with ``b1`` held at each of ``b1_values`` (then linear in ``b2..b5``).

    Returns ``{"b1", "coefficients": (n, 4) b2..b5, "rmse_K"}``: the valley along which b1 and b2 trade off.
    """
    from scipy import signal

    trials = list(trials)
    regs = [regressors(p) for p in trials]
    y = np.concatenate([p.dT for p in trials])
    coefs, rmse = [], []
    for b1 in b1_values:
        A = np.vstack([signal.lfilter([1.0], [1.0, -float(b1)], r, axis=0) for r in regs])
        x, *_ = np.linalg.lstsq(A, y, rcond=None)
        coefs.append(x)
        rmse.append(float(np.sqrt(np.mean((A @ x - y) ** 2))))
    return {"b1": np.asarray(b1_values, float), "coefficients": np.array(coefs), "rmse_K": np.array(rmse)}


def identification_uncertainty(thermal: ThermalModel, angle: AngleModel, trials: Sequence[PreparedTrial],
                               method: str = "output_error", clusters: Sequence | None = None
                               ) -> dict[str, Uncertainty]:
    """Both uncertainties: ``{"thermal": ..., "angle": ...}``, for the fit ``method`` made.

    ``clusters`` as for :func:`thermal_standard_errors` (default one per trial).
    """
    th = (thermal_standard_errors_equation_error if method == "equation_error" else thermal_standard_errors)
    return {"thermal": th(thermal, trials, clusters), "angle": angle_standard_errors(angle, trials, clusters)}


def _fit(trials: Sequence[PreparedTrial], k_s: float, initial: ThermalModel | None = None,
         method: str = "output_error"):
    if method == "equation_error":
        thermal = fit_thermal_equation_error(list(trials))
    else:
        thermal = fit_thermal_output_error(list(trials), initial=initial)
    return thermal, fit_angle(list(trials), k_s=k_s)


def bootstrap_over_trials(trials: Sequence[PreparedTrial], thermal: ThermalModel, angle: AngleModel,
                          n_resamples: int = 50, seed: int = 0) -> dict[str, np.ndarray]:
    """Refit on resamples of whole trials, stratified by voltage (drawn with replacement).

    Returns ``{"thermal": (n, 5) b1..b5, "angle": (n, 2) c/k_s, b/k_s}``.
    """
    trials = list(trials)
    rng = np.random.default_rng(seed)
    by_v: dict[float, list[PreparedTrial]] = {}
    for p in trials:
        by_v.setdefault(p.v_ref, []).append(p)
    th_rows, an_rows = [], []
    for _ in range(int(n_resamples)):
        sample = []
        for group in by_v.values():
            sample.extend(group[i] for i in rng.integers(0, len(group), len(group)))
        th, an = _fit(sample, angle.k_s, initial=thermal)
        th_rows.append([th.b1, th.b2, th.b3, th.b4, th.b5])
        an_rows.append([an.gain_rad_per_K, an.time_constant_s])
    return {"thermal": np.array(th_rows), "angle": np.array(an_rows)}


def _voltages(trials: Sequence[PreparedTrial]) -> list[float]:
    """The trials' voltages, highest first; at least two are needed to hold one out."""
    voltages = sorted({p.v_ref for p in trials}, reverse=True)
    if len(voltages) < 2:
        raise DataError("leave-one-voltage-out needs records at two or more voltages")
    return voltages


def leave_one_voltage_out_fits(trials: Sequence[PreparedTrial], k_s: float, initial: ThermalModel | None = None,
                               method: str = "output_error") -> dict[float, tuple[ThermalModel, AngleModel]]:
    """The fits on all voltages but one, for each voltage: ``{held-out voltage: (thermal, angle)}``."""
    trials = list(trials)
    voltages = _voltages(trials)
    return {v: _fit([p for p in trials if p.v_ref != v], k_s, initial=initial, method=method) for v in voltages}


def _coefficients(thermal: ThermalModel, angle: AngleModel) -> dict[str, float]:
    return {"b1": thermal.b1, "b2": thermal.b2, "b3": thermal.b3, "b4": thermal.b4, "b5": thermal.b5,
            "c_over_k_s": angle.gain_rad_per_K, "b_over_k_s": angle.time_constant_s,
            "c": angle.c, "b": angle.b, "k_s": angle.k_s}


def leave_one_voltage_out(trials: Sequence[PreparedTrial], k_s: float, initial: ThermalModel | None = None,
                          method: str = "output_error",
                          fits: dict[float, tuple[ThermalModel, AngleModel]] | None = None
                          ) -> dict[str, dict[str, Any]]:
    """Fit on all voltages but one and evaluate on that one, for each voltage.

    Returns ``{"4.0": {"temperature_rmse_K", "angle_rmse_deg", "angle_from_camera_rmse_deg",
    "coefficients": {b1..b5, c_over_k_s, b_over_k_s, c, b, k_s}}, ...}`` (the ``identify
    --json`` contract); ``fits`` reuses :func:`leave_one_voltage_out_fits`.
    """
    trials = list(trials)
    fits = fits if fits is not None else leave_one_voltage_out_fits(trials, k_s, initial=initial, method=method)
    out: dict[str, dict[str, Any]] = {}
    for v, (th, an) in fits.items():
        q = evaluate(th, an, [p for p in trials if p.v_ref == v])
        out[f"{v:.1f}"] = {"temperature_rmse_K": q.temperature_rmse_K, "angle_rmse_deg": q.angle_rmse_deg,
                           "angle_from_camera_rmse_deg": q.angle_from_camera_rmse_deg,
                           "coefficients": _coefficients(th, an)}
    return out


#: Two-sided 95 % critical value of Student's t with 4 degrees of freedom (five voltage clusters).
T_CRITICAL_95 = 2.7764451051977934  # scipy.stats.t.ppf(0.975, 4)


@dataclass(frozen=True)
class JackknifeResult:
    """The delete-one-voltage jackknife of ``b1..b5``, ``c_over_k_s``, ``b_over_k_s``.

    Attributes
    ----------
    names, values
        The coefficients and the full fit's values.
    std_error
        ``sqrt((G-1)/G sum_g (x_(g) - x_bar)^2)`` over the ``G`` leave-one-voltage-out fits.
    n_clusters, t_critical_95
        ``G`` and ``t_(0.975, G-1)`` (95 %: ``values +/- t_critical_95 * std_error``).
    shifts
        ``{voltage: (x_(g) - x) / std_error}``.
    """

    names: tuple[str, ...]
    values: np.ndarray
    std_error: np.ndarray
    n_clusters: int
    t_critical_95: float
    shifts: dict[float, np.ndarray]

    def as_dict(self) -> dict[str, float]:
        """``{name: standard error}``."""
        return {n: float(s) for n, s in zip(self.names, self.std_error)}


def voltage_jackknife(thermal: ThermalModel, angle: AngleModel,
                      fits: dict[float, tuple[ThermalModel, AngleModel]]) -> JackknifeResult:
    """Jackknife standard errors over voltage clusters from the leave-one-voltage-out fits."""
    from scipy import stats

    if len(fits) < 3:
        raise DataError("the jackknife over voltages needs records at three or more voltages")
    names = THERMAL_NAMES + ANGLE_NAMES
    full = np.array([_coefficients(thermal, angle)[n] for n in names])
    rows = {v: np.array([_coefficients(th, an)[n] for n in names]) for v, (th, an) in fits.items()}
    x = np.array(list(rows.values()))
    g = len(x)
    se = np.sqrt((g - 1) / g * np.sum((x - x.mean(axis=0)) ** 2, axis=0))
    return JackknifeResult(names, full, se, g, float(stats.t.ppf(0.975, g - 1)),
                           {v: (r - full) / se for v, r in rows.items()})


def synthetic_trials(template: Sequence[PreparedTrial], thermal: ThermalModel, angle: AngleModel,
                     camera_noise_K: float, encoder_noise_deg: float, seed: int) -> list[PreparedTrial]:
    """Records of the drive of ``template`` with eq. (7) and eq. (1) of known coefficients plus white noise.

    The rise is ``thermal`` simulated plus ``camera_noise_K``; the angle is eq. (1) of
    the noise-free rise plus ``encoder_noise_deg``.
    """
    rng = np.random.default_rng(seed)
    out = []
    for p in template:
        dT = simulate_thermal(thermal, p.dR, p.dV2)
        theta = simulate_angle(angle, dT, p.dt)
        out.append(replace(p, dT=dT + camera_noise_K * rng.standard_normal(dT.size),
                           theta=theta + np.radians(encoder_noise_deg) * rng.standard_normal(dT.size)))
    return out


def identify_report(result: IdentificationResult) -> dict[str, Any]:
    """The ``identify --json`` object: :meth:`~tpf.identify.IdentificationResult.to_json` plus uncertainty.

    ``std_error`` (the jackknife over voltages, ``std_error_method``, ``t_critical_95``;
    with two voltages the trial-clustered sandwich), ``std_error_voltage_clustered``,
    ``std_error_trial_clustered``, ``std_error_white``, ``correlation`` (of ``b1..b5``,
    trial-clustered) and ``leave_one_voltage_out``.
    """
    from scipy import stats

    _voltages(result.trials)   # before any computation (one voltage leaves the correlations undefined)
    out = result.to_json()
    unc = identification_uncertainty(result.thermal, result.angle, result.trials, method=result.method)
    fits = leave_one_voltage_out_fits(result.trials, result.angle.k_s, initial=result.thermal, method=result.method)
    by_v = voltage_clustered(result.thermal, result.angle, result.trials, method=result.method)
    by_trial = {**unc["thermal"].as_dict(), **unc["angle"].as_dict()}
    out["c_over_k_s"] = result.angle.gain_rad_per_K
    out["b_over_k_s"] = result.angle.time_constant_s
    if len(fits) >= 3:
        jack = voltage_jackknife(result.thermal, result.angle, fits)
        out["std_error"] = jack.as_dict()
        out["std_error_method"] = f"jackknife over {jack.n_clusters} voltages, leaving one out at a time"
        out["t_critical_95"] = jack.t_critical_95
    else:   # two voltages: no jackknife; the trial clusters, said to be too small
        out["std_error"] = by_trial
        out["std_error_method"] = (f"trial-clustered sandwich: records at {len(fits)} voltages, the jackknife over "
                                   "voltages needs three or more; too small where a voltage's trials share a model "
                                   "error")
        n_trials = len(result.trials)
        out["t_critical_95"] = float(stats.t.ppf(0.975, n_trials - 1))
    out["std_error_voltage_clustered"] = by_v
    out["std_error_trial_clustered"] = by_trial
    out["std_error_white"] = {**unc["thermal"].as_dict(robust=False), **unc["angle"].as_dict(robust=False)}
    out["correlation"] = {"names": list(THERMAL_NAMES), "matrix": unc["thermal"].correlation().tolist()}
    out["leave_one_voltage_out"] = leave_one_voltage_out(result.trials, result.angle.k_s, fits=fits)
    out["units"] = {**out.get("units", {}), "c_over_k_s": "rad/K", "b_over_k_s": "s"}
    return out


def voltage_clustered(thermal: ThermalModel, angle: AngleModel, trials: Sequence[PreparedTrial],
                      method: str = "output_error") -> dict[str, float]:
    """Standard errors of the cluster sandwich with one cluster per voltage."""
    unc = identification_uncertainty(thermal, angle, trials, method=method, clusters=[p.v_ref for p in trials])
    return {**unc["thermal"].as_dict(), **unc["angle"].as_dict()}
