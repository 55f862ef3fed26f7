"""Studies behind the book's chapters 4 to 6: the computations the chapters show.

Nothing here changes how the rig, the models or the controllers work; these
functions run them in the configurations a chapter needs and return plain
results (dataclasses and arrays) for it to print and plot.

* The virtual rig (chapter 4): a datasheet drawn from the parameter classes
  (:func:`datasheet`); where the heat goes (:func:`loss_budget`); the resistance sensing's noise and bias against the drive
  (:func:`sensing_noise_vs_drive`), the eq. (14) round trip; the voltage that
  holds an angle (:func:`holding_voltage`); free cooling and the frequency it
  limits (:func:`free_cooling`, :func:`cooling_limit_frequency`,
  :func:`cooling_shortfall`); the calibration's targets evaluated on a small
  neighbourhood of the calibrated point (:func:`neighbourhood`,
  :func:`evaluate_points`, :class:`BackgroundEvaluation`, :func:`calibration_targets`).
* Identification (chapter 5): our Table II with derived quantities
  (:func:`table_ii`), the one-node equivalent of the rig's physics
  (:func:`physical_thermal_model`, :func:`rig_angle_model`), simulations and residuals of fitted models
  (:func:`simulate_trials`), one-step against simulation error
  (:func:`one_step_rmse`), the bias of the equation-error fit
  (:func:`equation_error_bias`), the scale of ``c, b, k_s``
  (:func:`scale_invariance`), and the identified one-node model against the
  rig's two thermal nodes (:func:`one_node_vs_two_node`).
* Tracking (chapter 6): Table III's runs (:func:`tracking_runs`), the error
  floor the low-pass filter of eq. (3) sets (:func:`lowpass_floor_rms`,
  :func:`ideal_tracking_rms`), the error by phase and over one period
  (:func:`phase_split_rms`, :func:`fold_period`), the paper's ambiguous
  choices (:func:`ambiguity_study`), the spread over noise seeds
  (:func:`seed_spread`; Table III with it: :func:`table_iii_seeds`), the effect of ``tau`` (:func:`tau_study`) and an error
  budget with diagnostic variants (:func:`error_budget`,
  :class:`TrueTemperatureEstimator`).

Every study that draws noise takes its seed as an argument; none keeps state
between calls.
"""

from __future__ import annotations

import html
import inspect
import json
import math
import multiprocessing
import re
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from tpfbook.calibrate import PAPER_FEEDBACK_RMS, CalibrationPoint, apply, evaluate_rig
from tpf import (AngleInverse, AngleModel, Bridge, ControllerConfig, ControllerSpec, EstimatedTemperatureController,
                 EstimatorOptions, IdentificationResult, ModelEstimator, ParameterError, RigParams, RunResult, RunSpec,
                 ThermalModel, VirtualRig, desired_angle_deg, tracking_batch, tracking_run)
from tpf.data import IdentificationData, Trial
from tpf.experiments import run_step_experiment
from tpf.identify import PreparedTrial, fit_thermal_equation_error, fit_thermal_output_error, prepare_trial
from tpf.control import PAPER_CONTROLLERS as CONTROLLERS
from tpf.loop import DEFAULT_PERIODS, SCORED_PERIODS, TRAJECTORY_START_S
from tpf.models import (angle_inverse_coefficients, bridge_output, bridge_resistance, power_partials, simulate_angle,
                        simulate_thermal, thermal_model_from_physics)
from tpf.rig.physics import FibreConstants, mixed_convection_h, radiative_flux
from tpf.params import FibreParams, Instruments

__all__ = [
    # chapter 4
    "DatasheetRow",
    "datasheet",
    "bridge_round_trip",
    "LossBudget",
    "loss_budget",
    "SensingNoise",
    "sensing_noise_vs_drive",
    "holding_voltage",
    "FreeCooling",
    "free_cooling",
    "demanded_descent_rate",
    "cooling_limit_frequency",
    "cooling_shortfall",
    "calibrated_values",
    "neighbourhood",
    "BackgroundEvaluation",
    "evaluate_points",
    "CalibrationTarget",
    "calibration_targets",
    # chapter 5
    "ParameterRow",
    "table_ii",
    "physical_thermal_model",
    "rig_angle_model",
    "prepared_trials",
    "TrialSimulation",
    "simulate_trials",
    "one_step_rmse",
    "BiasPoint",
    "equation_error_bias",
    "ScalePoint",
    "scale_invariance",
    "NodeComparison",
    "one_node_vs_two_node",
    # chapter 6
    "tracking_runs",
    "lowpass_floor_rms",
    "ideal_tracking_rms",
    "phase_split_rms",
    "FoldedError",
    "fold_period",
    "AMBIGUITIES",
    "AmbiguityRow",
    "ambiguity_study",
    "seed_spread",
    "SeedTable",
    "table_iii_seeds",
    "tau_study",
    "TrueTemperatureEstimator",
    "BudgetRow",
    "error_budget",
    "phase_split_table",
    "plot_folded",
    "floor_table",
    "budget_table",
    "tau_table",
    "plot_tau",
    "ambiguity_table",
    # presentation
    "html_table",
]


# =========================================================================== chapter 4
# --------------------------------------------------------------------------- datasheet
@dataclass(frozen=True)
class DatasheetRow:
    """One line of the rig's datasheet.

    Attributes
    ----------
    part
        Which parameter class the value belongs to (``"fibre"``, ``"bridge"``,
        ``"instruments"``, ``"rig"``).
    name
        Field or property name in :mod:`tpf.params`.
    value
        The value, in ``unit``.
    unit
        Unit, read from the name's suffix (``_ohm``, ``_W_per_K``, ...).
    source
        Where the value comes from: ``"paper"``, ``"calibrated"`` (:mod:`tpfbook.calibrate`), ``"chosen"``
        (a modelling choice with its reason), ``"handbook"`` (a textbook,
        datasheet-class or design value) or ``"derived"`` (a property computed from the others).
    note
        The reason given in the class docstring (first sentences).
    """

    part: str
    name: str
    value: float
    unit: str
    source: str
    note: str


# Longest suffix first: "_W_per_K" must win over "_per_K" and "_K".
_UNIT_SUFFIXES: tuple[tuple[str, str], ...] = (
    ("_J_per_m3K", "J/(m^3 K)"),
    ("_J_per_kgK", "J/(kg K)"),
    ("_kg_per_m3", "kg/m^3"),
    ("_Nms_per_rad", "N m s/rad"),
    ("_Nm_per_rad", "N m/rad"),
    ("_Nm_per_K", "N m/K"),
    ("_W_per_K", "W/K"),
    ("_J_per_K", "J/K"),
    ("_m_per_s", "m/s"),
    ("_ohm_m", "ohm m"),
    ("_per_K", "1/K"),
    ("_ohm", "ohm"),
    ("_deg", "deg"),
    ("_m2", "m^2"),
    ("_Pa", "Pa"),
    ("_C", "degC"),
    ("_K", "K"),
    ("_V", "V"),
    ("_A", "A"),
    ("_s", "s"),
    ("_m", "m"),
    ("_bits", "bit"),
    ("_gain", "1"),
)


def _unit_of(name: str) -> str:
    for suffix, unit in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    return "1"


#: the datasheet's reason and source for every parameter field, by class (stored with the book's data)
DATASHEET_NOTES = Path(__file__).resolve().parent.parent / "data" / "datasheet_notes.json"


def _attribute_docs(cls: type) -> dict[str, str]:
    """The datasheet's note for each field of ``cls`` as ``{field name: description}``.

    The notes are the book's (:data:`DATASHEET_NOTES`); a field without one is an
    error, so that a new parameter cannot enter the datasheet without its source.
    """
    notes = json.loads(DATASHEET_NOTES.read_text(encoding="utf-8")).get(cls.__name__, {})
    missing = [f.name for f in fields(cls) if f.name not in notes]
    if missing:
        raise KeyError(f"{DATASHEET_NOTES.name} has no note for {cls.__name__}: {missing}")
    return notes


#: Fields whose docstring does not say where the value comes from, with the answer.
_NOTE_OVERRIDES: dict[str, tuple[str, str]] = {
    "copper_resistivity_ohm_m": ("handbook", "Annealed copper at 20 degC; with the diameter it gives the wire length."),
    "rest_voltage_V": ("paper", "V_min = 0.1 V (eq. 15): the drive before a run starts; the rig settles at it."),
    "adc_lsb_V": ("derived", "One AD count: 2 x range / 2^bits."),
}


def _source_of(note: str) -> str:
    """Classify a docstring reason by the words it uses (see :class:`DatasheetRow`)."""
    low = note.lower()
    if "*calibrated*" in low:
        return "calibrated"
    if low.startswith("from the paper") or "(paper)" in low or "(pex" in low or "(pmx" in low:
        return "paper"
    if "chosen" in low:
        return "chosen"
    return "handbook"


def _short(note: str, sentences: int = 2) -> str:
    text = " ".join(note.replace("``", "").replace("*", "").split())  # drop reST markup
    parts = re.split(r"(?<=[.!?])\s+", text)
    return " ".join(parts[:sentences]).strip()


_DERIVED = {
    "fibre": ("wire_length_m", "wire_heat_capacity_J_per_K", "fibre_heat_capacity_J_per_K",
              "outer_diameter_m", "envelope_area_m2", "torsion_stiffness_Nm_per_rad"),
    "bridge": ("gain",),
    "instruments": ("adc_lsb_V", "dac_lsb_V"),
}


