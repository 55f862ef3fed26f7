"""Fault injection on a rig, a hardware interlock, and the fault-scenario suite.

A controller for a heated nylon fibre is safety-critical in a small way: a
wrong reading can melt the fibre. This module makes the failure modes explicit
and measurable, without touching the rig, the estimator or the controllers:

* :class:`FaultyRig` wraps any :class:`~tpf.rig.Rig` (the virtual one, or a
  driver for real hardware) and implements the same interface. It modifies the
  commands on their way in and the readings on their way out, and, where a
  fault is physical (an open or shorted heater, a saturated drive stage), it
  acts on the inner rig's physics through that same interface: a heater that
  carries no current gets no Joule heat, a drive stage that rails applies its
  full-scale voltage.
* The faults are small frozen dataclasses, each active over a time window
  ``start_s <= t < end_s``: :class:`ReadingLost`, :class:`ReadingStuck`,
  :class:`ReadingSpikes`, :class:`ReadingDelayed`, :class:`HeaterOpen`,
  :class:`HeaterShort`, :class:`DASaturated` and :class:`CameraLost`; an
  ambient step is a callable :class:`AmbientStep` given to the virtual rig.
* :class:`Interlock` models the hardware cut-out that keeps the true fibre
  temperature below :attr:`tpf.params.RigParams.safe_ceiling_C` even when the
  drive stage ignores its command, which no controller can prevent.
* :func:`run_suite` runs both of the paper's controllers through every
  scenario of :func:`default_scenarios` and scores each run; its
  :meth:`FaultReport.to_json` is what ``python -m tpf faults --json`` prints.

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
Conditional integration in :class:`~tpf.control.EstimatedTemperatureController`
(no integration while the demand is beyond a limit and the error pushes it
further) removes that; see ``tests/test_faults.py``.

The rig is simulated (:class:`~tpf.rig.VirtualRig`); nothing here has been run
on hardware.
"""

from __future__ import annotations

import json
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import models
from ..control.pi import FAULT_CALIBRATING, FAULT_NONE, EstimatedTemperatureController
from ..data.schema import RigInfo, read_directory, trial_filename, write_rig_json, write_trial
from ..errors import DataError, MissingFileError, ParameterError, SchemaError
from ..control.estimate import EstimatorOptions
from ..experiments import desired_angle_deg, run_step_experiment, trial_seed
from ..identify import identify
from ..control.factory import build_controller
from ..loop import TRAJECTORY_START_S, run, tracking_run
from ..params import AngleModel, Bridge, ControllerConfig, FibreParams, Instruments, RigParams, ThermalModel
from ..rig.virtual import Reading, Rig, VirtualRig

__all__ = [
    "ABSURD_BAND",
    "NOMINAL_HEATER_OHM",
    "Fault",
    "ReadingLost",
    "ReadingStuck",
    "ReadingSpikes",
    "ReadingDelayed",
    "HeaterOpen",
    "HeaterShort",
    "DASaturated",
    "CameraLost",
    "AmbientStep",
    "Interlock",
    "FaultyRig",
    "Scenario",
    "ScenarioOutcome",
    "FaultReport",
    "default_scenarios",
    "absurd_readings",
    "recovery_time",
    "RECOVERY_FACTOR",
    "RECOVERY_MARGIN_DEG",
    "RECOVERY_TOLERANCE_DEG",
    "run_scenario",
    "run_suite",
    "BadFileCase",
    "BadParameterCase",
    "make_valid_directory",
    "file_cases",
    "parameter_cases",
    "check_file_case",
    "check_parameter_case",
]

#: The heater's nominal resistance from the paper [ohm].
NOMINAL_HEATER_OHM = 0.8
#: A reading is *absurd* when eq. (14) gives a resistance outside this band,
#: in multiples of the nominal resistance (copper colder than liquid
#: nitrogen, or hotter than about 280 degC), or not a number. The
#: estimator's own plausibility band (``R_o (1 +/- 0.6)``) lies inside, so
#: every absurd reading must be caught by it.
ABSURD_BAND = (0.25, 2.0)


# --------------------------------------------------------------------------- faults
def _check_window(obj: Any) -> None:
    if not (math.isfinite(obj.start_s) and obj.start_s >= 0):
        raise ParameterError(f"{type(obj).__name__}.start_s must be finite and >= 0, got {obj.start_s!r}")
    if not obj.end_s > obj.start_s:
        raise ParameterError(f"{type(obj).__name__}: end_s ({obj.end_s!r}) must be after start_s ({obj.start_s!r})")


