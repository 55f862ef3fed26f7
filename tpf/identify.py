"""Identification from step records (section III.B): eq. (7) by output or equation error, eq. (1) by output error
(camera rise to encoder, scale fixed by :func:`nominal_pair_stiffness`), and the Kalman filters' two-node model."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .data.schema import IdentificationData, Trial, read_directory
from .errors import DataError, FitError, ParameterError, ProvenanceError
from .models import bridge_resistance, heater_power, r2_voltage, simulate_angle, simulate_thermal
from .params import MAX_SOFTENING_PER_K, AngleModel, Bridge, FibreParams, Instruments, ThermalModel
from .two_node import SensorModel, TwoNodeModel

__all__ = ["read_records", "PreparedTrial", "prepare_trial", "prepare_all", "rest_rows", "regressors",
           "nominal_pair_stiffness", "output_error_residuals", "fit_thermal_output_error", "fit_thermal_equation_error",
           "fit_angle", "fit_angle_softening", "FitQuality", "evaluate", "IdentificationResult", "identify",
           "TwoNodeFit", "trial_signals", "identify_two_node", "process_noise_from_residuals"]


def read_records(source: IdentificationData | str | os.PathLike) -> IdentificationData:
    """``source`` if already read, else :func:`~tpf.data.schema.read_directory` of it."""
    return source if isinstance(source, IdentificationData) else read_directory(Path(source))


def nominal_pair_stiffness(fibre: FibreParams | None = None) -> float:
    """Passive torsional stiffness of the pair, ``2 G J / L`` [N m/rad] (G = 0.5 GPa): the scale of ``c, b, k_s``."""
    fibre = fibre if fibre is not None else FibreParams()
    return 2.0 * fibre.torsion_stiffness_Nm_per_rad


@dataclass(frozen=True)
class PreparedTrial:
    """One trial as the signals of eqs. (1) and (7): ``dR = R - R_o`` [ohm] (eq. 14), ``dV2 = V^2 - V_o^2``
    [V^2] across R2, camera rise ``dT`` [K] and encoder ``theta`` [rad] above their rest means."""

    name: str
    v_ref: float
    trial: int
    dt: float
    time_s: np.ndarray
    R: np.ndarray
    dR: np.ndarray
    dV2: np.ndarray
    dT: np.ndarray
    theta: np.ndarray
    R_o: float
    V_o: float
    T_o: float


def rest_rows(v_in: np.ndarray) -> int:
    """Number of leading rows before the drive first changes (the rest)."""
    changed = np.nonzero(v_in != v_in[0])[0]
    return int(changed[0]) if changed.size else len(v_in)


def prepare_trial(trial: Trial, bridge: Bridge, v_rest: float, dt: float) -> PreparedTrial:
    """:class:`PreparedTrial` of one trial; DataError if the bridge is not driven or eq. (14) gives R <= 0."""
    v_e = trial.excitation(v_rest)
    if (v_e <= 0).any():
        raise DataError(f"{trial.name}: the bridge must be driven at every sample (v_in > 0), "
                        f"found v_in <= 0 at {int((v_e <= 0).sum())} row(s)")
    R = bridge_resistance(trial.v_out_V, v_e, bridge)
    if not np.isfinite(R).all() or (R <= 0).any():
        raise DataError(f"{trial.name}: eq. (14) gives a non-positive resistance; "
                        f"check v_out_V and the resistors in rig.json")
    n_rest = rest_rows(trial.v_in_V)
    R_o = float(np.mean(R[:n_rest]))
    V_o = float(r2_voltage(v_rest, R_o, bridge.R2_ohm))
    V = r2_voltage(v_e, R, bridge.R2_ohm)
    T_o = float(np.mean(trial.temperature_C[:n_rest]))
    theta = np.radians(trial.angle_deg - np.mean(trial.angle_deg[:n_rest]))
    return PreparedTrial(name=trial.name, v_ref=trial.v_ref, trial=trial.trial, dt=dt, time_s=trial.time_s,
                         R=R, dR=R - R_o, dV2=V * V - V_o * V_o, dT=trial.temperature_C - T_o,
                         theta=theta, R_o=R_o, V_o=V_o, T_o=T_o)


def prepare_all(data: IdentificationData) -> list[PreparedTrial]:
    """:func:`prepare_trial` for every trial of ``data``, with its rig's bridge, ``V_min`` and period."""
    return [prepare_trial(t, data.rig.bridge, data.rig.v_min_V, data.rig.sample_period_s) for t in data.trials]


