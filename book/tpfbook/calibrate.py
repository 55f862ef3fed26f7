"""Calibration of the virtual rig against what the paper reports.

The rig's free physical parameters are chosen, within their plausible ranges,
so that the rig behaves as the paper's did *for the feedback-only controller*:

* RMS error 1.955 deg at 0.03 Hz and 2.787 deg at 0.06 Hz (Table III, top row);
* ``V_max`` can hold the trajectory's 16 deg peak in steady state;
* natural cooling is what limits the response near 0.06 Hz.

The proposed controller's row (1.286, 1.262 deg) is *not* a target: it is the
prediction the reproduction tests.

Each candidate rig goes through the whole pipeline, as the paper's rig did:
record the Table I step trials, identify eq. (7) and eq. (1) from them, then
run the feedback-only controller with the identified models. Two parameters
are searched (:data:`DEFAULT_GRID`): the chamber's air speed, which sets the
convective cooling and so the cooling time constant, and the bridge resistor
R2, which sets the heating power at V_max and so the loop gain of the
temperature feedback. Those two are what the feedback controller's error at
the two frequencies depends on most. :func:`calibrate_rig` reproduces the
values in :class:`~tpf.params.RigParams`.
"""

from __future__ import annotations

import itertools
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, fields, replace

import numpy as np

from tpf import ParameterError, RigParams, VirtualRig, generate_identification_data, identify, paper, tracking_run

__all__ = ["PAPER_FEEDBACK_RMS", "PAPER_PROPOSED_RMS", "DEFAULT_GRID", "CalibrationPoint", "evaluate_rig",
           "calibrate_rig", "with_fibre", "apply", "steady_angle_at", "cooling_time_constant"]

#: Table III's rows by frequency [Hz] -> RMS error [deg] (from :data:`tpf.paper.TABLE_III_RMS_DEG`).
PAPER_FEEDBACK_RMS = {float(f): row["feedback"] for f, row in paper.TABLE_III_RMS_DEG.items()}
PAPER_PROPOSED_RMS = {float(f): row["proposed"] for f, row in paper.TABLE_III_RMS_DEG.items()}


#: The calibrated parameters and the grid :func:`calibrate_rig` searches by default.
DEFAULT_GRID = {
    "chamber_air_speed_m_per_s": (0.2, 0.3, 0.4, 0.5),
    "R2_ohm": (5.6, 6.2, 6.8),
}


@dataclass(frozen=True)
class CalibrationPoint:
    """One candidate rig and how well it meets the targets."""

    values: dict[str, float]
    feedback_rms: dict[float, float]
    cooling_time_constant_s: float
    steady_angle_at_vmax_deg: float
    steady_fibre_at_vmax_C: float

    @property
    def cost(self) -> float:
        """Sum of squared relative errors against the paper's feedback row."""
        return float(sum((self.feedback_rms[f] / PAPER_FEEDBACK_RMS[f] - 1.0) ** 2 for f in PAPER_FEEDBACK_RMS))

    @property
    def worst_relative_error(self) -> float:
        return float(max(abs(self.feedback_rms[f] / PAPER_FEEDBACK_RMS[f] - 1.0) for f in PAPER_FEEDBACK_RMS))

    @property
    def holds_peak(self) -> bool:
        """V_max holds the 16 deg peak in steady state."""
        return self.steady_angle_at_vmax_deg >= 16.0


def with_fibre(params: RigParams, **changes) -> RigParams:
    """The rig with the same changes made to both fibres of the pair."""
    return replace(params, active=params.active.replace(**changes), opposing=params.opposing.replace(**changes))


def apply(params: RigParams, name: str, value: float) -> RigParams:
    """Set one named parameter: a field of the rig, of its bridge, or of both fibres."""
    if name in {f.name for f in fields(RigParams)}:
        return replace(params, **{name: value})
    if name in {f.name for f in fields(params.bridge)}:
        return replace(params, bridge=params.bridge.replace(**{name: value}))
    if name in {f.name for f in fields(params.active)}:
        return with_fibre(params, **{name: value})
    raise ParameterError(f"unknown rig parameter {name!r}")


