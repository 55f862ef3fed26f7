"""Studies of the predictive controllers (preview feed-forward, MPC) on runs the sweep does not score.

The sweep scores the frequencies 0.01-0.15 Hz (step 0.01) with noise seed 1.
The choices of the predictive controllers (the preview's lead, the MPC's
horizon and weights) are made here on other frequencies and other seeds
(:data:`STUDY_FREQUENCIES`, :data:`STUDY_SEEDS`), so that the sweep is not
the data they were tuned on. The score of a choice is the geometric mean
RMS over those runs (every frequency counts alike, whatever its size).

Chapter 10's long studies are stored (:mod:`tpfbook.stored`), each computed from the identification
of the shipped records by ``python -m tpfbook stored NAME --force``:

* ``predictive-choices`` (:func:`compute_choice_studies`): the lead, horizon, move-weight and
  move-blocking studies, one :class:`ChoiceStudy` each (:data:`CHOICES`);
* ``mpc-state`` (:func:`compute_mpc_state_study`): the MPC with eq. (7)'s estimate or the Kalman
  filter's as its state (:data:`MPC_STATES`);
* ``predictive-sweep`` (:func:`compute_predictive_sweep`): the sweep of every controller at
  :data:`PREDICTIVE_SWEEP_FREQUENCIES` (:class:`tpfbook.sweep.SweepResult`).

``tests/test_stored_predictive.py`` recomputes a part of each and compares.
"""

from __future__ import annotations

import math
import time
import dataclasses
import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tpf import AngleModel, IdentificationResult, ThermalModel, VirtualRig, build_controller, run, tracking_run
from tpf.control import (KalmanDesign, SinusoidReference, make_estimator, make_kalman_controller,
                         make_mpc_controller)
from tpf.paper import TRAJECTORY_START_S

from . import designs, stored
from .sweep import SweepResult, load_stored_sweep, save_stored_sweep, sweep

__all__ = ["STUDY_FREQUENCIES", "STUDY_SEEDS", "CHOICE_TOLERANCE", "ChoiceStudy", "choice_study", "lead_study", "mpc_study",
           "SolveTimes", "mpc_solve_times",
           "CHOICES", "CHOICE_STUDIES", "compute_choice_studies", "save_choice_studies", "choice_studies",
           "MPC_STATES", "MPC_STATE_STUDY", "mpc_with_state", "compute_mpc_state_study", "save_mpc_state_study",
           "mpc_state_study", "PREDICTIVE_SWEEP", "PREDICTIVE_SWEEP_FREQUENCIES", "sweep_controllers",
           "compute_predictive_sweep", "save_predictive_sweep", "predictive_sweep", "study_inputs"]

#: Frequencies of the choice studies: between and beside the sweep's, never on them [Hz].
STUDY_FREQUENCIES = (0.025, 0.045, 0.085, 0.125)
#: Noise seeds of the choice studies (the sweep uses seed 1).
STUDY_SEEDS = (101, 102)
#: Scores closer than this (relative) to the best count as equal where a choice costs compute: the
#: cheapest among them (the shortest horizon) is taken. At the study runs' scores (about 0.5 deg) it
#: is a few thousandths of a degree, below the two decimals the sweep prints.
CHOICE_TOLERANCE = 0.005