def datasheet(params: RigParams | None = None, derived: bool = True) -> list[DatasheetRow]:
    """The virtual rig's parameters as a datasheet, read from :mod:`tpf.params`.

    Every numeric field of :class:`~tpf.params.FibreParams` (the active
    fibre; the opposing one is identical by default),
    :class:`~tpf.params.Bridge`, :class:`~tpf.params.Instruments` and
    :class:`~tpf.params.RigParams` gives one row; its unit comes from the
    field's name and its reason and source from the class docstring. With
    ``derived``, the properties computed from those fields (heat capacities,
    torsion stiffness ``G J / L``, converter resolutions) follow.

    Parameters
    ----------
    params
        The rig (default: the calibrated :class:`~tpf.params.RigParams`).
    derived
        Whether to append the derived quantities.

    Returns
    -------
    list of DatasheetRow
    """
    params = params if params is not None else RigParams()
    parts: list[tuple[str, Any, type]] = [
        ("fibre", params.active, FibreParams),
        ("bridge", params.bridge, Bridge),
        ("instruments", params.instruments, Instruments),
        ("rig", params, RigParams),
    ]
    rows: list[DatasheetRow] = []
    for part, obj, cls in parts:
        docs = _attribute_docs(cls)
        for f in fields(obj):
            value = getattr(obj, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or is_dataclass(value):
                continue
            note = docs.get(f.name, "")
            source = _source_of(note)
            if f.name in _NOTE_OVERRIDES:
                source, note = _NOTE_OVERRIDES[f.name]
            rows.append(DatasheetRow(part, f.name, float(value), _unit_of(f.name), source, _short(note)))
        if derived:
            for name in _DERIVED.get(part, ()):
                prop = getattr(cls, name)
                note = inspect.getdoc(prop) or _NOTE_OVERRIDES.get(name, ("", ""))[1]
                unit = "V/V" if name == "gain" else _unit_of(name)
                rows.append(DatasheetRow(part, name, float(getattr(obj, name)), unit, "derived",
                                         _short(note, sentences=4)))
    return rows


def bridge_round_trip(bridge: Bridge, resistances_ohm: np.ndarray, drives_V: np.ndarray) -> np.ndarray:
    """Largest ``|R - eq14(forward(R))|`` [ohm] over a grid of resistances and drives.

    The forward model ``V_out = (R4/R3) V_e (R2/(R + R2) - 1/2)``
    (:func:`tpf.models.bridge_output`) followed by eq. (14)
    (:func:`tpf.models.bridge_resistance`) must give back ``R``; this returns
    the round-trip error for each drive (noise-free, so it is rounding only).
    """
    R = np.asarray(resistances_ohm, dtype=float)
    out = []
    for v in np.asarray(drives_V, dtype=float):
        back = bridge_resistance(bridge_output(R, v, bridge), v, bridge)
        out.append(float(np.max(np.abs(back - R))))
    return np.asarray(out)


@dataclass(frozen=True)
class LossBudget:
    """Where the Joule heat goes in steady state under a constant drive [W].

    Attributes
    ----------
    drive_V
        The constant drive.
    wire_C, fibre_C
        Settled winding and fibre temperatures [degC].
    joule_W
        Heating power ``V^2 R / (R + R2)^2``.
    paths
        Heat flow to the surroundings by path: convection and radiation from
        the winding and from the bare fibre, conduction into the leads and
        into the clamps. In steady state they add up to ``joule_W``.
    h_W_per_m2K
        The mixed-convection coefficient at the winding's temperature.
    """

    drive_V: float
    wire_C: float
    fibre_C: float
    joule_W: float
    paths: dict[str, float]
    h_W_per_m2K: float

    @property
    def total_loss_W(self) -> float:
        return float(sum(self.paths.values()))


def loss_budget(drive_V: float, params: RigParams | None = None, settle_s: float = 40.0) -> LossBudget:
    """Settle the noise-free rig at ``drive_V`` and split the heat loss by path.

    The terms are those of the rig's two-node energy balance (see
    :mod:`tpf.rig`), evaluated with the same correlations
    (:func:`tpf.rig.physics.mixed_convection_h`, :func:`tpf.rig.physics.radiative_flux`)
    at the settled temperatures.
    """
    params = params if params is not None else RigParams()
    fib, br = params.active, params.bridge
    rig = VirtualRig(params, seed=0, camera=False)
    rig.reset()
    for _ in range(int(round(settle_s / params.sample_period_s))):
        rig.step(float(drive_V))
    s = rig.state
    ta, tw, tf = s.ambient_C, s.wire_C, s.fibre_C
    f = FibreConstants(fib)   # the areas and conductances of the rig's definition
    aw, af = f.aw, f.af
    h = mixed_convection_h(tw, ta, f.d_out, params.chamber_air_speed_m_per_s)
    paths = {
        "convection (winding)": h * aw * (tw - ta),
        "convection (bare fibre)": h * af * (tf - ta),
        "radiation (winding)": radiative_flux(tw, ta, fib.emissivity) * aw,
        "radiation (bare fibre)": radiative_flux(tf, ta, fib.emissivity) * af,
        "conduction into leads": f.g_lead * (tw - ta),
        "conduction into clamps": f.g_end * (tf - ta),
    }
    joule = s.v_applied_V**2 * s.R_ohm / (s.R_ohm + br.R2_ohm) ** 2
    return LossBudget(float(drive_V), tw, tf, float(joule), {k: float(v) for k, v in paths.items()}, float(h))


# --------------------------------------------------------------------------- sensing noise
@dataclass(frozen=True)
class SensingNoise:
    """Quality of the resistance (so temperature) measurement at constant drives.

    All arrays have one value per drive. "Temperature equivalent" divides by
    the heater's ``dR/dT = R20 alpha`` (about 3.1 mohm/K), i.e. it is the
    winding temperature that the resistance error would stand for.

    Attributes
    ----------
    drive_V
        The constant drive ``V_in`` [V].
    wire_C
        True (settled) winding temperature at that drive [degC].
    resistance_std_ohm, resistance_bias_ohm
        Standard deviation and mean of eq. (14)'s resistance minus the true one.
    temperature_std_K, temperature_bias_K
        The same as temperature equivalents.
    predicted_std_K
        First-order prediction: the AD input noise (amplifier noise and
        quantisation, ``sqrt(sigma^2 + lsb^2/12)``) divided by the bridge's
        sensitivity ``|dV_out/dT|``.
    sensitivity_mV_per_K
        Bridge output change per kelvin of winding, ``|dV_out/dR| dR/dT`` [mV/K]:
        proportional to the drive.
    """

    drive_V: np.ndarray
    wire_C: np.ndarray
    resistance_std_ohm: np.ndarray
    resistance_bias_ohm: np.ndarray
    temperature_std_K: np.ndarray
    temperature_bias_K: np.ndarray
    predicted_std_K: np.ndarray
    sensitivity_mV_per_K: np.ndarray


def sensing_noise_vs_drive(drives_V: Sequence[float], params: RigParams | None = None, seed: int = 0,
                           settle_s: float = 25.0, samples: int = 2000) -> SensingNoise:
    """Measure the noise and bias of eq. (14) on the virtual rig at constant drives.

    For each drive the rig (camera off) is held at that drive for ``settle_s``
    so its temperature settles, then ``samples`` readings are converted to
    resistance by eq. (14), with the *commanded* drive as ``V_e`` (what a
    controller knows), and compared with the rig's true resistance.

    The bridge is excited by the heating drive itself, so its output, and
    its sensitivity to the resistance, scale with ``V_in``; the AD board's
    noise does not. At ``V_min = 0.1 V`` the same noise is forty times larger
    in kelvin than at 4 V. The bias at small drives comes from the DA board:
    one count is about 1.1 mV at the amplifier's output, 1 % of 0.1 V.

    Parameters
    ----------
    drives_V
        Constant drives to test [V], each > 0.
    params
        The rig (default: the calibrated one).
    seed
        Noise seed of the rig (the same for every drive).
    settle_s, samples
        Settling time before, and number of readings in, each measurement.
    """
    params = params if params is not None else RigParams()
    drives = np.asarray(list(drives_V), dtype=float)
    if drives.size == 0 or not (drives > 0).all():
        raise ParameterError("drives_V must be non-empty and > 0 (an undriven bridge gives no reading)")
    if samples < 2:
        raise ParameterError("samples must be >= 2")
    fib = params.active
    br = params.bridge
    ins = params.instruments
    r20 = fib.heater_resistance_ohm / (1.0 + fib.copper_tcr_per_K * (fib.heater_reference_C - 20.0))
    dR_dT = r20 * fib.copper_tcr_per_K
    sigma_v = math.sqrt(ins.bridge_noise_V**2 + ins.adc_lsb_V**2 / 12.0)
    wire, r_std, r_bias, pred, sens = [], [], [], [], []
    n_settle = int(round(settle_s / params.sample_period_s))
    for v in drives:
        rig = VirtualRig(params, seed=seed, camera=False)
        rig.reset()
        for _ in range(n_settle):
            rig.step(float(v))
        err = np.empty(samples)
        for i in range(samples):
            reading = rig.step(float(v))
            err[i] = float(bridge_resistance(reading.v_out, float(v), br)) - rig.state.R_ohm
        R = rig.state.R_ohm
        wire.append(rig.state.wire_C)
        r_std.append(float(np.std(err)))
        r_bias.append(float(np.mean(err)))
        dvdr = br.gain * v * br.R2_ohm / (R + br.R2_ohm) ** 2
        sens.append(1e3 * dvdr * dR_dT)
        pred.append(sigma_v / (dvdr * dR_dT))
    r_std_a = np.asarray(r_std)
    r_bias_a = np.asarray(r_bias)
    return SensingNoise(drive_V=drives, wire_C=np.asarray(wire), resistance_std_ohm=r_std_a,
                        resistance_bias_ohm=r_bias_a, temperature_std_K=r_std_a / dR_dT,
                        temperature_bias_K=r_bias_a / dR_dT, predicted_std_K=np.asarray(pred),
                        sensitivity_mV_per_K=np.asarray(sens))


# --------------------------------------------------------------------------- holding and cooling
def _steady_angle(params: RigParams, v_in: float, settle_s: float) -> float:
    rig = VirtualRig(params, seed=0, camera=False)
    rig.reset()
    for _ in range(int(round(settle_s / params.sample_period_s))):
        rig.step(v_in)
    return rig.state.angle_deg


def holding_voltage(angle_deg: float, params: RigParams | None = None, v_max: float = 4.0,
                    tol_V: float = 1e-3, settle_s: float = 40.0) -> float:
    """The constant drive [V] whose steady true angle is ``angle_deg`` (bisection).

    The steady angle rises monotonically with the drive. Each trial holds the
    noise-free rig at the drive for ``settle_s`` (more than ten cooling time
    constants) as :func:`tpfbook.calibrate.steady_angle_at` does.

    Raises
    ------
    ParameterError
        If even ``v_max`` cannot hold ``angle_deg``.
    """
    params = params if params is not None else RigParams()
    lo, hi = params.rest_voltage_V, float(v_max)
    if _steady_angle(params, hi, settle_s) < angle_deg:
        raise ParameterError(f"{v_max} V cannot hold {angle_deg} deg in steady state")
    while hi - lo > tol_V:
        mid = 0.5 * (lo + hi)
        if _steady_angle(params, mid, settle_s) < angle_deg:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class FreeCooling:
    """Natural cooling from a steadily held angle, the drive at V_min (true state, no noise).

    Attributes
    ----------
    time_s
        Time since the drive dropped to V_min [s].
    angle_deg
        True joint angle [deg].
    fibre_rise_K, wire_rise_K
        True fibre and winding temperatures above ambient [K].
    hold_V
        The drive that held the starting angle [V].
    """

    time_s: np.ndarray
    angle_deg: np.ndarray
    fibre_rise_K: np.ndarray
    wire_rise_K: np.ndarray
    hold_V: float

    def rate_at(self, angle_deg: float) -> float:
        """Fastest fall of the angle [deg/s] once it has come down to ``angle_deg``."""
        rate = -np.gradient(self.angle_deg, self.time_s)
        below = np.nonzero(self.angle_deg <= angle_deg)[0]
        if below.size == 0:
            raise ParameterError(f"free cooling never reaches {angle_deg} deg")
        return float(rate[below[0]])


def free_cooling(params: RigParams | None = None, peak_deg: float = 16.0, duration_s: float = 30.0,
                 hold_V: float | None = None) -> FreeCooling:
    """Hold ``peak_deg`` in steady state, then drop the drive to V_min and record the fall.

    Free cooling is the fastest the angle can fall with one heated fibre: no
    controller can command less than V_min. So it bounds from below what any
    controller can do in the trajectory's cooling phase.

    Parameters
    ----------
    params
        The rig (default: the calibrated one).
    peak_deg
        The starting angle (the trajectory's peak is 16 deg).
    duration_s
        How long to record the cooling.
    hold_V
        The holding drive, if already known (else :func:`holding_voltage`).
    """
    params = params if params is not None else RigParams()
    hold = holding_voltage(peak_deg, params) if hold_V is None else float(hold_V)
    rig = VirtualRig(params, seed=0, camera=False)
    rig.reset()
    for _ in range(int(round(40.0 / params.sample_period_s))):
        rig.step(hold)
    n = int(round(duration_s / params.sample_period_s)) + 1
    ang, fib, wire = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        s = rig.state
        ang[k], fib[k], wire[k] = s.angle_deg, s.fibre_C - s.ambient_C, s.wire_C - s.ambient_C
        if k < n - 1:
            rig.step(params.rest_voltage_V)
    return FreeCooling(np.arange(n) * params.sample_period_s, ang, fib, wire, hold)


def demanded_descent_rate(angle_deg, frequency_Hz: float, amplitude_deg: float = 8.0):
    """How fast the trajectory falls when it passes ``angle_deg`` [deg/s].

    On ``theta_d = A - A cos(phi)`` the speed is ``A omega sin(phi)``, i.e.
    ``omega sqrt(theta (2A - theta))`` in terms of the angle itself; it peaks
    at ``A omega`` at mid-stroke.
    """
    th = np.asarray(angle_deg, dtype=float)
    out = 2.0 * np.pi * frequency_Hz * np.sqrt(np.clip(th * (2.0 * amplitude_deg - th), 0.0, None))
    return float(out) if out.ndim == 0 else out


def cooling_limit_frequency(cooling: FreeCooling, amplitude_deg: float = 8.0) -> float:
    """Frequency [Hz] at which free cooling just keeps up with the trajectory's steepest descent.

    The trajectory falls fastest at mid-stroke (``theta = A``), at
    ``2 pi f A``; free cooling from the peak passes ``A`` at the rate
    :meth:`FreeCooling.rate_at`. Equating the two gives
    ``f_lim = rate(A) / (2 pi A)``: above it the actuator cannot follow the
    falling half of the trajectory at any drive.
    """
    return cooling.rate_at(amplitude_deg) / (2.0 * np.pi * amplitude_deg)


def cooling_shortfall(cooling: FreeCooling, frequency_Hz: float, amplitude_deg: float = 8.0) -> dict[str, float]:
    """How far free cooling stays above the falling half of the trajectory.

    Both start at the peak ``2A``; over the half period that the trajectory
    takes to reach 0, the free-cooling angle is the lowest any controller can
    reach. Returns the largest shortfall ``max(theta_free - theta_d, 0)`` and
    its RMS over the half period [deg].
    """
    half = 0.5 / frequency_Hz
    if cooling.time_s[-1] < half - 1e-9:
        raise ParameterError(f"free-cooling record ({cooling.time_s[-1]} s) shorter than half a period ({half} s)")
    m = cooling.time_s <= half + 1e-9
    t = cooling.time_s[m]
    thd = amplitude_deg + amplitude_deg * np.cos(2.0 * np.pi * frequency_Hz * t)
    short = np.maximum(cooling.angle_deg[m] - thd, 0.0)
    return {"max_deg": float(short.max()), "rms_deg": float(np.sqrt(np.mean(short**2)))}


# --------------------------------------------------------------------------- calibration
def _get(params: RigParams, name: str) -> float:
    """Read one named parameter, the counterpart of :func:`tpfbook.calibrate.apply`."""
    if name in {f.name for f in fields(RigParams)}:
        return float(getattr(params, name))
    if name in {f.name for f in fields(params.bridge)}:
        return float(getattr(params.bridge, name))
    if name in {f.name for f in fields(params.active)}:
        return float(getattr(params.active, name))
    raise ParameterError(f"unknown rig parameter {name!r}")


def calibrated_values(grid: dict[str, Sequence[float]], params: RigParams | None = None) -> dict[str, float]:
    """The values ``params`` (default: the calibrated rig) carries for the names in ``grid``."""
    params = params if params is not None else RigParams()
    return {name: _get(params, name) for name in grid}


def neighbourhood(centre: dict[str, float], grid: dict[str, Sequence[float]]) -> list[dict[str, float]]:
    """``centre`` and its nearest neighbours in ``grid``, one axis at a time.

    For each parameter, the grid values just below and just above the
    centre's value (where they exist) are taken with the other parameters
    left at the centre: ``1 + 2 n`` points at most, instead of the full
    product. The centre comes first.

    Raises
    ------
    ParameterError
        If a centre value is not on its grid axis.
    """
    points = [dict(centre)]
    for name, axis in grid.items():
        values = sorted(float(v) for v in axis)
        c = float(centre[name])
        match = [i for i, v in enumerate(values) if math.isclose(v, c, rel_tol=1e-9, abs_tol=1e-12)]
        if not match:
            raise ParameterError(f"{name} = {c} is not on its grid {values}")
        i = match[0]
        for j in (i - 1, i + 1):
            if 0 <= j < len(values):
                p = dict(centre)
                p[name] = values[j]
                points.append(p)
    return points


def _evaluate_point(job: tuple[RigParams, dict[str, float], int, int]) -> CalibrationPoint:
    base, values, seed, run_seed = job
    params = base
    for name, value in values.items():
        params = apply(params, name, value)
    return evaluate_rig(params, seed=seed, run_seed=run_seed, values=values)


class BackgroundEvaluation:
    """:func:`tpfbook.calibrate.evaluate_rig` on several candidate rigs, running while other work goes on.

    With ``processes > 1`` the points are submitted at once to a pool of
    worker processes (started with the ``"spawn"`` method, which is safe from
    a Jupyter kernel, whose threads make ``fork`` risky), so a notebook can
    go on with other cells; :meth:`results` waits for them. With
    ``processes <= 1`` nothing runs until :meth:`results` is called, which
    then evaluates the points one by one in this process.

    Parameters
    ----------
    points
        Parameter values (names as in :data:`tpfbook.calibrate.DEFAULT_GRID`) to
        set on ``base``, e.g. from :func:`neighbourhood`.
    base
        The rig they modify (default: the calibrated one).
    seed, run_seed
        Seeds of the identification data and of the tracking runs, as in
        :func:`tpfbook.calibrate.calibrate_rig`.
    processes
        Worker processes (each point takes about five seconds of one core).
    """

    def __init__(self, points: Sequence[dict[str, float]], base: RigParams | None = None, seed: int = 0,
                 run_seed: int = 1, processes: int = 1) -> None:
        base = base if base is not None else RigParams()
        self._jobs = [(base, {k: float(v) for k, v in p.items()}, int(seed), int(run_seed)) for p in points]
        self._results: list[CalibrationPoint] | None = None
        self._pool: ProcessPoolExecutor | None = None
        self._futures: list[Any] = []
        if processes > 1 and len(self._jobs) > 1:
            self._pool = ProcessPoolExecutor(min(processes, len(self._jobs)),
                                             mp_context=multiprocessing.get_context("spawn"))
            self._futures = [self._pool.submit(_evaluate_point, job) for job in self._jobs]

    def results(self) -> list[CalibrationPoint]:
        """The evaluated points, in the order given (waits for the workers; idempotent)."""
        if self._results is None:
            if self._pool is not None:
                try:
                    self._results = [f.result() for f in self._futures]
                finally:
                    self._pool.shutdown()
                    self._pool = None
            else:
                self._results = [_evaluate_point(job) for job in self._jobs]
        return list(self._results)


def evaluate_points(points: Sequence[dict[str, float]], base: RigParams | None = None, seed: int = 0,
                    run_seed: int = 1, processes: int = 1) -> list[CalibrationPoint]:
    """Run :func:`tpfbook.calibrate.evaluate_rig` on each point and wait for the results.

    The blocking form of :class:`BackgroundEvaluation` (same parameters).
    """
    return BackgroundEvaluation(points, base, seed=seed, run_seed=run_seed, processes=processes).results()


@dataclass(frozen=True)
class CalibrationTarget:
    """One target of the calibration and how well it is met.

    Attributes
    ----------
    target
        What is asked.
    ours
        The calibrated rig's value.
    goal
        The paper's value or the threshold.
    relative_error
        ``ours / goal - 1`` where a value is matched (``nan`` for thresholds).
    met
        Whether the target is met.
    """

    target: str
    ours: float
    goal: float
    relative_error: float
    met: bool


def calibration_targets(point: CalibrationPoint, limit_frequency_Hz: float, tolerance: float = 0.15,
                        peak_deg: float = 16.0, safe_ceiling_C: float = 150.0,
                        near_factor: float = 1.5) -> list[CalibrationTarget]:
    """The calibration's targets (see :mod:`tpfbook.calibrate`) checked on one evaluated rig.

    * feedback-only RMS at 0.03 and 0.06 Hz within ``tolerance`` of the
      paper's Table III (1.955 and 2.787 deg);
    * the steady angle at ``V_max`` at least ``peak_deg``, and the fibre
      then below ``safe_ceiling_C``;
    * natural cooling limiting near 0.06 Hz: the cooling-limited frequency
      (:func:`cooling_limit_frequency`) at least 0.06 Hz (the paper ran
      there) and at most ``near_factor`` times it ("almost the maximum").

    Parameters
    ----------
    point
        An evaluated rig (:func:`tpfbook.calibrate.evaluate_rig`).
    limit_frequency_Hz
        Its cooling-limited frequency.
    """
    rows = []
    for f, paper in PAPER_FEEDBACK_RMS.items():
        ours = point.feedback_rms[f]
        rel = ours / paper - 1.0
        rows.append(CalibrationTarget(f"feedback-only RMS at {f:g} Hz [deg]", ours, paper, rel, abs(rel) <= tolerance))
    rows.append(CalibrationTarget("steady angle at V_max [deg], at least", point.steady_angle_at_vmax_deg, peak_deg,
                                  math.nan, point.steady_angle_at_vmax_deg >= peak_deg))
    rows.append(CalibrationTarget("steady fibre temperature at V_max [degC], below", point.steady_fibre_at_vmax_C,
                                  safe_ceiling_C, math.nan, point.steady_fibre_at_vmax_C < safe_ceiling_C))
    f_hi = max(PAPER_FEEDBACK_RMS)
    rows.append(CalibrationTarget(f"cooling-limited frequency [Hz], within {f_hi:g}..{near_factor * f_hi:g}",
                                  limit_frequency_Hz, f_hi, math.nan,
                                  f_hi <= limit_frequency_Hz <= near_factor * f_hi))
    return rows


# =========================================================================== chapter 5
@dataclass(frozen=True)
class ParameterRow:
    """One identified or derived parameter: name, value, unit and meaning."""

    name: str
    value: float
    unit: str
    meaning: str


def table_ii(thermal: ThermalModel, angle: AngleModel, R_o_ohm: float, R2_ohm: float) -> list[ParameterRow]:
    """Our Table II: ``b1..b5`` of eq. (7) and ``c, b, k_s`` of eq. (1), and what follows from them.

    Derived rows:

    * thermal time constant ``-dt / ln b1`` (the pole of eq. 7);
    * the one-node heat capacity and loss conductance implied by eq. (7)'s
      ``b1`` and ``b3`` if ``df/dV^2 = R_o / R2^2`` is taken exactly (with V
      the R2 voltage, eq. 6): ``C_v + alpha S_c dt = dt R_o / (R2^2 b3)``,
      ``C_v = b1 (C_v + alpha S_c dt)`` and ``alpha S_c = (1 - b1)(C_v + alpha S_c dt)/dt``;
    * the static gain ``c / k_s`` of eq. (2) in deg/K and its time constant ``b / k_s``.

    Parameters
    ----------
    thermal, angle
        Identified models (e.g. :func:`tpf.identify.identify`), or the rig's
        equivalents (:func:`physical_thermal_model`, :func:`rig_angle_model`).
    R_o_ohm
        The rest resistance ``R_o`` the model was made with.
    R2_ohm
        The bridge's series resistor (from ``rig.json``).
    """
    th, an = thermal, angle
    dt = th.dt_s
    rows = [
        ParameterRow("b1", th.b1, "1", "memory of the previous temperature rise"),
        ParameterRow("b2", th.b2, "K/ohm", "weight of the resistance change dR"),
        ParameterRow("b3", th.b3, "K/V^2", "weight of the input change dV^2"),
        ParameterRow("b4", th.b4, "K/ohm^2", "weight of dR^2"),
        ParameterRow("b5", th.b5, "K/(ohm V^2)", "weight of dR dV^2"),
        ParameterRow("c", an.c, "N m/K", "temperature coefficient (torque per kelvin)"),
        ParameterRow("b", an.b, "N m s/rad", "viscosity coefficient"),
        ParameterRow("k_s", an.k_s, "N m/rad", "spring constant"),
    ]
    tau = -dt / math.log(th.b1) if 0.0 < th.b1 < 1.0 else math.nan
    rows.append(ParameterRow("thermal time constant", tau, "s", "-dt / ln(b1)"))
    total = dt * R_o_ohm / (R2_ohm**2 * th.b3) if th.b3 > 0 else math.nan
    rows.append(ParameterRow("implied C_v", th.b1 * total, "J/K", "heat capacity from b1, b3"))
    rows.append(ParameterRow("implied alpha S_c", (1.0 - th.b1) * total / dt, "W/K", "loss conductance from b1, b3"))
    rows.append(ParameterRow("static gain c/k_s", math.degrees(an.gain_rad_per_K), "deg/K", "angle per kelvin, eq. (2)"))
    rows.append(ParameterRow("angle time constant b/k_s", an.time_constant_s, "s", "pole of eq. (2)"))
    return rows


def rig_angle_model(params: RigParams | None = None) -> AngleModel:
    """The rig's joint as eq. (1) with the opposing fibre passive and cold.

    ``c`` is the active fibre's torque coefficient, ``b`` the two fibres'
    damping together and ``k_s`` their cold stiffnesses ``G J / L`` together;
    the rig's stiffness softening with temperature is left out (eq. 1 has no
    place for it).
    """
    params = params if params is not None else RigParams()
    a, b = params.active, params.opposing
    return AngleModel(c=a.torque_coefficient_Nm_per_K, b=a.viscosity_Nms_per_rad + b.viscosity_Nms_per_rad,
                      k_s=a.torsion_stiffness_Nm_per_rad + b.torsion_stiffness_Nm_per_rad)


def physical_thermal_model(params: RigParams | None = None, drive_V: float = 3.0, R_o_ohm: float | None = None,
                           v_rest: float | None = None) -> tuple[ThermalModel, float, float]:
    """The one-node equivalent of the rig's two-node physics, as eq. (7) coefficients.

    ``C_v`` is the sum of the winding's and the fibre's heat capacities;
    ``alpha S_c`` is the effective loss conductance ``P / (T_w - T_a)`` of the
    winding at a steady ``drive_V`` (convection, radiation and leads
    together, linearised at that operating point); the partial derivatives
    are those of eq. (6) with V the R2 voltage (:func:`tpf.models.power_partials`).
    This is what eq. (7)'s coefficients would be if the rig were one node.

    Returns
    -------
    (ThermalModel, C_v [J/K], alpha S_c [W/K])
    """
    params = params if params is not None else RigParams()
    fib, br = params.active, params.bridge
    heat_capacity = fib.wire_heat_capacity_J_per_K + fib.fibre_heat_capacity_J_per_K
    rig = VirtualRig(params, seed=0, camera=False)
    rig.reset()
    for _ in range(int(round(40.0 / params.sample_period_s))):
        rig.step(drive_V)
    s = rig.state
    power = s.v_applied_V**2 * s.R_ohm / (s.R_ohm + br.R2_ohm) ** 2
    conductance = power / (s.wire_C - s.ambient_C)
    r_o = fib.heater_resistance_ohm if R_o_ohm is None else float(R_o_ohm)
    v_rest = params.rest_voltage_V if v_rest is None else float(v_rest)
    v_o = v_rest * br.R2_ohm / (r_o + br.R2_ohm)
    model = thermal_model_from_physics(heat_capacity, conductance, power_partials(r_o, v_o, br.R2_ohm),
                                       params.sample_period_s)
    return model, heat_capacity, conductance


def prepared_trials(data: IdentificationData, trial_numbers: Iterable[int] | None = None) -> list[PreparedTrial]:
    """The trials of ``data`` (optionally only some trial numbers) as eq. (7)/(1) signals.

    :func:`tpf.identify.prepare_trial` on each: resistance by eq. (14),
    ``dR``, ``dV^2``, the camera's ``dT`` and the angle in radians.
    """
    keep = None if trial_numbers is None else set(trial_numbers)
    return [prepare_trial(t, data.rig.bridge, data.rig.v_min_V, data.rig.sample_period_s)
            for t in data.trials if keep is None or t.trial in keep]


@dataclass(frozen=True)
class TrialSimulation:
    """Measured and simulated signals of one trial (output-error view).

    Attributes
    ----------
    name, v_ref, trial
        Which trial.
    time_s
        Time [s].
    dT_measured_K, dT_sim_K
        Camera rise and eq. (7) simulated from the measured ``dR``, ``dV^2``.
    angle_measured_deg, angle_sim_deg
        Encoder angle and eq. (1) driven by the simulated rise.
    """

    name: str
    v_ref: float
    trial: int
    time_s: np.ndarray
    dT_measured_K: np.ndarray
    dT_sim_K: np.ndarray
    angle_measured_deg: np.ndarray
    angle_sim_deg: np.ndarray

    @property
    def temperature_residual_K(self) -> np.ndarray:
        return self.dT_measured_K - self.dT_sim_K

    @property
    def angle_residual_deg(self) -> np.ndarray:
        return self.angle_measured_deg - self.angle_sim_deg


def simulate_trials(thermal: ThermalModel, angle: AngleModel, trials: Sequence[PreparedTrial]) -> list[TrialSimulation]:
    """Simulate eq. (7), then eq. (1), over each trial (as :func:`tpf.identify.evaluate` scores them)."""
    out = []
    for p in trials:
        sim_T = simulate_thermal(thermal, p.dR, p.dV2)
        sim_th = simulate_angle(angle, sim_T, p.dt)
        out.append(TrialSimulation(p.name, p.v_ref, p.trial, p.time_s, p.dT, sim_T, np.degrees(p.theta),
                                   np.degrees(sim_th)))
    return out


def one_step_rmse(thermal: ThermalModel, trials: Sequence[PreparedTrial]) -> float:
    """RMS error [K] of eq. (7)'s one-step-ahead prediction from the *measured* ``dT_{k-1}``.

    This is the equation-error criterion; the output-error criterion runs eq.
    (7) on its own output instead (:func:`simulate_trials`).
    """
    res = []
    for p in trials:
        pred = (thermal.b1 * p.dT[:-1] + thermal.b2 * p.dR[1:] + thermal.b3 * p.dV2[1:]
                + thermal.b4 * p.dR[1:] ** 2 + thermal.b5 * p.dR[1:] * p.dV2[1:])
        res.append(pred - p.dT[1:])
    return float(np.sqrt(np.mean(np.concatenate(res) ** 2)))


@dataclass(frozen=True)
class BiasPoint:
    """Both fits on synthetic data of known parameters with one noise level.

    Attributes
    ----------
    noise_K
        Standard deviation of the white noise added to the true ``dT``.
    equation_error, output_error
        The fitted models.
    equation_error_sim_rmse_K, output_error_sim_rmse_K
        RMS difference between each fitted model's simulation and the true
        model's (noise-free) simulation [K].
    """

    noise_K: float
    equation_error: ThermalModel
    output_error: ThermalModel
    equation_error_sim_rmse_K: float
    output_error_sim_rmse_K: float


def equation_error_bias(true_model: ThermalModel, trials: Sequence[PreparedTrial], noise_levels_K: Sequence[float],
                        seed: int) -> list[BiasPoint]:
    """Fit both methods to data made by eq. (7) itself, with measurement noise of known size.

    Each trial's measured ``dR`` and ``dV^2`` drive ``true_model``
    (:func:`tpf.models.simulate_thermal`); white noise of each level in
    ``noise_levels_K`` is added to the resulting ``dT`` (the camera's role),
    and eq. (7) is fitted by equation error and by output error. Without
    noise both recover ``true_model``; with noise, the equation-error fit
    (whose regressor ``dT_{k-1}`` carries the noise) is biased.

    Parameters
    ----------
    true_model
        The parameters to recover.
    trials
        Supply ``dR``, ``dV2`` and the time base (their ``dT`` is replaced).
    noise_levels_K
        Noise standard deviations to try.
    seed
        Seed of the noise (``np.random.default_rng(seed)``, drawn in order).
    """
    rng = np.random.default_rng(seed)
    clean = [simulate_thermal(true_model, p.dR, p.dV2) for p in trials]
    out = []
    for sigma in noise_levels_K:
        noisy = [replace(p, dT=c + float(sigma) * rng.standard_normal(len(c))) for p, c in zip(trials, clean)]
        ee = fit_thermal_equation_error(noisy)
        oe = fit_thermal_output_error(noisy)

        def sim_err(model: ThermalModel) -> float:
            d = np.concatenate([simulate_thermal(model, p.dR, p.dV2) - c for p, c in zip(trials, clean)])
            return float(np.sqrt(np.mean(d**2)))

        out.append(BiasPoint(float(sigma), ee, oe, sim_err(ee), sim_err(oe)))
    return out


@dataclass(frozen=True)
class ScalePoint:
    """The angle model scaled by one factor: its response and eq. (4)'s coefficients.

    Attributes
    ----------
    factor
        ``c, b, k_s`` all multiplied by this.
    max_angle_difference_deg
        Largest difference of eq. (1)'s response from the unscaled model's.
    a1, a2, a3
        Eq. (4)'s coefficients of the scaled model.
    """

    factor: float
    model: AngleModel
    max_angle_difference_deg: float
    a1: float
    a2: float
    a3: float


def scale_invariance(angle: AngleModel, dT_K: np.ndarray, dt_s: float, factors: Sequence[float] = (0.1, 1.0, 10.0),
                     tau_s: float = 0.7) -> list[ScalePoint]:
    """Show that ``(c, b, k_s)`` and ``(s c, s b, s k_s)`` predict the same angle.

    Eq. (1) divided by ``b`` involves only ``c/b`` and ``k_s/b``, so neither the
    angle response to ``dT_K`` (:func:`tpf.models.simulate_angle`) nor the
    inverse filter's coefficients ``a1, a2, a3`` of eq. (4) change with the
    common factor: records of angle and temperature cannot fix it.
    """
    ref = simulate_angle(angle, dT_K, dt_s)
    out = []
    for s in factors:
        if not s > 0:
            raise ParameterError(f"scale factors must be > 0, got {s}")
        m = AngleModel(c=angle.c * s, b=angle.b * s, k_s=angle.k_s * s)
        diff = float(np.max(np.abs(np.degrees(simulate_angle(m, dT_K, dt_s) - ref))))
        a1, a2, a3 = angle_inverse_coefficients(m, tau_s, dt_s)
        out.append(ScalePoint(float(s), m, diff, a1, a2, a3))
    return out


@dataclass(frozen=True)
class NodeComparison:
    """One step trial on the virtual rig with the identified model's view and the rig's truth.

    Attributes
    ----------
    time_s, v_in_V
        Time and drive.
    estimate_K
        Eq. (14) on the bridge readings, then eq. (7) simulated (the
        identified one-node model's temperature rise, as the controllers'
        estimator computes it).
    camera_K
        Camera rise above its rest mean (what the model was fitted to).
    fibre_K, wire_K
        True rise of the nylon fibre and of the copper winding above their
        values at the start.
    angle_deg, angle_model_deg
        True angle and eq. (1) driven by ``estimate_K``.
    """

    time_s: np.ndarray
    v_in_V: np.ndarray
    estimate_K: np.ndarray
    camera_K: np.ndarray
    fibre_K: np.ndarray
    wire_K: np.ndarray
    angle_deg: np.ndarray
    angle_model_deg: np.ndarray

    def rms(self, a: str, b: str) -> float:
        """RMS difference of two of the temperature series, e.g. ``rms("estimate_K", "fibre_K")``."""
        return float(np.sqrt(np.mean((getattr(self, a) - getattr(self, b)) ** 2)))


def one_node_vs_two_node(result: IdentificationResult, v_ref: float = 4.0, seed: int = 99,
                         params: RigParams | None = None) -> NodeComparison:
    """Run a Table I step on a fresh virtual rig and compare the identified model with the truth.

    The record passes through the same preparation as the identification
    data (:func:`tpf.identify.prepare_trial`), so ``estimate_K`` is exactly
    what the identified model makes of it; the rig's true winding and fibre
    temperatures (:func:`tpf.experiments.run_step_experiment`) show what the
    one-node model lumps together.

    Parameters
    ----------
    result
        The identified models.
    v_ref
        Step voltage of eq. (15).
    seed
        Noise seed of the rig (choose one not used for the data).
    params
        The rig (default: the calibrated one).
    """
    params = params if params is not None else RigParams()
    rig = VirtualRig(params, seed=seed, camera=True)
    rec = run_step_experiment(rig, v_ref, params.rest_voltage_V)
    trial = Trial(name=f"step_{v_ref:.1f}V_seed{seed}", v_ref=v_ref, trial=0, time_s=rec.time_s, v_in_V=rec.v_in_V,
                  v_out_V=rec.v_out_V, temperature_C=rec.temperature_C, angle_deg=rec.angle_deg)
    p = prepare_trial(trial, params.bridge, params.rest_voltage_V, params.sample_period_s)
    est = simulate_thermal(result.thermal, p.dR, p.dV2)
    return NodeComparison(time_s=rec.time_s, v_in_V=rec.v_in_V, estimate_K=est, camera_K=p.dT,
                          fibre_K=rec.true_fibre_C - rec.true_fibre_C[0], wire_K=rec.true_wire_C - rec.true_wire_C[0],
                          angle_deg=rec.angle_deg,
                          angle_model_deg=np.degrees(simulate_angle(result.angle, est, p.dt)))


# =========================================================================== chapter 6
def tracking_runs(thermal: ThermalModel, angle: AngleModel, seed: int = 1, frequencies: Sequence[float] = (0.03, 0.06),
                  controllers: Sequence[str] = CONTROLLERS, **kwargs: Any) -> dict[tuple[str, float], RunResult]:
    """Table III's runs: each controller at each frequency, ``{(controller, f): RunResult}``.

    Each run is :func:`tpf.loop.tracking_run` on a fresh virtual rig with
    noise seed ``seed`` (``python -m tpf reproduce`` uses ``seed=1``); further
    keywords go to it (e.g. ``config``, ``estimator_options``,
    ``ff_previous``).
    """
    return {(k, float(f)): tracking_run(k, float(f), thermal, angle, seed=seed, **kwargs)
            for f in frequencies for k in controllers}


def lowpass_floor_rms(frequency_Hz: float, tau_s: float, amplitude_deg: float = 8.0) -> float:
    """RMS error [deg] that the low-pass filter of eq. (3) alone causes, in steady state.

    If the rig were exactly eq. (1) and the temperature followed ``dT_d``
    perfectly, the angle would be the desired angle filtered by
    ``1/(1 + tau s)``. For ``A cos(omega t)`` the error's amplitude is
    ``A omega tau / sqrt(1 + omega^2 tau^2)``, and its RMS that over sqrt(2).
    """
    w = 2.0 * np.pi * frequency_Hz
    return float(amplitude_deg * w * tau_s / math.sqrt(1.0 + (w * tau_s) ** 2) / math.sqrt(2.0))


def ideal_tracking_rms(angle: AngleModel, frequency_Hz: float, tau_s: float = 0.7, dt_s: float = 0.01,
                       periods: int = DEFAULT_PERIODS, scored_periods: int = SCORED_PERIODS,
                       amplitude_deg: float = 8.0) -> float:
    """RMS error [deg] of a perfect plant: eq. (4) and then eq. (1) with the same model, scored like a run.

    The desired angle goes through the discrete inverse of eq. (4) to
    ``dT_d``; a plant that is exactly eq. (1) (:func:`tpf.models.simulate_angle`)
    and whose temperature is exactly ``dT_d`` turns it back into an angle. The
    remaining error is the filter's (:func:`lowpass_floor_rms`) plus
    discretisation, over the same window as :meth:`tpf.loop.RunResult.rms`.
    """
    period = 1.0 / frequency_Hz
    duration = TRAJECTORY_START_S + periods * period
    n = int(round(duration / dt_s))
    t = np.arange(n) * dt_s
    thd = desired_angle_deg(t, frequency_Hz, amplitude_deg, TRAJECTORY_START_S)
    dT = AngleInverse(angle, tau_s, dt_s).run(np.radians(thd))
    th = np.degrees(simulate_angle(angle, dT, dt_s))
    t0 = TRAJECTORY_START_S + (periods - scored_periods) * period
    m = (t >= t0 - 1e-9) & (t <= duration - dt_s + 1e-9)
    return float(np.sqrt(np.mean((th[m] - thd[m]) ** 2)))


def phase_split_rms(result: RunResult) -> dict[str, float]:
    """RMS error [deg] in the scored window, split by whether the desired angle rises or falls.

    ``"heating"``: samples where ``theta_d`` increases (the fibre must warm);
    ``"cooling"``: where it decreases (the fibre must cool); ``"all"``: both.
    Also the share of the cooling samples commanded at V_min (``"cooling_at_vmin"``)
    and of the heating samples at V_max (``"heating_at_vmax"``).
    """
    m = result.scored_mask(None)
    slope = np.gradient(result.theta_d_deg)
    err = result.angle_deg - result.theta_d_deg
    up, down = m & (slope > 0), m & (slope < 0)
    v_min = float(np.min(result.v_in_V))
    return {
        "all": result.rms(),
        "heating": float(np.sqrt(np.mean(err[up] ** 2))),
        "cooling": float(np.sqrt(np.mean(err[down] ** 2))),
        "heating_at_vmax": float(np.mean(result.v_in_V[up] >= result.v_max_V - 1e-12)),
        "cooling_at_vmin": float(np.mean(result.v_in_V[down] <= v_min + 1e-12)),
    }


@dataclass(frozen=True)
class FoldedError:
    """A run's scored window folded onto one period (mean over the scored periods).

    Attributes
    ----------
    phase
        Position in the period, 0 to 1 (0 and 1: the trough, 0.5: the peak,
        where heating turns into cooling).
    theta_d_deg, angle_deg, error_deg
        Desired and measured angle and their difference.
    v_in_V
        Command.
    """

    phase: np.ndarray
    theta_d_deg: np.ndarray
    angle_deg: np.ndarray
    error_deg: np.ndarray
    v_in_V: np.ndarray


def fold_period(result: RunResult, bins: int = 200) -> FoldedError:
    """Average a tracking run's scored window over its periods, in ``bins`` phase bins."""
    if result.frequency_Hz is None:
        raise ParameterError("fold_period needs a run with a frequency")
    m = result.scored_mask(None)
    phase = ((result.time_s[m] - TRAJECTORY_START_S) * result.frequency_Hz) % 1.0
    idx = np.minimum((phase * bins).astype(int), bins - 1)
    count = np.bincount(idx, minlength=bins).astype(float)
    if (count == 0).any():
        raise ParameterError("too many bins for the samples in the window")

    def mean(x: np.ndarray) -> np.ndarray:
        return np.bincount(idx, weights=x[m], minlength=bins) / count

    err = result.angle_deg - result.theta_d_deg
    return FoldedError((np.arange(bins) + 0.5) / bins, mean(result.theta_d_deg), mean(result.angle_deg),
                       mean(err), mean(result.v_in_V))


#: The paper's ambiguous choices (see :mod:`tpf.control.estimate` and :mod:`tpf.control`):
#: ``(choice, option, controller keywords, estimator option keywords)``; the
#: library's defaults come first. ``"given"`` is filled with ``R_o`` from the
#: identification by :func:`ambiguity_study`.
AMBIGUITIES: tuple[tuple[str, str, dict[str, Any], dict[str, Any]], ...] = (
    ("defaults", "desired / rest_mean / previous", {}, {}),
    ("eq. (8): which dT_{k-1}", "estimated", {"ff_previous": "estimated"}, {}),
    ("R_o", "first_sample", {}, {"r_o_method": "first_sample"}),
    ("R_o", "given", {}, {"r_o_method": "given"}),
    ("eq. (7): input at step k", "lagged", {}, {"input_alignment": "lagged"}),
)


@dataclass(frozen=True)
class AmbiguityRow:
    """RMS errors [deg] of one alternative, ``rms[(controller, f)]`` (``nan`` where it does not apply)."""

    choice: str
    option: str
    rms: dict[tuple[str, float], float]


def ambiguity_study(thermal: ThermalModel, angle: AngleModel, r_o_ohm: float, seed: int = 1,
                    frequencies: Sequence[float] = (0.03, 0.06), controllers: Sequence[str] = CONTROLLERS,
                    alternatives=AMBIGUITIES) -> list[AmbiguityRow]:
    """Run every alternative of :data:`AMBIGUITIES` with both controllers at both frequencies.

    Each alternative changes one choice from the defaults. ``ff_previous``
    only matters to the feed-forward, so it is not run (``nan``) for the
    feedback-only controller.

    Parameters
    ----------
    thermal, angle
        Identified models.
    r_o_ohm
        ``R_o`` for the ``"given"`` option (e.g. ``identify(...).R_o_ohm``).
    seed
        Noise seed of every run (the same rig noise for all alternatives).
    """
    rows = []
    for choice, option, ctrl_kw, est_kw in alternatives:
        est_kw = dict(est_kw)
        if est_kw.get("r_o_method") == "given":
            est_kw["r_o_ohm"] = float(r_o_ohm)
        options = EstimatorOptions(**est_kw) if est_kw else None
        rms: dict[tuple[str, float], float] = {}
        for kind in controllers:
            for f in frequencies:
                if kind != "proposed" and "ff_previous" in ctrl_kw:
                    rms[(kind, float(f))] = math.nan
                    continue
                res = tracking_run(kind, float(f), thermal, angle, seed=seed, estimator_options=options, **ctrl_kw)
                rms[(kind, float(f))] = res.rms()
        rows.append(AmbiguityRow(choice, option, rms))
    return rows


def seed_spread(thermal: ThermalModel, angle: AngleModel, seeds: Sequence[int],
                frequencies: Sequence[float] = (0.03, 0.06), controllers: Sequence[str] = CONTROLLERS,
                **kwargs: Any) -> dict[tuple[str, float], np.ndarray]:
    """RMS errors [deg] of the same run repeated with different rig noise seeds: ``{(controller, f): array}``."""
    return {(k, float(f)): np.array([tracking_run(k, float(f), thermal, angle, seed=int(s), **kwargs).rms()
                                     for s in seeds])
            for f in frequencies for k in controllers}


@dataclass(frozen=True)
class SeedTable:
    """Table III over noise seeds: ``rms[(controller, f)]`` is an array over :attr:`seeds` [deg].

    The first seed is the printed one (``python -m tpf reproduce`` uses seed
    1); the others give the spread beside it.
    """

    seeds: tuple[int, ...]
    rms: dict[tuple[str, float], np.ndarray]

    @property
    def controllers(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(k for k, _ in self.rms))

    @property
    def frequencies(self) -> tuple[float, ...]:
        return tuple(dict.fromkeys(f for _, f in self.rms))

    def printed(self, controller: str, f: float) -> float:
        """The RMS of the first seed."""
        return float(self.rms[(controller, float(f))][0])

    def others(self, controller: str, f: float) -> np.ndarray:
        """The RMS of every seed but the first."""
        return self.rms[(controller, float(f))][1:]

    def seed_label(self) -> str:
        """``"seeds 2-11"`` (or a list when the other seeds are not a range)."""
        o = self.seeds[1:]
        if list(o) == list(range(o[0], o[0] + len(o))):
            return f"seeds {o[0]}-{o[-1]}"
        return "seeds " + ",".join(map(str, o))

    def text(self, paper: dict[str, dict[str, float]] | None = None) -> str:
        """Table III: the printed seed, mean +/- sd over the other seeds, and the paper's value.

        Two decimals: what holds on every machine
        (:data:`tpfbook.reproducibility.TOLERANCES`); an sd shown as
        ``0.00`` is below 0.005 deg.
        """
        fs = self.frequencies
        head1 = f"{'RMS error [deg]':16s}" + "".join(f"{f'f = {f:g} Hz':^33s}" for f in fs)
        lab = self.seed_label()
        head2 = f"{'':16s}" + "".join(f"{'seed ' + str(self.seeds[0]):>8s}{lab:>16s}{'paper':>9s}" for _ in fs)
        lines = [head1, head2]
        for k in self.controllers:
            cells = []
            for f in fs:
                o = self.others(k, f)
                ref = (paper or {}).get(f"{f:g}", {}).get(k)
                cells.append(f"{self.printed(k, f):8.2f}{f'{o.mean():.2f} ± {o.std(ddof=1):.2f}':>16s}"
                             + (f"{ref:9.3f}" if ref is not None else f"{'-':>9s}"))
            lines.append(f"{k:16s}" + "".join(cells))
        return "\n".join(lines)


def table_iii_seeds(thermal: ThermalModel, angle: AngleModel, seeds: Sequence[int],
                    frequencies: Sequence[float] = (0.03, 0.06),
                    controllers: Sequence[str] = ("feedback", "proposed", "kalman"),
                    kalman_design: Any = None) -> SeedTable:
    """Table III's runs repeated over noise ``seeds`` (the first is the printed one).

    The paper's two controllers run batched (:func:`tpf.batch.tracking_batch`,
    which equals :func:`tpf.loop.tracking_run` run by run); ``"kalman"`` runs
    one by one with ``kalman_design`` (:func:`tpf.control.kalman.design_kalman`,
    required for it: designing it takes seconds, and which records it is
    designed on is the caller's choice).
    """
    seeds = tuple(int(s) for s in seeds)
    if len(seeds) < 2:
        raise ParameterError("table_iii_seeds needs the printed seed and at least one other")
    if "kalman" in controllers and kalman_design is None:
        raise ParameterError("table_iii_seeds: pass kalman_design= (tpf.control.kalman.design_kalman) "
                             "to run the Kalman controller")
    paper = [k for k in controllers if k in CONTROLLERS]
    rms: dict[tuple[str, float], np.ndarray] = {}
    specs = [(k, float(f), s) for k in paper for f in frequencies for s in seeds]
    if specs:
        runs = [RunSpec(ControllerSpec.of(k, thermal, angle), f, seed=s) for k, f, s in specs]
        values = tracking_batch(runs, record="score").rms()
        for (k, f, _), v in zip(specs, values):
            rms.setdefault((k, f), []).append(float(v))
    for k in controllers:
        if k in CONTROLLERS:
            continue
        extra = {"design": kalman_design} if k == "kalman" else {}
        for f in frequencies:
            rms[(k, float(f))] = [tracking_run(k, float(f), thermal, angle, seed=s, **extra).rms() for s in seeds]
    order = [(k, float(f)) for k in controllers for f in frequencies]
    return SeedTable(seeds, {key: np.array(rms[key]) for key in order})


def tau_study(thermal: ThermalModel, angle: AngleModel, taus: Sequence[float], seed: int = 1,
              frequencies: Sequence[float] = (0.03, 0.06),
              controllers: Sequence[str] = CONTROLLERS) -> dict[tuple[str, float], np.ndarray]:
    """RMS errors [deg] for each filter constant ``tau`` of eq. (3): ``{(controller, f): array over taus}``.

    Every other controller parameter is the paper's
    (:class:`~tpf.params.ControllerConfig`).
    """
    return {(k, float(f)): np.array([tracking_run(k, float(f), thermal, angle, seed=seed,
                                                  config=ControllerConfig(tau_s=float(tau))).rms() for tau in taus])
            for f in frequencies for k in controllers}


# --------------------------------------------------------------------------- chapter 6: tables and figures
def phase_split_table(runs: dict[tuple[str, float], RunResult], frequencies: Sequence[float]) -> str:
    """:func:`phase_split_rms` and the phase lag of each run, as text (RMS 2 decimals, lag 1)."""
    lines = ["                     RMS [deg]            share of samples          phase lag",
             "                 heating   cooling   heating at V_max  cooling at V_min     [s]"]
    for f in frequencies:
        for kind in CONTROLLERS:
            r = runs[(kind, float(f))]
            s = phase_split_rms(r)
            lines.append(f"{kind:9s}{f:5.2f} Hz  {s['heating']:6.2f}    {s['cooling']:6.2f}       "
                         f"{100 * s['heating_at_vmax']:5.0f} %          {100 * s['cooling_at_vmin']:5.0f} %"
                         f"         {r.phase_lag_s():5.1f}")
    return "\n".join(lines)


def plot_folded(runs: dict[tuple[str, float], RunResult], frequencies: Sequence[float],
                v_limits: tuple[float, float] = (0.1, 4.0)):
    """Angle, error and command of each controller folded onto one period (:func:`fold_period`)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, len(frequencies), figsize=(11, 8), sharex=True, squeeze=False)
    for j, f in enumerate(frequencies):
        for kind, colour in zip(CONTROLLERS, ("C0", "C1")):
            fe = fold_period(runs[(kind, float(f))])
            ax[0, j].plot(fe.phase, fe.angle_deg, colour, label=kind)
            ax[1, j].plot(fe.phase, fe.error_deg, colour)
            ax[2, j].plot(fe.phase, fe.v_in_V, colour)
        ax[0, j].plot(fe.phase, fe.theta_d_deg, "k", lw=1, label="desired")
        ax[0, j].set_title(f"f = {f} Hz")
        for a in ax[:, j]:
            a.axvline(0.5, color="0.6", ls=":", lw=1)
        ax[1, j].axhline(0, color="k", lw=0.5)
        for v in v_limits:
            ax[2, j].axhline(v, color="0.6", ls="--", lw=0.8)
        ax[2, j].set_xlabel("phase in the period (0.5 = peak)")
    ax[0, 0].set_ylabel("angle [deg]")
    ax[1, 0].set_ylabel("error [deg]")
    ax[2, 0].set_ylabel("$V_{in}$ [V]")
    ax[0, 0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def floor_table(angle: AngleModel, proposed_rms: dict[float, float], paper_rms: dict[float, float],
                tau_s: float = 0.7) -> str:
    """The low-pass floor (formula and ideal plant) beside the proposed controller's RMS, ours and the paper's."""
    lines = [f"{'':12s}{'low-pass floor':>16s}{'ideal plant':>16s}{'proposed':>10s}{'paper':>10s}",
             f"{'':12s}{'(formula)':>16s}{'(eq. 4, eq. 1)':>16s}{'ours':>10s}{'':>10s}"]
    for f, ours in proposed_rms.items():
        floor = lowpass_floor_rms(f, tau_s)
        ideal = ideal_tracking_rms(angle, f, tau_s=tau_s)
        lines.append(f"{f'f = {f} Hz':12s}{floor:12.3f} deg{ideal:12.3f} deg{ours:6.2f} deg{paper_rms[f]:10.3f}")
    return "\n".join(lines)


def budget_table(thermal: ThermalModel, angle: AngleModel, frequencies: Sequence[float], seed: int = 1,
                 tau_s: float = 0.7) -> str:
    """:func:`error_budget` of the proposed controller at each frequency, with the floor, as text."""
    lines = []
    for f in frequencies:
        lines.append(f"f = {f} Hz, proposed controller")
        for row in error_budget(thermal, angle, f, seed=seed):
            lines.append(f"   {row.variant:52s} RMS {row.rms_deg:6.2f} deg   at V_max "
                         f"{100 * row.saturated_fraction:3.0f} %   max fibre {row.max_fibre_C:5.1f} degC")
        lines.append(f"   {'low-pass floor of eq. (3)':52s}     {lowpass_floor_rms(f, tau_s):6.3f} deg")
    return "\n".join(lines)


def tau_table(taus: Sequence[float], tau_rms: dict[tuple[str, float], np.ndarray]) -> str:
    """:func:`tau_study`'s RMS errors as text, one line per ``tau`` (two decimals)."""
    keys = list(tau_rms)
    lines = ["tau [s]  " + "  ".join(f"{k} {f} Hz" for k, f in keys)]
    for i, tau in enumerate(taus):
        lines.append(f"{tau:5.2f}    " + "  ".join(f"{tau_rms[key][i]:{len(key[0]) + len(str(key[1])) + 4}.2f}"
                                                  for key in keys))
    return "\n".join(lines)


def plot_tau(taus: Sequence[float], tau_rms: dict[tuple[str, float], np.ndarray],
             paper_rms: dict[float, float] | None = None, ax=None):
    """:func:`tau_study` against ``tau``, with the floor of each frequency and the paper's proposed RMS."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 4))
    tt = np.linspace(0.05, max(taus) + 0.05, 100)
    freqs = list(dict.fromkeys(f for _, f in tau_rms))
    for j, f in enumerate(freqs):
        c = f"C{j}"
        if ("proposed", f) in tau_rms:
            ax.plot(taus, tau_rms[("proposed", f)], "o-", color=c, label=f"proposed, {f} Hz")
        if ("feedback", f) in tau_rms:
            ax.plot(taus, tau_rms[("feedback", f)], "s:", color=c, label=f"feedback, {f} Hz")
        ax.plot(tt, [lowpass_floor_rms(f, t) for t in tt], "--", color=c, lw=0.8, label=f"floor, {f} Hz")
        if paper_rms is not None:
            ax.plot([0.7], [paper_rms[f]], "*", color=c, ms=12, label=f"paper, proposed, {f} Hz")
    ax.set_xlabel(r"filter constant $\tau$ [s]")
    ax.set_ylabel("RMS error [deg]")
    ax.legend(fontsize=7, ncol=2)
    return ax.figure


def ambiguity_table(rows: Sequence[AmbiguityRow], frequencies: Sequence[float]) -> str:
    """:func:`ambiguity_study` as text, two decimals, ``-`` where a choice does not apply."""
    lines = [f"{'choice':28s} {'option':32s}" + "".join(f"{k[:4]} {f:4.2f}".rjust(11)
                                                      for k in CONTROLLERS for f in frequencies)]
    for row in rows:
        cells = "".join(("-" if math.isnan(row.rms[(k, float(f))]) else f"{row.rms[(k, float(f))]:.2f}").rjust(11)
                        for k in CONTROLLERS for f in frequencies)
        lines.append(f"{row.choice:28s} {row.option:32s}{cells}")
    return "\n".join(lines)


class TrueTemperatureEstimator:
    """Diagnostic only: an estimator that reports the virtual rig's *true* fibre temperature rise.

    It breaks the paper's premise on purpose (no sensor of the fibre's
    temperature exists on the real rig): it answers "how much of the
    tracking error is the estimate's fault?". The resistance ``R``, ``dR``,
    ``ready`` and ``valid`` come from a wrapped
    :class:`~tpf.control.estimate.ModelEstimator` fed the same readings, so the
    feed-forward of eq. (8) and the rest period behave as usual.

    Parameters
    ----------
    inner
        The estimator whose resistance and status are passed through.
    rig
        The virtual rig whose true state is read.
    node
        ``"fibre"`` (what twists) or ``"wire"`` (the winding).
    """

    def __init__(self, inner: ModelEstimator, rig: VirtualRig, node: str = "fibre") -> None:
        if node not in ("fibre", "wire"):
            raise ParameterError(f"node must be 'fibre' or 'wire', got {node!r}")
        self.inner = inner
        self.rig = rig
        self.node = node
        self.R = self.dR = self.estimate = 0.0
        self.ready = False
        self.valid = True
        self._T0 = 0.0

    def _true(self) -> float:
        s = self.rig.state
        return s.fibre_C if self.node == "fibre" else s.wire_C

    def _sync(self) -> None:
        i = self.inner
        self.R, self.dR, self.ready, self.valid = i.R, i.dR, i.ready, i.valid

    def start(self, v_out: float, v_e: float) -> None:
        self.inner.start(v_out, v_e)
        self._T0 = self._true()
        self.estimate = 0.0
        self._sync()

    def update(self, v_out: float, v_e: float) -> float:
        self.inner.update(v_out, v_e)
        self._sync()
        self.estimate = self._true() - self._T0
        return self.estimate


@dataclass(frozen=True)
class BudgetRow:
    """One variant of a run in an error budget: what was changed and the RMS error [deg]."""

    variant: str
    rms_deg: float
    saturated_fraction: float
    max_fibre_C: float


def error_budget(thermal: ThermalModel, angle: AngleModel, frequency_Hz: float, kind: str = "proposed",
                 seed: int = 1, unlimited_v_max: float = 8.0) -> list[BudgetRow]:
    """Take away the tracking error's causes one at a time (diagnostic variants of one run).

    Variants, all with the same rig noise seed:

    1. the paper's controller as run (``V_max = 4 V``, estimated temperature);
    2. ``V_max`` raised to ``unlimited_v_max`` (no heating saturation);
    3. the true fibre temperature instead of the estimate
       (:class:`TrueTemperatureEstimator`);
    4. both.

    What remains after 4 is what eq. (3)'s low-pass filter, the angle model's
    mismatch and natural cooling cause; :func:`lowpass_floor_rms` gives the
    filter's share.
    """
    out = []
    for label, v_max, oracle in (("as run (V_max = 4 V, estimated temperature)", None, False),
                                 (f"V_max = {unlimited_v_max:g} V (no saturation)", unlimited_v_max, False),
                                 ("true fibre temperature fed back", None, True),
                                 (f"both (V_max = {unlimited_v_max:g} V and true temperature)", unlimited_v_max, True)):
        rig = VirtualRig(seed=seed, camera=False)
        config = ControllerConfig(dt_s=rig.sample_period_s) if v_max is None else \
            ControllerConfig(dt_s=rig.sample_period_s, v_max_V=float(v_max))
        est: Any = ModelEstimator(thermal, rig.bridge, config.v_min_V, config.dt_s)
        if oracle:
            est = TrueTemperatureEstimator(est, rig)
        ctrl = EstimatedTemperatureController(thermal, angle, rig.bridge, config=config,
                                              feedforward=(kind == "proposed"), estimator=est)
        res = tracking_run(ctrl, frequency_Hz, rig=rig, seed=seed)
        out.append(BudgetRow(label, res.rms(), res.saturated_fraction, res.max_fibre_temperature_C))
    return out


# =========================================================================== presentation
def html_table(headers: Sequence[str], rows: Iterable[Sequence[Any]], floatfmt: str = ".3f",
               code_columns: Sequence[int] = (), wide_column: int | None = None) -> str:
    """An HTML table for a notebook's rich output (``IPython.display.HTML``).

    Cells are escaped; floats are formatted with ``floatfmt`` and ``nan``
    shown as a dash; the columns in ``code_columns`` are set as code, and
    ``wide_column`` (long text) is kept at least 16 em wide so it wraps
    rather than squeezes.
    """
    def cell(j: int, v: Any) -> str:
        if isinstance(v, float):
            text = "-" if math.isnan(v) else format(v, floatfmt)
        else:
            text = str(v)
        text = html.escape(text)
        style = ' style="min-width:16em"' if j == wide_column else ""
        return f"<td{style}><code>{text}</code></td>" if j in code_columns else f"<td{style}>{text}</td>"

    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in headers)
    body = "".join("<tr>" + "".join(cell(j, v) for j, v in enumerate(row)) + "</tr>" for row in rows)
    return (f'<table class="tpf-table" style="font-size:0.8em"><thead><tr>{head}</tr></thead>'
            f"<tbody>{body}</tbody></table>")
