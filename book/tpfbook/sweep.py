"""Frequency sweep: RMS error and phase lag of every controller from 0.01 to 0.15 Hz.

The paper tests two frequencies, 0.03 and 0.06 Hz, "although we know that
taking all range of the frequency response is the best way to evaluate the
control performance, it is difficult to investigate experimentally"
(section IV). On the simulated rig it is not: :func:`sweep` runs the paper's
tracking experiment (5 s rest, three periods of
``theta_d = -8 cos(2 pi f (t - 5)) + 8`` deg, scored over the last two, as
:meth:`tpf.loop.RunResult.rms`) at every frequency of a sweep, for

* the paper's two controllers, ``"feedback"`` and ``"proposed"``, and any
  :class:`~tpf.batch.ControllerSpec` variant, all in one batched simulation
  (:mod:`tpf.batch`);
* any other controller given by a factory ``f(thermal, angle, rig) ->
  Controller``, run one at a time through :func:`tpf.loop.tracking_run`;
  ``"kalman"`` (:func:`tpf.control.kalman.make_kalman_controller`) and
  ``"antagonistic"`` (:func:`tpf.control.antagonistic.make_antagonistic_controller`)
  are found by name when their modules can be imported.

It reports each controller's RMS, its phase lag (:meth:`RunResult.phase_lag_s`),
the frequency at which its RMS passes 2 deg (linear interpolation between
sweep points, :func:`crossing_frequency`), and, when :mod:`tpfbook.bounds` has
stored bounds for this rig, the achievable limit and each controller's ratio
to it. Everything is simulated: the rig is :class:`~tpf.rig.VirtualRig`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import stored
from .bounds import SWEEP_FREQUENCIES, load_bounds
from tpf import (AngleModel, ControllerSpec, IdentificationResult, ParameterError, RigParams, RunSpec, TPFError,
                 ThermalModel, VirtualRig, data_dir as shipped_data_dir, identify, tracking_run)
from tpf.control.antagonistic import make_antagonistic_controller
from tpf.control.factory import PREDICTIVE_CONTROLLERS, predictive_angle_model, split_models
from tpf.control.kalman import design_kalman, make_kalman_controller
from tpf.control.mpc import make_mpc_controller
from tpf.control.preview import make_preview_controller
from tpf.loop import DEFAULT_PERIODS
from tpf.validate import check_frequency, check_run_request, check_workers
from tpfbook.batchtools import parallel_batch, process_pool
from tpf.progress import ProgressLike, open_bar

__all__ = [
    "MAX_FREQUENCIES",
    "check_frequencies",
    "with_angle_model",
    "SWEEP_FREQUENCIES",
    "BATCHED",
    "EXTRA_FACTORIES",
    "THRESHOLD_DEG",
    "SweepResult",
    "save_stored_sweep",
    "load_stored_sweep",
    "crossing_frequency",
    "available_extras",
    "resolve_controllers",
    "run_single",
    "run_single_jobs",
    "sweep",
    "stored_bounds",
    "sweep_report",
]

#: Most frequencies in one sweep or bounds request (the default sweep has 15, the bounds 17).
MAX_FREQUENCIES = 200


def with_angle_model(make, angle: AngleModel, thermal: ThermalModel, _angle_given: AngleModel, rig, **kwargs: Any):
    """``make(thermal, angle, rig, **kwargs)`` ignoring the angle given: ``partial(with_angle_model, make, angle)``
    is a picklable factory whose angle model is fixed."""
    return make(thermal, angle, rig, **kwargs)


def check_frequencies(frequencies: Any, dt_s: float = 0.01, name: str = "frequencies") -> list[float]:
    """A list of trajectory frequencies: 1 to :data:`MAX_FREQUENCIES` values, each as :func:`check_frequency`."""
    values = list(frequencies)
    if not 1 <= len(values) <= MAX_FREQUENCIES:
        raise ParameterError(f"{name}: {len(values):,} values, expected 1 to {MAX_FREQUENCIES}")
    return [check_frequency(f, dt_s, name=f"a frequency of {name}") for f in values]

#: Controllers simulated by the batch.
BATCHED = ("feedback", "proposed")
#: Controllers that run one rig at a time, by name: ``name -> factory``.
EXTRA_FACTORIES: dict[str, Callable[..., Any]] = {
    "kalman": make_kalman_controller,
    "antagonistic": make_antagonistic_controller,
    "preview": make_preview_controller,
    "mpc": make_mpc_controller,
}
#: The tracking-error threshold whose crossing frequency is reported [deg].
THRESHOLD_DEG = 2.0

Factory = Callable[..., Any]


def crossing_frequency(frequencies: Sequence[float], rms_deg: Sequence[float],
                       threshold_deg: float = THRESHOLD_DEG) -> float:
    """The frequency at which the RMS error first rises through ``threshold_deg``.

    Linear interpolation between the two sweep points either side of the
    first upward crossing. Returns ``nan`` when the RMS stays below the
    threshold over the whole sweep, and the lowest frequency when it is
    already above there (the crossing lies at or below the sweep). The same
    rule for every controller (:mod:`tpf.control.antagonistic` re-exports it).

    Examples
    --------
    >>> crossing_frequency([0.01, 0.02, 0.03], [1.0, 1.5, 2.5])
    0.025
    """
    f = np.asarray(frequencies, dtype=float)
    r = np.asarray(rms_deg, dtype=float)
    if f.ndim != 1 or f.shape != r.shape or len(f) == 0:
        raise ParameterError("frequencies and rms_deg must be 1-d and of equal length")
    order = np.argsort(f)
    f, r = f[order], r[order]
    if r[0] > threshold_deg:
        return float(f[0])
    for i in range(1, len(f)):
        if r[i] > threshold_deg:
            return float(f[i - 1] + (threshold_deg - r[i - 1]) * (f[i] - f[i - 1]) / (r[i] - r[i - 1]))
    return math.nan


def available_extras(names: Sequence[str] = tuple(EXTRA_FACTORIES)) -> dict[str, Factory]:
    """The named extra controllers, as ``{name: factory}``."""
    return {name: EXTRA_FACTORIES[name] for name in names}


def resolve_controllers(controllers: Sequence[str] | Mapping[str, Any] | None,
                        thermal: ThermalModel | IdentificationResult, angle: AngleModel | None = None,
                        data_dir=None) -> tuple[dict[str, ControllerSpec], dict[str, Factory]]:
    """Split a controller selection into batched specs and single-run factories.

    ``controllers`` is a list of names (:data:`BATCHED` and
    :data:`EXTRA_FACTORIES`; unimportable extras are skipped), or a mapping
    ``{name: "feedback" | "proposed" | ControllerSpec | factory}``. Default:
    every batched controller and every importable extra.

    ``thermal`` is an :class:`~tpf.identify.IdentificationResult` (``angle``
    then ``None``), or eq. (7) with ``angle``. The Kalman controller's design
    (:func:`tpf.control.kalman.design_kalman`, a few seconds) is made once
    here, from ``data_dir`` if given, else from the identification's own
    records. So is the angle model of the predictive controllers
    (``"preview"``, ``"mpc"``): the identification's
    :attr:`~tpf.identify.IdentificationResult.predictive_angle`, or eq. (1) with
    the softening spring identified from ``data_dir``
    (:func:`tpf.control.factory.predictive_angle_model`), or ``angle`` itself
    if it is already a softening model. Bare models without ``data_dir``
    cannot give either: :class:`~tpf.errors.ProvenanceError`.
    """
    thermal, angle, ident = split_models(thermal, angle)
    if controllers is None:
        controllers = list(BATCHED) + list(EXTRA_FACTORIES)
    if not isinstance(controllers, Mapping):
        names = list(controllers)
        unknown = [n for n in names if n not in BATCHED and n not in EXTRA_FACTORIES]
        if unknown:
            raise ParameterError(f"unknown controller(s) {unknown}: choose from "
                                 f"{', '.join(BATCHED + tuple(EXTRA_FACTORIES))}")
        extras = available_extras([n for n in names if n in EXTRA_FACTORIES])
        controllers = {n: (n if n in BATCHED else extras[n]) for n in names if n in BATCHED or n in extras}
    specs: dict[str, ControllerSpec] = {}
    factories: dict[str, Factory] = {}
    for name, c in controllers.items():
        if isinstance(c, str):
            if c in BATCHED:
                specs[name] = ControllerSpec.of(c, thermal, angle, name=name)
                continue
            c = available_extras([c]).get(c)
            if c is None:
                continue
        if isinstance(c, ControllerSpec):
            specs[name] = c.replace(name=name)
        elif callable(c):
            factories[name] = c
        else:
            raise ParameterError(f"controller {name!r}: expected a name, a ControllerSpec or a factory")
    if "kalman" in factories and factories["kalman"] is available_extras(["kalman"]).get("kalman"):
        # the design once for all runs; a partial, so that worker processes can receive it
        design = design_kalman(ident) if ident is not None and data_dir is None else design_kalman(thermal, data_dir)
        factories["kalman"] = functools.partial(factories["kalman"], design=design)
    predictive = [n for n in PREDICTIVE_CONTROLLERS
                  if n in factories and factories[n] is available_extras([n]).get(n)]
    if predictive:
        # eq. (1) with the softening spring, identified once from the same records (angle_model_for)
        softening = predictive_angle_model(ident if ident is not None and data_dir is None else angle, data_dir)
        for n in predictive:
            factories[n] = functools.partial(with_angle_model, factories[n], softening)
    return specs, factories


def stored_bounds(frequencies: Sequence[float], params: RigParams | None = None) -> dict[str, np.ndarray]:
    """The achievable limits stored by :mod:`tpfbook.bounds` at ``frequencies`` (``nan`` where none).

    Returns ``{"bound": ..., "antagonistic_bound": ...}`` with the keys that
    have at least one stored value, or ``{}`` when :mod:`tpfbook.bounds` is missing
    or has no stored table for this rig.
    """
    try:
        table = load_bounds(params=params)
    except TPFError:  # no file, or a table for another rig: no bound
        return {}
    out = {}
    for key, seq in (("bound", table.single), ("antagonistic_bound", table.antagonistic)):
        vals = np.full(len(frequencies), np.nan)
        for i, f in enumerate(frequencies):
            for r in seq:
                if abs(r.frequency_Hz - f) < 1e-9:
                    vals[i] = r.rms_deg
        if np.isfinite(vals).any():
            out[key] = vals
    return out


@dataclass(frozen=True)
class SweepResult:
    """RMS error and phase lag of each controller at each frequency of a sweep.

    Attributes
    ----------
    frequency_Hz
        The frequencies, ascending.
    seeds
        Noise seeds; each controller ran once per seed at each frequency.
    rms_deg, phase_lag_s
        ``{controller: (n_freq, n_seeds)}``: RMS tracking error [deg] and the
        delay that best aligns the measured with the desired angle [s].
    max_fibre_C
        ``{controller: (n_freq, n_seeds)}``: highest true fibre temperature.
    bounds
        ``{"bound" | "antagonistic_bound": (n_freq,)}`` from :func:`stored_bounds`.
    wall_s
        Wall time per part of the sweep.
    """

    frequency_Hz: np.ndarray
    seeds: tuple[int, ...]
    rms_deg: dict[str, np.ndarray]
    phase_lag_s: dict[str, np.ndarray]
    max_fibre_C: dict[str, np.ndarray]
    bounds: dict[str, np.ndarray] = field(default_factory=dict)
    wall_s: dict[str, float] = field(default_factory=dict)
    threshold_deg: float = THRESHOLD_DEG

    @property
    def controllers(self) -> tuple[str, ...]:
        return tuple(self.rms_deg)

    def mean_rms(self, name: str) -> np.ndarray:
        """RMS of ``name`` at each frequency, averaged over the seeds."""
        return self.rms_deg[name].mean(axis=1)

    def mean_phase_lag(self, name: str) -> np.ndarray:
        return self.phase_lag_s[name].mean(axis=1)

    def crossings(self) -> dict[str, float]:
        """Each controller's (and bound's) 2-deg crossing frequency [Hz] (:func:`crossing_frequency`)."""
        out = {n: crossing_frequency(self.frequency_Hz, self.mean_rms(n), self.threshold_deg) for n in self.rms_deg}
        for key, vals in self.bounds.items():
            if np.isfinite(vals).all():
                out[key] = crossing_frequency(self.frequency_Hz, vals, self.threshold_deg)
        return out

    def ratio_to_bound(self) -> dict[str, np.ndarray]:
        """Each controller's RMS over the bound that applies to it (the antagonistic one for ``antagonistic``)."""
        out = {}
        for name in self.rms_deg:
            key = "antagonistic_bound" if name.startswith("antagonistic") else "bound"
            if key in self.bounds:
                out[name] = self.mean_rms(name) / self.bounds[key]
        return out

    def bound_violations(self, tolerance: float = 1e-6) -> list[tuple[str, float, float]]:
        """``(controller, frequency, ratio)`` wherever a controller beats its bound (a bug, if ever non-empty)."""
        out = []
        for name, ratio in self.ratio_to_bound().items():
            for f, r in zip(self.frequency_Hz, ratio):
                if np.isfinite(r) and r < 1.0 - tolerance:
                    out.append((name, float(f), float(r)))
        return out

    def to_json(self) -> dict[str, Any]:
        """The ``sweep --json`` contract (``nan`` becomes ``null`` when dumped by the CLI)."""
        rms = {n: self.mean_rms(n).tolist() for n in self.rms_deg}
        rms.update({k: v.tolist() for k, v in self.bounds.items()})
        out: dict[str, Any] = {
            "frequency_Hz": self.frequency_Hz.tolist(),
            "rms_deg": rms,
            "phase_lag_s": {n: self.mean_phase_lag(n).tolist() for n in self.phase_lag_s},
            "crossing_2deg_Hz": self.crossings(),
            "max_fibre_temperature_C": {n: self.max_fibre_C[n].max(axis=1).tolist() for n in self.max_fibre_C},
            "seeds": list(self.seeds),
            "threshold_deg": self.threshold_deg,
            "simulated": True,
            "wall_s": dict(self.wall_s),
        }
        ratios = self.ratio_to_bound()
        if ratios:
            out["ratio_to_bound"] = {n: v.tolist() for n, v in ratios.items()}
            out["bound_violations"] = [list(v) for v in self.bound_violations()]
        if len(self.seeds) > 1:
            out["rms_deg_per_seed"] = {n: v.tolist() for n, v in self.rms_deg.items()}
        return out

    def table(self) -> str:
        """A Markdown table: one row per frequency, RMS (and phase lag) per controller."""
        names = list(self.rms_deg)
        head = ["f [Hz]"] + [f"{n} RMS [deg]" for n in names] + list(self.bounds) + [f"{n} lag [s]" for n in names]
        lines = ["| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
        for i, f in enumerate(self.frequency_Hz):
            row = [f"{f:.3f}"] + [f"{self.mean_rms(n)[i]:.3f}" for n in names]
            row += [f"{self.bounds[k][i]:.3f}" for k in self.bounds]
            row += [f"{self.mean_phase_lag(n)[i]:.2f}" for n in names]
            lines.append("| " + " | ".join(row) + " |")
        return "\n".join(lines)

    def plot(self, axes=None):
        """RMS error and phase lag against frequency, the 2-deg line and the crossings."""
        import matplotlib.pyplot as plt

        if axes is None:
            fig, axes = plt.subplots(1, 2, figsize=(12, 4.4))
        else:
            fig = axes[0].figure
        f = self.frequency_Hz
        cross = self.crossings()
        ax = axes[0]
        for i, n in enumerate(self.rms_deg):
            r = self.rms_deg[n]
            ax.plot(f, r.mean(axis=1), "-o", ms=3.5, color=f"C{i}", label=n)
            if r.shape[1] > 1:
                ax.fill_between(f, r.min(axis=1), r.max(axis=1), color=f"C{i}", alpha=0.15, lw=0)
            c = cross.get(n, math.nan)
            if math.isfinite(c):
                ax.plot([c], [self.threshold_deg], "v", color=f"C{i}", ms=8)
        for key, style in (("bound", "k-"), ("antagonistic_bound", "k--")):
            if key in self.bounds:
                ax.plot(f, self.bounds[key], style, lw=1.4, label=key.replace("_", " "))
        ax.axhline(self.threshold_deg, color="0.5", ls=":", lw=1.0)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("RMS error [deg]")
        ax.set_title("tracking error (markers: 2 deg crossings)")
        ax.legend(fontsize=8)
        ax = axes[1]
        for i, n in enumerate(self.phase_lag_s):
            ax.plot(f, self.mean_phase_lag(n), "-o", ms=3.5, color=f"C{i}", label=n)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("phase lag [s]")
        ax.set_title("delay of the measured angle behind the desired")
        ax.legend(fontsize=8)
        fig.tight_layout()
        return fig


def run_single(factory: Factory, thermal: ThermalModel, angle: AngleModel, frequency_Hz: float, seed: int = 1,
               rig_params: RigParams | None = None, ambient_C: float | None = None) -> dict[str, float]:
    """One tracking run of a non-batched controller on a fresh ``VirtualRig`` (camera off).

    Returns the scores the sweep and the robustness studies use: ``rms_deg``,
    ``phase_lag_s``, ``max_fibre_C`` and ``estimation_rms_K``.
    """
    rig = VirtualRig(rig_params, seed=seed, ambient=ambient_C, camera=False)
    res = tracking_run(factory(thermal, angle, rig), frequency_Hz, rig=rig, seed=seed)
    try:
        est = res.estimation_rms()
    except Exception:  # a controller without a temperature estimate
        est = math.nan
    return {"rms_deg": res.rms(), "phase_lag_s": res.phase_lag_s(), "max_fibre_C": res.max_fibre_temperature_C,
            "estimation_rms_K": est}


def _single_job(job: tuple) -> tuple:
    """``run_single`` for a worker: ``job = (key, factory, thermal, angle, f, seed, params, ambient)``."""
    key, factory, thermal, angle, f, seed, params, ambient = job
    return key, run_single(factory, thermal, angle, f, seed, params, ambient)


def run_single_jobs(jobs: Sequence[tuple], workers: int = 1, bar=None) -> list[tuple]:
    """Run ``_single_job`` tuples, in ``workers`` processes if more than one; returns ``(key, scores)`` in order."""
    outs = []
    workers = check_workers(workers)
    if workers > 1 and len(jobs) > 1:
        with process_pool(workers) as pool:   # its workers end with this process (SIGTERM, Ctrl-C)
            for out in pool.map(_single_job, jobs):
                outs.append(out)
                if bar is not None:
                    bar.update(1)
    else:
        for job in jobs:
            outs.append(_single_job(job))
            if bar is not None:
                bar.update(1)
    return outs


def sweep(thermal: ThermalModel | IdentificationResult, angle: AngleModel | None = None,
          frequencies: Sequence[float] | None = None,
          controllers: Sequence[str] | Mapping[str, Any] | None = None, seeds: Sequence[int] = (1,),
          rig_params: RigParams | None = None, progress: ProgressLike = True, workers: int = 1,
          data_dir=None, bounds: bool = True) -> SweepResult:
    """Run the tracking experiment at every frequency for every controller.

    Parameters
    ----------
    thermal, angle
        The identification, ``tpf.identify.identify(dir)`` (``angle`` then
        ``None``), or its models (eqs. 7 and 1).
    frequencies
        Default :data:`SWEEP_FREQUENCIES`.
    controllers
        See :func:`resolve_controllers`. Default: feedback, proposed, and the
        Kalman and antagonistic controllers if importable.
    seeds
        Noise seeds of the rig; every controller meets the same noise.
    rig_params
        The rig (default calibrated).
    progress
        ``True``: a tqdm bar on stderr; ``None``/``False``: silent; or a bar
        factory (:mod:`tpf.progress`).
    workers
        Processes for the single-run controllers (and to split the batch);
        with more than one, factories must be picklable (module-level
        functions or :func:`functools.partial` of them).
    data_dir
        Identification data for the Kalman design and the predictive angle
        model (default the identification's own records; required with bare
        models if those controllers run).
    bounds
        Attach :func:`stored_bounds` when available.
    """
    freqs = np.sort(np.asarray(SWEEP_FREQUENCIES if frequencies is None else list(frequencies), dtype=float))
    if freqs.size == 0 or not (freqs > 0).all():
        raise ParameterError("frequencies must be positive")
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise ParameterError("need at least one seed")
    params = rig_params if rig_params is not None else RigParams()
    specs, factories = resolve_controllers(controllers, thermal, angle, data_dir)
    thermal, angle, _ = split_models(thermal, angle)
    if not specs and not factories:
        raise ParameterError("no controller to run")
    shape = (len(freqs), len(seeds))
    rms = {n: np.full(shape, np.nan) for n in list(specs) + list(factories)}
    lag = {n: np.full(shape, np.nan) for n in rms}
    tmax = {n: np.full(shape, np.nan) for n in rms}
    wall: dict[str, float] = {}
    jobs = [((n, i, j), fac, thermal, angle, float(f), s, params, None)
            for n, fac in factories.items() for i, f in enumerate(freqs) for j, s in enumerate(seeds)]
    bar = open_bar(progress, (1 if specs else 0) + len(jobs), "sweep", unit="job")
    if specs:
        t0 = time.perf_counter()
        runs, where = [], []
        for n, spec in specs.items():
            for i, f in enumerate(freqs):
                for j, s in enumerate(seeds):
                    runs.append(RunSpec(spec, float(f), seed=s, rig_params=params))
                    where.append((n, i, j))
        res = parallel_batch(runs, record=("angle_deg", "fibre_C"), workers=workers)
        r_rms, r_lag, r_max = res.rms(), res.phase_lag_s(), res.max_fibre_temperature_C()
        for k, (n, i, j) in enumerate(where):
            rms[n][i, j], lag[n][i, j], tmax[n][i, j] = r_rms[k], r_lag[k], r_max[k]
        wall["batched"] = time.perf_counter() - t0
        bar.set_postfix_str(f"batched {len(runs)} runs")
        bar.update(1)
    if jobs:
        t0 = time.perf_counter()
        for (n, i, j), sc in run_single_jobs(jobs, workers, bar):
            rms[n][i, j], lag[n][i, j], tmax[n][i, j] = sc["rms_deg"], sc["phase_lag_s"], sc["max_fibre_C"]
        wall["single_runs"] = time.perf_counter() - t0
    bar.close()
    found = stored_bounds(freqs.tolist(), params) if bounds else {}
    return SweepResult(frequency_Hz=freqs, seeds=seeds, rms_deg=rms, phase_lag_s=lag, max_fibre_C=tmax,
                       bounds=found, wall_s=wall)


def save_stored_sweep(name: str, result: SweepResult, inputs: Mapping[str, Any], force: bool = False):
    """Store ``result`` as stored study ``name`` (:func:`tpfbook.stored.save`) without its bounds, which are a
    stored study of their own and attached again by :func:`load_stored_sweep`."""
    return stored.save(name, dataclasses.replace(result, bounds={}), inputs, force=force)


def load_stored_sweep(name: str, inputs: Mapping[str, Any]) -> SweepResult:
    """Stored sweep ``name`` (checked against ``inputs``), with the bounds stored now for its frequencies
    (:func:`stored_bounds`)."""
    result = stored.load(name, inputs, types=(SweepResult,))
    return dataclasses.replace(result, bounds=stored_bounds(result.frequency_Hz.tolist()))


def sweep_report(frequencies: Sequence[float] | None = None, controllers: Sequence[str] | None = None,
                 progress: ProgressLike = True, data_dir=None, seeds: Sequence[int] = (1,), workers: int | None = None) -> dict[str, Any]:
    """Identify from the data, run :func:`sweep`, return its JSON (the ``python -m tpfbook sweep --json`` contract).

    ``{"frequency_Hz": [...], "rms_deg": {"feedback": [...], "proposed": [...],
    "kalman": [...], "antagonistic": [...], "bound": [...],
    "antagonistic_bound": [...]}, "phase_lag_s": {...}, "crossing_2deg_Hz": {...}, ...}``
    with the keys that could be filled (extras only when importable, bounds
    only when stored for this rig). ``workers`` processes share the runs
    (the one-at-a-time controllers dominate the time and split evenly).
    """
    if frequencies is not None:
        frequencies = check_frequencies(frequencies)   # at most MAX_FREQUENCIES of them, each finite and > 0
    for f in frequencies if frequencies is not None else ():
        check_run_request(f, DEFAULT_PERIODS)  # every run's length, before anything is computed
    workers = check_workers(workers)
    data_dir = data_dir if data_dir is not None else shipped_data_dir()
    ident = identify(data_dir)
    res = sweep(ident, frequencies=frequencies, controllers=controllers, seeds=seeds,
                progress=progress, workers=workers)
    return res.to_json()
