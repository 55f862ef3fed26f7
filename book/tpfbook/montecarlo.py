"""Robustness: the controllers on rigs they were not identified on.

The paper identifies its models in a thermostatic chamber at 25 degC "because
when the ambient temperature changes, all the identified parameters would be
changed" (section III), and claims that updating the feed-forward with the
measured resistance, eq. (8) with the measured ``dR_k``, "makes it possible
for the controller to be robust for the change in temperature of the
environment" (section II.C). Two studies test this on the simulated rig, with
the models identified at 25 degC throughout:

* :func:`ambient_study`: the chamber at 20 to 35 degC (``VirtualRig(ambient=...)``:
  the air, the radiative surroundings and the rest temperature change; the
  fibres' torque-free temperature, a property of the heat-set twist, stays at
  25 degC). Beside the paper's controllers it runs the variants that isolate
  the claim (:class:`tpf.control.variants.VariantController`): eq. (8) with ``dR = 0``
  (the feed-forward blind to the heater), with the ``dR`` the copper law
  predicts on the desired trajectory, and the proposed controller with ``R_o``
  fixed at its identification value instead of re-measured at rest before
  every run.
* :func:`monte_carlo`: rigs whose physical parameters (:data:`DRIFTABLE`) are
  each drifted by up to +-20 % (uniformly, independently, from a seeded
  :class:`numpy.random.Generator`), the fibre-to-fibre and set-up-to-set-up
  variation a controller identified on one fibre would meet on the next.

Both are batched (:mod:`tpf.batch`); controllers that the batch cannot
simulate (Kalman, antagonistic) run one at a time (:func:`tpfbook.sweep.run_single`).
The rig is simulated.
"""

from __future__ import annotations

import functools
import json
import math
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from tpf import (AngleModel, ControllerSpec, EstimatorOptions, ParameterError, RigParams, RunSpec, ThermalModel,
                 build_controller, generate_identification_data, identify, paper)
from tpf.control.antagonistic import make_antagonistic_controller
from tpf.control.kalman import design_kalman, make_kalman_controller
from tpf.data import atomic_write_text
from tpf.errors import DataError, MissingFileError, ProvenanceError
from tpf.progress import ProgressLike, open_bar
from ._paths import book_data_path
from .batchtools import parallel_batch
from .sweep import resolve_controllers, run_single_jobs

__all__ = [
    "Drift",
    "DRIFTABLE",
    "DEFAULT_AMBIENTS",
    "drift_params",
    "drifted_rigs",
    "robustness_controllers",
    "AmbientStudy",
    "ambient_study",
    "MonteCarloStudy",
    "monte_carlo",
    "distribution_summary",
    "angle_gain_factor",
    "MC_EXTRAS_PATH",
    "MC_EXTRAS_COMMAND",
    "MC_PREDICTIVE_PATH",
    "MC_PREDICTIVE_COMMAND",
    "predictive_monte_carlo",
    "identified_on_rig",
    "REIDENTIFIED_MPC",
    "save_monte_carlo",
    "load_monte_carlo",
    "extras_monte_carlo",
]

#: Chamber temperatures of the ambient study [degC] (identification at 25 degC).
DEFAULT_AMBIENTS: tuple[float, ...] = (20.0, 22.5, 25.0, 27.5, 30.0, 32.5, 35.0)


@dataclass(frozen=True)
class Drift:
    """One physical parameter that differs from rig to rig.

    Attributes
    ----------
    target
        ``"active"`` or ``"opposing"`` (a :class:`~tpf.params.FibreParams`
        field of that fibre) or ``"rig"`` (a :class:`~tpf.params.RigParams` field).
    name
        The field.
    reason
        Why it varies.
    upper
        A physical ceiling the drifted value is clipped to (emissivity <= 1).
    """

    target: str
    name: str
    reason: str
    upper: float = math.inf

    @property
    def label(self) -> str:
        return f"{self.target}.{self.name}"


_FIBRE_DRIFTS = (
    ("heater_resistance_ohm", "winding: turns and wire tolerance", math.inf),
    ("wire_fibre_conductance_W_per_K", "how tightly the winding sits on the fibre", math.inf),
    ("surface_factor", "corrugation of the wound surface", math.inf),
    ("emissivity", "enamel finish (at most 1)", 1.0),
    ("lead_conductance_W_per_K", "length and gauge of the leads", math.inf),
    ("end_conductance_W_per_K", "clamping of the fibre ends", math.inf),
    ("nylon_specific_heat_J_per_kgK", "nylon grade and moisture", math.inf),
    ("shear_modulus_Pa", "nylon grade, twist and heat-setting", math.inf),
    ("shear_modulus_tc_per_K", "softening towards the glass transition", math.inf),
    ("torque_coefficient_Nm_per_K", "inserted twist and heat-setting", math.inf),
    ("viscosity_Nms_per_rad", "internal damping of the twisted fibre", math.inf),
)
#: The drifted parameters: the physics of each fibre that a maker does not control
#: to better than tens of percent, and the chamber's air speed. Geometry, the
#: bridge resistors and the instruments are taken as known.
DRIFTABLE: tuple[Drift, ...] = tuple(
    Drift(t, n, r, u) for t in ("active", "opposing") for n, r, u in _FIBRE_DRIFTS
) + (Drift("rig", "chamber_air_speed_m_per_s", "fan setting and position in the chamber"),)