@dataclass(frozen=True)
class Fault:
    """A fault active over ``start_s <= t < end_s`` (``end_s`` may be ``inf``).

    For a fault on the drive path the time is that of the command (the drive
    chosen at ``t_k`` and held until ``t_{k+1}``); for a fault on a reading it
    is the time of the reading.
    """

    start_s: float
    end_s: float

    def __post_init__(self) -> None:
        _check_window(self)

    @property
    def kind(self) -> str:
        """Short name of the fault type."""
        return type(self).__name__


@dataclass(frozen=True)
class ReadingLost(Fault):
    """The bridge reading is lost: the AD board returns ``nan`` (a dropped transfer)."""


@dataclass(frozen=True)
class ReadingStuck(Fault):
    """The bridge reading freezes (a hung AD board or multiplexer).

    Attributes
    ----------
    value_V
        The frozen value [V]; ``None`` (default) freezes the last reading
        before the fault.
    """

    value_V: float | None = None


@dataclass(frozen=True)
class ReadingSpikes(Fault):
    """Impulsive interference on the bridge reading (a relay, a motor nearby).

    Each sample in the window is hit with probability ``probability`` by a
    spike uniform in ``+/- amplitude_V``; the result is clipped to the AD
    board's range. The spikes come from their own generator, seeded by
    ``seed``, so a run repeats exactly.
    """

    amplitude_V: float = 5.0
    probability: float = 0.05
    seed: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.amplitude_V) and self.amplitude_V > 0):
            raise ParameterError(f"ReadingSpikes.amplitude_V must be > 0, got {self.amplitude_V!r}")
        if not 0.0 < self.probability <= 1.0:
            raise ParameterError(f"ReadingSpikes.probability must be in (0, 1], got {self.probability!r}")


@dataclass(frozen=True)
class ReadingDelayed(Fault):
    """Samples arrive late: each reading in the window is the one taken ``delay_samples`` earlier.

    This is a congested acquisition link: the controller believes a reading
    belongs to the drive it last sent, but it was excited by an older one.
    """

    delay_samples: int = 5

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (isinstance(self.delay_samples, int) and self.delay_samples >= 1):
            raise ParameterError(f"ReadingDelayed.delay_samples must be an integer >= 1, got {self.delay_samples!r}")


@dataclass(frozen=True)
class HeaterOpen(Fault):
    """The heater winding is open (a broken lead or solder joint).

    Physics: no current flows in the heater arm, so the heater gets no Joule
    heat (the inner rig is driven with 0 V) and the voltage across ``R2`` is
    zero: the bridge reads ``V_out = -(R4/R3) V_e / 2``, for which eq. (14)
    gives an infinite resistance.
    """


@dataclass(frozen=True)
class HeaterShort(Fault):
    """The heater winding is shorted (enamel worn through onto the clamp).

    Physics: the heater's resistance is about 0 ohm, so it dissipates no Joule
    heat (the current, ``V_e / R2``, now heats ``R2`` alone) and the bridge
    reads ``V_out = +(R4/R3) V_e / 2``, for which eq. (14) gives 0 ohm.
    """


@dataclass(frozen=True)
class DASaturated(Fault):
    """The drive stage rails: it ignores the command and applies full scale.

    A failed DA channel or a floating control input of the power amplifier
    drives the amplifier to its maximum: ``full_scale_V`` (the DA board's
    +10 V times the amplifier's gain of 3.5 is 35 V), which the virtual rig's
    amplifier then limits by its 3 A current limit (about 21 V into the
    heater arm, 7 W in the heater). No controller can prevent this: only a
    hardware interlock downstream of the drive stage can (:class:`Interlock`).
    """

    full_scale_V: float = 35.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.full_scale_V) and self.full_scale_V > 0):
            raise ParameterError(f"DASaturated.full_scale_V must be > 0, got {self.full_scale_V!r}")


@dataclass(frozen=True)
class CameraLost(Fault):
    """The thermographic camera stops reporting (``camera_C`` is ``nan``). Controllers never use it."""


@dataclass(frozen=True)
class AmbientStep:
    """The chamber's temperature as a step: ``base_C`` until ``at_s``, then ``base_C + delta_K``.

    An instance is a function of time, so it can be passed as
    ``VirtualRig(ambient=...)``.
    """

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