def regressors(p: PreparedTrial) -> np.ndarray:
    """Columns ``dR, dV2, dR^2, dR dV2`` of eq. (7)."""
    return np.column_stack([p.dR, p.dV2, p.dR * p.dR, p.dR * p.dV2])


def fit_thermal_equation_error(trials: list[PreparedTrial]) -> ThermalModel:
    """Least-squares fit of eq. (7) with the measured ``dT_{k-1}`` as a regressor."""
    return ThermalModel(*map(float, _equation_error_coefficients(trials)), dt_s=trials[0].dt)


def _equation_error_coefficients(trials: list[PreparedTrial]) -> np.ndarray:
    """``b1..b5`` of the equation-error fit, not validated: a start of the output-error fit (may have ``b3 <= 0``)."""
    rows, target = [], []
    for p in trials:
        reg = regressors(p)
        rows.append(np.column_stack([p.dT[:-1], reg[1:]]))
        target.append(p.dT[1:])
    A, y = np.vstack(rows), np.concatenate(target)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    b1 = float(np.clip(coef[0], 0.0, 1.0 - 1e-9))
    return np.array([b1, *map(float, coef[1:])])


def output_error_residuals(x: np.ndarray, trials: list[PreparedTrial], regs: list[np.ndarray]
                           ) -> tuple[np.ndarray, np.ndarray]:
    """Residual ``sim - dT`` of eq. (7) at ``x = b1..b5`` and its exact Jacobian (``regs``: :func:`regressors`)."""
    from scipy import signal

    b1 = x[0]
    res, jac = [], []
    a = [1.0, -b1]
    for p, reg in zip(trials, regs):
        drive = reg @ x[1:]
        sim = signal.lfilter([1.0], a, drive)
        res.append(sim - p.dT)
        prev = np.concatenate(([0.0], sim[:-1]))
        cols = [signal.lfilter([1.0], a, prev)]
        cols.extend(signal.lfilter([1.0], a, reg[:, j]) for j in range(reg.shape[1]))
        jac.append(np.column_stack(cols))
    return np.concatenate(res), np.vstack(jac)


def fit_thermal_output_error(trials: list[PreparedTrial], initial: ThermalModel | None = None) -> ThermalModel:
    """Output-error fit of eq. (7), simulated from ``dT = 0``: bounded Gauss-Newton with the exact Jacobian from
    ``initial``, the equation-error fit and a physical start; the best is kept. DataError: no (valid) fit."""
    from scipy import optimize

    if not trials:
        raise DataError("no trials to fit")
    regs = [regressors(p) for p in trials]
    starts = []
    if initial is not None:
        starts.append(np.array([initial.b1, initial.b2, initial.b3, initial.b4, initial.b5]))
    ee = _equation_error_coefficients(trials)  # a start value, not a model: not validated
    ee[0] = min(ee[0], 0.999)
    starts.append(ee)
    dt = trials[0].dt
    # physical start: C = 0.015 J/K, tau = 3 s, P = V^2 R / R2^2 (b3 ~ dt R_o/(C R2^2))
    starts.append(np.array([float(np.exp(-dt / 3.0)), 0.0, dt * 0.02 / 0.015, 0.0, dt * 0.02 / 0.015]))
    last: list = [None, None]  # residual and Jacobian come from one pass: keep the last x's

    def both(x):
        key = x.tobytes()
        if last[0] != key:
            last[0], last[1] = key, output_error_residuals(x, trials, regs)
        return last[1]

    lo, hi = [0.0, -np.inf, -np.inf, -np.inf, -np.inf], [1.0 - 1e-9, np.inf, np.inf, np.inf, np.inf]
    best = None
    for s in starts:
        x0 = np.array(s, dtype=float)
        if not np.isfinite(x0).all():
            continue
        x0[0] = min(max(x0[0], 0.0), 1.0 - 1e-6)
        sol = optimize.least_squares(lambda x: both(x)[0], x0, jac=lambda x: both(x)[1], bounds=(lo, hi),
                                     x_scale="jac", method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=500)
        if best is None or sol.cost < best.cost:
            best = sol
    x = best.x
    try:
        return ThermalModel(float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(x[4]), dt_s=dt)
    except ParameterError as exc:  # the fit's result is the model: validated here, and only here
        raise DataError(f"the output-error fit of eq. (7) gives no valid model ({exc})") from None