def drift_params(base: RigParams, rng: np.random.Generator, max_rel: float = 0.2,
                 drifts: Sequence[Drift] = DRIFTABLE) -> tuple[RigParams, np.ndarray]:
    """One rig with every parameter of ``drifts`` multiplied by ``U(1 - max_rel, 1 + max_rel)``.

    Parameters
    ----------
    base
        The calibrated rig.
    rng
        The seeded generator (``np.random.default_rng(seed)``); one uniform
        draw per drift, in the order of ``drifts``.
    max_rel
        Largest relative drift (0.2: +-20 %).
    drifts
        What to drift.

    Returns
    -------
    RigParams, numpy.ndarray
        The rig and the realised factors (value / base value, after clipping
        at :attr:`Drift.upper`).
    """
    if not 0.0 <= max_rel < 1.0:
        raise ParameterError(f"max_rel must be in [0, 1), got {max_rel}")
    factors = 1.0 + rng.uniform(-max_rel, max_rel, size=len(drifts))
    changes: dict[str, dict[str, float]] = {"active": {}, "opposing": {}, "rig": {}}
    realised = np.empty(len(drifts))
    for i, (d, k) in enumerate(zip(drifts, factors)):
        holder = base if d.target == "rig" else getattr(base, d.target)
        old = getattr(holder, d.name)
        new = min(old * k, d.upper)
        changes[d.target][d.name] = new
        realised[i] = new / old if old != 0 else 1.0
    params = replace(base, active=replace(base.active, **changes["active"]),
                     opposing=replace(base.opposing, **changes["opposing"]), **changes["rig"])
    return params, realised


def drifted_rigs(n_rigs: int, rng: np.random.Generator, max_rel: float = 0.2, base: RigParams | None = None,
                 drifts: Sequence[Drift] = DRIFTABLE) -> tuple[list[RigParams], np.ndarray]:
    """``n_rigs`` drifted rigs (:func:`drift_params`) and their factors, ``(n_rigs, len(drifts))``."""
    if n_rigs < 1:
        raise ParameterError("n_rigs must be >= 1")
    base = base if base is not None else RigParams()
    out, fac = [], []
    for _ in range(n_rigs):
        p, f = drift_params(base, rng, max_rel, drifts)
        out.append(p)
        fac.append(f)
    return out, np.array(fac)


def angle_gain_factor(params: RigParams, base: RigParams | None = None) -> float:
    """Static angle per kelvin of the active fibre, ``c_A / (k_A + k_B)``, relative to ``base``'s.

    The controllers turn a desired angle into a desired temperature with the
    identified eq. (1); without an angle sensor nothing corrects a rig whose
    angle gain differs, so this one number explains much of the spread.
    """
    base = base if base is not None else RigParams()

    def gain(p: RigParams) -> float:
        return p.active.torque_coefficient_Nm_per_K / (p.active.torsion_stiffness_Nm_per_rad
                                                       + p.opposing.torsion_stiffness_Nm_per_rad)

    return gain(params) / gain(base)


def robustness_controllers(thermal: ThermalModel, angle: AngleModel, r_o_ohm: float | None = None
                           ) -> dict[str, ControllerSpec]:
    """The batched controllers of the robustness studies.

    ``feedback`` and ``proposed`` (the paper's), ``proposed (dR = 0)`` and
    ``proposed (dR predicted)`` (eq. 8 without the measured resistance, see
    :mod:`tpf.control.variants`), and, with ``r_o_ohm``, ``proposed (R_o fixed)``: the
    estimator's ``R_o`` fixed at ``r_o_ohm`` (e.g. the identification's,
    ``IdentificationResult.R_o_ohm``) instead of the rest mean of every run.
    """
    out = {
        "feedback": ControllerSpec.of("feedback", thermal, angle, name="feedback"),
        "proposed": ControllerSpec.of("proposed", thermal, angle, name="proposed"),
        "proposed (dR = 0)": ControllerSpec.of("proposed", thermal, angle, ff_resistance="zero",
                                               name="proposed (dR = 0)"),
        "proposed (dR predicted)": ControllerSpec.of("proposed", thermal, angle, ff_resistance="predicted",
                                                     name="proposed (dR predicted)"),
    }
    if r_o_ohm is not None:
        out["proposed (R_o fixed)"] = ControllerSpec.of(
            "proposed", thermal, angle, estimator_options=EstimatorOptions(r_o_method="given", r_o_ohm=float(r_o_ohm)),
            name="proposed (R_o fixed)")
    return out


