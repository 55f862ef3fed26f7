"""Chapter 5's studies of the identification: hold-out, bootstrap, the b1-b2 valley, synthetic records.

Built on :mod:`tpf.identify` and :mod:`tpf.uncertainty` (their public names only).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Sequence

import numpy as np

from tpf.data import IdentificationData
from tpf.errors import DataError
from tpf.identify import (PreparedTrial, evaluate, fit_angle, fit_angle_softening, fit_thermal_output_error, identify,
                          prepare_all, read_records, regressors)
from tpf.models import simulate_angle, simulate_thermal
from tpf.params import AngleModel, ThermalModel
from tpf.selection import ModelSelection, n_parameters
from tpf.uncertainty import Uncertainty

__all__ = ["identify_angle_softening", "holdout_validation", "bootstrap_over_trials", "profile_b1",
           "combination_errors", "synthetic_trials", "selection_rows", "selection_table"]


def identify_angle_softening(source: IdentificationData | str) -> AngleModel:
    """``identify(source).angle_softening`` without the thermal fit."""
    return fit_angle_softening(prepare_all(read_records(source)))


def holdout_validation(source: IdentificationData | str, held_out: int = 3,
                       method: str = "output_error") -> dict[str, Any]:
    """Fit on all trials but number ``held_out`` of each voltage and evaluate on those held out.

    Returns ``{"thermal", "angle"}`` of the training fit and ``{"train", "test"}`` :class:`~tpf.identify.FitQuality`.
    """
    data = read_records(source)
    numbers = sorted({t.trial for t in data.trials})
    if held_out not in numbers or len(numbers) < 2:
        raise DataError(f"{data.directory}: hold-out needs trial {held_out} and at least one other trial")
    result = identify(data.select([n for n in numbers if n != held_out]), method=method)
    return {"thermal": result.thermal, "angle": result.angle, "train": result.fit,
            "test": evaluate(result.thermal, result.angle, prepare_all(data.select([held_out])))}


def bootstrap_over_trials(trials: Sequence[PreparedTrial], thermal: ThermalModel, angle: AngleModel,
                          n_resamples: int = 50, seed: int = 0) -> dict[str, np.ndarray]:
    """Refit on resamples of whole trials, stratified by voltage (drawn with replacement).

    Returns ``{"thermal": (n, 5) b1..b5, "angle": (n, 2) c/k_s, b/k_s}``.
    """
    rng = np.random.default_rng(seed)
    by_v: dict[float, list[PreparedTrial]] = {}
    for p in trials:
        by_v.setdefault(p.v_ref, []).append(p)
    th_rows, an_rows = [], []
    for _ in range(int(n_resamples)):
        sample = [g[i] for g in by_v.values() for i in rng.integers(0, len(g), len(g))]
        th, an = fit_thermal_output_error(sample, initial=thermal), fit_angle(sample, k_s=angle.k_s)
        th_rows.append([th.b1, th.b2, th.b3, th.b4, th.b5])
        an_rows.append([an.gain_rad_per_K, an.time_constant_s])
    return {"thermal": np.array(th_rows), "angle": np.array(an_rows)}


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


def combination_errors(unc: Uncertainty, robust: bool = True) -> list[tuple[np.ndarray, float]]:
    """The independent combinations ``sum_i d_i z_i`` of ``z_i = (x_i - x_i^hat) / se_i``, best determined first.

    The eigenvectors ``d`` of the correlation matrix (unit norm, largest entry positive) and the square root of
    each eigenvalue, its standard error in the same units.
    """
    w, v = np.linalg.eigh(unc.correlation(robust))
    out = []
    for k in np.argsort(w):
        d = v[:, k] * np.sign(v[np.argmax(np.abs(v[:, k])), k])
        out.append((d, float(np.sqrt(max(w[k], 0.0)))))
    return out


def synthetic_trials(template: Sequence[PreparedTrial], thermal: ThermalModel, angle: AngleModel,
                     camera_noise_K: float, encoder_noise_deg: float, seed: int) -> list[PreparedTrial]:
    """The drive of ``template`` through eq. (7) and eq. (1) of known coefficients, plus white noise.

    The rise is ``thermal`` simulated plus ``camera_noise_K``; the angle is eq. (1) of the noise-free rise plus
    ``encoder_noise_deg``.
    """
    rng = np.random.default_rng(seed)
    out = []
    for p in template:
        dT = simulate_thermal(thermal, p.dR, p.dV2)
        theta = simulate_angle(angle, dT, p.dt)
        out.append(replace(p, dT=dT + camera_noise_K * rng.standard_normal(dT.size),
                           theta=theta + np.radians(encoder_noise_deg) * rng.standard_normal(dT.size)))
    return out


def selection_rows(sel: ModelSelection) -> list[dict[str, Any]]:
    """One row per candidate: parameters, validation and fit errors, chosen."""
    return [{"candidate": n, "parameters": n_parameters(n), "validation_rmse_deg": sel.validation_rmse_deg[n],
             "fit_rmse_deg": sel.fit_rmse_deg[n], "chosen": n == sel.choice} for n in sel.candidates]


def selection_table(sel: ModelSelection, digits: int = 4) -> str:
    """:func:`selection_rows` as a plain-text table."""
    lines = [f"{'candidate':<16}{'params':>7}{'LOVO RMS [deg]':>16}{'fit RMS [deg]':>15}  chosen"]
    for r in selection_rows(sel):
        lines.append(f"{r['candidate']:<16}{r['parameters']:>7}{r['validation_rmse_deg']:>16.{digits}f}"
                     f"{r['fit_rmse_deg']:>15.{digits}f}  {'*' if r['chosen'] else ''}")
    return "\n".join(lines)