def fit_angle(trials: list[PreparedTrial], k_s: float | None = None) -> AngleModel:
    """Output-error fit of eq. (1), camera rise to encoder angle, scaled by ``k_s``; DataError if no rise."""
    from scipy import optimize

    if not trials:
        raise DataError("no trials to fit")
    k_s = nominal_pair_stiffness() if k_s is None else float(k_s)
    if not k_s > 0:
        raise ParameterError(f"k_s must be > 0, got {k_s}")
    dt = trials[0].dt
    # start: static gain from the end of each heating phase, tau = 0.3 s
    ratios = []
    for p in trials:
        late = (p.time_s > 0.9 * p.time_s[np.argmax(p.dT)]) & (p.time_s <= p.time_s[np.argmax(p.dT)])
        if late.any() and np.mean(p.dT[late]) > 1.0:
            ratios.append(np.mean(p.theta[late]) / np.mean(p.dT[late]))
    g0 = float(np.median(ratios)) if ratios else 0.005
    if not g0 > 0:
        raise DataError("angle fit failed: the angle does not rise with temperature in these records")

    def fun(x):
        gain, tau = np.exp(x)
        model = AngleModel(c=gain, b=tau, k_s=1.0)
        return np.concatenate([simulate_angle(model, p.dT, dt) - p.theta for p in trials])

    sol = optimize.least_squares(fun, np.log([g0, 0.3]), method="lm", xtol=1e-12, ftol=1e-12)
    gain, tau = (float(v) for v in np.exp(sol.x))
    # gain = c/k_s, tau = b/k_s
    return AngleModel(c=gain * k_s, b=tau * k_s, k_s=k_s)


def fit_angle_softening(trials: list[PreparedTrial], k_s: float | None = None,
                        start: AngleModel | None = None) -> AngleModel:
    """Eq. (1) with a softening spring ``k_s (1 - beta dT)`` by output error, from ``start`` (:func:`fit_angle`)."""
    from scipy import optimize

    k_s = nominal_pair_stiffness() if k_s is None else float(k_s)
    linear = start if start is not None else fit_angle(trials, k_s=k_s)
    dt = trials[0].dt

    def fun(x):
        model = AngleModel(c=math.exp(x[0]), b=math.exp(x[1]), k_s=1.0,
                           softening_per_K=min(max(float(x[2]), 0.0), MAX_SOFTENING_PER_K))
        return np.concatenate([simulate_angle(model, p.dT, dt) - p.theta for p in trials])

    x0 = [math.log(linear.gain_rad_per_K), math.log(linear.time_constant_s), 0.0]
    sol = optimize.least_squares(fun, x0, bounds=([-np.inf, -np.inf, 0.0], [np.inf, np.inf, MAX_SOFTENING_PER_K]),
                                 xtol=1e-12, ftol=1e-12)
    gain, tau = math.exp(sol.x[0]), math.exp(sol.x[1])
    return AngleModel(c=gain * k_s, b=tau * k_s, k_s=k_s, softening_per_K=float(sol.x[2]))


