"""How certain the identified coefficients are (section III.B, eqs. 1 and 7): ``s^2 (J^T J)^-1``, the cluster
sandwich, and the jackknife over voltages (the reported ``std_error``; a voltage's trials share one model error).
Eq. (1)'s are for ``c/k_s`` [rad/K] and ``b/k_s`` [s] (the scale is not identifiable)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from .errors import DataError, ParameterError
from .identify import (IdentificationResult, PreparedTrial, evaluate, fit_angle, fit_thermal_equation_error,
                       fit_thermal_output_error, output_error_residuals, regressors)
from .models import simulate_angle
from .params import AngleModel, ThermalModel

__all__ = ["THERMAL_NAMES", "ANGLE_NAMES", "Uncertainty", "thermal_standard_errors",
           "thermal_standard_errors_equation_error", "angle_standard_errors", "identification_uncertainty",
           "leave_one_voltage_out", "identify_report", "voltage_jackknife", "leave_one_voltage_out_fits",
           "JackknifeResult", "voltage_clustered"]

THERMAL_NAMES = ("b1", "b2", "b3", "b4", "b5")
ANGLE_NAMES = ("c_over_k_s", "b_over_k_s")


@dataclass(frozen=True)
class Uncertainty:
    """Fitted values, ``s^2 (J^T J)^-1`` (white residuals) and the cluster sandwich with its small-sample factor
    (one cluster per trial unless ``clusters`` said otherwise); ``residual_std`` is ``s``."""

    names: tuple[str, ...]
    values: np.ndarray
    covariance: np.ndarray
    robust_covariance: np.ndarray
    residual_std: float
    n_samples: int

    @property
    def std_error(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    @property
    def robust_std_error(self) -> np.ndarray:
        return np.sqrt(np.diag(self.robust_covariance))

    def correlation(self, robust: bool = True) -> np.ndarray:
        cov = self.robust_covariance if robust else self.covariance
        se = np.sqrt(np.diag(cov))
        return cov / np.outer(se, se)

    def as_dict(self, robust: bool = True) -> dict[str, float]:
        """``{name: standard error}``, trial-robust by default."""
        se = self.robust_std_error if robust else self.std_error
        return {n: float(s) for n, s in zip(self.names, se)}


def _covariances(residuals: list[np.ndarray], jacobians: list[np.ndarray], n_params: int,
                 clusters: Sequence | None = None):
    J, r = np.vstack(jacobians), np.concatenate(residuals)
    n = r.size
    if n <= n_params:
        raise DataError(f"{n} residuals cannot determine {n_params} coefficients")
    # the pseudo-inverse via SVD: J^T J is badly conditioned (b1..b5 differ by orders of magnitude)
    u, sv, vt = np.linalg.svd(J, full_matrices=False)
    inv, s2 = (vt.T / sv**2) @ vt, float(r @ r) / (n - n_params)
    scores: dict[Any, np.ndarray] = {}
    for i, (rg, Jg) in enumerate(zip(residuals, jacobians)):
        key = i if clusters is None else clusters[i]
        scores[key] = scores.get(key, 0.0) + Jg.T @ rg
    meat = sum(np.outer(g, g) for g in scores.values())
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
    """Uncertainty of ``b1..b5`` of the output-error fit of eq. (7) (``clusters``: a label per trial)."""
    return _thermal_uncertainty(thermal, trials, lambda x, p: output_error_residuals(x, [p], [regressors(p)]), clusters)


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
    """Uncertainty of ``c/k_s`` [rad/K] and ``b/k_s`` [s] of the fit of eq. (1); ParameterError beyond eq. (1)."""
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


def identification_uncertainty(thermal: ThermalModel, angle: AngleModel, trials: Sequence[PreparedTrial],
                               method: str = "output_error", clusters: Sequence | None = None
                               ) -> dict[str, Uncertainty]:
    """``{"thermal": ..., "angle": ...}`` uncertainties of the fit ``method`` made."""
    th = (thermal_standard_errors_equation_error if method == "equation_error" else thermal_standard_errors)
    return {"thermal": th(thermal, trials, clusters), "angle": angle_standard_errors(angle, trials, clusters)}


def _fit(trials: Sequence[PreparedTrial], k_s: float, initial: ThermalModel | None = None,
         method: str = "output_error"):
    trials = list(trials)
    thermal = (fit_thermal_equation_error(trials) if method == "equation_error"
               else fit_thermal_output_error(trials, initial=initial))
    return thermal, fit_angle(trials, k_s=k_s)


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
    return {v: _fit([p for p in trials if p.v_ref != v], k_s, initial, method) for v in _voltages(trials)}


def _coefficients(thermal: ThermalModel, angle: AngleModel) -> dict[str, float]:
    return {"b1": thermal.b1, "b2": thermal.b2, "b3": thermal.b3, "b4": thermal.b4, "b5": thermal.b5,
            "c_over_k_s": angle.gain_rad_per_K, "b_over_k_s": angle.time_constant_s,
            "c": angle.c, "b": angle.b, "k_s": angle.k_s}


def leave_one_voltage_out(trials: Sequence[PreparedTrial], k_s: float, initial: ThermalModel | None = None,
                          method: str = "output_error", fits: dict[float, tuple[ThermalModel, AngleModel]] | None = None
                          ) -> dict[str, dict[str, Any]]:
    """``{"4.0": {"temperature_rmse_K", "angle_rmse_deg", "angle_from_camera_rmse_deg", "coefficients"}, ...}``:
    each voltage evaluated with the fit on the others (``fits`` from :func:`leave_one_voltage_out_fits`)."""
    trials = list(trials)
    fits = fits if fits is not None else leave_one_voltage_out_fits(trials, k_s, initial=initial, method=method)
    out: dict[str, dict[str, Any]] = {}
    for v, (th, an) in fits.items():
        q = evaluate(th, an, [p for p in trials if p.v_ref == v])
        out[f"{v:.1f}"] = {"temperature_rmse_K": q.temperature_rmse_K, "angle_rmse_deg": q.angle_rmse_deg,
                           "angle_from_camera_rmse_deg": q.angle_from_camera_rmse_deg,
                           "coefficients": _coefficients(th, an)}
    return out


@dataclass(frozen=True)
class JackknifeResult:
    """Delete-one-voltage jackknife: ``std_error``, ``G = n_clusters``, ``t_(0.975, G-1)``, and the ``shifts``
    ``{voltage: (x_(g) - x) / std_error}``."""

    names: tuple[str, ...]
    values: np.ndarray
    std_error: np.ndarray
    n_clusters: int
    t_critical_95: float
    shifts: dict[float, np.ndarray]

    def as_dict(self) -> dict[str, float]:
        return {n: float(s) for n, s in zip(self.names, self.std_error)}


def voltage_jackknife(thermal: ThermalModel, angle: AngleModel,
                      fits: dict[float, tuple[ThermalModel, AngleModel]]) -> JackknifeResult:
    """Jackknife standard errors over voltages from :func:`leave_one_voltage_out_fits`."""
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


def identify_report(result: IdentificationResult) -> dict[str, Any]:
    """The ``identify --json`` object: ``to_json()`` plus ``std_error`` (jackknife over voltages; with two
    voltages the trial-clustered sandwich) and the comparison errors, ``correlation``, ``leave_one_voltage_out``."""
    from scipy import stats

    _voltages(result.trials)   # before any computation (one voltage leaves the correlations undefined)
    out = result.to_json()
    unc = identification_uncertainty(result.thermal, result.angle, result.trials, method=result.method)
    fits = leave_one_voltage_out_fits(result.trials, result.angle.k_s, initial=result.thermal, method=result.method)
    by_v = voltage_clustered(result.thermal, result.angle, result.trials, method=result.method)
    by_trial = {**unc["thermal"].as_dict(), **unc["angle"].as_dict()}
    out.update(c_over_k_s=result.angle.gain_rad_per_K, b_over_k_s=result.angle.time_constant_s)
    if len(fits) >= 3:
        jack = voltage_jackknife(result.thermal, result.angle, fits)
        out.update(std_error=jack.as_dict(), std_error_method=f"jackknife over {jack.n_clusters} voltages, leaving "
                   "one out at a time", t_critical_95=jack.t_critical_95)
    else:   # two voltages: no jackknife; the trial clusters, said to be too small
        out["std_error"] = by_trial
        out["std_error_method"] = (f"trial-clustered sandwich: records at {len(fits)} voltages, the jackknife over "
                                   "voltages needs three or more; too small where a voltage's trials share a model "
                                   "error")
        out["t_critical_95"] = float(stats.t.ppf(0.975, len(result.trials) - 1))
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
