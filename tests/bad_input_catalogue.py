"""The bad-input catalogue: malformed files and non-physical parameters, each with the error it must give.

Test data, not library code: ``tests/test_bad_input.py`` runs every case (and
every file case through the command line too), and the book's appendix counts
them. Each case names the specific :class:`~tpf.errors.TPFError` subclass the
library must raise.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tpf import models
from tpf.rig.faults import Interlock, ReadingDelayed, ReadingLost, ReadingSpikes
from tpfbook.faults import Scenario
from tpf.control.estimate import EstimatorOptions
from tpf.control.factory import build_controller
from tpf.control.pi import EstimatedTemperatureController
from tpf.data.schema import RigInfo, read_directory, trial_filename, write_rig_json, write_trial
from tpf.errors import DataError, MissingFileError, ParameterError, SchemaError
from tpf.experiments import desired_angle_deg, run_step_experiment, trial_seed
from tpf.identify import identify
from tpf.loop import run, tracking_run
from tpf.params import AngleModel, Bridge, ControllerConfig, FibreParams, Instruments, RigParams, ThermalModel
from tpf.rig.virtual import VirtualRig

# A catalogue of malformed files and non-physical parameters, each with the
# specific exception the library must raise. The tests run every case (and
# every file case through the command line too); the book counts them.

_TRIAL = "step_4.0V_trial1.csv"


@dataclass(frozen=True)
class BadFileCase:
    """One malformed input directory and the error it must give.

    Attributes
    ----------
    name, description
        Identifier and what is wrong.
    error
        The :mod:`tpf.errors` class the library must raise.
    target
        The file the one-line message must name (``""``: the path given).
    apply
        Spoils a valid directory (made by :func:`make_valid_directory`) in
        place and returns the path to hand to the library (usually the
        directory itself).
    stage
        ``"read"`` if :func:`tpf.data.read_directory` must refuse it,
        ``"identify"`` if it reads but :func:`tpf.identify.identify` must.
    """

    name: str
    description: str
    error: type[Exception]
    target: str
    apply: Callable[[Path], Path]
    stage: str = "read"


@dataclass(frozen=True)
class BadParameterCase:
    """One non-physical or inconsistent parameter set and the error making it must give.

    ``build()`` makes the object (or calls the function); it must raise
    ``error`` at once, not deep inside a run.
    """

    name: str
    description: str
    build: Callable[[], Any]
    error: type[Exception] = ParameterError


def make_valid_directory(directory: str | Path, seed: int = 0, duration_s: float = 42.0) -> Path:
    """Write a small, valid identification directory: two short step trials and ``rig.json``.

    The trials (4.0 V and 1.8 V, trial 1) are recorded on the virtual rig
    (:func:`tpf.experiments.run_step_experiment`) for ``duration_s``: the
    5 s rest, the 35 s step and the start of the cooling (a record must hold
    all three, :data:`tpf.data.schema.MIN_PHASE_S`). Every :class:`BadFileCase`
    spoils a copy of this.
    """
    directory = Path(directory)
    params = RigParams()
    for v_ref in (4.0, 1.8):
        rig = VirtualRig(params, seed=trial_seed(seed, v_ref, 1), camera=True)
        rec = run_step_experiment(rig, v_ref, params.rest_voltage_V, duration_s=duration_s)
        write_trial(directory / trial_filename(v_ref, 1), rec.time_s, rec.v_in_V, rec.v_out_V,
                    rec.temperature_C, rec.angle_deg)
    b = params.bridge
    write_rig_json(directory / "rig.json", RigInfo(
        R1_ohm=b.R1_ohm, R2_ohm=b.R2_ohm, R3_ohm=b.R3_ohm, R4_ohm=b.R4_ohm, ambient_C=params.ambient_C,
        v_min_V=params.rest_voltage_V, sample_period_s=params.sample_period_s, extra={"simulated": True}))
    return directory


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


def _write_lines(path: Path, lines: list[str]) -> None:
    path.write_text("\n".join(lines) + "\n")


def _edit_trial(fn: Callable[[list[str]], list[str]]) -> Callable[[Path], Path]:
    def apply(directory: Path) -> Path:
        path = directory / _TRIAL
        _write_lines(path, fn(_lines(path)))
        return directory
    return apply


def _edit_column(column: str, fn: Callable[[int, str], str]) -> Callable[[Path], Path]:
    """Rewrite one column's cells: ``fn(row_number, cell) -> new cell`` (row 0 is the first data row)."""
    def edit(lines: list[str]) -> list[str]:
        header = lines[0].split(",")
        j = header.index(column)
        out = [lines[0]]
        for i, line in enumerate(lines[1:]):
            cells = line.split(",")
            cells[j] = fn(i, cells[j])
            out.append(",".join(cells))
        return out
    return _edit_trial(edit)