@dataclass(frozen=True)
class ChoiceStudy:
    """RMS [deg] of one controller for each candidate value of one choice, on the study runs.

    ``rms_deg[i, j, s]``: candidate ``values[i]``, ``frequency_Hz[j]``, ``seeds[s]``.
    """

    name: str
    values: tuple
    frequency_Hz: tuple[float, ...]
    seeds: tuple[int, ...]
    rms_deg: np.ndarray

    @property
    def score(self) -> np.ndarray:
        """Geometric mean RMS over frequencies and seeds, per candidate."""
        return np.exp(np.mean(np.log(self.rms_deg), axis=(1, 2)))

    @property
    def best(self):
        return self.values[int(np.argmin(self.score))]

    def within(self, rel: float = CHOICE_TOLERANCE) -> tuple:
        """The candidates whose score is within ``rel`` (relative) of the best, in the order given."""
        sc = self.score
        best = np.nanmin(sc)
        return tuple(v for v, s in zip(self.values, sc) if s <= (1.0 + rel) * best)

    def plot(self, ax=None):
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(figsize=(6, 3.5))
        x = np.arange(len(self.values))
        for j, f in enumerate(self.frequency_Hz):
            r = self.rms_deg[:, j, :].mean(axis=1)
            ax.plot(x, r / r.min(), marker="o", lw=1, label=f"{f:g} Hz")
        ax.plot(x, self.score / self.score.min(), "k-", lw=2, label="geometric mean")
        ax.set_xticks(x, [str(v) for v in self.values])
        ax.set_xlabel(self.name)
        ax.set_ylabel("RMS / its best")
        ax.legend(fontsize=8)
        return ax


def choice_study(make: Callable[[object, VirtualRig], object], values: Sequence, name: str,
                 frequencies: Sequence[float] = STUDY_FREQUENCIES, seeds: Sequence[int] = STUDY_SEEDS) -> ChoiceStudy:
    """Run ``make(value, rig)`` (a controller for the rig) for every value, frequency and seed."""
    rms = np.full((len(values), len(frequencies), len(seeds)), math.nan)
    for i, v in enumerate(values):
        for j, f in enumerate(frequencies):
            for s, seed in enumerate(seeds):
                rig = VirtualRig(seed=seed, camera=False)
                rms[i, j, s] = tracking_run(make(v, rig), float(f), rig=rig, seed=seed).rms()
    return ChoiceStudy(name, tuple(values), tuple(float(f) for f in frequencies), tuple(int(s) for s in seeds), rms)


def lead_study(thermal: ThermalModel, angle: AngleModel, leads: Sequence[float] = (0.0, 0.05, 0.1, 0.15, 0.2, 0.3, 0.4),
               **kwargs) -> ChoiceStudy:
    """The preview controller's RMS for each lead [s] (:func:`choice_study`)."""
    return choice_study(lambda lead, rig: build_controller("preview", thermal, angle, rig, lead_s=lead),
                        leads, "lead [s]", **kwargs)


def mpc_study(thermal: ThermalModel, angle: AngleModel, name: str, values: Sequence, **kwargs) -> ChoiceStudy:
    """The MPC's RMS for each value of one of its choices (``"horizon_s"``, ``"move_weight"``, ``"resolve_every"``)."""
    extra = kwargs.pop("fixed", {})
    return choice_study(lambda v, rig: build_controller("mpc", thermal, angle, rig, **{name: v, **extra}),
                        values, name, **kwargs)


@dataclass(frozen=True)
class SolveTimes:
    """Wall times [s] of the MPC's ``command`` calls that solved its QP, and the plan's size."""

    decisions: int
    solve_s: np.ndarray

    @property
    def median_ms(self) -> float:
        return 1e3 * float(np.median(self.solve_s))


def mpc_solve_times(thermal: ThermalModel, angle: AngleModel, frequency_Hz: float = 0.06,
                    duration_s: float = 15.0, seed: int = 1, **mpc_kwargs) -> SolveTimes:
    """Time every ``command`` of the MPC (``mpc_kwargs`` to its factory) over a run at ``frequency_Hz``.

    Only the samples that solved the QP after the trajectory's start are kept
    (the estimator's share of them is microseconds); the others hold the plan.
    """
    rig = VirtualRig(seed=seed, camera=False)
    ctrl = build_controller("mpc", thermal, angle, rig, **mpc_kwargs)
    inner, times, k = ctrl.command, [], [0]
    first = int(round(TRAJECTORY_START_S / rig.sample_period_s))

    def command(reading, theta_d_deg):
        before, t0 = ctrl.solve_count, time.perf_counter()
        out = inner(reading, theta_d_deg)
        if ctrl.solve_count > before and k[0] >= first:
            times.append(time.perf_counter() - t0)
        k[0] += 1
        return out

    ctrl.command = command
    run(rig, ctrl, SinusoidReference(frequency_Hz), duration_s)
    return SolveTimes(int(ctrl.M), np.asarray(times))