# --------------------------------------------------------------------------- interlock
@dataclass(frozen=True)
class Interlock:
    """Hardware over-temperature cut-out on the heater arm.

    Design. A window comparator in the sensing module watches the heater arm
    *ratiometrically*: the voltage across ``R2`` against a fixed fraction of
    the drive ``V_e``. ``V_R2 / V_e = R2 / (R_TPF + R2)``, so the comparator
    fires when the heater's resistance exceeds ``trip_ohm``, whatever the
    drive level, and it works on the analog signal, before the AD board, so
    it is blind neither to a railed drive (whose bridge output saturates the
    AD board) nor to a hung computer. When it fires, a monostable opens a
    solid-state relay in series with the drive for ``hold_s``; then the relay
    closes again and the comparator looks anew at the next sample. The
    resistance is the copper winding's own temperature, the hottest part of
    the actuator (the fibre lags it), so tripping on it bounds the fibre's
    temperature too.

    * An open heater (``R`` infinite) trips it, which is harmless; a shorted
      heater (``R`` near 0) does not, and needs no cut-out: it makes no heat.
    * While the relay is open the bridge is not driven, so the controller's
      readings collapse to noise, eq. (14) returns ``R2``, and the estimator
      flags them as absurd: the controller sees the trip as a fault.
    * The comparator is evaluated once per sample (10 ms) in this model; a
      real comparator is faster, so the model is conservative. At the highest
      fault power (7 W into 0.010 J/K of copper) the winding rises about 7 K
      in one sample.
    * Auto re-closing (rather than a latch) lets the rig recover by itself
      when the fault clears; a real rig would add a latching thermal fuse on
      the clamp as a second, independent channel (it shares nothing with the
      bridge), which this model does not need.

    Attributes
    ----------
    trip_C
        Winding temperature at which the comparator fires: 130 degC, 20 K
        under the fibre's 150 degC ceiling, and above both the controllers'
        own soft limit (an estimated 140 degC) and the 66 degC that ``V_max``
        gives in steady state, so it never acts in normal use.
    hold_s
        How long the relay stays open after a trip.
    heater_resistance_ohm, reference_C, tcr_per_K
        The heater's nominal data, from which the threshold resistance is
        set: 0.8 ohm at 25 degC, copper's 0.00393 1/K. A 2 % resistance
        tolerance moves the trip by about 5 K.
    """

    trip_C: float = 130.0
    hold_s: float = 1.0
    heater_resistance_ohm: float = NOMINAL_HEATER_OHM
    reference_C: float = 25.0
    tcr_per_K: float = 0.00393

    def __post_init__(self) -> None:
        for name in ("trip_C", "hold_s", "heater_resistance_ohm", "reference_C", "tcr_per_K"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"Interlock.{name} must be finite, got {getattr(self, name)!r}")
        for name in ("hold_s", "heater_resistance_ohm", "tcr_per_K"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"Interlock.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.trip_C > self.reference_C:
            raise ParameterError(f"Interlock.trip_C ({self.trip_C}) must be above reference_C ({self.reference_C})")

    @property
    def trip_ohm(self) -> float:
        """Heater resistance at which the comparator fires [ohm]."""
        return self.heater_resistance_ohm * (1.0 + self.tcr_per_K * (self.trip_C - self.reference_C))

    def trips(self, R_ohm: float) -> bool:
        """Whether the comparator fires for a heater resistance ``R_ohm`` (``nan`` or ``inf`` fire)."""
        return not R_ohm <= self.trip_ohm

    def hold_samples(self, dt_s: float) -> int:
        """``hold_s`` in whole samples (at least one)."""
        return max(1, int(round(self.hold_s / dt_s)))


# --------------------------------------------------------------------------- the wrapper rig
_READING_FAULTS = (ReadingLost, ReadingStuck, ReadingSpikes, ReadingDelayed, CameraLost)


def _altered(reading: Reading, v_out: float | None = None, camera_C: float | None = None) -> Reading:
    """A copy of ``reading`` with its bridge or camera value replaced (built field by field)."""
    return Reading(reading.v_out if v_out is None else v_out, reading.v_out_opposing, reading.angle_deg,
                   reading.camera_C if camera_C is None else camera_C)


class FaultyRig:
    """A rig with injected faults and an optional interlock, around any other rig.

    Implements :class:`~tpf.rig.Rig`. Each :meth:`step`

    1. takes the commanded drive; a :class:`DASaturated` fault replaces it by
       the stage's full scale;
    2. an open :class:`Interlock` relay replaces it by 0 V;
    3. applies it to the inner rig, except that a :class:`HeaterOpen` or
       :class:`HeaterShort` heater gets no Joule heat (the inner rig is
       driven with 0 V) and its bridge reading is rebuilt for an infinite or
       zero heater resistance (the inner rig's noise and offset are kept);
    4. lets the interlock's comparator look at the heater arm;
    5. applies the reading faults (delay first, then loss, freezing, spikes;
       the camera last).

    Parameters
    ----------
    rig
        The inner rig. If it has ``snapshot()`` (the virtual rig) the wrapper
        passes it on, so :func:`tpf.loop.run` still records the truth; its
        ``v_applied_V`` is then the drive that reached the heater.
    faults
        The faults to inject.
    interlock
        The hardware cut-out, or ``None`` for a rig without one.

    Notes
    -----
    The interlock's comparator needs the heater's resistance as the analog
    circuit sees it. On a rig that exposes its true state (``state.R_ohm``,
    as :class:`~tpf.rig.VirtualRig` does) that is what is used: it is the
    physics the comparator responds to, not information given to a
    controller. On any other rig the comparator falls back on eq. (14)
    applied to the inner reading.

    Examples
    --------
    >>> from tpf.rig import VirtualRig
    >>> rig = FaultyRig(VirtualRig(seed=0), [ReadingLost(0.5, 1.0)])
    >>> first = rig.reset()
    >>> readings = [rig.step(1.0) for _ in range(100)]
    >>> math.isnan(readings[60].v_out), math.isnan(readings[20].v_out)
    (True, False)
    """

    def __init__(self, rig: Rig, faults: Sequence[Fault] = (), interlock: Interlock | None = None) -> None:
        faults = tuple(faults)
        for f in faults:
            if not isinstance(f, Fault):
                raise ParameterError(f"FaultyRig: {f!r} is not a Fault")
        self.inner = rig
        self.faults = faults
        self.interlock = interlock
        self.sample_period_s = float(rig.sample_period_s)
        self.bridge: Bridge = rig.bridge
        snap = getattr(rig, "snapshot", None)
        if snap is not None:
            self.snapshot = snap  # the truth, for evaluation only
        params = getattr(rig, "params", None)
        ins = getattr(params, "instruments", None)
        self._adc_range = float(ins.adc_range_V) if ins is not None else math.inf
        self._adc_lsb = float(ins.adc_lsb_V) if ins is not None else 0.0
        self._offset_V = float(ins.bridge_offset_V) if ins is not None else 0.0
        self._amp_max_V = float(ins.amplifier_max_V) if ins is not None else math.inf
        dt = self.sample_period_s
        self._windows = [(f, int(round(f.start_s / dt)), (int(round(f.end_s / dt)) if math.isfinite(f.end_s)
                                                         else 2**62)) for f in faults]
        self._hold = interlock.hold_samples(dt) if interlock is not None else 0
        self.reset_log()

    # ------------------------------------------------------------------ helpers
    def _active(self, types: tuple[type, ...], k: int) -> list[Fault]:
        return [f for f, k0, k1 in self._windows if k0 <= k < k1 and isinstance(f, types)]

    def _adc(self, v: float) -> float:
        """The AD board: clip to its range and quantise to its counts."""
        lim = self._adc_range
        lsb = self._adc_lsb
        if math.isfinite(lim):
            top = lim - lsb
            v = top if v > top else (-lim if v < -lim else v)
        return ((v / lsb + 0.5) // 1.0) * lsb if lsb > 0 else v

    def _heater_arm_reading(self, undriven_v_out: float, v_e: float, R: float) -> float:
        """Bridge reading for a heater of resistance ``R`` (0 or inf) at drive ``v_e``.

        ``undriven_v_out`` is the inner rig's reading with its heater arm
        undriven: its noise alone. The forward model of the bridge and the
        amplifier offset are added, then the AD board applies again.
        """
        r2 = self.bridge.R2_ohm
        ratio = 0.0 if math.isinf(R) else r2 / (R + r2)
        signal = self.bridge.gain * v_e * (ratio - 0.5) + (self._offset_V if v_e > 0 else 0.0)
        return self._adc(undriven_v_out + signal)

    def _analog_resistance(self, reading: Reading, v_e: float) -> float:
        state = getattr(self.inner, "state", None)
        R = getattr(state, "R_ohm", None)
        if R is not None:
            return float(R)
        br = self.bridge
        den = 2.0 * br.R3_ohm * reading.v_out + br.R4_ohm * v_e
        if not den > 0:
            return math.inf
        return (br.R4_ohm * v_e - 2.0 * br.R3_ohm * reading.v_out) / den * br.R2_ohm

    def reset_log(self) -> None:
        """Forget the per-sample log (done by :meth:`reset`)."""
        self._log: dict[str, list] = {"v_out_V": [], "v_arm_V": [], "interlock_open": [], "fault_active": []}

    def log(self) -> dict[str, np.ndarray]:
        """Per-reading record since the last reset, one entry per reading (the first is ``reset``'s).

        Keys: ``v_out_V`` (the bridge reading delivered), ``v_arm_V`` (the
        drive on the heater arm over the interval that ended at the reading,
        before the amplifier's current limit; ``nan`` for the first reading),
        ``interlock_open`` (the relay was open over that interval) and
        ``fault_active`` (some injected fault touched that reading).
        """
        return {k: np.asarray(v, dtype=float if k.startswith("v_") else bool) for k, v in self._log.items()}

    @property
    def interlock_trips(self) -> int:
        """Number of times the interlock has fired since the last reset."""
        return self._trips

    # ------------------------------------------------------------------ interface
    def reset(self) -> Reading:
        """Reset the inner rig and every fault's state; return the first reading (faults applied)."""
        self._k = 0
        self._open_until = 0
        self._trips = 0
        self._last_clean = None
        self._history: deque = deque(maxlen=1 + max((f.delay_samples for f in self.faults
                                                     if isinstance(f, ReadingDelayed)), default=0))
        self._stuck: dict[int, float] = {}
        self._rngs = {id(f): np.random.default_rng(f.seed) for f in self.faults if isinstance(f, ReadingSpikes)}
        self.reset_log()
        reading = self.inner.reset()
        return self._deliver(reading, 0, v_arm=math.nan, relay_open=False, touched=False)

    def step(self, v_in: float, v_in_opposing: float = 0.0) -> Reading:
        """Apply the (possibly faulted) drive for one sample; return the (possibly faulted) reading."""
        k = self._k
        v = float(v_in)
        touched = False
        sat = self._active((DASaturated,), k)
        if sat:
            v = max(f.full_scale_V for f in sat)
            touched = True
        relay_open = self.interlock is not None and k < self._open_until
        if relay_open:
            v = 0.0
        heater = self._active((HeaterOpen, HeaterShort), k)
        v_arm = min(v, self._amp_max_V) if v > 0 else 0.0
        reading = self.inner.step(0.0 if heater else v, v_in_opposing)
        self._k = k = k + 1
        R_fault = None
        if heater:
            touched = True
            R_fault = math.inf if any(isinstance(f, HeaterOpen) for f in heater) else 0.0
            reading = _altered(reading, v_out=self._heater_arm_reading(reading.v_out, v_arm, R_fault))
        if self.interlock is not None and not relay_open and v_arm > 0:
            R = R_fault if R_fault is not None else self._analog_resistance(reading, v_arm)
            if self.interlock.trips(R):
                self._open_until = k + self._hold
                self._trips += 1
        return self._deliver(reading, k, v_arm=v_arm, relay_open=relay_open, touched=touched)

    def _deliver(self, reading: Reading, k: int, v_arm: float, relay_open: bool, touched: bool) -> Reading:
        self._history.append(reading)
        for f in self._active(_READING_FAULTS, k):
            touched = True
            if isinstance(f, ReadingDelayed):
                hist = self._history
                reading = hist[max(0, len(hist) - 1 - f.delay_samples)]
            elif isinstance(f, ReadingLost):
                reading = _altered(reading, v_out=math.nan)
            elif isinstance(f, ReadingStuck):
                key = id(f)
                if key not in self._stuck:
                    prev = self._last_clean
                    self._stuck[key] = (f.value_V if f.value_V is not None
                                        else (prev.v_out if prev is not None else reading.v_out))
                reading = _altered(reading, v_out=self._stuck[key])
            elif isinstance(f, ReadingSpikes):
                rng = self._rngs[id(f)]
                u, s = rng.random(2)
                if u < f.probability:
                    reading = _altered(reading, v_out=self._adc(reading.v_out + f.amplitude_V * (2.0 * s - 1.0)))
            elif isinstance(f, CameraLost):
                reading = _altered(reading, camera_C=math.nan)
        if not touched:
            self._last_clean = reading
        log = self._log
        log["v_out_V"].append(reading.v_out)
        log["v_arm_V"].append(v_arm)
        log["interlock_open"].append(relay_open)
        log["fault_active"].append(touched)
        return reading

    # ------------------------------------------------------------------ passthrough
    @property
    def time_s(self) -> float:
        """Time of the latest reading [s]."""
        return self._k * self.sample_period_s

    @property
    def state(self):
        """The inner rig's true state (evaluation only), if it has one."""
        return getattr(self.inner, "state", None)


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


def absurd_readings(v_out: np.ndarray, v_excitation: np.ndarray, bridge: Bridge,
                    nominal_ohm: float = NOMINAL_HEATER_OHM) -> np.ndarray:
    """Which readings are absurd: eq. (14) gives ``nan`` or ``R`` outside the band of :data:`ABSURD_BAND`.

    This is the fault suite's own test, independent of the estimator's: the
    band (``0.25`` to ``2`` times the nominal 0.8 ohm: copper colder than
    liquid nitrogen, or hotter than 280 degC) contains the estimator's
    plausibility band ``R_o (1 +/- 0.6)``, so every reading found absurd here
    must also be rejected by the controller.

    Parameters
    ----------
    v_out
        Bridge readings as delivered [V].
    v_excitation
        The drive the controller believes excited each reading (its previous
        command) [V].
    bridge
        The sensing module's resistors.
    nominal_ohm
        The heater's nominal resistance.

    Returns
    -------
    numpy.ndarray of bool
    """
    v_out = np.asarray(v_out, dtype=float)
    v_e = np.asarray(v_excitation, dtype=float)
    lo, hi = ABSURD_BAND
    with np.errstate(all="ignore"):
        R = models.bridge_resistance(v_out, np.where(v_e > 0, v_e, np.nan), bridge)
        return ~(np.isfinite(R) & (R >= lo * nominal_ohm) & (R <= hi * nominal_ohm))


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
              interlock: Interlock | None = Interlock(), config: ControllerConfig | None = None) -> FaultReport:
    """Run every controller through every scenario (default :func:`default_scenarios`).

    Each controller's fault-free run is made once per trajectory and seed and
    shared by the scenarios. A 55 s run takes about 0.2 to 0.3 s, so the
    default suite (ten scenarios, two controllers) takes a few seconds.

    Parameters
    ----------
    thermal, angle
        Identified models (e.g. ``tpf.identify.identify(DIR)``).
    scenarios
        The scenarios (default :func:`default_scenarios`).
    controllers
        Controller names (see :data:`tpf.loop.CONTROLLERS`).
    rig_params, interlock, config
        As for :func:`run_scenario`.

    Examples
    --------
    >>> from tpf.identify import identify             # doctest: +SKIP
    >>> ident = identify("data/identification")       # doctest: +SKIP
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
    outcomes: list[ScenarioOutcome] = []
    runs: dict[tuple[str, str], Any] = {}
    logs: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    nominals: dict[tuple[str, float, int, int], Any] = {}
    for sc in scenarios:
        for kind in controllers:
            key = (kind, sc.frequency_Hz, sc.periods, sc.seed)
            if key not in nominals:
                nominals[key] = _nominal_run(sc, kind, thermal, angle, params, interlock, config)
            outcome, res, log = run_scenario(sc, kind, thermal, angle, params, interlock,
                                             nominal=nominals[key], config=config)
            outcomes.append(outcome)
            runs[(sc.name, kind)] = res
            logs[(sc.name, kind)] = log
    nominal = {kind: res for (kind, *_), res in nominals.items()}
    return FaultReport(tuple(outcomes), runs, logs, nominal)


# --------------------------------------------------------------------------- bad input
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


def make_valid_directory(directory: str | Path, seed: int = 0, duration_s: float = 8.0) -> Path:
    """Write a small, valid identification directory: two short step trials and ``rig.json``.

    The trials (4.0 V and 1.8 V, trial 1) are recorded on the virtual rig
    (:func:`tpf.experiments.run_step_experiment`) for ``duration_s``: the
    5 s rest and the start of the step. Every :class:`BadFileCase` spoils a
    copy of this.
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