def distribution_summary(values: np.ndarray, threshold: float = 2.0) -> dict[str, float]:
    """Median, quartiles, 5th/95th percentiles, mean, max and the share below ``threshold``."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {k: math.nan for k in ("median", "q25", "q75", "iqr", "p5", "p95", "mean", "max", "frac_below")}
    q5, q25, q50, q75, q95 = np.percentile(v, [5, 25, 50, 75, 95])
    return {"median": float(q50), "q25": float(q25), "q75": float(q75), "iqr": float(q75 - q25),
            "p5": float(q5), "p95": float(q95), "mean": float(v.mean()), "max": float(v.max()),
            "frac_below": float(np.mean(v < threshold))}


def _union_frequencies(a: Sequence[float], b: Sequence[float]) -> tuple[float, ...]:
    return tuple(sorted(set(a) | set(b)))


def _regrid(values: np.ndarray, freqs: Sequence[float], union: Sequence[float], axis: int) -> np.ndarray:
    """Place ``values`` (frequencies along ``axis``) on the ``union`` grid, ``nan`` elsewhere."""
    shape = list(values.shape)
    shape[axis] = len(union)
    out = np.full(shape, np.nan)
    for j, f in enumerate(freqs):
        idx = [slice(None)] * values.ndim
        src = list(idx)
        idx[axis] = union.index(f)
        src[axis] = j
        out[tuple(idx)] = values[tuple(src)]
    return out


def _split(controllers, thermal, angle, data_dir):
    """Batched specs and single-run factories from a mapping or a list of names."""
    if isinstance(controllers, Mapping):
        specs = {n: c.replace(name=n) for n, c in controllers.items() if isinstance(c, ControllerSpec)}
        rest = {n: c for n, c in controllers.items() if not isinstance(c, ControllerSpec)}
        s2, factories = resolve_controllers(rest, thermal, angle, data_dir) if rest else ({}, {})
        specs.update(s2)
        return specs, factories
    return resolve_controllers(controllers, thermal, angle, data_dir)


# --------------------------------------------------------------------------- ambient
@dataclass(frozen=True)
class AmbientStudy:
    """RMS error of each controller against the chamber temperature.

    Attributes
    ----------
    ambient_C, frequencies, seeds
        The grid.
    rms_deg, estimation_rms_K
        ``{controller: (n_ambient, n_freq, n_seeds)}``: tracking error and
        the RMS of the estimated minus the true fibre temperature rise.
    identified_at_C
        Ambient of the identification (25 degC).
    """

    ambient_C: np.ndarray
    frequencies: tuple[float, ...]
    seeds: tuple[int, ...]
    rms_deg: dict[str, np.ndarray]
    estimation_rms_K: dict[str, np.ndarray]
    identified_at_C: float = 25.0
    wall_s: float = 0.0

    def mean_rms(self, name: str) -> np.ndarray:
        """``(n_ambient, n_freq)``, averaged over seeds."""
        return self.rms_deg[name].mean(axis=2)

    def sensitivity(self) -> dict[str, dict[str, dict[str, float]]]:
        """Per controller and frequency: RMS at the identification ambient, the range over ambient,
        the largest rise above the identification value relative to it, and the least-squares slope [deg/K]."""
        k0 = int(np.argmin(np.abs(self.ambient_C - self.identified_at_C)))
        out: dict[str, dict[str, dict[str, float]]] = {}
        for n in self.rms_deg:
            m = self.mean_rms(n)
            out[n] = {}
            for j, f in enumerate(self.frequencies):
                col = m[:, j]
                if not np.isfinite(col).all():   # this controller did not run at this frequency
                    continue
                out[n][f"{f:g}"] = {"at_identification": float(col[k0]), "min": float(col.min()),
                                    "max": float(col.max()), "range": float(col.max() - col.min()),
                                    "worst_rel_increase": float((col.max() - col[k0]) / col[k0]),
                                    "slope_deg_per_K": float(np.polyfit(self.ambient_C, col, 1)[0])}
        return out

    def merged(self, other: AmbientStudy) -> AmbientStudy:
        """Both studies' controllers in one (same ambients and seeds; frequencies joined, ``nan`` where not run)."""
        if not (np.array_equal(self.ambient_C, other.ambient_C) and self.seeds == other.seeds):
            raise ParameterError("can only merge ambient studies over the same ambients and seeds")
        union = _union_frequencies(self.frequencies, other.frequencies)
        rms, est = {}, {}
        for st in (self, other):
            for n in st.rms_deg:
                rms[n] = _regrid(st.rms_deg[n], st.frequencies, union, 1)
                est[n] = _regrid(st.estimation_rms_K[n], st.frequencies, union, 1)
        return replace(self, frequencies=union, rms_deg=rms, estimation_rms_K=est, wall_s=self.wall_s + other.wall_s)

    def to_json(self) -> dict[str, Any]:
        return {"ambient_C": self.ambient_C.tolist(), "frequency_Hz": list(self.frequencies),
                "seeds": list(self.seeds),
                "rms_deg": {n: self.mean_rms(n).tolist() for n in self.rms_deg},
                "estimation_rms_K": {n: v.mean(axis=2).tolist() for n, v in self.estimation_rms_K.items()},
                "sensitivity": self.sensitivity(), "simulated": True}

    def plot(self, axes=None):
        """RMS against ambient, one panel per frequency, and the estimation error."""
        import matplotlib.pyplot as plt

        nf = len(self.frequencies)
        if axes is None:
            fig, axes = plt.subplots(1, nf + 1, figsize=(5.2 * (nf + 1), 4.2))
        else:
            fig = axes[0].figure
        for j, f in enumerate(self.frequencies):
            ax = axes[j]
            for i, n in enumerate(self.rms_deg):
                r = self.rms_deg[n][:, j, :]
                ax.plot(self.ambient_C, r.mean(axis=1), "-o", ms=3.5, color=f"C{i}", label=n)
                if r.shape[1] > 1:
                    ax.fill_between(self.ambient_C, r.min(axis=1), r.max(axis=1), color=f"C{i}", alpha=0.12, lw=0)
            ax.axvline(self.identified_at_C, color="0.5", ls=":", lw=0.8)
            ax.set_xlabel("chamber temperature [degC]")
            ax.set_ylabel("RMS error [deg]")
            ax.set_title(f"{f:g} Hz (identified at {self.identified_at_C:g} degC)")
        axes[0].legend(fontsize=7)
        ax = axes[nf]
        j = nf - 1
        for i, n in enumerate(self.estimation_rms_K):
            e = self.estimation_rms_K[n][:, j, :].mean(axis=1)
            if np.isfinite(e).any():
                ax.plot(self.ambient_C, e, "-o", ms=3.5, color=f"C{i}", label=n)
        ax.axvline(self.identified_at_C, color="0.5", ls=":", lw=0.8)
        ax.set_xlabel("chamber temperature [degC]")
        ax.set_ylabel("estimation RMS [K]")
        ax.set_title(f"estimated minus true fibre rise, {self.frequencies[j]:g} Hz")
        fig.tight_layout()
        return fig


