"""The paper's experiments: the identification steps (eq. 15, Table I), the tracking trajectory (section IV) and
:func:`generate_identification_data` (``python -m tpf generate-data``), which made the shipped data."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import paper
from .data.schema import RigInfo, rig_json_text, trial_csv_text, trial_filename
from .errors import ParameterError
from .params import RigParams
from .rig.interface import Rig
from .rig.virtual import VirtualRig
from .safeio import AtomicDirectory
from .validate import check_seed

__all__ = ["TABLE_I_VOLTAGES", "TRIALS_PER_VOLTAGE", "STEP_ON_S", "STEP_OFF_S", "STEP_RECORD_S", "step_voltage",
           "desired_angle_deg", "trial_seed", "StepRecord", "run_step_experiment", "generate_identification_data"]

TABLE_I_VOLTAGES = paper.TABLE_I_VOLTAGES_V
TRIALS_PER_VOLTAGE = paper.TRIALS_PER_VOLTAGE
STEP_ON_S = paper.STEP_ON_S
STEP_OFF_S = paper.STEP_OFF_S
#: Record length [s]: 5 s of rest, 35 s of heating, 30 s of cooling (about twelve 2.4 s time constants).
STEP_RECORD_S = 70.0


def step_voltage(t_s, v_ref: float, v_min: float = 0.1, t_on: float = STEP_ON_S, t_off: float = STEP_OFF_S):
    """Eq. (15): ``V_ref`` for ``t_on < t < t_off``, ``V_min`` otherwise."""
    t = np.asarray(t_s, dtype=float)
    out = np.where((t > t_on) & (t < t_off), v_ref, v_min)
    return float(out) if out.ndim == 0 else out


def desired_angle_deg(t_s, frequency_Hz: float, amplitude_deg: float = paper.TRAJECTORY_AMPLITUDE_DEG,
                      t_start: float = paper.TRAJECTORY_START_S):
    """Section IV's trajectory: 0 until ``t_start``, then ``-A cos(2 pi f (t - t_start)) + A``."""
    if not frequency_Hz > 0:
        raise ParameterError(f"frequency must be > 0 Hz, got {frequency_Hz}")
    t = np.asarray(t_s, dtype=float)
    out = np.where(t < t_start, 0.0,
                   -amplitude_deg * np.cos(2.0 * np.pi * frequency_Hz * (t - t_start)) + amplitude_deg)
    return float(out) if out.ndim == 0 else out


def trial_seed(seed: int, v_ref: float, trial: int) -> int:
    """Noise seed of one trial: ``1000 seed + 10 round(10 V_ref) + trial``, so each trial differs."""
    return 1000 * int(seed) + 10 * int(round(10 * v_ref)) + int(trial)


@dataclass(frozen=True)
class StepRecord:
    """One step experiment as recorded (the columns of the schema) plus the rig's truth."""

    time_s: np.ndarray
    v_in_V: np.ndarray
    v_out_V: np.ndarray
    temperature_C: np.ndarray
    angle_deg: np.ndarray
    true_fibre_C: np.ndarray
    true_wire_C: np.ndarray


def run_step_experiment(rig: Rig, v_ref: float, v_min: float = 0.1, duration_s: float = STEP_RECORD_S) -> StepRecord:
    """Apply eq. (15) open loop to one fibre (the other is a passive spring) and record it."""
    n = int(round(duration_s / rig.sample_period_s)) + 1
    t = np.arange(n) * rig.sample_period_s
    v_cmd = step_voltage(t, v_ref, v_min)
    reading, rows = rig.reset(), []
    truth = getattr(rig, "state", None) is not None
    for k in range(n):
        s = rig.state if truth else None
        rows.append((reading.v_out, reading.camera_C, reading.angle_deg, s.fibre_C if s is not None else np.nan,
                     s.wire_C if s is not None else np.nan))
        if k < n - 1:
            reading = rig.step(float(v_cmd[k]), 0.0)
    return StepRecord(t, v_cmd, *np.array(rows, dtype=float).T)


def generate_identification_data(directory: str | os.PathLike, seed: int = 0, params: RigParams | None = None,
                                 force: bool = False, voltages=TABLE_I_VOLTAGES,
                                 trials: int = TRIALS_PER_VOLTAGE) -> list[Path]:
    """Record the Table I protocol on the virtual rig (``params``; each trial seeded by :func:`trial_seed`) and
    write ``step_*.csv`` and ``rig.json`` to ``directory``, whole or not at all (a concurrent run is a
    :class:`~tpf.errors.BusyError`); ``force`` replaces the set's own files. Returns the files."""
    if str(directory) == "":
        raise ParameterError("generate_identification_data: an empty directory name ('') is not a directory")
    seed = check_seed(seed)   # the limit every command uses (a longer seed would not be read back)
    if seed is None:
        raise ParameterError("generate_identification_data: seed must be an integer, got None")
    params = params if params is not None else RigParams()
    directory = Path(directory)
    names = [trial_filename(v, n) for v in voltages for n in range(1, trials + 1)]
    names.append("rig.json")
    written, v_min = [], params.rest_voltage_V
    with AtomicDirectory(directory, names, force=force, last="rig.json") as out:
        for v in voltages:
            for n in range(1, trials + 1):
                rig = VirtualRig(params, seed=trial_seed(seed, v, n), camera=True)
                rec = run_step_experiment(rig, v, v_min)
                text = trial_csv_text(rec.time_s, rec.v_in_V, rec.v_out_V, rec.temperature_C, rec.angle_deg)
                written.append(out.write(trial_filename(v, n), text.encode("utf-8")))
        b = params.bridge
        info = RigInfo(R1_ohm=b.R1_ohm, R2_ohm=b.R2_ohm, R3_ohm=b.R3_ohm, R4_ohm=b.R4_ohm,
                       ambient_C=params.ambient_C, v_min_V=v_min, sample_period_s=params.sample_period_s,
                       extra={"simulated": True, "generator": "tpf.experiments.generate_identification_data",
                              "seed": int(seed), "command": f"python -m tpf generate-data DIR --seed {int(seed)}"})
        written.append(out.write("rig.json", rig_json_text(info).encode("utf-8")))
    return written