# --------------------------------------------------------------------------- stored studies
#: Stored study of the choices (``book/data/stored/predictive-choices.json``).
CHOICE_STUDIES = "predictive-choices"
#: The choice studies: key -> (controller, the factory's keyword, candidates, seeds).
CHOICES: dict[str, tuple[str, str, tuple, tuple[int, ...]]] = {
    "lead": ("preview", "lead_s", (0.0, 0.05, 0.1, 0.2, 0.3), (101,)),
    "horizon": ("mpc", "horizon_s", (2.0, 3.0, 4.0, 5.0, 6.0), STUDY_SEEDS),
    "move weight": ("mpc", "move_weight", (0.0, 1e-3, 1e-2, 1e-1), STUDY_SEEDS),
    "blocking": ("mpc", "fine_s", (5.0, 1.0, 0.5), STUDY_SEEDS),
}
#: Stored study of the MPC's state (``book/data/stored/mpc-state.json``).
MPC_STATE_STUDY = "mpc-state"
#: The MPC's states: eq. (7)'s estimate; the Kalman filter's with the softening spring; the Kalman
#: filter's with eq. (1) refitted to the filter's fibre rise (``KalmanDesign.angle_fibre``).
MPC_STATES = ("eq. (7)", "Kalman", "Kalman, fibre eq. (1)")
#: Stored sweep of chapter 10 (``book/data/stored/predictive-sweep.json``).
PREDICTIVE_SWEEP = "predictive-sweep"
#: Its frequencies: 0.02 to 0.15 Hz in steps of 0.01 [Hz].
PREDICTIVE_SWEEP_FREQUENCIES = tuple(round(0.01 * k, 2) for k in range(2, 16))
_SWEEP_NAMES = ("feedback", "proposed", "kalman", "preview", "mpc", "mpc, paper's eq. (1)")


def study_inputs(ident: IdentificationResult, **more: Any) -> dict[str, Any]:
    """What a stored study of this module depends on: the identification (:func:`stored.identification_inputs`),
    the softening spring the predictive controllers use, and ``more`` (candidates, frequencies, seeds)."""
    soft = ident.angle_softening
    spring = [float(getattr(soft, f.name)) for f in dataclasses.fields(soft)]
    return {**stored.identification_inputs(ident), "softening": spring, **more}


def _choice(thermal: ThermalModel, angle: AngleModel, key: str, values: Sequence | None = None,
            **kwargs) -> ChoiceStudy:
    kind, keyword, candidates, seeds = CHOICES[key]
    values = candidates if values is None else tuple(values)
    kwargs.setdefault("seeds", seeds)
    if kind == "preview":
        return lead_study(thermal, angle, leads=values, **kwargs)
    return mpc_study(thermal, angle, keyword, values, **kwargs)


def compute_choice_studies(ident: IdentificationResult, keys: Sequence[str] = tuple(CHOICES),
                           values: Sequence | None = None, **kwargs) -> dict[str, ChoiceStudy]:
    """The choice studies ``keys`` of :data:`CHOICES` with the softening spring (what is stored); ``values``,
    ``frequencies`` and ``seeds`` choose a part of one (the tests recompute one run of each)."""
    return {k: _choice(ident.thermal, ident.angle_softening, k, values, **kwargs) for k in keys}


def _choice_inputs(ident: IdentificationResult) -> dict[str, Any]:
    return study_inputs(ident, choices={k: list(v[1:]) for k, v in CHOICES.items()},
                        frequencies=list(STUDY_FREQUENCIES))


def save_choice_studies(ident: IdentificationResult, force: bool = False) -> Path:
    """Compute the choice studies from ``ident`` and store them."""
    return stored.save(CHOICE_STUDIES, compute_choice_studies(ident), _choice_inputs(ident), force=force)


def choice_studies(ident: IdentificationResult) -> dict[str, ChoiceStudy]:
    """The stored choice studies of ``ident``, by key of :data:`CHOICES` (StaleResultError if made from others)."""
    return stored.load(CHOICE_STUDIES, _choice_inputs(ident), types=(ChoiceStudy,))