def ambient_study(thermal: ThermalModel, angle: AngleModel, ambients: Sequence[float] = DEFAULT_AMBIENTS,
                  controllers: Mapping[str, Any] | Sequence[str] | None = None,
                  frequencies: Sequence[float] = paper.TRAJECTORY_FREQUENCIES_HZ, seeds: Sequence[int] = (1, 2, 3),
                  rig_params: RigParams | None = None, r_o_ohm: float | None = None, workers: int = 1,
                  data_dir=None) -> AmbientStudy:
    """Run every controller at every chamber temperature (models identified at 25 degC).

    Parameters
    ----------
    thermal, angle
        Identified models.
    ambients
        Chamber temperatures [degC], as ``VirtualRig(ambient=...)``.
    controllers
        ``{name: ControllerSpec | factory | name}`` or names (see
        :func:`tpfbook.sweep.resolve_controllers`); default
        :func:`robustness_controllers` (with ``r_o_ohm``).
    frequencies, seeds
        Trajectory frequencies and noise seeds.
    rig_params
        The rig (default calibrated; its ``ambient_C`` is the identification's).
    r_o_ohm
        ``R_o`` of the ``proposed (R_o fixed)`` variant of the default set.
    workers
        Processes for the batch and the single runs.
    """
    amb = np.asarray(list(ambients), dtype=float)
    if amb.size == 0:
        raise ParameterError("need at least one ambient temperature")
    params = rig_params if rig_params is not None else RigParams()
    if controllers is None:
        controllers = robustness_controllers(thermal, angle, r_o_ohm)
    specs, factories = _split(controllers, thermal, angle, data_dir)
    freqs, seeds = tuple(float(f) for f in frequencies), tuple(int(s) for s in seeds)
    shape = (amb.size, len(freqs), len(seeds))
    names = list(specs) + list(factories)
    rms = {n: np.full(shape, np.nan) for n in names}
    est = {n: np.full(shape, np.nan) for n in names}
    t0 = time.perf_counter()
    runs, where = [], []
    for n, spec in specs.items():
        for a, ta in enumerate(amb):
            for j, f in enumerate(freqs):
                for k, s in enumerate(seeds):
                    runs.append(RunSpec(spec, f, seed=s, rig_params=params, ambient_C=float(ta)))
                    where.append((n, a, j, k))
    if runs:
        res = parallel_batch(runs, record=("angle_deg", "fibre_C", "dT_est_K"), workers=workers)
        for idx, (n, a, j, k) in enumerate(where):
            r = res.run_result(idx)
            rms[n][a, j, k] = r.rms()
            est[n][a, j, k] = r.estimation_rms()
    jobs = [((n, a, j, k), fac, thermal, angle, f, s, params, float(ta)) for n, fac in factories.items()
            for a, ta in enumerate(amb) for j, f in enumerate(freqs) for k, s in enumerate(seeds)]
    for (n, a, j, k), sc in run_single_jobs(jobs, workers):
        rms[n][a, j, k] = sc["rms_deg"]
        est[n][a, j, k] = sc["estimation_rms_K"]
    return AmbientStudy(ambient_C=amb, frequencies=freqs, seeds=seeds, rms_deg=rms, estimation_rms_K=est,
                        identified_at_C=params.ambient_C, wall_s=time.perf_counter() - t0)


