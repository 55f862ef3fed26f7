"""How certain the identified coefficients are (section III.B, eqs. 1 and 7).

The paper reports point values only. This module adds, for the output-error
fit of eq. (7) and the fit of eq. (1):

* :func:`thermal_standard_errors` and :func:`angle_standard_errors`: the
  linearised covariance ``s^2 (J^T J)^-1`` of a least-squares fit, with
  ``J`` the exact Jacobian of the simulated output (for eq. 7 the recursive
  filter the fit itself uses) and ``s^2`` the residual variance. It assumes
  white, equal-variance residuals: honest for white camera noise (see the
  coverage test in ``tests/test_uncertainty.py``), too small when the residual
  is mostly slow model error, as on the virtual rig. Hence also
* cluster sandwich covariances that let the residual within a cluster be
  correlated in any way: one cluster per trial (*trial-robust*), or one per
  voltage (:func:`voltage_clustered`), and
  :func:`bootstrap_over_trials`, which resamples whole trials and refits;
* :func:`leave_one_voltage_out`: fit on four of the five Table I voltages,
  test on the fifth, which tests generalisation rather than only new noise;
  and :func:`voltage_jackknife`, the spread of those five fits' coefficients.

**Which standard errors are reported** (``identify --json`` ``std_error``,
:func:`identify_report`): the jackknife over voltages. The three trials of a
voltage share one model error (the same operating point, the same misfit of
eq. 7 and eq. 1), so the independent units are the five voltages, not the 15
trials: clustered by trial, the errors come out 1.6 to 1.9 times smaller
than clustered by voltage. With only five clusters a sandwich estimate is
itself uncertain and biased low (its ``G/(G-1)`` factor corrects the bias
only for many clusters), and its linearisation misses how far a fit really
moves when a voltage is taken away (the nonlinear eq. 1 fit, the trade-off of
``b1`` against ``b2``). The delete-one-cluster jackknife (CR3's exact,
refitted form) removes both problems: ``Var = (G-1)/G sum_g (x_(g) -
x_bar)^2`` over the five leave-one-voltage-out fits, which are made anyway for
the validation. It is conservative (the jackknife variance errs on the large
side), and a 95 % interval is ``x +/- t_(0.975, G-1) se`` with ``G - 1 = 4``
degrees of freedom (2.78, not 1.96), :data:`T_CRITICAL_95`.

The angle model is identified only up to a common scale of ``c, b, k_s``
(see :mod:`tpf.identify`), so its uncertainties are given for the two ratios
``c/k_s`` [rad/K] and ``b/k_s`` [s].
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
    names
        Coefficient names, in the order of the arrays.
    values
        The fitted values.
    covariance
        Linearised covariance ``s^2 (J^T J)^-1`` (white residuals).
    robust_covariance
        Cluster sandwich covariance ``(J^T J)^-1 (sum_g J_g^T r_g r_g^T J_g)
        (J^T J)^-1`` with the usual ``G/(G-1)`` factor, which allows any
        correlation of the residual within a cluster: one per trial unless
        the function was given other ``clusters``.
    residual_std
        ``s``, the RMS residual corrected for the degrees of freedom.
    n_samples
        Number of residuals.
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
    """Uncertainty of ``b1..b5`` of an output-error fit of eq. (7) to ``trials``.

    Uses the exact Jacobian of the recursive simulation at ``thermal`` (the
    one :func:`tpf.identify.fit_thermal_output_error` iterates with).
    ``clusters`` labels each trial's cluster for the sandwich (default one
    cluster per trial; ``[p.v_ref for p in trials]`` clusters by voltage).
    """
    return _thermal_uncertainty(thermal, trials, lambda x, p: output_error_residuals(x, [p], [regressors(p)]),
                                clusters)


def _equation_error_residual(x: np.ndarray, p: PreparedTrial) -> tuple[np.ndarray, np.ndarray]:
    A = np.column_stack([p.dT[:-1], regressors(p)[1:]])
    return A @ x - p.dT[1:], A


def thermal_standard_errors_equation_error(thermal: ThermalModel, trials: Sequence[PreparedTrial],
                                           clusters: Sequence | None = None) -> Uncertainty:
    """Uncertainty of ``b1..b5`` of an equation-error fit of eq. (7) (linear least squares).

    The Jacobian is the regressor matrix ``[dT_{k-1}, dR_k, dV2_k, dR_k^2,
    dR_k dV2_k]`` itself. (Both covariances describe the scatter of that
    estimate, not its bias from the camera's noise in ``dT_{k-1}``.)
    """
    return _thermal_uncertainty(thermal, trials, _equation_error_residual, clusters)


def _angle_sim(gain: float, tau: float, p: PreparedTrial) -> np.ndarray:
    return simulate_angle(AngleModel(c=gain, b=tau, k_s=1.0), p.dT, p.dt)


def angle_standard_errors(angle: AngleModel, trials: Sequence[PreparedTrial],
                          clusters: Sequence | None = None) -> Uncertainty:
    """Uncertainty of ``c/k_s`` [rad/K] and ``b/k_s`` [s] of the fit of eq. (1).

    Eq. (1) is driven by the camera's temperature rise, as in
    :func:`tpf.identify.fit_angle`; the Jacobian is taken by central
    differences (relative step 1e-6).
    """
    trials = list(trials)
    if not trials:
        raise DataError("no trials")
    if not angle.is_linear:
        raise ParameterError("angle_standard_errors is for the fit of the paper's eq. (1), "
                             "not for an AngleModel with softening_per_K > 0")
    gain, tau = angle.gain_rad_per_K, angle.time_constant_s
    res, jac = [], []
    for p in trials:
        base = _angle_sim(gain, tau, p)
        cols = []
        for j, v in enumerate((gain, tau)):
            h = 1e-6 * v
            args_hi = [gain, tau]
            args_lo = [gain, tau]
            args_hi[j] += h
            args_lo[j] -= h
            cols.append((_angle_sim(*args_hi, p) - _angle_sim(*args_lo, p)) / (2 * h))
        res.append(base - p.theta)
        jac.append(np.column_stack(cols))
    cov, rob, s, n = _covariances(res, jac, 2, clusters)
    return Uncertainty(ANGLE_NAMES, np.array([gain, tau]), cov, rob, s, n)


def combination_errors(unc: Uncertainty, robust: bool = True) -> list[tuple[np.ndarray, float]]:
    """The independent combinations of the standardised coefficients, best determined first.

    With ``z_i = (x_i - x_i^hat) / se_i`` each coefficient's error in units
    of its own standard error, the eigenvectors ``d`` of the correlation
    matrix are the combinations ``sum_i d_i z_i`` that the data determine
    independently, and the square root of each eigenvalue is the standard
    error of that combination in the same units: 1 for a combination known
    as well as a single coefficient, much less than 1 for one that the data
    fix far better than any of its members (the members then trade off along
    the other directions). Returns ``(d, standard error)`` pairs; ``d`` has
    unit norm, its largest entry positive.
    """
    w, v = np.linalg.eigh(unc.correlation(robust))
    out = []
    for k in np.argsort(w):
        d = v[:, k] * np.sign(v[np.argmax(np.abs(v[:, k])), k])
        out.append((d, float(np.sqrt(max(w[k], 0.0)))))
    return out


def profile_b1(trials: Sequence[PreparedTrial], b1_values: Sequence[float]) -> dict[str, np.ndarray]:
    """The output-error fit of eq. (7) with ``b1`` held at each of ``b1_values``.

    With ``b1`` fixed, the simulated output of eq. (7) is linear in
    ``b2..b5`` (each regressor passed through the same recursive filter), so
    each point is one linear least-squares solve. Returns ``{"b1": ...,
    "coefficients": (n, 4) array of b2..b5, "rmse_K": ...}``: the valley of
    the cost along which b1 and b2 trade off.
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
    """Refit on resamples of whole trials (drawn with replacement, same size).

    Resampling is stratified by voltage (each voltage keeps its number of
    trials), so every resample still spans Table I. Returns arrays of shape
    ``(n_resamples, 5)`` under ``"thermal"`` (``b1..b5``) and
    ``(n_resamples, 2)`` under ``"angle"`` (``c/k_s``, ``b/k_s``).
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
    """Fit on all voltages but one, evaluate on that one, for each voltage.

    Returns ``{"4.0": {"temperature_rmse_K": ..., "angle_rmse_deg": ...,
    "angle_from_camera_rmse_deg": ..., "coefficients": {"b1": ..., ...,
    "c_over_k_s": ..., "b_over_k_s": ..., "c": ..., "b": ..., "k_s": ...}},
    ...}``, keyed by the held-out voltage formatted with one decimal (the
    ``identify --json`` contract); ``coefficients`` are that fit's.
    ``fits`` reuses :func:`leave_one_voltage_out_fits` already made.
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
T_CRITICAL_95 = 2.7764451051977934  # scipy.stats.t.ppf(0.975, 4), checked by the tests


@dataclass(frozen=True)
class JackknifeResult:
    """The delete-one-voltage jackknife of the identified coefficients.

    Attributes
    ----------
    names
        ``b1..b5``, ``c_over_k_s``, ``b_over_k_s``.
    values
        The full fit's coefficients.
    std_error
        ``sqrt((G-1)/G sum_g (x_(g) - x_bar)^2)`` over the ``G`` leave-one-voltage-out fits.
    n_clusters
        ``G``, the number of voltages.
    t_critical_95
        ``t_(0.975, G-1)``: a 95 % interval is ``values +/- t_critical_95 * std_error``.
    shifts
        ``{voltage: (x_(g) - x) / std_error}``: how far leaving each voltage out moves each coefficient.
    """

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
    """Jackknife standard errors over voltage clusters from the leave-one-voltage-out fits (see the module docstring)."""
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
    """Records made from eq. (7) and eq. (1) with known coefficients, plus white noise.

    The drive signals ``dR``, ``dV2`` are those of ``template`` (so the
    excitation is the paper's protocol); the temperature rise is eq. (7)
    simulated with ``thermal`` plus white noise of ``camera_noise_K``, and the
    angle is eq. (1) of the noise-free rise plus white noise of
    ``encoder_noise_deg``. Used to test that the reported standard errors cover
    the truth.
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
    """The ``identify --json`` object: :meth:`IdentificationResult.to_json` plus uncertainty.

    Adds ``"std_error"``: standard errors of ``b1..b5``, ``c_over_k_s``
    [rad/K] and ``b_over_k_s`` [s], from the jackknife over the voltages
    (:func:`voltage_jackknife`; why, in the module docstring), with
    ``"std_error_method"`` naming it and ``"t_critical_95"`` the critical value
    of its 95 % intervals; for comparison ``"std_error_voltage_clustered"``
    (the linearised sandwich with one cluster per voltage),
    ``"std_error_trial_clustered"`` (one per trial, what ``std_error`` held
    before) and ``"std_error_white"`` (white residuals); ``"correlation"``
    (of ``b1..b5``, trial-clustered: five voltage clusters give a covariance
    of rank four at most) and ``"leave_one_voltage_out"`` (see
    :func:`leave_one_voltage_out`, each entry with its fit's coefficients).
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
    """Standard errors from the cluster sandwich with one cluster per voltage (``G/(G-1)`` corrected).

    The trials of a voltage are merged into one cluster (:func:`identification_uncertainty`
    on the merged records: each record's own simulation is unchanged, only the
    grouping of the sandwich's meat).
    """
    unc = identification_uncertainty(thermal, angle, trials, method=method, clusters=[p.v_ref for p in trials])
    return {**unc["thermal"].as_dict(), **unc["angle"].as_dict()}