def steady_angle_at(params: RigParams, v_in: float) -> tuple[float, float]:
    """Steady true angle [deg] and fibre temperature [degC] under a constant drive (noise-free)."""
    rig = VirtualRig(params, seed=0, camera=False)
    rig.reset()
    for _ in range(int(60.0 / params.sample_period_s)):
        rig.step(v_in)
    s = rig.state
    return s.angle_deg, s.fibre_C


def cooling_time_constant(params: RigParams) -> float:
    """Time for the true fibre rise to fall to 1/e after a 3.0 V step (free cooling at V_min)."""
    rig = VirtualRig(params, seed=0, camera=False)
    rig.reset()
    dt = params.sample_period_s
    for _ in range(int(40.0 / dt)):
        rig.step(3.0)
    rise0 = rig.state.fibre_C - rig.state.ambient_C
    k = 0
    while rig.state.fibre_C - rig.state.ambient_C > rise0 / np.e and k < 10000:
        rig.step(params.rest_voltage_V)
        k += 1
    return k * dt


def evaluate_rig(params: RigParams, seed: int = 0, run_seed: int = 1, values: dict[str, float] | None = None
                 ) -> CalibrationPoint:
    """Run the whole pipeline on one candidate rig (see the module docstring)."""
    with tempfile.TemporaryDirectory() as tmp:
        generate_identification_data(tmp, seed=seed, params=params, force=True)
        ident = identify(tmp)
    rms = {f: tracking_run("feedback", f, ident.thermal, ident.angle, rig_params=params, seed=run_seed).rms()
           for f in PAPER_FEEDBACK_RMS}
    angle, fibre = steady_angle_at(params, 4.0)
    return CalibrationPoint(values=dict(values or {}), feedback_rms=rms,
                            cooling_time_constant_s=cooling_time_constant(params),
                            steady_angle_at_vmax_deg=angle, steady_fibre_at_vmax_C=fibre)


def _evaluate_job(job):
    params, values, seed, run_seed = job
    return evaluate_rig(params, seed=seed, run_seed=run_seed, values=values)


def calibrate_rig(grid: dict[str, tuple[float, ...]] | None = None, base: RigParams | None = None,
                  seed: int = 0, run_seed: int = 1, processes: int = 1,
                  progress=None) -> tuple[CalibrationPoint, list[CalibrationPoint]]:
    """Grid search over the calibrated parameters; return the best point and all points.

    A candidate qualifies only if ``V_max`` holds the 16 deg peak in steady
    state. The best is the qualifying point of least
    :attr:`~CalibrationPoint.cost`. With the default grid and base this
    returns the values :class:`~tpf.params.RigParams` carries.

    Parameters
    ----------
    grid
        Parameter name to the values to try (default :data:`DEFAULT_GRID`).
    processes
        Worker processes (each point takes several seconds).
    progress
        Called with each :class:`CalibrationPoint` as it is done.
    """
    grid = grid if grid is not None else DEFAULT_GRID
    base = base if base is not None else RigParams()
    names = list(grid)
    jobs = []
    for combo in itertools.product(*(grid[n] for n in names)):
        params = base
        values = dict(zip(names, map(float, combo)))
        for n, v in values.items():
            params = apply(params, n, v)
        jobs.append((params, values, seed, run_seed))
    points = []
    if processes > 1:
        with ProcessPoolExecutor(processes) as pool:
            for pt in pool.map(_evaluate_job, jobs):
                points.append(pt)
                if progress is not None:
                    progress(pt)
    else:
        for job in jobs:
            pt = _evaluate_job(job)
            points.append(pt)
            if progress is not None:
                progress(pt)
    ok = [p for p in points if p.holds_peak]
    best = min(ok or points, key=lambda p: p.cost)
    return best, points