# --------------------------------------------------------------------------- Monte Carlo
@dataclass(frozen=True)
class MonteCarloStudy:
    """RMS error of each controller over rigs with drifted parameters.

    Attributes
    ----------
    drifts, factors
        The drifted parameters and each rig's realised factors,
        ``(n_rigs, len(drifts))``.
    seeds
        Each rig's noise seed (drawn from the same generator).
    frequencies
        Trajectory frequencies.
    rms_deg, max_fibre_C
        ``{controller: (n_rigs, n_freq)}``.
    nominal_rms_deg
        ``{controller: (n_freq,)}``: on the calibrated rig (seed 1).
    max_rel
        The largest relative drift.
    gain_factor
        Each rig's :func:`angle_gain_factor`.
    """

    drifts: tuple[Drift, ...]
    factors: np.ndarray
    seeds: np.ndarray
    frequencies: tuple[float, ...]
    rms_deg: dict[str, np.ndarray]
    max_fibre_C: dict[str, np.ndarray]
    nominal_rms_deg: dict[str, np.ndarray]
    max_rel: float
    gain_factor: np.ndarray
    wall_s: float = 0.0
    threshold_deg: float = 2.0

    @property
    def n_rigs(self) -> int:
        return int(self.factors.shape[0])

    def summary(self) -> dict[str, dict[str, dict[str, float]]]:
        """:func:`distribution_summary` per controller and frequency (rigs where it ran)."""
        return {n: {f"{f:g}": distribution_summary(v[:, j], self.threshold_deg) for j, f in enumerate(self.frequencies)
                    if np.isfinite(v[:, j]).any()}
                for n, v in self.rms_deg.items()}

    def paired(self, a: str = "proposed", b: str = "feedback") -> dict[str, float]:
        """Share of rigs on which ``a`` has the lower RMS than ``b``, per frequency."""
        out = {}
        for j, f in enumerate(self.frequencies):
            x, y = self.rms_deg[a][:, j], self.rms_deg[b][:, j]
            m = np.isfinite(x) & np.isfinite(y)
            out[f"{f:g}"] = float(np.mean(x[m] < y[m])) if m.any() else math.nan
        return out

    def sensitivity(self, controller: str = "proposed", frequency_Hz: float | None = None, top: int = 5
                    ) -> list[tuple[str, float]]:
        """Parameters ranked by the Spearman rank correlation of their factor with the RMS."""
        from scipy.stats import spearmanr

        j = len(self.frequencies) - 1 if frequency_Hz is None else self.frequencies.index(float(frequency_Hz))
        y = self.rms_deg[controller][:, j]
        m = np.isfinite(y)
        rows = []
        for i, d in enumerate(self.drifts):
            x = self.factors[m, i]
            if np.ptp(x) == 0:
                continue
            rho = spearmanr(x, y[m]).statistic
            rows.append((d.label, float(rho)))
        rows.sort(key=lambda r: -abs(r[1]))
        return rows[:top]

    def to_json(self) -> dict[str, Any]:
        return {"n_rigs": self.n_rigs, "max_rel": self.max_rel, "frequency_Hz": list(self.frequencies),
                "angle_gain_factor_range": [float(self.gain_factor.min()), float(self.gain_factor.max())],
                "drifted": [d.label for d in self.drifts], "summary": self.summary(),
                "nominal_rms_deg": {n: v.tolist() for n, v in self.nominal_rms_deg.items()},
                "proposed_beats_feedback": self.paired() if {"proposed", "feedback"} <= set(self.rms_deg) else None,
                "simulated": True}

    def merged(self, other: MonteCarloStudy) -> MonteCarloStudy:
        """Both studies' controllers in one (the same rigs and seeds; frequencies joined, ``nan`` where not run)."""
        if not (np.array_equal(self.factors, other.factors) and np.array_equal(self.seeds, other.seeds)):
            raise ParameterError("can only merge Monte Carlo studies over the same rigs (same rng and n_rigs)")
        union = _union_frequencies(self.frequencies, other.frequencies)
        rms, tmax, nominal = {}, {}, {}
        for st in (self, other):
            for n in st.rms_deg:
                rms[n] = _regrid(st.rms_deg[n], st.frequencies, union, 1)
                tmax[n] = _regrid(st.max_fibre_C[n], st.frequencies, union, 1)
            for n, v in st.nominal_rms_deg.items():
                nominal[n] = _regrid(np.asarray(v), st.frequencies, union, 0)
        return replace(self, frequencies=union, rms_deg=rms, max_fibre_C=tmax, nominal_rms_deg=nominal,
                       wall_s=self.wall_s + other.wall_s)

    def gain_correlation(self, controller: str = "proposed") -> dict[str, float]:
        """Spearman correlation of ``|gain_factor - 1|`` with the RMS, per frequency."""
        from scipy.stats import spearmanr

        out = {}
        for j, f in enumerate(self.frequencies):
            y = self.rms_deg[controller][:, j]
            m = np.isfinite(y)
            if m.sum() > 2:
                out[f"{f:g}"] = float(spearmanr(np.abs(self.gain_factor[m] - 1.0), y[m]).statistic)
            else:
                out[f"{f:g}"] = math.nan
        return out

    def plot(self, axes=None, controller: str = "proposed"):
        """Distributions per controller and frequency (box plots with the calibrated rig marked), and the
        RMS against each rig's angle gain (:func:`angle_gain_factor`)."""
        import matplotlib.pyplot as plt

        nf = len(self.frequencies)
        if axes is None:
            fig, axes = plt.subplots(1, nf + 1, figsize=(5.5 * (nf + 1), 4.5))
        else:
            fig = axes[0].figure
        for j, f in enumerate(self.frequencies):
            ax = axes[j]
            names = [n for n in self.rms_deg if np.isfinite(self.rms_deg[n][:, j]).any()]
            data = [self.rms_deg[n][:, j][np.isfinite(self.rms_deg[n][:, j])] for n in names]
            ax.boxplot(data, whis=(5, 95), showfliers=True, flierprops={"markersize": 2})
            for i, n in enumerate(names):
                if n in self.nominal_rms_deg:
                    ax.plot(i + 1, self.nominal_rms_deg[n][j], "r*", ms=9, label="calibrated rig" if i == 0 else None)
            names = [f"{n}\n({len(d)} rigs)" if len(d) < self.n_rigs else n for n, d in zip(names, data)]
            ax.axhline(self.threshold_deg, color="0.5", ls=":", lw=0.8)
            ax.set_xticks(range(1, len(names) + 1))
            ax.set_xticklabels(names, rotation=25, ha="right", fontsize=8)
            ax.set_ylabel("RMS error [deg]")
            ax.set_title(f"up to {self.n_rigs} rigs, +-{self.max_rel * 100:.0f} %, {f:g} Hz")
            ax.legend(fontsize=7)
        ax = axes[nf]
        for jj, f in enumerate(self.frequencies):
            ax.plot(self.gain_factor, self.rms_deg[controller][:, jj], ".", ms=4, color=f"C{jj}", label=f"{f:g} Hz")
        ax.axvline(1.0, color="0.5", ls=":", lw=0.8)
        ax.set_xlabel(r"angle gain $c_A/(k_A+k_B)$ / calibrated")
        ax.set_ylabel(f"{controller} RMS [deg]")
        ax.set_title("RMS against the angle gain the controller cannot see")
        ax.legend(fontsize=7)
        fig.tight_layout()
        return fig


