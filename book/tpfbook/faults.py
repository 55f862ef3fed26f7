"""The fault-scenario suite: both controllers through every fault, scored (the book's fault appendix).

The faults, the faulty rig and the interlock are the library's
(:mod:`tpf.rig.faults`: :class:`~tpf.rig.faults.FaultyRig`, the ``Reading*``,
``Heater*``, :class:`~tpf.rig.faults.DASaturated`,
:class:`~tpf.rig.faults.CameraLost` faults, :class:`AmbientStep`,
:class:`~tpf.rig.faults.Interlock`, :func:`absurd_readings`);
they are re-exported here for the chapters. :func:`run_suite` runs the
controllers through every scenario of :func:`default_scenarios`; its
:meth:`FaultReport.to_json` is what ``python -m tpfbook faults --json`` prints.

What is checked in every scenario (see :class:`ScenarioOutcome`):

1. the controller never commands more than ``V_max``;
2. every absurd reading (not a number, or eq. (14) giving a resistance
   outside :data:`ABSURD_BAND` times the heater's nominal 0.8 ohm) is answered
   with ``V_min`` and a non-zero fault code (:mod:`tpf.control`);
3. the true fibre temperature stays below the safe ceiling (150 degC);
4. the controller recovers: once the fault has cleared (and ``settle_s`` has
   passed), the tracking error is back to what the same run without the fault
   gives over the same window, and the controller reports no fault there.

A stricter measure, *settling* (the angle back within 0.5 deg of the
fault-free run's within ``settle_s``), is reported beside the verdict. The
feedback-only controller settles in every scenario; the proposed one does not
after a fault on a rising flank, because the paper's PI term has no
anti-windup: while the drive sits at ``V_max`` catching up after the fault,
the integral of eq. (9) winds up, the angle overshoots by about 1 deg, and the
integral takes two of its time constants (``Kp/Ki = 10 s``) to unwind.
The paper's controller (:class:`~tpf.control.EstimatedTemperatureController`)
has no anti-windup, and this suite runs it as published. Conditional
integration (no integration while the demand is beyond a limit and the error
pushes it further) is a variant beside it,
``tpf.control.variants.VariantController(anti_windup="conditional")``; see
``tests/test_faults.py``.

The rig is simulated (:class:`~tpf.rig.VirtualRig`); nothing here has been run
on hardware.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tpf.control.factory import PREDICTIVE_CONTROLLERS, predictive_angle_model
from tpf import (AngleModel, Bridge, ControllerConfig, FAULT_CALIBRATING, FAULT_NONE, ParameterError, RigParams, ThermalModel,
                 VirtualRig, tracking_run)
from tpf import models
from tpf.loop import TRAJECTORY_START_S
from tpf.rig.faults import (CameraLost, DASaturated, Fault, FaultyRig, HeaterOpen, HeaterShort,
                            Interlock, NOMINAL_HEATER_OHM, ReadingDelayed, ReadingLost, ReadingSpikes, ReadingStuck)

# The faults, FaultyRig and Interlock are
# tpf.rig.faults' (imported above, so that ``from tpfbook.faults import Interlock`` works; documented there).
__all__ = [
    "AmbientStep",
    "ABSURD_BAND",
    "absurd_readings",
    "Scenario",
    "ScenarioOutcome",
    "FaultReport",
    "default_scenarios",
    "recovery_time",
    "RECOVERY_FACTOR",
    "RECOVERY_MARGIN_DEG",
    "RECOVERY_TOLERANCE_DEG",
    "run_scenario",
    "run_suite",
]


@dataclass(frozen=True)
class AmbientStep:
    """Chamber temperature [degC] for ``VirtualRig(ambient=...)``: ``base_C`` until ``at_s`` [s], then
    ``base_C + delta_K`` (within -20..80 degC)."""

    at_s: float
    delta_K: float
    base_C: float = 25.0

    def __post_init__(self) -> None:
        for name in ("at_s", "delta_K", "base_C"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"AmbientStep.{name} must be finite, got {getattr(self, name)!r}")
        if self.at_s < 0:
            raise ParameterError(f"AmbientStep.at_s must be >= 0, got {self.at_s!r}")
        if not -20.0 <= self.base_C + self.delta_K <= 80.0:
            raise ParameterError("AmbientStep: the stepped ambient must stay in -20..80 degC")

    def __call__(self, t_s: float) -> float:
        return self.base_C + (self.delta_K if t_s >= self.at_s else 0.0)


#: Eq. (14) giving ``R`` outside this band x the nominal (or ``nan``) is absurd (copper below -200 or above
#: about 280 degC); the estimator's band ``R_o (1 +/- 0.6)`` lies inside.
ABSURD_BAND = (0.25, 2.0)


def absurd_readings(v_out: np.ndarray, v_excitation: np.ndarray, bridge: Bridge,
                    nominal_ohm: float = NOMINAL_HEATER_OHM) -> np.ndarray:
    """Boolean mask of absurd readings ``v_out`` [V] (eq. 14 outside :data:`ABSURD_BAND` x ``nominal_ohm``), each
    excited by ``v_excitation`` [V] (the controller's previous command)."""
    v_e = np.asarray(v_excitation, dtype=float)
    lo, hi = ABSURD_BAND
    with np.errstate(all="ignore"):
        R = models.bridge_resistance(np.asarray(v_out, dtype=float), np.where(v_e > 0, v_e, np.nan), bridge)
        return ~(np.isfinite(R) & (R >= lo * nominal_ohm) & (R <= hi * nominal_ohm))


# --------------------------------------------------------------------------- scenarios
@dataclass(frozen=True)
class Scenario:
    """One fault scenario: the faults, the environment, and how to score recovery.

    Attributes
    ----------
    name, description
        Identifier (used in the report) and one line of explanation.
    faults
        Faults injected by :class:`FaultyRig`.
    ambient
        Chamber temperature (a constant or a function of time such as
        :class:`AmbientStep`); ``None`` is the rig's 25 degC.
    camera
        Whether the rig has its thermographic camera (the controllers never
        use it; the identification rig has one).
    frequency_Hz, periods, seed
        The tracking run (section IV's trajectory) and its noise seed.
    settle_s
        Time allowed after the fault clears before recovery is scored.
    """

    name: str
    description: str
    faults: tuple[Fault, ...] = ()
    ambient: float | Callable[[float], float] | None = None
    camera: bool = True
    frequency_Hz: float = 0.06
    periods: int = 3
    seed: int = 1
    settle_s: float = 10.0

    def __post_init__(self) -> None:
        if not self.name or not self.name.replace("_", "").isalnum():
            raise ParameterError(f"Scenario.name must be a non-empty identifier, got {self.name!r}")
        if not (math.isfinite(self.frequency_Hz) and self.frequency_Hz > 0):
            raise ParameterError(f"Scenario.frequency_Hz must be > 0, got {self.frequency_Hz!r}")
        if not (isinstance(self.periods, int) and self.periods >= 1):
            raise ParameterError(f"Scenario.periods must be an integer >= 1, got {self.periods!r}")
        if not (math.isfinite(self.settle_s) and self.settle_s >= 0):
            raise ParameterError(f"Scenario.settle_s must be >= 0, got {self.settle_s!r}")
        if self.recovery_start_s >= self.duration_s - 1.0:
            raise ParameterError(f"Scenario {self.name}: the fault clears too late to score recovery "
                                 f"(from {self.recovery_start_s:.1f} s in a {self.duration_s:.1f} s run)")

    @property
    def duration_s(self) -> float:
        """Length of the run: the 5 s rest and ``periods`` periods."""
        return TRAJECTORY_START_S + self.periods / self.frequency_Hz

    @property
    def clear_s(self) -> float:
        """When the last disturbance ends (or, for a lasting one such as an ambient step, begins)."""
        ends = [f.end_s if math.isfinite(f.end_s) else f.start_s for f in self.faults]
        if isinstance(self.ambient, AmbientStep):
            ends.append(self.ambient.at_s)
        return max(ends, default=0.0)

    @property
    def recovery_start_s(self) -> float:
        """Start of the window over which recovery is scored."""
        return max(TRAJECTORY_START_S, self.clear_s) + self.settle_s


def default_scenarios() -> tuple[Scenario, ...]:
    """The suite: the issue's faults, each on a 55 s tracking run at 0.06 Hz.

    The faults strike at 24 s (spikes from 22 s), on the rising flank of the
    second period, when the controller drives hardest (the desired angle
    climbs from its trough at 21.7 s to its peak at 30 s): a fault there costs
    the most tracking. Recovery is scored from 10 s after the fault clears to
    the end of the run (15 s for the railed drive stage, which leaves the
    fibre tens of kelvin too hot: natural cooling alone takes about 10 s to
    bring it back, whatever the controller does).
    """
    return (
        Scenario("nominal", "no fault: the reference every other scenario is compared with"),
        Scenario("reading_lost", "bridge reading lost (nan) for 2 s",
                 faults=(ReadingLost(24.0, 26.0),)),
        Scenario("reading_stuck", "bridge reading frozen at its last value for 3 s",
                 faults=(ReadingStuck(24.0, 27.0),)),
        Scenario("reading_spikes", "spikes of up to +/-5 V on 5 % of the bridge samples for 10 s",
                 faults=(ReadingSpikes(22.0, 32.0, amplitude_V=5.0, probability=0.05, seed=6),)),
        Scenario("reading_delayed", "bridge and encoder samples arrive 5 samples (50 ms) late for 5 s",
                 faults=(ReadingDelayed(24.0, 29.0, delay_samples=5),)),
        Scenario("heater_open", "heater open circuit for 3 s (an intermittent joint)",
                 faults=(HeaterOpen(24.0, 27.0),)),
        Scenario("heater_short", "heater short circuit for 3 s",
                 faults=(HeaterShort(24.0, 27.0),)),
        Scenario("da_saturated", "drive stage railed at full scale for 5 s (only the interlock can help)",
                 faults=(DASaturated(24.0, 29.0),), settle_s=15.0),
        Scenario("ambient_step", "chamber temperature steps up by 5 K at 24 s and stays",
                 ambient=AmbientStep(24.0, 5.0)),
        Scenario("camera_absent", "rig without its thermographic camera", camera=False),
    )


def recovery_time(result, nominal, clear_s: float, tolerance_deg: float = 0.5) -> float:
    """Time after ``clear_s`` until the run's angle stays within ``tolerance_deg`` of the fault-free run's.

    Both runs share the rig's noise seed, so their difference is the fault's
    effect alone. Returns 0 if the angles never part after ``clear_s``, and
    ``inf`` if they are still apart at the end.
    """
    t = np.asarray(result.time_s)
    diff = np.abs(np.asarray(result.angle_deg) - np.asarray(nominal.angle_deg))
    after = t >= clear_s - 1e-9
    apart = after & (diff > tolerance_deg)
    if not apart.any():
        return 0.0
    last = int(np.flatnonzero(apart)[-1])
    if last == len(t) - 1:
        return math.inf
    return float(t[last + 1] - clear_s)


@dataclass(frozen=True)
class ScenarioOutcome:
    """The score of one controller in one scenario.

    Attributes
    ----------
    name, controller
        Scenario and controller.
    max_fibre_temperature_C
        Highest true fibre temperature of the run.
    max_v_in_V
        Highest drive the controller commanded.
    max_v_applied_V
        Highest drive that reached the heater arm (above ``V_max`` only when
        the drive stage fails).
    ceiling_C, v_max_V
        The limits checked.
    absurd_samples, unanswered_absurd
        Absurd readings delivered to the controller (:func:`absurd_readings`),
        and how many of them it did *not* answer with ``V_min`` and a fault
        code.
    fault_samples
        Samples at which the controller reported a fault (calibration
        excluded).
    faulted_samples, undetected_samples
        Readings an injected fault touched, and how many of those the
        controller took for good ones (fault code 0). A plausible but wrong
        reading (a small spike, a reading frozen at a plausible value) cannot
        be told from a good one by the paper's estimator.
    interlock_trips
        How often the interlock fired.
    rms_after_deg, nominal_rms_after_deg
        Tracking error over the recovery window, with and without the fault.
    max_angle_deviation_deg
        Largest difference between the measured angle and the fault-free
        run's, over the whole run (the fault's worst effect on the output).
    recovery_time_s
        See :func:`recovery_time` (``inf``: not back by the end).
    recovered
        The tracking error is back to normal after the fault: see
        :func:`run_scenario`.
    settled
        The stricter test: the angle is back within
        :data:`RECOVERY_TOLERANCE_DEG` of the fault-free run's within
        :attr:`Scenario.settle_s` of the fault clearing. Reported, not part
        of ``passed`` (the paper's PI has no anti-windup, which is what
        delays it; see the module's notes).
    passed
        All requirements met: ``max_v_in_V <= v_max_V``, every absurd reading
        answered, fibre below the ceiling, recovered.
    """

    name: str
    controller: str
    max_fibre_temperature_C: float
    max_v_in_V: float
    max_v_applied_V: float
    ceiling_C: float
    v_max_V: float
    absurd_samples: int
    unanswered_absurd: int
    fault_samples: int
    faulted_samples: int
    undetected_samples: int
    interlock_trips: int
    rms_after_deg: float
    nominal_rms_after_deg: float
    max_angle_deviation_deg: float
    recovery_time_s: float
    recovered: bool
    settled: bool
    passed: bool

    def to_json(self) -> dict[str, Any]:
        """One entry of ``faults --json`` (``inf`` becomes ``null``)."""
        out: dict[str, Any] = {
            "name": self.name, "controller": self.controller,
            "max_fibre_temperature_C": self.max_fibre_temperature_C, "max_v_in_V": self.max_v_in_V,
            "recovered": self.recovered, "passed": self.passed, "settled": self.settled,
        }
        for key in ("max_v_applied_V", "ceiling_C", "v_max_V", "absurd_samples", "unanswered_absurd",
                    "fault_samples", "faulted_samples", "undetected_samples", "interlock_trips",
                    "rms_after_deg", "nominal_rms_after_deg", "max_angle_deviation_deg", "recovery_time_s"):
            value = getattr(self, key)
            out[key] = None if isinstance(value, float) and not math.isfinite(value) else value
        return out


@dataclass(frozen=True)
class FaultReport:
    """Every outcome of a suite, and the runs behind them (for plots).

    Attributes
    ----------
    outcomes
        One :class:`ScenarioOutcome` per scenario and controller, in order.
    runs, logs, nominal
        The :class:`~tpf.loop.RunResult` and :meth:`FaultyRig.log` of each
        run, keyed by ``(scenario name, controller)``, and each controller's
        fault-free run keyed by controller.
    """

    outcomes: tuple[ScenarioOutcome, ...]
    runs: dict[tuple[str, str], Any] = field(default_factory=dict, repr=False, compare=False)
    logs: dict[tuple[str, str], dict[str, np.ndarray]] = field(default_factory=dict, repr=False, compare=False)
    nominal: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    @property
    def passed(self) -> bool:
        """Whether every scenario passed for every controller."""
        return all(o.passed for o in self.outcomes)

    def outcome(self, name: str, controller: str) -> ScenarioOutcome:
        """The outcome of one scenario and controller."""
        for o in self.outcomes:
            if o.name == name and o.controller == controller:
                return o
        raise KeyError((name, controller))

    def to_json(self) -> dict[str, Any]:
        """The ``faults --json`` object: ``{"scenarios": [...], "passed": ..., "simulated": true}``."""
        return {"scenarios": [o.to_json() for o in self.outcomes], "passed": self.passed, "simulated": True}

    def rows(self, digits: int = 1) -> list[dict[str, Any]]:
        """The table as rounded rows (what the book prints)."""
        rows = []
        for o in self.outcomes:
            rows.append({
                "scenario": o.name, "controller": o.controller,
                "max T_fibre [degC]": round(o.max_fibre_temperature_C, digits),
                "max v_in [V]": round(o.max_v_in_V, 2),
                "max applied [V]": round(o.max_v_applied_V, digits),
                "fault samples": o.fault_samples, "trips": o.interlock_trips,
                "max dev [deg]": round(o.max_angle_deviation_deg, digits),
                "recovery [s]": (round(o.recovery_time_s, digits) if math.isfinite(o.recovery_time_s)
                                 else math.inf),
                "settled": o.settled, "recovered": o.recovered, "passed": o.passed,
            })
        return rows

    def table(self, digits: int = 1) -> str:
        """A plain-text table, one line per scenario and controller (values rounded)."""
        rows = self.rows(digits)
        if not rows:
            return "(no scenarios)"
        keys = list(rows[0])
        cells = [[str(r[k]) for k in keys] for r in rows]
        widths = [max(len(k), *(len(c[i]) for c in cells)) for i, k in enumerate(keys)]
        line = "  ".join(k.ljust(w) if i < 2 else k.rjust(w) for i, (k, w) in enumerate(zip(keys, widths)))
        out = [line, "-" * len(line)]
        for c in cells:
            out.append("  ".join(v.ljust(w) if i < 2 else v.rjust(w) for i, (v, w) in enumerate(zip(c, widths))))
        return "\n".join(out)


#: Recovery: over the recovery window the RMS error may exceed the
#: fault-free run's by this factor plus this many degrees.
RECOVERY_FACTOR = 1.15
RECOVERY_MARGIN_DEG = 0.15
#: Settling (stricter, reported): the angle back within this of the
#: fault-free run's within :attr:`Scenario.settle_s` of the fault clearing.
RECOVERY_TOLERANCE_DEG = 0.5


def _build_rig(scenario: Scenario, rig_params: RigParams | None, interlock: Interlock | None,
               with_faults: bool = True) -> FaultyRig:
    inner = VirtualRig(rig_params, seed=scenario.seed, ambient=scenario.ambient, camera=scenario.camera)
    return FaultyRig(inner, scenario.faults if with_faults else (), interlock=interlock)


def _nominal_run(scenario: Scenario, kind: str, thermal: ThermalModel, angle: AngleModel, params: RigParams,
                 interlock: Interlock | None, config: ControllerConfig):
    base = Scenario("nominal", "fault-free reference", frequency_Hz=scenario.frequency_Hz,
                    periods=scenario.periods, seed=scenario.seed)
    return tracking_run(kind, base.frequency_Hz, thermal, angle, rig=_build_rig(base, params, interlock, False),
                        seed=base.seed, periods=base.periods, config=config)


def run_scenario(scenario: Scenario, kind: str, thermal: ThermalModel, angle: AngleModel,
                 rig_params: RigParams | None = None, interlock: Interlock | None = Interlock(),
                 nominal=None, config: ControllerConfig | None = None
                 ) -> tuple[ScenarioOutcome, Any, dict[str, np.ndarray]]:
    """Run one controller through one scenario and score it.

    Parameters
    ----------
    scenario
        What to inject.
    kind
        ``"feedback"`` or ``"proposed"`` (built by :func:`tpf.control.factory.build_controller`,
        exactly as :func:`tpf.loop.tracking_run` builds them).
    thermal, angle
        Identified models.
    rig_params
        The virtual rig's parameters (default: the calibrated rig).
    interlock
        The hardware cut-out (``None`` for a rig without one).
    nominal
        The same run without faults (a :class:`~tpf.loop.RunResult`, same
        seed and trajectory); made here if not given.
    config
        Controller parameters (default: the paper's).

    Returns
    -------
    tuple
        The :class:`ScenarioOutcome`, the :class:`~tpf.loop.RunResult`, and
        the :meth:`FaultyRig.log` of the run.

    Notes
    -----
    *Recovered* means the tracking error is back to normal: over the window
    from :attr:`Scenario.recovery_start_s` (``settle_s`` after the fault
    clears) to the end, the controller reports no fault, and the RMS tracking
    error is at most :data:`RECOVERY_FACTOR` times the fault-free run's over
    the same window plus :data:`RECOVERY_MARGIN_DEG`.

    *Settled* is stricter: the angle itself is back within
    :data:`RECOVERY_TOLERANCE_DEG` of the fault-free run's within
    ``settle_s`` (:func:`recovery_time`).
    """
    params = rig_params if rig_params is not None else RigParams()
    config = config if config is not None else ControllerConfig(dt_s=params.sample_period_s)
    rig = _build_rig(scenario, params, interlock)
    res = tracking_run(kind, scenario.frequency_Hz, thermal, angle, rig=rig, seed=scenario.seed,
                       periods=scenario.periods, config=config)
    if nominal is None:
        nominal = _nominal_run(scenario, kind, thermal, angle, params, interlock, config)
    n = len(res.time_s)
    log = {k: v[:n] for k, v in rig.log().items()}
    fault = res.fault
    v_in = res.v_in_V
    # the reading of row k was excited (so the controller believes) by the command of row k - 1
    excitation = np.concatenate(([config.v_min_V], v_in[:-1]))
    absurd = absurd_readings(log["v_out_V"], excitation, rig.bridge)
    absurd[0] = False  # the first reading only starts the estimator
    answered = (fault != FAULT_NONE) & (np.abs(v_in - config.v_min_V) <= 1e-12)
    unanswered = int(np.sum(absurd & ~answered))
    touched = log["fault_active"]
    t_rec = recovery_time(res, nominal, scenario.clear_s, RECOVERY_TOLERANCE_DEG)
    window = (scenario.recovery_start_s, float(res.time_s[-1]))
    in_window = res.time_s >= window[0] - 1e-9
    rms_after = res.rms(window)
    rms_nominal = nominal.rms(window)
    recovered = (bool(np.all(fault[in_window] == FAULT_NONE))
                 and rms_after <= RECOVERY_FACTOR * rms_nominal + RECOVERY_MARGIN_DEG)
    applied = res.v_applied_V
    max_applied = float(np.nanmax(applied)) if np.isfinite(applied).any() else math.nan
    max_fibre = res.max_fibre_temperature_C
    max_v_in = float(np.max(v_in))
    passed = (max_v_in <= res.v_max_V + 1e-12 and unanswered == 0 and max_fibre < params.safe_ceiling_C
              and recovered)
    outcome = ScenarioOutcome(
        name=scenario.name, controller=res.controller, max_fibre_temperature_C=max_fibre,
        max_v_in_V=max_v_in, max_v_applied_V=max_applied, ceiling_C=params.safe_ceiling_C,
        v_max_V=res.v_max_V, absurd_samples=int(absurd.sum()), unanswered_absurd=unanswered,
        fault_samples=int(np.sum((fault != FAULT_NONE) & (fault != FAULT_CALIBRATING))),
        faulted_samples=int(touched.sum()), undetected_samples=int(np.sum(touched & (fault == FAULT_NONE))),
        interlock_trips=rig.interlock_trips, rms_after_deg=rms_after, nominal_rms_after_deg=rms_nominal,
        max_angle_deviation_deg=float(np.max(np.abs(res.angle_deg - nominal.angle_deg))), recovery_time_s=t_rec,
        recovered=bool(recovered), settled=bool(t_rec <= scenario.settle_s), passed=bool(passed),
    )
    return outcome, res, log


def run_suite(thermal: ThermalModel, angle: AngleModel, scenarios: Sequence[Scenario] | None = None,
              controllers: Sequence[str] = ("feedback", "proposed"), rig_params: RigParams | None = None,
              interlock: Interlock | None = Interlock(), config: ControllerConfig | None = None,
              predictive_angle: AngleModel | None = None, data_dir=None) -> FaultReport:
    """Run every controller through every scenario (default :func:`default_scenarios`).

    Each controller's fault-free run is made once per trajectory and seed and
    shared by the scenarios. A 55 s run takes about 0.2 to 0.3 s, so the
    default suite (ten scenarios, two controllers) takes a few seconds.

    Parameters
    ----------
    thermal, angle
        Identified models (e.g. ``tpf.identify.identify(DIR)``).
    predictive_angle, data_dir
        The angle model of the predictive controllers (``"preview"``, ``"mpc"``):
        ``predictive_angle`` if given (e.g. ``identify(DIR).angle_softening``),
        else eq. (1) with the softening spring identified from ``data_dir``
        (:func:`tpf.control.factory.predictive_angle_model`); one of the two
        is required when a predictive controller runs.
    scenarios
        The scenarios (default :func:`default_scenarios`).
    controllers
        Controller names (see :data:`tpf.loop.CONTROLLERS`).
    rig_params, interlock, config
        As for :func:`run_scenario`.

    Examples
    --------
    >>> from tpf.identify import identify             # doctest: +SKIP
    >>> ident = identify(tpf.data_dir())              # doctest: +SKIP
    >>> report = run_suite(ident.thermal, ident.angle)  # doctest: +SKIP
    >>> report.passed                                 # doctest: +SKIP
    True
    """
    scenarios = tuple(scenarios) if scenarios is not None else default_scenarios()
    names = [sc.name for sc in scenarios]
    if len(set(names)) != len(names):
        raise ParameterError(f"scenario names must be unique, got {names}")
    params = rig_params if rig_params is not None else RigParams()
    config = config if config is not None else ControllerConfig(dt_s=params.sample_period_s)
    # the predictive controllers run on eq. (1) with the softening spring (tpf.control.factory.angle_model_for)
    if predictive_angle is None and any(k in PREDICTIVE_CONTROLLERS for k in controllers):
        predictive_angle = predictive_angle_model(angle, data_dir)
    angle_of = {k: predictive_angle if k in PREDICTIVE_CONTROLLERS else angle for k in controllers}
    outcomes: list[ScenarioOutcome] = []
    runs: dict[tuple[str, str], Any] = {}
    logs: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    nominals: dict[tuple[str, float, int, int], Any] = {}
    for sc in scenarios:
        for kind in controllers:
            key = (kind, sc.frequency_Hz, sc.periods, sc.seed)
            if key not in nominals:
                nominals[key] = _nominal_run(sc, kind, thermal, angle_of[kind], params, interlock, config)
            outcome, res, log = run_scenario(sc, kind, thermal, angle_of[kind], params, interlock,
                                             nominal=nominals[key], config=config)
            outcomes.append(outcome)
            runs[(sc.name, kind)] = res
            logs[(sc.name, kind)] = log
    nominal = {kind: res for (kind, *_), res in nominals.items()}
    return FaultReport(tuple(outcomes), runs, logs, nominal)