@dataclass(frozen=True)
class FitQuality:
    """RMS errors: eq. (7) against the camera, eqs. (7)+(1) and eq. (1) from the camera against the encoder."""

    temperature_rmse_K: float
    angle_rmse_deg: float
    angle_from_camera_rmse_deg: float
    per_trial: dict[str, dict[str, float]] = field(default_factory=dict)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def evaluate(thermal: ThermalModel, angle: AngleModel, trials: list[PreparedTrial]) -> FitQuality:
    """Simulate the models on each trial: the RMS errors of :class:`FitQuality`."""
    names = ("temperature_rmse_K", "angle_rmse_deg", "angle_from_camera_rmse_deg")
    pooled: tuple[list, list, list] = ([], [], [])
    per = {}
    for p in trials:
        sim_T = simulate_thermal(thermal, p.dR, p.dV2)
        res = (sim_T - p.dT, np.degrees(simulate_angle(angle, sim_T, p.dt) - p.theta),
               np.degrees(simulate_angle(angle, p.dT, p.dt) - p.theta))
        for acc, r in zip(pooled, res):
            acc.append(r)
        per[p.name] = {n: _rms(r) for n, r in zip(names, res)}
    return FitQuality(*(_rms(np.concatenate(acc)) for acc in pooled), per)


@dataclass(frozen=True)
class IdentificationResult:
    """Eq. (7), eq. (1) (and with softening), their fit, the prepared trials and the records (``data``, None only
    by hand); ``memo`` keeps the Kalman design and angle-model selection made from them (empty in a copy)."""

    thermal: ThermalModel
    angle: AngleModel
    fit: FitQuality
    method: str
    R_o_ohm: float
    trials: tuple[PreparedTrial, ...] = field(repr=False)
    angle_softening: AngleModel | None = None
    fit_softening: FitQuality | None = None
    data: IdentificationData | None = field(default=None, repr=False, compare=False)
    memo: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def directory(self) -> Path | None:
        return None if self.data is None else self.data.directory

    def require_data(self, purpose: str) -> IdentificationData:
        if self.data is None:
            raise ProvenanceError(f"{purpose} needs the records this identification came from, and this "
                                  f"IdentificationResult has none: identify with tpf.identify(directory)")
        return self.data

    def to_json(self) -> dict[str, Any]:
        """The ``identify --json`` contract (keys may be added, never renamed)."""
        out: dict[str, Any] = dict(self.thermal.as_dict())
        out.update({"c": self.angle.c, "b": self.angle.b, "k_s": self.angle.k_s})
        out["fit"] = {"temperature_rmse_K": self.fit.temperature_rmse_K, "angle_rmse_deg": self.fit.angle_rmse_deg,
                      "angle_from_camera_rmse_deg": self.fit.angle_from_camera_rmse_deg}
        if self.angle_softening is not None and self.fit_softening is not None:
            a, f = self.angle_softening, self.fit_softening
            out["angle_softening"] = {"c": a.c, "b": a.b, "k_s": a.k_s, "softening_per_K": a.softening_per_K,
                                      "fit": {"angle_rmse_deg": f.angle_rmse_deg,
                                              "angle_from_camera_rmse_deg": f.angle_from_camera_rmse_deg}}
        out.update(method=self.method, R_o_ohm=self.R_o_ohm)
        if self.directory is not None:
            out["directory"] = str(self.directory)
        out["units"] = {"c": "N m/K", "b": "N m s/rad", "k_s": "N m/rad", "b1": "1", "b2": "K/ohm",
                        "b3": "K/V^2", "b4": "K/ohm^2", "b5": "K/(ohm V^2)", "softening_per_K": "1/K"}
        return out


def identify(source: IdentificationData | str | os.PathLike, method: str = "output_error") -> IdentificationResult:
    """Identify eq. (7) (``method``: ``"output_error"`` or ``"equation_error"``), eq. (1) and eq. (1) with
    softening from a directory in the data schema (:mod:`tpf.data`) or data already read."""
    data = read_records(source)
    trials = prepare_all(data)
    if method == "output_error":
        thermal = fit_thermal_output_error(trials)
    elif method == "equation_error":
        thermal = fit_thermal_equation_error(trials)
    else:
        raise ParameterError(f"unknown identification method {method!r}: use 'output_error' or 'equation_error'")
    angle = fit_angle(trials)
    fit = evaluate(thermal, angle, trials)
    softening = fit_angle_softening(trials, k_s=angle.k_s, start=angle)
    R_o = float(np.mean([p.R_o for p in trials]))
    return IdentificationResult(thermal=thermal, angle=angle, fit=fit, method=method, R_o_ohm=R_o,
                                trials=tuple(trials), angle_softening=softening,
                                fit_softening=evaluate(thermal, softening, trials), data=data)


