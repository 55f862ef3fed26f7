"""The angle model's structure chosen by leave-one-voltage-out validation: of :data:`CANDIDATES` within
:data:`SELECTION_TOLERANCE` of the lowest pooled error, the fewest-parameter one, fitted on every record."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .data.schema import IdentificationData
from .errors import DataError, ParameterError
from .identify import PreparedTrial, fit_angle, fit_angle_softening, nominal_pair_stiffness, prepare_all, read_records
from .models import simulate_angle
from .params import MAX_SOFTENING_PER_K, QUADRATIC_RANGE_PER_K, AngleModel

__all__ = ["CANDIDATES", "CANDIDATE_TERMS", "SELECTION_TOLERANCE", "ModelSelection", "select_angle_model",
           "fit_candidate", "n_parameters"]

#: The terms each candidate adds to eq. (1) (:class:`~tpf.params.AngleModel`): a softening spring, a quadratic
#: torque ``c (dT + q dT^2)``, a second, slow time constant.
CANDIDATE_TERMS: dict[str, tuple[str, ...]] = {
    "eq1": (), "softening": ("softening",), "quadratic": ("quadratic",), "slow": ("slow",),
    "softening+slow": ("softening", "slow"), "quadratic+slow": ("quadratic", "slow")}
#: The candidate structures, simplest first (the order of the table; ties go to the simpler).
CANDIDATES: tuple[str, ...] = tuple(CANDIDATE_TERMS)
#: Relative margin of the validation error within which the simpler candidate is preferred.
SELECTION_TOLERANCE = 0.02
#: Range of the slow mode's time constant [s]: ten times eq. (1)'s lag to about four times the 70 s record.
SLOW_TIME_RANGE_S = (3.0, 300.0)


def _model(x: np.ndarray, terms: tuple[str, ...], k_s: float) -> AngleModel:
    gain, tau = math.exp(x[0]), math.exp(x[1])
    kw: dict[str, float] = {}
    i = 2
    if "softening" in terms:
        kw["softening_per_K"] = min(max(float(x[i]), 0.0), MAX_SOFTENING_PER_K)
        i += 1
    if "quadratic" in terms:
        kw["quadratic_per_K"] = min(max(float(x[i]), QUADRATIC_RANGE_PER_K[0]), QUADRATIC_RANGE_PER_K[1])
        i += 1
    if "slow" in terms:
        kw["slow_gain_rad_per_K"] = max(float(x[i]), 0.0)
        kw["slow_time_s"] = math.exp(x[i + 1])
    return AngleModel(c=gain * k_s, b=tau * k_s, k_s=k_s, **kw)


def fit_candidate(name: str, trials: list[PreparedTrial], k_s: float | None = None,
                  linear: AngleModel | None = None) -> AngleModel:
    """Output-error fit of candidate ``name``, from eq. (1)'s fit ``linear`` with added terms at zero
    (the slow mode at a tenth of the gain and 20 s)."""
    from scipy import optimize

    if name not in CANDIDATE_TERMS:
        raise ParameterError(f"unknown angle-model candidate {name!r}: choose one of {', '.join(CANDIDATES)}")
    if not trials:
        raise DataError("no trials to fit")
    k_s = nominal_pair_stiffness() if k_s is None else float(k_s)
    terms = CANDIDATE_TERMS[name]
    linear = fit_angle(trials, k_s=k_s) if linear is None else linear
    if not terms:
        return linear
    if terms == ("softening",):  # the one fit of eq. (1) with the softening spring
        return fit_angle_softening(trials, k_s=k_s, start=linear)
    dt, x0 = trials[0].dt, [math.log(linear.gain_rad_per_K), math.log(linear.time_constant_s)]
    lo, hi = [-np.inf, -np.inf], [np.inf, np.inf]
    if "softening" in terms:
        x0.append(0.0), lo.append(0.0), hi.append(MAX_SOFTENING_PER_K)
    if "quadratic" in terms:
        x0.append(0.0), lo.append(QUADRATIC_RANGE_PER_K[0]), hi.append(QUADRATIC_RANGE_PER_K[1])
    if "slow" in terms:
        x0 += [0.1 * linear.gain_rad_per_K, math.log(20.0)]
        lo += [0.0, math.log(SLOW_TIME_RANGE_S[0])]
        hi += [np.inf, math.log(SLOW_TIME_RANGE_S[1])]
    x0, theta = np.clip(np.asarray(x0, dtype=float), lo, hi), np.concatenate([p.theta for p in trials])

    def fun(x):
        model = _model(x, terms, 1.0)
        return np.concatenate([simulate_angle(model, p.dT, dt) for p in trials]) - theta

    sol = optimize.least_squares(fun, x0, bounds=(lo, hi), xtol=1e-10, ftol=1e-10)
    return _model(sol.x, terms, k_s)


def n_parameters(name: str) -> int:
    """Free parameters of candidate ``name`` (eq. 1: ``c/b``, ``k_s/b``)."""
    return 2 + sum(2 if t == "slow" else 1 for t in CANDIDATE_TERMS[name])


def _rms_deg(model: AngleModel, trials: list[PreparedTrial]) -> float:
    res = np.concatenate([simulate_angle(model, p.dT, p.dt) - p.theta for p in trials])
    return float(np.degrees(np.sqrt(np.mean(res * res))))


@dataclass(frozen=True)
class ModelSelection:
    """Per candidate the validation error [deg] (pooled and per voltage left out) and the fit error on every
    record; the ``choice``, its ``model``, and every candidate's fit on every record."""

    candidates: tuple[str, ...]
    validation_rmse_deg: dict[str, float]
    per_voltage_rmse_deg: dict[str, dict[float, float]]
    fit_rmse_deg: dict[str, float]
    choice: str
    model: AngleModel
    models: dict[str, AngleModel] = field(repr=False)
    voltages: tuple[float, ...] = ()

    def to_json(self) -> dict[str, Any]:
        m = self.model
        return {"choice": self.choice, "candidates": list(self.candidates),
                "validation_rmse_deg": dict(self.validation_rmse_deg), "fit_rmse_deg": dict(self.fit_rmse_deg),
                "per_voltage_rmse_deg": {n: {f"{v:g}": e for v, e in d.items()}
                                         for n, d in self.per_voltage_rmse_deg.items()},
                "model": {"c": m.c, "b": m.b, "k_s": m.k_s, "softening_per_K": m.softening_per_K,
                          "quadratic_per_K": m.quadratic_per_K, "slow_gain_rad_per_K": m.slow_gain_rad_per_K,
                          "slow_time_s": m.slow_time_s}}


