"""Stored studies of the identification chapter (5) and the beyond-the-paper chapter (8).

Each is computed by ``python -m tpfbook stored NAME --force`` into ``book/data/stored/NAME.json``
(:mod:`tpfbook.stored`) with the inputs it depends on (the identification's coefficients, the rig's
and the controllers' parameters, the seeds, the frequencies), and loaded back as the same result type
the chapter would have computed, so its methods (tables, plots) still apply:

* ``ident-bootstrap``: :func:`tpfbook.identification.bootstrap_over_trials` of the output-error
  identification, 20 resamples of whole trials, each refitting eqs. (7) and (1);
* ``beyond-sweep``: :func:`tpfbook.sweep.sweep` of the feedback, proposed, Kalman and antagonistic
  controllers over :data:`tpfbook.sweep.SWEEP_FREQUENCIES`.

``tests/test_stored_tracking.py`` recomputes a part of each and compares.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from tpf import ControllerConfig, IdentificationResult, RigParams
from tpf.control import make_antagonistic_controller, make_kalman_controller

from . import designs, stored
from .identification import bootstrap_over_trials
from .sweep import SWEEP_FREQUENCIES, SweepResult, load_stored_sweep, save_stored_sweep, sweep

__all__ = ["IDENT_BOOTSTRAP", "BEYOND_SWEEP", "BOOTSTRAP_RESAMPLES", "SWEEP_SEEDS", "SWEEP_CONTROLLERS",
           "compute_bootstrap", "save_bootstrap", "ident_bootstrap", "beyond_controllers", "compute_beyond_sweep",
           "save_beyond_sweep", "beyond_sweep"]

IDENT_BOOTSTRAP = "ident-bootstrap"
BEYOND_SWEEP = "beyond-sweep"
#: Chapter 5's bootstrap: resamples and seed of :func:`bootstrap_over_trials`.
BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED = 20, 0
#: Chapter 8's sweep: one noise seed per controller and frequency.
SWEEP_SEEDS: tuple[int, ...] = (1,)
SWEEP_CONTROLLERS: tuple[str, ...] = ("feedback", "proposed", "kalman", "antagonistic")


def _plain(obj: Any) -> Any:
    """A dataclass's fields as plain JSON values (stored inputs hold no type tags)."""
    return stored.decode(stored.encode(dataclasses.asdict(obj)))


def _run_inputs(ident: IdentificationResult) -> dict[str, Any]:
    """What a closed-loop study depends on: the identification, the calibrated rig, the paper's controller."""
    return {**stored.identification_inputs(ident), "rig": _plain(RigParams()),
            "controller": _plain(ControllerConfig())}


# --------------------------------------------------------------------------- chapter 5: the bootstrap
def _bootstrap_inputs(ident: IdentificationResult) -> dict[str, Any]:
    return {**stored.identification_inputs(ident), "trials": [p.name for p in ident.trials],
            "n_resamples": BOOTSTRAP_RESAMPLES, "seed": BOOTSTRAP_SEED}


def compute_bootstrap(ident: IdentificationResult, n_resamples: int = BOOTSTRAP_RESAMPLES) -> dict[str, np.ndarray]:
    """``bootstrap_over_trials(ident.trials, ident.thermal, ident.angle, n_resamples, seed=0)``; the first
    ``k`` resamples do not depend on ``n_resamples`` (one random stream)."""
    return bootstrap_over_trials(list(ident.trials), ident.thermal, ident.angle,
                                 n_resamples=n_resamples, seed=BOOTSTRAP_SEED)


def save_bootstrap(ident: IdentificationResult, force: bool = False) -> Path:
    """Compute chapter 5's bootstrap from ``ident`` (the output-error identification) and store it."""
    return stored.save(IDENT_BOOTSTRAP, compute_bootstrap(ident), _bootstrap_inputs(ident), force=force)


def ident_bootstrap(ident: IdentificationResult) -> dict[str, np.ndarray]:
    """The stored bootstrap of ``ident``: ``{"thermal": (20, 5) b1..b5, "angle": (20, 2)}``."""
    return stored.load(IDENT_BOOTSTRAP, _bootstrap_inputs(ident))


# --------------------------------------------------------------------------- chapter 8: the sweep
def _sweep_inputs(ident: IdentificationResult) -> dict[str, Any]:
    return {**_run_inputs(ident), "frequencies": [float(f) for f in SWEEP_FREQUENCIES],
            "seeds": list(SWEEP_SEEDS), "controllers": list(SWEEP_CONTROLLERS)}


def beyond_controllers(ident: IdentificationResult) -> dict[str, Any]:
    """Chapter 8's four controllers: the paper's two, the Kalman one (stored design) and the antagonistic one."""
    kalman = functools.partial(make_kalman_controller, design=designs.kalman_design(ident))
    return {"feedback": "feedback", "proposed": "proposed", "kalman": kalman,
            "antagonistic": make_antagonistic_controller}


def compute_beyond_sweep(ident: IdentificationResult, frequencies: Sequence[float] | None = None,
                         workers: int = 2) -> SweepResult:
    """``sweep`` of :func:`beyond_controllers` over ``frequencies`` (default all of ``SWEEP_FREQUENCIES``)."""
    return sweep(ident.thermal, ident.angle, frequencies=frequencies, controllers=beyond_controllers(ident),
                 seeds=SWEEP_SEEDS, workers=workers, progress=False)


def save_beyond_sweep(ident: IdentificationResult, force: bool = False) -> Path:
    """Compute chapter 8's sweep and store it."""
    return save_stored_sweep(BEYOND_SWEEP, compute_beyond_sweep(ident), _sweep_inputs(ident), force=force)


def beyond_sweep(ident: IdentificationResult) -> SweepResult:
    """The stored sweep of chapter 8, as the :class:`SweepResult` :func:`compute_beyond_sweep` returns; the
    achievable bounds beside it are read afresh (:func:`stored_bounds`, themselves a stored study)."""
    return load_stored_sweep(BEYOND_SWEEP, _sweep_inputs(ident))