def _rename_column(old: str, new: str) -> Callable[[Path], Path]:
    return _edit_trial(lambda lines: [lines[0].replace(old, new)] + lines[1:])


def _write_raw(name: str, data: bytes) -> Callable[[Path], Path]:
    def apply(directory: Path) -> Path:
        (directory / name).write_bytes(data)
        return directory
    return apply


def _edit_rig(fn: Callable[[dict], Any]) -> Callable[[Path], Path]:
    def apply(directory: Path) -> Path:
        path = directory / "rig.json"
        raw = json.loads(path.read_text())
        fn(raw)
        path.write_text(json.dumps(raw))  # json writes nan as NaN, which Python's reader accepts
        return directory
    return apply


def _set(key: str, value: Any) -> Callable[[dict], None]:
    return lambda raw: raw.__setitem__(key, value)


def _swap_rows(i: int, j: int) -> Callable[[list[str]], list[str]]:
    def edit(lines: list[str]) -> list[str]:
        lines = list(lines)
        lines[i], lines[j] = lines[j], lines[i]
        return lines
    return edit


def _repeat_time(i: int) -> Callable[[list[str]], list[str]]:
    def edit(lines: list[str]) -> list[str]:
        lines = list(lines)
        prev = lines[i - 1].split(",")[0]
        cells = lines[i].split(",")
        cells[0] = prev
        lines[i] = ",".join(cells)
        return lines
    return edit


def _remove(pattern: str) -> Callable[[Path], Path]:
    def apply(directory: Path) -> Path:
        for p in directory.glob(pattern):
            p.unlink()
        return directory
    return apply


def _rename_trials(directory: Path) -> Path:
    for p in directory.glob("step_*.csv"):
        p.rename(p.with_name(p.name.replace("V_trial", "V_")))
    return directory


def _scale(factor: float, offset: float = 0.0, after_row: int = -1) -> Callable[[int, str], str]:
    return lambda i, cell: f"{float(cell) * factor + offset:.6f}" if i > after_row else cell