def select_angle_model(source: IdentificationData | str | os.PathLike,
                       candidates: tuple[str, ...] = CANDIDATES) -> ModelSelection:
    """Choose the angle model's structure from records by leave-one-voltage-out validation. ParameterError for an
    unknown candidate; DataError for records at fewer than three voltages."""
    data = read_records(source)
    unknown = [n for n in candidates if n not in CANDIDATE_TERMS]
    if unknown or not candidates:
        raise ParameterError(f"unknown angle-model candidates {unknown}: choose from {', '.join(CANDIDATES)}")
    trials = prepare_all(data)
    voltages = tuple(sorted({p.v_ref for p in trials}))
    if len(voltages) < 3:
        raise DataError(f"{data.directory}: leave-one-voltage-out validation needs records at three voltages or "
                        f"more, found {len(voltages)}")
    k_s = nominal_pair_stiffness()
    folds = {v: ([p for p in trials if p.v_ref != v], [p for p in trials if p.v_ref == v]) for v in voltages}
    start = {v: fit_angle(train, k_s=k_s) for v, (train, _) in folds.items()}  # eq. (1): every candidate's start
    per: dict[str, dict[float, float]] = {}
    pooled: dict[str, float] = {}
    for name in candidates:
        sq, count, per[name] = 0.0, 0, {}
        for v, (train, test) in folds.items():
            e = _rms_deg(fit_candidate(name, train, k_s, linear=start[v]), test)
            per[name][v] = e
            n = sum(len(p.theta) for p in test)
            sq += e * e * n
            count += n
        pooled[name] = math.sqrt(sq / count)
    linear = fit_angle(trials, k_s=k_s)
    models = {n: fit_candidate(n, trials, k_s, linear=linear) for n in candidates}
    fit = {n: _rms_deg(m, trials) for n, m in models.items()}
    best = min(pooled.values())
    near = [n for n in candidates if pooled[n] <= best * (1.0 + SELECTION_TOLERANCE)]
    choice = min(near, key=lambda n: (n_parameters(n), candidates.index(n)))
    return ModelSelection(candidates=tuple(candidates), validation_rmse_deg=pooled, per_voltage_rmse_deg=per,
                          fit_rmse_deg=fit, choice=choice, model=models[choice], models=models, voltages=voltages)