def monte_carlo(thermal: ThermalModel, angle: AngleModel, n_rigs: int = 200,
                rng: np.random.Generator | None = None, max_rel: float = 0.2,
                controllers: Mapping[str, Any] | Sequence[str] | None = None,
                frequencies: Sequence[float] = paper.TRAJECTORY_FREQUENCIES_HZ, base: RigParams | None = None,
                drifts: Sequence[Drift] = DRIFTABLE, extras_n_rigs: int | None = None, workers: int = 1,
                data_dir=None, progress: ProgressLike = None) -> MonteCarloStudy:
    """Run every controller on ``n_rigs`` drifted rigs (:func:`drifted_rigs`).

    Parameters
    ----------
    thermal, angle
        Identified on the calibrated rig.
    n_rigs
        Number of rigs.
    rng
        Seeded generator for the drifts and each rig's noise seed (default
        ``np.random.default_rng(0)``): the study is repeatable with it.
    max_rel
        Largest relative drift of each parameter (0.2: +-20 %).
    controllers
        As in :func:`ambient_study`; default ``feedback`` and ``proposed``.
    frequencies
        Trajectory frequencies.
    base, drifts
        The calibrated rig and what to drift.
    extras_n_rigs
        Run the non-batched controllers on only the first this-many rigs
        (they take about 0.1 s per simulated 10 s each); default all.
    workers
        Processes.
    progress
        A bar over the batch (one step) and the single runs (one step each):
        ``None`` (silent), ``True`` (tqdm) or a factory (:mod:`tpf.progress`).
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    base = base if base is not None else RigParams()
    rigs, factors = drifted_rigs(n_rigs, rng, max_rel, base, drifts)
    seeds = rng.integers(0, 2**31 - 1, size=n_rigs)
    if controllers is None:
        controllers = {k: v for k, v in robustness_controllers(thermal, angle).items() if k in ("feedback", "proposed")}
    specs, factories = _split(controllers, thermal, angle, data_dir)
    freqs = tuple(float(f) for f in frequencies)
    names = list(specs) + list(factories)
    rms = {n: np.full((n_rigs, len(freqs)), np.nan) for n in names}
    tmax = {n: np.full((n_rigs, len(freqs)), np.nan) for n in names}
    nominal = {}
    t0 = time.perf_counter()
    runs, where = [], []
    for n, spec in specs.items():
        for j, f in enumerate(freqs):
            for i in range(n_rigs):
                runs.append(RunSpec(spec, f, seed=int(seeds[i]), rig_params=rigs[i]))
                where.append((n, i, j))
            runs.append(RunSpec(spec, f, seed=1, rig_params=base))
            where.append((n, -1, j))
    m = n_rigs if extras_n_rigs is None else min(n_rigs, int(extras_n_rigs))
    jobs = [((n, i, j), fac, thermal, angle, f, int(seeds[i]), rigs[i], None)
            for n, fac in factories.items() for j, f in enumerate(freqs) for i in range(m)]
    jobs += [((n, -1, j), fac, thermal, angle, f, 1, base, None) for n, fac in factories.items()
             for j, f in enumerate(freqs)]
    bar = open_bar(progress, (1 if runs else 0) + len(jobs), "Monte Carlo", unit="job")
    if runs:
        res = parallel_batch(runs, record=("angle_deg", "fibre_C"), workers=workers)
        bar.set_postfix_str(f"batched {len(runs)} runs")
        bar.update(1)
        r_rms, r_max = res.rms(), res.max_fibre_temperature_C()
        for idx, (n, i, j) in enumerate(where):
            if i < 0:
                nominal.setdefault(n, np.full(len(freqs), np.nan))[j] = r_rms[idx]
            else:
                rms[n][i, j], tmax[n][i, j] = r_rms[idx], r_max[idx]
    for (n, i, j), sc in run_single_jobs(jobs, workers, bar):
        if i < 0:
            nominal.setdefault(n, np.full(len(freqs), np.nan))[j] = sc["rms_deg"]
        else:
            rms[n][i, j], tmax[n][i, j] = sc["rms_deg"], sc["max_fibre_C"]
    bar.close()
    return MonteCarloStudy(drifts=tuple(drifts), factors=factors, seeds=seeds, frequencies=freqs, rms_deg=rms,
                           max_fibre_C=tmax, nominal_rms_deg=nominal, max_rel=float(max_rel),
                           gain_factor=np.array([angle_gain_factor(p, base) for p in rigs]),
                           wall_s=time.perf_counter() - t0)


# --------------------------------------------------------------------------- stored Monte Carlo
#: The Monte Carlo of the two single-run controllers (Kalman, antagonistic) on all
#: 200 rigs takes several minutes, longer than a chapter may: it is stored here,
#: made by :data:`MC_EXTRAS_COMMAND`, and a test recomputes some rigs and matches.
MC_EXTRAS_PATH = book_data_path("robustness", "monte_carlo_extras.json")
MC_EXTRAS_COMMAND = "python -m tpfbook monte-carlo --force"
MC_SEED = 2019


def save_monte_carlo(study: MonteCarloStudy, path: str | Path, force: bool = False,
                     command: str = MC_EXTRAS_COMMAND) -> Path:
    """Write a :class:`MonteCarloStudy` as JSON (every array, so it loads back whole; atomic, no overwrite)."""
    payload = {
        "simulated": True, "command": command, "max_rel": study.max_rel, "frequency_Hz": list(study.frequencies),
        "drifts": [d.label for d in study.drifts], "factors": study.factors.tolist(),
        "seeds": [int(s) for s in study.seeds], "gain_factor": study.gain_factor.tolist(),
        "rms_deg": {n: v.tolist() for n, v in study.rms_deg.items()},
        "max_fibre_C": {n: v.tolist() for n, v in study.max_fibre_C.items()},
        "nominal_rms_deg": {n: np.asarray(v).tolist() for n, v in study.nominal_rms_deg.items()},
        "threshold_deg": study.threshold_deg, "wall_s": study.wall_s,
    }
    return atomic_write_text(path, json.dumps(payload, indent=1) + "\n", force=force)


def load_monte_carlo(path: str | Path = MC_EXTRAS_PATH) -> MonteCarloStudy:
    """Read a study written by :func:`save_monte_carlo` (its drifts must be among :data:`DRIFTABLE`)."""
    path = Path(path)
    if not path.is_file():
        command = MC_PREDICTIVE_COMMAND if path == MC_PREDICTIVE_PATH else MC_EXTRAS_COMMAND
        raise MissingFileError(f"{path}: no stored Monte Carlo (make it with {command})")
    raw = json.loads(path.read_text())
    by_label = {d.label: d for d in DRIFTABLE}
    try:
        drifts = tuple(by_label[label] for label in raw["drifts"])
    except KeyError as exc:
        raise DataError(f"{path}: unknown drifted parameter {exc.args[0]!r}") from None
    arr = {n: np.asarray([[math.nan if x is None else x for x in row] for row in v], dtype=float)
           for n, v in raw["rms_deg"].items()}
    tmax = {n: np.asarray([[math.nan if x is None else x for x in row] for row in v], dtype=float)
            for n, v in raw["max_fibre_C"].items()}
    return MonteCarloStudy(drifts=drifts, factors=np.asarray(raw["factors"], dtype=float),
                           seeds=np.asarray(raw["seeds"], dtype=np.int64),
                           frequencies=tuple(float(f) for f in raw["frequency_Hz"]), rms_deg=arr, max_fibre_C=tmax,
                           nominal_rms_deg={n: np.asarray(v, dtype=float) for n, v in raw["nominal_rms_deg"].items()},
                           max_rel=float(raw["max_rel"]), gain_factor=np.asarray(raw["gain_factor"], dtype=float),
                           wall_s=float(raw.get("wall_s", 0.0)), threshold_deg=float(raw.get("threshold_deg", 2.0)))


def extras_monte_carlo(thermal: ThermalModel, angle: AngleModel, data_dir=None, n_rigs: int = 200,
                       extras_n_rigs: int | None = None, seed: int = MC_SEED, workers: int | None = None,
                       progress: ProgressLike = None) -> MonteCarloStudy:
    """The Kalman (chapter 7) and antagonistic controllers on the Monte Carlo's rigs, at 0.06 Hz.

    The same rigs and noise seeds as :func:`monte_carlo` with
    ``np.random.default_rng(seed)`` and ``n_rigs`` (so the two studies merge);
    ``extras_n_rigs`` runs only the first rigs (for the test that recomputes
    stored values). ``progress`` as in :func:`monte_carlo`. ``data_dir``, the
    records ``thermal`` and ``angle`` were identified from, is required: the
    Kalman design is fitted to them.
    """
    if data_dir is None:
        raise ProvenanceError("extras_monte_carlo needs data_dir, the records the models were identified from "
                              "(the Kalman design is fitted to them)")
    kalman = functools.partial(make_kalman_controller, design=design_kalman(thermal, data_dir))
    return monte_carlo(thermal, angle, n_rigs=n_rigs, rng=np.random.default_rng(seed),
                       controllers={"kalman": kalman, "antagonistic": make_antagonistic_controller},
                       frequencies=(0.06,), extras_n_rigs=extras_n_rigs, workers=workers, data_dir=data_dir,
                       progress=progress)


#: The Monte Carlo of the predictive controllers (preview, MPC; issue 13), stored, made by
#: :data:`MC_PREDICTIVE_COMMAND`.
MC_PREDICTIVE_PATH = book_data_path("robustness", "monte_carlo_predictive.json")
MC_PREDICTIVE_COMMAND = "python -m tpfbook monte-carlo --predictive --force"


#: The Monte Carlo entry of the MPC built on models identified on each drifted rig itself.
REIDENTIFIED_MPC = "mpc (identified on each rig)"


def identified_on_rig(kind: str, thermal: ThermalModel, angle: AngleModel, rig, **kwargs):  # noqa: ARG001
    """Controller ``kind`` on models identified on ``rig`` itself, not the ones given.

    The Table I protocol is recorded on a virtual rig with ``rig``'s
    parameters (:func:`tpf.experiments.generate_identification_data`, seed 0,
    into a temporary directory) and identified (:func:`tpf.identify.identify`),
    as an experimenter would for each new fibre; ``thermal`` and ``angle`` are
    ignored. A factory ``f(thermal, angle, rig)`` with ``kind`` bound
    (``functools.partial(identified_on_rig, "mpc")``). About 5 s a rig.
    """
    with tempfile.TemporaryDirectory(prefix="tpf-identify-") as directory:
        generate_identification_data(directory, seed=0, params=rig.params)
        ident = identify(directory)
    return build_controller(kind, ident, rig, **kwargs)


def predictive_monte_carlo(thermal: ThermalModel, angle: AngleModel, data_dir=None, n_rigs: int = 200,
                           extras_n_rigs: int | None = None, seed: int = MC_SEED, workers: int | None = None,
                           progress: ProgressLike = None) -> MonteCarloStudy:
    """The preview and MPC controllers on the Monte Carlo's rigs at 0.06 Hz (the rigs of :func:`extras_monte_carlo`).

    ``"preview"`` and ``"mpc"`` run on the models identified on the calibrated
    rig (from ``data_dir``), like every other controller of the Monte Carlo;
    :data:`REIDENTIFIED_MPC` runs the MPC on models identified on each drifted
    rig (:func:`identified_on_rig`), which tells the models' share of the spread
    from the controller's.
    """
    controllers = {"preview": "preview", "mpc": "mpc", REIDENTIFIED_MPC: functools.partial(identified_on_rig, "mpc")}
    return monte_carlo(thermal, angle, n_rigs=n_rigs, rng=np.random.default_rng(seed), controllers=controllers,
                       frequencies=(0.06,), extras_n_rigs=extras_n_rigs, workers=workers, data_dir=data_dir,
                       progress=progress)