@dataclass(frozen=True)
class TwoNodeFit:
    """The two-node model and amplifier offset [V] fitted to step trials; per trial the winding residual, its
    specified sigma, the fibre rise [K], the drive [V] and the ``R_o`` error [K]."""

    model: TwoNodeModel
    offset_V: float
    residual_K: tuple[np.ndarray, ...] = field(repr=False)
    sigma_K: tuple[np.ndarray, ...] = field(repr=False)
    fibre_K: tuple[np.ndarray, ...] = field(repr=False)
    excitation_V: tuple[np.ndarray, ...] = field(repr=False)
    names: tuple[str, ...] = field(repr=False)
    chi2_per_sample: float = float("nan")
    reference_error_K: tuple[float, ...] = field(default=(), repr=False)

    def rms_K(self, min_drive_V: float = 0.0) -> float:
        """RMS residual over samples driven at ``min_drive_V`` or more [K]."""
        e = np.concatenate([r[v >= min_drive_V] for r, v in zip(self.residual_K, self.excitation_V)])
        return float(np.sqrt(np.mean(e * e)))


def trial_signals(trial: Trial, sensor: SensorModel, v_rest: float):
    """Power above rest [W], bridge winding rise [K], its sigma [K], applied drive [V], and ``d, e``: under an
    amplifier offset ``b`` the rise becomes ``(rise + b d) / (1 + b e)``."""
    v_cmd = trial.excitation(v_rest)
    R = sensor.resistance(trial.v_out_V, v_cmd)
    if not np.isfinite(R).all() or (R <= 0).any():
        raise DataError(f"{trial.name}: eq. (14) gives a non-positive resistance")
    n = rest_rows(trial.v_in_V)
    R_o = float(np.mean(R[:n]))
    k = sensor.ohm_per_K(R_o)
    ve = sensor.applied_drive(v_cmd)
    power = heater_power(ve, R, sensor.bridge.R2_ohm)
    power = power - np.mean(power[:n])
    slope = sensor.resistance_slope(R, ve)  # an offset b moves R by slope * b, R_o by its rest mean
    rest = float(np.mean(slope[:n]))
    return power, (R - R_o) / k, slope * math.sqrt(sensor.voltage_variance_V2) / k, ve, (slope - rest) / k, rest / R_o


def _cannot_fit(data: IdentificationData, reason: object) -> FitError:
    return FitError(f"{data.directory}: the two-node model of the Kalman filter cannot be fitted to these records "
                    f"({reason}); no Kalman design can be made from them: use the proposed controller (eq. 7), "
                    f"or pass a KalmanDesign made elsewhere (design=)")


def _projected(d: np.ndarray, w2: np.ndarray) -> tuple[np.ndarray, float]:
    """``d`` less its inverse-variance weighted mean (a trial's reference error) and that mean."""
    beta = float(np.dot(d, w2) / np.sum(w2))
    return d - beta, beta