def file_cases() -> tuple[BadFileCase, ...]:
    """Every malformed-directory case (40): trial files, ``rig.json``, the directory itself."""
    T, J = _TRIAL, "rig.json"
    at = (lambda k, v: (lambda i, cell: v if i == k else cell))
    return (
        # columns and units
        BadFileCase("missing_column", "the v_out_V column is absent", SchemaError, T,
                    _edit_trial(lambda ls: [",".join(c for j, c in enumerate(l.split(",")) if j != 2) for l in ls])),
        BadFileCase("renamed_column", "temperature_C is called temp_C", SchemaError, T,
                    _rename_column("temperature_C", "temp_C")),
        BadFileCase("renamed_unit", "angle_deg is called angle_rad", SchemaError, T,
                    _rename_column("angle_deg", "angle_rad")),
        BadFileCase("semicolon_separated", "columns separated by semicolons", SchemaError, T,
                    _edit_trial(lambda ls: [l.replace(",", ";") for l in ls])),
        BadFileCase("v_out_in_mV", "the bridge output written in mV", DataError, T,
                    _edit_column("v_out_V", _scale(1000.0))),
        BadFileCase("v_in_in_mV", "the drive written in mV", DataError, T, _edit_column("v_in_V", _scale(1000.0))),
        BadFileCase("temperature_in_kelvin", "the camera column in kelvin", DataError, T,
                    _edit_column("temperature_C", _scale(1.0, 273.15))),
        BadFileCase("temperature_in_degF", "the camera column in degF", DataError, T,
                    _edit_column("temperature_C", _scale(1.8, 32.0))),
        # values
        BadFileCase("nan_value", "a nan in v_out_V", DataError, T, _edit_column("v_out_V", at(10, "nan"))),
        BadFileCase("infinite_value", "an inf in temperature_C", DataError, T,
                    _edit_column("temperature_C", at(20, "inf"))),
        BadFileCase("empty_value", "an empty angle_deg cell", DataError, T, _edit_column("angle_deg", at(30, ""))),
        BadFileCase("text_value", "'n/a' in v_in_V", DataError, T, _edit_column("v_in_V", at(40, "n/a"))),
        BadFileCase("short_row", "a row without its last value", DataError, T,
                    _edit_trial(lambda ls: ls[:50] + [ls[50].rsplit(",", 1)[0]] + ls[51:])),
        # whole-file problems
        BadFileCase("empty_file", "a zero-byte trial file", DataError, T, _write_raw(T, b"")),
        BadFileCase("blank_file", "a trial file of blank lines", DataError, T, _write_raw(T, b"\n  \n\n")),
        BadFileCase("header_only", "the header and no data", DataError, T, _edit_trial(lambda ls: ls[:1])),
        BadFileCase("single_row", "one data row", DataError, T, _edit_trial(lambda ls: ls[:2])),
        BadFileCase("not_utf8", "binary garbage, not text", DataError, T,
                    _write_raw(T, b"time_s,v_in_V\n\xff\xfe\x00\x81\x9c")),
        BadFileCase("nul_bytes", "NUL bytes inside the CSV", DataError, T,
                    _edit_trial(lambda ls: ls[:5] + ["0.05\x00,0.1,0.19,25.0,0.0"] + ls[6:])),
        # time axis
        BadFileCase("time_backwards", "two rows swapped: time goes backwards", DataError, T,
                    _edit_trial(_swap_rows(100, 101))),
        BadFileCase("time_repeated", "a time stamp repeated", DataError, T, _edit_trial(_repeat_time(100))),
        BadFileCase("uneven_sampling", "a row missing: one step of 20 ms", DataError, T,
                    _edit_trial(lambda ls: ls[:100] + ls[101:])),
        BadFileCase("sample_period_mismatch", "sampled at 20 ms, rig.json says 10 ms", DataError, T,
                    _edit_column("time_s", _scale(2.0))),
        BadFileCase("bridge_not_driven", "v_in_V is 0 after the rest: eq. (14) has no signal", DataError, T,
                    _edit_column("v_in_V", lambda i, cell: "0.000000" if i >= 100 else cell), stage="identify"),
        # rig.json
        BadFileCase("rig_json_missing", "no rig.json", MissingFileError, J, _remove("rig.json")),
        BadFileCase("rig_json_malformed", "rig.json is not valid JSON", SchemaError, J,
                    _write_raw(J, b'{"R1_ohm": 1000, "R2_ohm": ')),
        BadFileCase("rig_json_empty", "rig.json is empty", SchemaError, J, _write_raw(J, b"")),
        BadFileCase("rig_json_not_object", "rig.json holds a list", SchemaError, J, _write_raw(J, b"[1000, 6.2]")),
        BadFileCase("rig_json_not_utf8", "rig.json is binary", SchemaError, J, _write_raw(J, b"\xff\xfe\x81")),
        BadFileCase("rig_json_missing_key", "rig.json lacks R2_ohm", SchemaError, J,
                    _edit_rig(lambda raw: raw.pop("R2_ohm"))),
        BadFileCase("rig_json_text_value", "R2_ohm given as a string", SchemaError, J,
                    _edit_rig(_set("R2_ohm", "6.2"))),
        BadFileCase("rig_json_boolean", "ambient_C given as true", SchemaError, J, _edit_rig(_set("ambient_C", True))),
        BadFileCase("rig_json_nan", "R3_ohm is NaN", SchemaError, J, _edit_rig(_set("R3_ohm", float("nan")))),
        BadFileCase("rig_json_negative_resistor", "R2_ohm is negative", SchemaError, J,
                    _edit_rig(_set("R2_ohm", -6.2))),
        BadFileCase("rig_json_zero_sample_period", "sample_period_s is 0", SchemaError, J,
                    _edit_rig(_set("sample_period_s", 0))),
        BadFileCase("rig_json_negative_v_min", "v_min_V is negative", SchemaError, J, _edit_rig(_set("v_min_V", -0.1))),
        # the directory
        BadFileCase("no_trials", "rig.json but no trial files", MissingFileError, "", _remove("step_*.csv")),
        BadFileCase("misnamed_trials", "trial files not named step_{V}V_trial{n}.csv", MissingFileError, "",
                    _rename_trials),
        BadFileCase("not_a_directory", "a trial file given instead of its directory", MissingFileError, "",
                    lambda d: d / T),
        BadFileCase("missing_directory", "a directory that does not exist", MissingFileError, "",
                    lambda d: d / "no_such_directory"),
    )


