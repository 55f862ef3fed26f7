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
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import models
from ..control.factory import PREDICTIVE_CONTROLLERS, predictive_angle_model
from ..control.interface import FAULT_CALIBRATING, FAULT_NONE
from ..errors import ParameterError
from ..loop import TRAJECTORY_START_S, tracking_run
from ..params import COPPER_TCR_PER_K, AngleModel, Bridge, ControllerConfig, RigParams, ThermalModel
from ..rig.interface import Reading, Rig
from ..rig.virtual import VirtualRig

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
    tcr_per_K: float = COPPER_TCR_PER_K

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
    def protection(self):
        """The inner rig's protection record (:attr:`tpf.rig.VirtualRig.protection`), ``None`` if it keeps none."""
        return getattr(self.inner, "protection", None)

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