def identify_two_node(source: IdentificationData | str | os.PathLike, instruments: Instruments | None = None,
                      initial: TwoNodeModel | None = None) -> TwoNodeFit:
    """Fit :class:`~tpf.two_node.TwoNodeModel` and the amplifier offset to the bridge's winding rise (eq. 14). Output
    error, inverse-variance weighted by the specification (``instruments``), each trial's ``R_o`` error projected out,
    from ``initial`` (default 10 mJ/K, 6 mW/K, 30 mW/K, 5 mJ/K). FitError: no fit, no explained rise at drives >= 1 V,
    or a slow time constant beyond ten records."""
    from scipy import optimize

    data = read_records(source)
    info = data.rig
    if not data.trials:
        raise DataError(f"{data.directory}: no trials to fit")
    dt = info.sample_period_s
    sensor = SensorModel.from_instruments(info.bridge, instruments, ambient_C=info.ambient_C)
    init = initial if initial is not None else TwoNodeModel(0.01, 0.006, 0.03, 0.005, dt)
    sig0 = [trial_signals(t, sensor, info.v_min_V) for t in data.trials]
    power = [s[0] for s in sig0]
    scale = 1e-4  # the offset is searched in units of 0.1 mV

    def residuals(p):
        with np.errstate(over="ignore"):   # a trial step far out: inf parameters, refused by the model's check
            params = np.exp(p[:4])
        b, out = p[4] * scale, []
        for (w, _), s in zip(TwoNodeModel(*params, dt_s=dt).simulate_many(power, fibre=False), sig0):
            isg = 1.0 / s[2]
            out.append(_projected(w - (s[1] + b * s[4]) / (1.0 + b * s[5]), isg * isg)[0] * isg)
        return np.concatenate(out)

    x0 = np.r_[np.log([init.C_w_J_per_K, init.G_w_W_per_K, init.G_wf_W_per_K, init.C_f_J_per_K]), 0.0]
    try:  # a step far out: a model without finite discretisation (FitError) or parameters (ParameterError)
        sol = optimize.least_squares(residuals, x0, diff_step=1e-4)
        model = TwoNodeModel(*map(float, np.exp(sol.x[:4])), dt_s=dt)
        model.discrete()
    except (np.linalg.LinAlgError, FloatingPointError, ValueError) as exc:
        raise _cannot_fit(data, f"{type(exc).__name__}: {exc}") from None
    if not sol.success:
        raise _cannot_fit(data, f"the fit did not converge: {sol.message}")
    offset = float(sol.x[4] * scale)
    try:  # final residuals with eq. (14) exactly at the identified offset
        final = [trial_signals(t, replace(sensor, offset_V=offset), info.v_min_V) for t in data.trials]
    except DataError as exc:
        raise _cannot_fit(data, f"at the fitted offset of {1e3 * offset:.3g} mV, {exc}") from None
    sims = model.simulate_many([f[0] for f in final])
    res, betas = zip(*(_projected(w - f[1], 1.0 / (f[2] * f[2])) for (w, _), f in zip(sims, final)))
    sig = tuple(f[2] for f in final)
    chi2 = float(np.mean(np.concatenate([(r / s) ** 2 for r, s in zip(res, sig)])))
    strong = [f[3] >= 1.0 for f in final]  # where the bridge reads well the fit must explain the rise
    rise = np.concatenate([f[1][m] for f, m in zip(final, strong)])
    miss = np.concatenate([r[m] for r, m in zip(res, strong)])
    if rise.size == 0 or not np.sqrt(np.mean(miss * miss)) < 0.5 * np.sqrt(np.mean(rise * rise)):
        raise _cannot_fit(data, "the fitted model does not explain the winding's rise the bridge measured "
                                "(residual RMS at drives >= 1 V not below half the measured rise)")
    longest = max(float(t.time_s[-1] - t.time_s[0]) for t in data.trials)
    slow = model.time_constants_s()[0]
    if not slow < 10.0 * longest:
        raise _cannot_fit(data, f"its slow time constant, {slow:.3g} s, is not identified by records of at most "
                                f"{longest:.0f} s")
    return TwoNodeFit(model=model, offset_V=offset, residual_K=tuple(res), sigma_K=sig,
                      fibre_K=tuple(f for _, f in sims), excitation_V=tuple(f[3] for f in final),
                      names=tuple(t.name for t in data.trials), chi2_per_sample=chi2, reference_error_K=tuple(betas))


def process_noise_from_residuals(fit: TwoNodeFit) -> float:
    """Variance ``q_P`` [W^2 per step] of white power noise: ``gamma(1) = q_P c A Sigma c^T``, from the winding
    residual's lag-one autocovariance (unbiased by white measurement noise). DataError if ``gamma(1) <= 0``."""
    from scipy import linalg

    a, b = fit.model.discrete()
    gain = float((a @ linalg.solve_discrete_lyapunov(a, np.outer(b, b)))[0, 0])
    num = den = 0.0
    for e, s in zip(fit.residual_K, fit.sigma_K):
        w = 1.0 / (s[1:] * s[:-1]) ** 2
        num += float(np.sum(w * e[1:] * e[:-1]))
        den += float(np.sum(w))
    g1 = num / den
    if not g1 > 0:
        raise DataError(f"the residuals' lag-one autocovariance is {g1:.3g} K^2: no model error to speak of")
    return g1 / gain