def parameter_cases() -> tuple[BadParameterCase, ...]:
    """Every non-physical or inconsistent parameter case: each must be refused when the object is made."""
    th = ThermalModel(b1=0.9955, b2=0.0022, b3=0.013, b4=-0.19, b5=0.016)
    an = AngleModel(c=7.6e-7, b=4.8e-5, k_s=1.04e-4)
    br = Bridge()
    pp = models.power_partials(0.8, 0.1 * 6.2 / 7.0, 6.2)
    C = ControllerConfig
    P = BadParameterCase

    def physics(c=0.016, g=0.003, partials=pp, dt=0.01):
        return lambda: models.thermal_model_from_physics(c, g, partials, dt)

    def short_run():
        rig = VirtualRig(seed=0, camera=False)
        return run(rig, build_controller("feedback", th, an, rig), lambda t: 0.0 * t, 0.01)

    return (
        # the controller's parameters (section IV)
        P("tau_zero", "tau = 0", lambda: C(tau_s=0.0)),
        P("tau_negative", "tau < 0", lambda: C(tau_s=-0.7)),
        P("tau_infinite", "tau = inf", lambda: C(tau_s=math.inf)),
        P("dt_zero", "dt = 0", lambda: C(dt_s=0.0)),
        P("dt_negative", "dt < 0", lambda: C(dt_s=-0.01)),
        P("v_min_above_v_max", "V_min > V_max", lambda: C(v_min_V=5.0, v_max_V=4.0)),
        P("v_min_equal_v_max", "V_min = V_max", lambda: C(v_min_V=4.0, v_max_V=4.0)),
        P("v_max_zero", "V_max = 0", lambda: C(v_min_V=0.0, v_max_V=0.0)),
        P("v_min_negative", "V_min < 0", lambda: C(v_min_V=-0.1)),
        P("kp_negative", "Kp < 0", lambda: C(kp=-1.4)),
        P("ki_negative", "Ki < 0", lambda: C(ki=-0.14)),
        P("kp_nan", "Kp = nan", lambda: C(kp=math.nan)),
        P("kp_text", "Kp given as a string", lambda: C(kp="1.4")),
        # the identified models
        P("b1_one", "b1 = 1: eq. (7) an integrator", lambda: ThermalModel(1.0, 0.0, 0.01, 0.0, 0.0)),
        P("b1_negative", "b1 < 0", lambda: ThermalModel(-0.1, 0.0, 0.01, 0.0, 0.0)),
        P("b3_zero", "b3 = 0: the drive does not heat", lambda: ThermalModel(0.99, 0.0, 0.0, 0.0, 0.0)),
        P("b3_negative", "b3 < 0: the drive cools", lambda: ThermalModel(0.99, 0.0, -0.01, 0.0, 0.0)),
        P("b2_nan", "b2 = nan", lambda: ThermalModel(0.99, math.nan, 0.01, 0.0, 0.0)),
        P("thermal_dt_zero", "the model's dt = 0", lambda: ThermalModel(0.99, 0.0, 0.01, 0.0, 0.0, dt_s=0.0)),
        P("angle_c_zero", "c = 0", lambda: AngleModel(c=0.0, b=4.8e-5, k_s=1e-4)),
        P("angle_b_negative", "b < 0", lambda: AngleModel(c=7.6e-7, b=-4.8e-5, k_s=1e-4)),
        P("angle_k_s_zero", "k_s = 0", lambda: AngleModel(c=7.6e-7, b=4.8e-5, k_s=0.0)),
        # eqs. (5)-(6) from physics
        P("heat_capacity_negative", "C_v < 0", physics(c=-0.016)),
        P("heat_capacity_zero", "C_v = 0", physics(c=0.0)),
        P("heat_capacity_nan", "C_v = nan", physics(c=math.nan)),
        P("heat_capacity_infinite", "C_v = inf", physics(c=math.inf)),
        P("loss_negative", "alpha S_c < 0", physics(g=-0.003)),
        P("loss_zero", "alpha S_c = 0: no heat loss", physics(g=0.0)),
        P("physics_dt_zero", "dt = 0", physics(dt=0.0)),
        P("physics_dt_negative", "dt < 0", physics(dt=-0.01)),
        P("partials_nan", "a nan partial derivative", physics(partials=(math.nan, 0.02, 0.0, 0.026))),
        P("partials_three", "three partial derivatives, not four", physics(partials=(0.0, 0.02, 0.0))),
        P("partials_no_heating", "df/dV2 = 0", physics(partials=(0.0, 0.0, 0.0, 0.026))),
        P("power_partials_r2_zero", "R2 = 0", lambda: models.power_partials(0.8, 0.1, 0.0)),
        P("power_partials_r_o_negative", "R_o < 0", lambda: models.power_partials(-0.8, 0.1, 6.2)),
        # eqs. (3)-(4) and (13)
        P("inverse_tau_zero", "eq. (4) with tau = 0", lambda: models.angle_inverse_coefficients(an, 0.0, 0.01)),
        P("inverse_dt_negative", "eq. (4) with dt < 0", lambda: models.AngleInverse(an, 0.7, -0.01)),
        P("saturate_limits_swapped", "eq. (13) with V_min > V_max", lambda: models.saturate(1.0, 4.0, 0.1)),
        P("saturate_v_min_negative", "eq. (13) with V_min < 0", lambda: models.saturate(1.0, -0.1, 4.0)),
        # the rig's physics and instruments
        P("bridge_r2_zero", "R2 = 0", lambda: Bridge(R2_ohm=0.0)),
        P("bridge_r1_negative", "R1 < 0", lambda: Bridge(R1_ohm=-1000.0)),
        P("bridge_r4_infinite", "R4 = inf", lambda: Bridge(R4_ohm=math.inf)),
        P("copper_heat_capacity_negative", "negative volumetric heat capacity of copper",
          lambda: FibreParams(copper_heat_capacity_J_per_m3K=-3.45e6)),
        P("nylon_specific_heat_zero", "nylon's specific heat = 0",
          lambda: FibreParams(nylon_specific_heat_J_per_kgK=0.0)),
        P("fibre_diameter_negative", "negative fibre diameter", lambda: FibreParams(fibre_diameter_m=-0.4e-3)),
        P("emissivity_above_one", "emissivity 1.5", lambda: FibreParams(emissivity=1.5)),
        P("wire_coverage_zero", "no winding", lambda: FibreParams(wire_coverage=0.0)),
        P("shear_modulus_negative", "G < 0", lambda: FibreParams(shear_modulus_Pa=-0.5e9)),
        P("bridge_noise_negative", "negative noise", lambda: Instruments(bridge_noise_V=-1e-3)),
        P("camera_weight_above_one", "camera weight 2", lambda: Instruments(camera_wire_weight=2.0)),
        P("rig_sample_period_zero", "the rig's dt = 0", lambda: RigParams(sample_period_s=0.0)),
        P("rig_ambient_absurd", "ambient 500 degC", lambda: RigParams(ambient_C=500.0)),
        P("rig_ceiling_below_ambient", "safe ceiling under ambient", lambda: RigParams(ambient_C=30.0,
                                                                                       safe_ceiling_C=20.0)),
        P("rig_air_speed_negative", "negative air speed", lambda: RigParams(chamber_air_speed_m_per_s=-0.1)),
        P("rig_substeps_zero", "no integration steps",
          lambda: VirtualRig(substeps=0)),
        # estimator, controller, runs
        P("estimator_unknown_r_o", "unknown R_o method", lambda: EstimatorOptions(r_o_method="median")),
        P("estimator_given_without_r_o", "'given' R_o without a value", lambda: EstimatorOptions(r_o_method="given")),
        P("estimator_rest_negative", "negative rest period", lambda: EstimatorOptions(rest_s=-1.0)),
        P("estimator_unknown_alignment", "unknown input alignment", lambda: EstimatorOptions(input_alignment="next")),
        P("controller_max_rise_zero", "soft interlock at 0 K",
          lambda: EstimatedTemperatureController(th, an, br, max_rise_K=0.0)),
        P("controller_ff_previous", "unknown dT_{k-1} choice for eq. (8)",
          lambda: EstimatedTemperatureController(th, an, br, ff_previous="measured")),
        P("controller_dt_mismatch", "model for 10 ms, controller at 20 ms",
          lambda: EstimatedTemperatureController(th, an, br, config=C(dt_s=0.02))),
        P("controller_unknown", "unknown controller name",
          lambda: build_controller("bang-bang", th, an, VirtualRig(camera=False))),
        P("tracking_frequency_zero", "trajectory at 0 Hz", lambda: tracking_run("feedback", 0.0, th, an)),
        P("tracking_scored_periods", "more scored periods than run",
          lambda: tracking_run("feedback", 0.06, th, an, periods=1, scored_periods=2)),
        P("run_too_short", "a run of one sample", short_run),
        P("trajectory_frequency_negative", "trajectory at -0.03 Hz", lambda: desired_angle_deg(1.0, -0.03)),
        # the fault suite's own parameters
        P("fault_window_reversed", "a fault that ends before it starts", lambda: ReadingLost(20.0, 10.0)),
        P("fault_start_negative", "a fault before t = 0", lambda: ReadingLost(-1.0, 10.0)),
        P("spike_probability_zero", "spikes that never happen", lambda: ReadingSpikes(0.0, 1.0, probability=0.0)),
        P("delay_zero", "a delay of 0 samples", lambda: ReadingDelayed(0.0, 1.0, delay_samples=0)),
        P("interlock_trip_below_reference", "cut-out under its reference temperature",
          lambda: Interlock(trip_C=20.0)),
        P("interlock_hold_zero", "cut-out that never holds", lambda: Interlock(hold_s=0.0)),
        P("scenario_fault_too_late", "a fault that clears after the run ends",
          lambda: Scenario("late", "", faults=(ReadingLost(50.0, 54.0),))),
    )


def check_file_case(case: BadFileCase, workdir: str | Path) -> Exception | None:
    """Make a valid directory in ``workdir``, spoil it with ``case``, and return what the library raised.

    Returns the exception (or ``None`` if nothing was raised, which is a
    failure of the library's validation).
    """
    target = case.apply(make_valid_directory(Path(workdir)))
    try:
        if case.stage == "identify":
            identify(target)
        else:
            read_directory(target)
    except Exception as exc:  # noqa: BLE001 - the caller judges the type
        return exc
    return None


def check_parameter_case(case: BadParameterCase) -> Exception | None:
    """Make the object of ``case`` and return what was raised (``None``: nothing was)."""
    try:
        case.build()
    except Exception as exc:  # noqa: BLE001 - the caller judges the type
        return exc
    return None
