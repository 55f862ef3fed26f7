"""Studies of the predictive controllers (preview feed-forward, MPC) on runs the sweep does not score.

The sweep scores the frequencies 0.01-0.15 Hz (step 0.01) with noise seed 1.
The choices of the predictive controllers (the preview's lead, the MPC's
horizon and weights) are made here on other frequencies and other seeds
(:data:`STUDY_FREQUENCIES`, :data:`STUDY_SEEDS`), so that the sweep is not
the data they were tuned on. The score of a choice is the geometric mean
RMS over those runs (every frequency counts alike, whatever its size).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from tpf import AngleModel, ThermalModel, VirtualRig, build_controller, run, tracking_run
from tpf.control import SinusoidReference
from tpf.paper import TRAJECTORY_START_S

__all__ = ["STUDY_FREQUENCIES", "STUDY_SEEDS", "CHOICE_TOLERANCE", "ChoiceStudy", "choice_study", "lead_study", "mpc_study",
           "SolveTimes", "mpc_solve_times"]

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
