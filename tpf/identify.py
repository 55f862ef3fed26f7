"""Identification of eq. (7) and eq. (1) from step records (section III.B).

Two fits of the thermal model are offered:

* **output error** (:func:`fit_thermal_output_error`): run eq. (7)
  recursively from the measured resistance and input, and minimise the
  squared difference between its output and the camera's temperature rise.
  The paper names only its solver (the generalised reduced gradient method),
  not its objective; output error is our choice, the fit the controller needs,
  because the controller also runs eq. (7) recursively on its own output;
* **equation error** (:func:`fit_thermal_equation_error`): ordinary least
  squares of ``dT_k`` on ``dT_{k-1}`` (the *measured* previous value) and the
  other regressors. It is linear and instant, but biased by the camera's noise
  in the regressor ``dT_{k-1}`` and optimises one-step prediction, which at
  100 Hz says little about a simulation over thousands of steps.

The angle model is fitted by output error from the camera's temperature rise to
the encoder angle. Only ``c/b`` and ``k_s/b`` can be identified from angle and
temperature records (scaling ``c``, ``b`` and ``k_s`` together changes no
prediction of eq. 2); the scale is fixed by setting ``k_s`` to the passive
stiffness of the two fibres computed from their geometry and a handbook shear
modulus, :func:`nominal_pair_stiffness`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize, signal

from .data.schema import IdentificationData, Trial, read_directory
from .errors import DataError, ParameterError, ProvenanceError
from .models import bridge_resistance, r2_voltage, simulate_angle, simulate_thermal
from .params import MAX_SOFTENING_PER_K, AngleModel, Bridge, FibreParams, ThermalModel

__all__ = [
    "PreparedTrial",
    "prepare_trial",
    "nominal_pair_stiffness",
    "fit_thermal_output_error",
    "fit_thermal_equation_error",
    "fit_angle",
    "fit_angle_softening",
    "identify_angle_softening",
    "FitQuality",
    "evaluate",
    "IdentificationResult",
    "identify",
    "holdout_validation",
]


def nominal_pair_stiffness(fibre: FibreParams | None = None) -> float:
    """Passive torsional stiffness of the antagonistic pair, ``2 G J / L`` [N m/rad].

    Computed from the paper's fibre geometry and a handbook shear modulus of
    0.5 GPa: this is what fixes the scale of ``c, b, k_s``.
    """
    fibre = fibre if fibre is not None else FibreParams()
    return 2.0 * fibre.torsion_stiffness_Nm_per_rad


@dataclass(frozen=True)
class PreparedTrial:
    """One trial turned into the signals of eqs. (1) and (7).

    Attributes
    ----------
    dR, dV2
        ``R_k - R_o`` [ohm] (eq. 14) and ``V_k^2 - V_o^2`` [V^2] with V the
        R2 voltage during the interval ending at ``t_k``.
    dT
        Camera temperature rise above its rest mean [K].
    theta
        Encoder angle [rad] minus its rest mean.
    R_o, V_o, T_o
        Rest values (means over the rows before the drive first changes).
    """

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


def _rest_rows(v_in: np.ndarray) -> int:
    """Number of leading rows before the drive first changes (at least 1)."""
    changed = np.nonzero(v_in != v_in[0])[0]
    return int(changed[0]) if changed.size else len(v_in)


def prepare_trial(trial: Trial, bridge: Bridge, v_rest: float, dt: float) -> PreparedTrial:
    """Compute ``dR, dV2, dT, theta`` for one trial (see :class:`PreparedTrial`)."""
    v_e = trial.excitation(v_rest)
    if (v_e <= 0).any():
        raise DataError(f"{trial.name}: the bridge must be driven at every sample (v_in > 0), "
                        f"found v_in <= 0 at {int((v_e <= 0).sum())} row(s)")
    R = bridge_resistance(trial.v_out_V, v_e, bridge)
    if not np.isfinite(R).all() or (R <= 0).any():
        raise DataError(f"{trial.name}: eq. (14) gives a non-positive resistance; "
                        f"check v_out_V and the resistors in rig.json")
    n_rest = _rest_rows(trial.v_in_V)
    R_o = float(np.mean(R[:n_rest]))
    V_o = float(v_rest * bridge.R2_ohm / (R_o + bridge.R2_ohm))
    V = r2_voltage(v_e, R, bridge.R2_ohm)
    T_o = float(np.mean(trial.temperature_C[:n_rest]))
    theta = np.radians(trial.angle_deg - np.mean(trial.angle_deg[:n_rest]))
    return PreparedTrial(name=trial.name, v_ref=trial.v_ref, trial=trial.trial, dt=dt, time_s=trial.time_s,
                         R=R, dR=R - R_o, dV2=V * V - V_o * V_o, dT=trial.temperature_C - T_o,
                         theta=theta, R_o=R_o, V_o=V_o, T_o=T_o)


def _prepare_all(data: IdentificationData) -> list[PreparedTrial]:
    return [prepare_trial(t, data.rig.bridge, data.rig.v_min_V, data.rig.sample_period_s) for t in data.trials]


def _regressors(p: PreparedTrial) -> np.ndarray:
    """Columns ``dR, dV2, dR^2, dR dV2`` of eq. (7)."""
    return np.column_stack([p.dR, p.dV2, p.dR * p.dR, p.dR * p.dV2])


# --------------------------------------------------------------------------- thermal fits
def fit_thermal_equation_error(trials: list[PreparedTrial]) -> ThermalModel:
    """Least-squares fit of eq. (7) with the measured ``dT_{k-1}`` as a regressor."""
    return ThermalModel(*map(float, _equation_error_coefficients(trials)), dt_s=trials[0].dt)


def _equation_error_coefficients(trials: list[PreparedTrial]) -> np.ndarray:
    """``b1..b5`` of the equation-error fit, not yet validated as a model.

    On noisy records the estimate is biased (the noisy ``dT_{k-1}``
    regressor) and may even have ``b3 <= 0``; as a start value of the
    output-error fit it need not be a valid model, only the fit's result is.
    """
    rows, target = [], []
    for p in trials:
        reg = _regressors(p)
        rows.append(np.column_stack([p.dT[:-1], reg[1:]]))
        target.append(p.dT[1:])
    A = np.vstack(rows)
    y = np.concatenate(target)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    b1 = float(np.clip(coef[0], 0.0, 1.0 - 1e-9))
    return np.array([b1, *map(float, coef[1:])])


def _oe_residuals_and_jac(x: np.ndarray, trials: list[PreparedTrial], regs: list[np.ndarray]):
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
    """Output-error fit of eq. (7): minimise ``sum (sim_k - dT_k)^2`` over all trials.

    The simulation starts from ``dT = 0`` at each record's first row and is
    driven by the measured ``dR`` and ``dV2``; the exact Jacobian is itself a
    recursive filter, so the fit is a bounded Gauss-Newton (trust-region
    reflective) iteration. Two starts are tried, the equation-error estimate
    and a physical one (``tau = 3 s``, power-only input), and the better kept.
    """
    if not trials:
        raise DataError("no trials to fit")
    regs = [_regressors(p) for p in trials]
    starts = []
    if initial is not None:
        starts.append(np.array([initial.b1, initial.b2, initial.b3, initial.b4, initial.b5]))
    ee = _equation_error_coefficients(trials)  # a start value, not a model: not validated
    ee[0] = min(ee[0], 0.999)
    starts.append(ee)
    dt = trials[0].dt
    # physical start: C = 0.015 J/K, tau = 3 s, P = V^2 R / R2^2 (b3 ~ dt R_o/(C R2^2))
    starts.append(np.array([float(np.exp(-dt / 3.0)), 0.0, dt * 0.02 / 0.015, 0.0, dt * 0.02 / 0.015]))
    best = None
    for s in starts:
        x0 = np.array(s, dtype=float)
        if not np.isfinite(x0).all():
            continue
        x0[0] = min(max(x0[0], 0.0), 1.0 - 1e-6)

        def fun(x):
            return _oe_residuals_and_jac(x, trials, regs)[0]

        def jac(x):
            return _oe_residuals_and_jac(x, trials, regs)[1]

        lo = [0.0, -np.inf, -np.inf, -np.inf, -np.inf]
        hi = [1.0 - 1e-9, np.inf, np.inf, np.inf, np.inf]
        sol = optimize.least_squares(fun, x0, jac=jac, bounds=(lo, hi), x_scale="jac", method="trf",
                                     xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=500)
        if best is None or sol.cost < best.cost:
            best = sol
    x = best.x
    try:
        return ThermalModel(float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(x[4]), dt_s=dt)
    except ParameterError as exc:  # the fit's result is the model: validated here, and only here
        raise DataError(f"the output-error fit of eq. (7) gives no valid model ({exc})") from None


# --------------------------------------------------------------------------- angle fit
def fit_angle(trials: list[PreparedTrial], k_s: float | None = None) -> AngleModel:
    """Output-error fit of eq. (1) from the camera's temperature rise to the encoder angle.

    Fits ``c/b`` and ``k_s/b``; ``k_s`` is then fixed to ``k_s``
    (default :func:`nominal_pair_stiffness`), which sets ``b`` and ``c``.
    """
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
    """Output-error fit of eq. (1) with a softening spring, ``k_s (1 - beta dT)``, camera rise to encoder angle.

    The paper's eq. (1) has one stiffness; a nylon fibre's shear modulus, and
    with it the torsional stiffness, falls as it warms, so the static gain
    ``c / (k_s (1 - beta dT))`` grows with the rise. The step records at five
    voltages reach different rises and so fix ``beta`` together with
    ``c/b`` and ``k_s/b`` (started from the linear fit, ``start``, default
    :func:`fit_angle`). ``k_s`` sets the scale as there.
    """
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


# --------------------------------------------------------------------------- evaluation
@dataclass(frozen=True)
class FitQuality:
    """How well the identified models reproduce records.

    Attributes
    ----------
    temperature_rmse_K
        Eq. (7) simulated from the measured ``dR``, ``dV2`` against the camera.
    angle_rmse_deg
        The whole chain: eq. (7) simulated, then eq. (1), against the encoder.
    angle_from_camera_rmse_deg
        Eq. (1) driven by the camera's temperature, against the encoder.
    per_trial
        The same three figures for each trial, by file name.
    """

    temperature_rmse_K: float
    angle_rmse_deg: float
    angle_from_camera_rmse_deg: float
    per_trial: dict[str, dict[str, float]] = field(default_factory=dict)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def evaluate(thermal: ThermalModel, angle: AngleModel, trials: list[PreparedTrial]) -> FitQuality:
    """Simulate the models on each trial and report RMS errors (see :class:`FitQuality`)."""
    t_res, a_res, c_res, per = [], [], [], {}
    for p in trials:
        sim_T = simulate_thermal(thermal, p.dR, p.dV2)
        sim_th = simulate_angle(angle, sim_T, p.dt)
        cam_th = simulate_angle(angle, p.dT, p.dt)
        rt, ra, rc = sim_T - p.dT, np.degrees(sim_th - p.theta), np.degrees(cam_th - p.theta)
        t_res.append(rt)
        a_res.append(ra)
        c_res.append(rc)
        per[p.name] = {"temperature_rmse_K": _rms(rt), "angle_rmse_deg": _rms(ra),
                       "angle_from_camera_rmse_deg": _rms(rc)}
    return FitQuality(_rms(np.concatenate(t_res)), _rms(np.concatenate(a_res)), _rms(np.concatenate(c_res)), per)


@dataclass(frozen=True)
class IdentificationResult:
    """Identified models, their fit, and the records they came from (provenance).

    Everything a controller takes from identification comes from here: eq.
    (7) (:attr:`thermal`), eq. (1) (:attr:`angle`), the predictive
    controllers' angle model (chosen from :attr:`data` by
    :func:`tpf.control.factory.predictive_angle_model`) and, through
    :attr:`data`, the records a Kalman design is fitted to
    (:func:`tpf.control.kalman.design_kalman` accepts this object).

    Attributes
    ----------
    thermal, angle
        Eq. (7) and the paper's eq. (1).
    fit
        How well they reproduce the records.
    method
        The thermal fit (``"output_error"`` or ``"equation_error"``).
    R_o_ohm
        Mean rest resistance of the trials.
    trials
        The prepared trials the models were fitted to.
    angle_softening, fit_softening
        Eq. (1) with a softening spring, fitted to the same records, and its fit.
    data
        The records themselves (:class:`~tpf.data.schema.IdentificationData`:
        the directory, its ``rig.json`` and the trials); ``None`` only for a
        result built by hand, which then cannot give a Kalman design.
    memo
        Designs derived from :attr:`data` by the layers above (the Kalman
        design), kept so that they are made once per identification; a copy
        made with :func:`dataclasses.replace` starts with an empty one.
    """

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
        """The directory the records were read from (``None`` if unknown)."""
        return None if self.data is None else self.data.directory

    def require_data(self, purpose: str) -> IdentificationData:
        """:attr:`data`, or a :class:`~tpf.errors.ProvenanceError` saying that ``purpose`` needs the records."""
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
        out["method"] = self.method
        out["R_o_ohm"] = self.R_o_ohm
        if self.directory is not None:
            out["directory"] = str(self.directory)
        out["units"] = {"c": "N m/K", "b": "N m s/rad", "k_s": "N m/rad", "b1": "1", "b2": "K/ohm",
                        "b3": "K/V^2", "b4": "K/ohm^2", "b5": "K/(ohm V^2)", "softening_per_K": "1/K"}
        return out

    def plot(self, trial_names=None, ax=None):
        """Measured against simulated temperature and angle for some trials."""
        import matplotlib.pyplot as plt

        trials = [p for p in self.trials if trial_names is None or p.name in trial_names]
        if ax is None:
            fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        else:
            fig = ax[0].figure
        for p in trials:
            sim_T = simulate_thermal(self.thermal, p.dR, p.dV2)
            sim_th = simulate_angle(self.angle, sim_T, p.dt)
            line, = ax[0].plot(p.time_s, p.dT, lw=0.6, alpha=0.6)
            ax[0].plot(p.time_s, sim_T, color=line.get_color(), lw=1.5, ls="--")
            ax[1].plot(p.time_s, np.degrees(p.theta), color=line.get_color(), lw=0.6, alpha=0.6)
            ax[1].plot(p.time_s, np.degrees(sim_th), color=line.get_color(), lw=1.5, ls="--")
        ax[0].set_ylabel("temperature rise [K]")
        ax[1].set_ylabel("angle [deg]")
        ax[1].set_xlabel("time [s]")
        ax[0].set_title(f"{self.method} fit: measured (thin) and simulated (dashed)")
        fig.tight_layout()
        return fig


def identify(source: IdentificationData | str | os.PathLike, method: str = "output_error") -> IdentificationResult:
    """Identify ``b1..b5`` and ``c, b, k_s`` from a directory in the data schema.

    Parameters
    ----------
    source
        A directory (see :mod:`tpf.data`) or data already read.
    method
        ``"output_error"`` (default, see the module docstring) or ``"equation_error"``.
    """
    data = source if isinstance(source, IdentificationData) else read_directory(Path(source))
    trials = _prepare_all(data)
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


def identify_angle_softening(source: IdentificationData | str | os.PathLike) -> AngleModel:
    """Eq. (1) with the softening spring from a directory in the data schema, without the thermal fit.

    The same model as ``identify(source).angle_softening`` (the same trials,
    the same linear start, the same fit), for callers that need only it.
    """
    data = source if isinstance(source, IdentificationData) else read_directory(Path(source))
    return fit_angle_softening(_prepare_all(data))


def holdout_validation(source: IdentificationData | str | os.PathLike, held_out: int = 3,
                       method: str = "output_error") -> dict[str, Any]:
    """Fit on all trials but number ``held_out`` of each voltage; evaluate on those held out.

    Returns a dict with the models fitted on the training trials and a
    :class:`FitQuality` for each of the training and held-out sets.
    """
    data = source if isinstance(source, IdentificationData) else read_directory(Path(source))
    numbers = sorted({t.trial for t in data.trials})
    if held_out not in numbers or len(numbers) < 2:
        raise DataError(f"{data.directory}: hold-out needs trial {held_out} and at least one other trial")
    train = data.select([n for n in numbers if n != held_out])
    test = data.select([held_out])
    result = identify(train, method=method)
    test_trials = _prepare_all(test)
    return {"thermal": result.thermal, "angle": result.angle, "train": result.fit,
            "test": evaluate(result.thermal, result.angle, test_trials)}