def mpc_with_state(state: str, rig: VirtualRig, thermal: ThermalModel, softening: AngleModel,
                   design: KalmanDesign):
    """The MPC for ``rig`` with the state ``state`` of :data:`MPC_STATES`."""
    if state == MPC_STATES[0]:
        return build_controller("mpc", thermal, softening, rig)
    angle = softening if state == MPC_STATES[1] else design.angle_fibre
    kalman = make_estimator(design, "ekf", rig.sample_period_s)
    return build_controller("mpc", thermal, angle, rig, estimator=kalman)


def compute_mpc_state_study(ident: IdentificationResult, states: Sequence[str] = MPC_STATES,
                            **kwargs) -> ChoiceStudy:
    """The MPC with each state on the study runs (seed 101), the Kalman design of
    :func:`tpfbook.designs.kalman_design` (``design_kalman(ident)``, stored)."""
    design = designs.kalman_design(ident)
    kwargs.setdefault("seeds", (101,))
    return choice_study(lambda state, rig: mpc_with_state(state, rig, ident.thermal, ident.angle_softening, design),
                        tuple(states), "MPC state", **kwargs)


def _state_inputs(ident: IdentificationResult) -> dict[str, Any]:
    return study_inputs(ident, states=list(MPC_STATES), frequencies=list(STUDY_FREQUENCIES), seeds=[101])


def save_mpc_state_study(ident: IdentificationResult, force: bool = False) -> Path:
    """Compute the MPC-state study from ``ident`` and store it."""
    return stored.save(MPC_STATE_STUDY, compute_mpc_state_study(ident), _state_inputs(ident), force=force)


def mpc_state_study(ident: IdentificationResult) -> ChoiceStudy:
    """The stored MPC-state study of ``ident``."""
    return stored.load(MPC_STATE_STUDY, _state_inputs(ident), types=(ChoiceStudy,))


def sweep_controllers(ident: IdentificationResult) -> dict[str, Any]:
    """Chapter 10's sweep controllers: the five of the book and the MPC on the paper's eq. (1). The Kalman
    controller gets the stored design (:func:`tpfbook.designs.kalman_design`, ``design_kalman(ident)``)."""
    chosen: dict[str, Any] = {n: n for n in _SWEEP_NAMES[:-1]}
    chosen["kalman"] = functools.partial(make_kalman_controller, design=designs.kalman_design(ident))
    chosen[_SWEEP_NAMES[-1]] = make_mpc_controller          # the bare factory: the paper's eq. (1)
    return chosen


def compute_predictive_sweep(ident: IdentificationResult, frequencies: Sequence[float] = PREDICTIVE_SWEEP_FREQUENCIES,
                             names: Sequence[str] = _SWEEP_NAMES, workers: int = 1) -> SweepResult:
    """:func:`tpfbook.sweep.sweep` of :func:`sweep_controllers` (those ``names``) at ``frequencies``, seed 1."""
    chosen = {n: c for n, c in sweep_controllers(ident).items() if n in names}
    return sweep(ident, frequencies=frequencies, controllers=chosen, progress=False, workers=workers)


def _sweep_inputs(ident: IdentificationResult) -> dict[str, Any]:
    return study_inputs(ident, frequencies=list(PREDICTIVE_SWEEP_FREQUENCIES), controllers=list(_SWEEP_NAMES),
                        seeds=[1])


def save_predictive_sweep(ident: IdentificationResult, force: bool = False) -> Path:
    """Compute chapter 10's sweep from ``ident`` and store it (its bounds are attached again on load)."""
    return save_stored_sweep(PREDICTIVE_SWEEP, compute_predictive_sweep(ident), _sweep_inputs(ident), force=force)


def predictive_sweep(ident: IdentificationResult) -> SweepResult:
    """The stored sweep of ``ident``, with the bounds stored now for its frequencies (:func:`stored_bounds`)."""
    return load_stored_sweep(PREDICTIVE_SWEEP, _sweep_inputs(ident))
